"""Trainer tests: prompt-mode freezing, the loss combination, DDP (2-process gloo under torchrun)
equals one process with the same global batch, exact resume after SIGKILL, config handling.
Tiny CPU runs: DPTracker-T, batch 2-4, a few iterations on small synthetic night frames."""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

from dptracker_core.model import build_model
from dptracker_core.model.checkpoint import read_checkpoint
from dptracker_core.train.config import ConfigError, load_config
from dptracker_core.train.trainer import (
    PROMPT_KEYS,
    RankBatchSampler,
    Trainer,
    configure_trainable,
    export_inference_weights,
    set_train_mode,
    trainable_names,
)

REPO = Path(__file__).resolve().parent.parent


def tiny_config(tmp_path: Path, **sections) -> Path:
    tree = {
        "mode": "full", "seed": 3, "device": "cpu", "output_dir": str(tmp_path / "out"),
        "model": {"variant": "t"},
        "data": {"datasets": [{"name": "synthetic", "options": {
            "num_sequences": 3, "seed": 500, "num_worlds": 1,
            "sequence": {"width": 192, "height": 160, "num_frames": 20}}}],
            "samples_per_epoch": 6, "max_gap": 10, "min_sequence_length": 10},
        "train": {"epochs": 1, "batch_size": 2, "num_threads": 1, "progress": False},
    }
    for key, value in sections.items():
        if isinstance(value, dict):
            tree.setdefault(key, {}).update(value)
        else:
            tree[key] = value
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def run_cli(args: list[str], cwd: Path = REPO, torchrun: int = 0, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    if torchrun:
        command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={torchrun}",
                   "-m", "dptracker_core.train.cli", *args]
    else:
        command = [sys.executable, "-m", "dptracker_core.train.cli", *args]
    result = subprocess.run(command, cwd=cwd, env=env, check=False, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def read_log(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


LOSS_COLUMNS = ("loss/total", "loss/giou", "loss/l1", "loss/focal", "loss/activeness", "loss/mine", "iou")


# --------------------------------------------------------------------------- prompt mode

def test_prompt_mode_trains_exactly_the_official_prompt_parameters():
    net = build_model("t")
    names = configure_trainable(net, "prompt")
    assert names == sorted(trainable_names(net, "prompt"))
    for name, parameter in net.named_parameters():
        is_prompt = any(k in name for k in PROMPT_KEYS)
        assert parameter.requires_grad == is_prompt, name
        if is_prompt:
            assert any(k in name for k in ("illumination_prompter", "view_prompter", "illublock", "viewblock")), name
    frozen = [n for n, p in net.named_parameters() if not p.requires_grad]
    assert any("active_score_module" in n for n in frozen) and any(n.startswith("global_stat_x.") for n in frozen)
    assert any(n.startswith("box_head.") for n in frozen) and "backbone.patch_embed.proj.weight" in frozen
    set_train_mode(net, "prompt")   # as the official trainer: the whole network in training mode
    assert all(module.training for module in net.modules())
    set_train_mode(net, "prompt", frozen_modules_eval=True)
    assert net.backbone.training and net.backbone.view_prompter.training
    assert not net.box_head.training and not net.global_stat_x.training


def head_batchnorm_statistics(net) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in net.box_head.state_dict().items() if "running_" in k}


@pytest.mark.parametrize("frozen_modules_eval", [False, True], ids=["official", "frozen_eval"])
def test_prompt_step_moves_the_frozen_head_statistics_as_the_official_trainer(tmp_path, frozen_modules_eval):
    config = load_config(tiny_config(tmp_path, mode="prompt", train={"frozen_modules_eval": frozen_modules_eval}))
    trainer = Trainer(config)
    before = head_batchnorm_statistics(trainer.net)
    assert before, "the head has no BatchNorm"
    set_train_mode(trainer.net, "prompt", config.train.frozen_modules_eval)
    trainer.train_step(torch.utils.data.default_collate([trainer.dataset[0], trainer.dataset[1]]))
    after = head_batchnorm_statistics(trainer.net)
    moved = {k for k in before if not torch.equal(before[k], after[k])}
    if frozen_modules_eval:
        assert not moved, f"frozen head BatchNorm statistics moved: {sorted(moved)}"
    else:
        assert moved == set(before), f"head BatchNorm statistics that did not follow the batch: {set(before) - moved}"


def test_one_prompt_step_changes_only_prompt_parameters(tmp_path):
    config = load_config(tiny_config(tmp_path, mode="prompt", train={"frozen_modules_eval": True}))
    trainer = Trainer(config)
    before = {k: v.clone() for k, v in trainer.net.state_dict().items()}
    set_train_mode(trainer.net, "prompt", config.train.frozen_modules_eval)
    batch = torch.utils.data.default_collate([trainer.dataset[0], trainer.dataset[1]])
    status = trainer.train_step(batch)
    assert torch.isfinite(torch.tensor(status["loss/total"]))
    after = trainer.net.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    params = dict(trainer.net.named_parameters())
    prompt = {n for n in params if any(k in n for k in PROMPT_KEYS)}
    assert changed - prompt <= {k for k in changed if "view_prompter" in k and "running" in k or
                                "num_batches_tracked" in k and "view_prompter" in k}, sorted(changed - prompt)[:10]
    assert not {k for k in changed if k.startswith("box_head.")}, "frozen head BatchNorm statistics moved"
    changed_prompt = changed & prompt
    assert len(changed_prompt) > 0.9 * len(prompt), f"{len(changed_prompt)} of {len(prompt)} prompt tensors moved"
    assert any("view_prompter" in k and "running_mean" in k for k in changed), "view prompter BN stats not updated"


# --------------------------------------------------------------------------- the loss combination

def test_trainer_combines_the_loss_terms_with_the_configured_weights(tmp_path):
    config = load_config(tiny_config(tmp_path))
    trainer = Trainer(config)
    batch = torch.utils.data.default_collate([trainer.dataset[0], trainer.dataset[1]])
    trainer.net.train()
    with torch.no_grad():
        total, status = trainer.step_module(batch)
    expected = (2 * status["loss/giou"] + 5 * status["loss/l1"] + 1 * status["loss/focal"]
                + 50 * status["loss/activeness"] + 1e-4 * status["loss/mine"])
    assert float(total) == pytest.approx(expected, rel=1e-5)
    assert set(status) >= {"loss/giou", "loss/l1", "loss/focal", "loss/activeness", "loss/mine", "iou"}

    # Hand-made case: a perfect box prediction leaves only focal, activeness and MINE terms;
    # weights from the config reach the loss.
    config = load_config(tiny_config(tmp_path), ["loss.mine=0", "loss.activeness=10", "loss.activeness_target=0.5"])
    trainer = Trainer(config)
    outputs_box = torch.tensor([[[0.5, 0.5, 0.2, 0.2]]]).repeat(2, 1, 1)
    heatmap = torch.zeros(2, 16, 16)
    heatmap[:, 8, 8] = 1
    score = torch.full((2, 1, 16, 16), 1e-4)
    score[:, :, 8, 8] = 1 - 1e-4
    outputs = {"pred_boxes": outputs_box, "score_map": score,
               "probs_active": [torch.full((2, 1), 0.75)] * 10, "backbone_feat": torch.zeros(2, 320, 192)}
    hand = {"search_anno": torch.tensor([[0.4, 0.4, 0.2, 0.2]] * 2), "template_anno": torch.tensor([[0.25, 0.25, 0.5, 0.5]] * 2),
            "heatmap": heatmap}
    total, status = trainer.step_module.loss(outputs, hand)
    assert status["loss/giou"] == pytest.approx(0, abs=1e-6) and status["loss/l1"] == pytest.approx(0, abs=1e-6)
    assert "loss/mine" not in status
    assert status["loss/activeness"] == pytest.approx(0.25, abs=1e-6)
    assert float(total) == pytest.approx(status["loss/focal"] + 10 * 0.25, rel=1e-5)


# --------------------------------------------------------------------------- distributed

def test_rank_batches_partition_the_global_batch():
    shards = [list(RankBatchSampler(6, 3, r, 3)) for r in range(3)]
    for k in range(3):
        assert sorted(item for s in shards for item in s[k]) == list(range(6 * k, 6 * k + 6))
    assert list(RankBatchSampler(4, 3, 1, 2, start=2)) == [[9, 11]]
    with pytest.raises(ValueError):
        RankBatchSampler(5, 1, 0, 2)


@pytest.mark.slow
def test_two_process_gloo_run_equals_one_process_with_the_same_global_batch(tmp_path):
    # MINE's mismatched pairs are formed within each rank's local batch (as officially), which
    # makes that one term depend on the split: it is switched off here; BatchNorms are synchronised.
    overrides = ["loss.mine=0", "train.batch_size=4", "data.samples_per_epoch=8", "train.epochs=1"]
    config = tiny_config(tmp_path)
    run_cli(["--config", str(config), "--output", str(tmp_path / "one"), *overrides])
    run_cli(["--config", str(config), "--output", str(tmp_path / "two"), *overrides], torchrun=2)
    one = read_checkpoint(tmp_path / "one" / "checkpoints" / "last.pth.tar")
    two = read_checkpoint(tmp_path / "two" / "checkpoints" / "last.pth.tar")
    assert one["global_step"] == two["global_step"] == 2 and two["world_size"] == 2
    initial = Trainer(load_config(config, ["train.batch_size=4", "data.samples_per_epoch=8"])).net.state_dict()
    # Adam turns rounding-level gradients into lr-sized steps (e.g. conv biases in front of a
    # BatchNorm, whose true gradient is 0), so single elements may differ by ~lr; the trajectory as
    # a whole must agree: the parameter difference is a tiny fraction of the parameter updates.
    difference_sq = update_sq = 0.0
    for key, value in one["net"].items():
        if not value.is_floating_point():
            assert torch.equal(value, two["net"][key]), key
            continue
        difference_sq += float((value - two["net"][key]).double().norm() ** 2)
        update_sq += float((value - initial[key]).double().norm() ** 2)
    assert update_sq > 0
    assert (difference_sq / update_sq) ** 0.5 < 5e-3
    # Same losses, iteration by iteration (rank-averaged in the 2-process log).
    rows_one, rows_two = read_log(tmp_path / "one" / "log.csv"), read_log(tmp_path / "two" / "log.csv")
    for a, b in zip(rows_one, rows_two, strict=True):
        for column in ("loss/total", "loss/giou", "loss/l1", "loss/focal", "loss/activeness", "grad_norm"):
            assert float(a[column]) == pytest.approx(float(b[column]), rel=1e-3), (a["global_step"], column)


# --------------------------------------------------------------------------- resume

@pytest.mark.slow
def test_resume_after_sigkill_continues_with_identical_losses(tmp_path):
    # Two epochs of three iterations: killed once the first epoch's checkpoint is written.
    config = tiny_config(tmp_path, train={"epochs": 2, "batch_size": 2, "num_threads": 1, "progress": False})
    run_cli(["--config", str(config), "--output", str(tmp_path / "straight")])

    killed = tmp_path / "killed"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    process = subprocess.Popen([sys.executable, "-m", "dptracker_core.train.cli", "--config", str(config),
                                "--output", str(killed)], cwd=REPO, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    epoch_file = killed / "checkpoints" / "DPTrackerT_ep0001.pth.tar"
    deadline = time.time() + 240
    while not epoch_file.exists() and process.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert process.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    state = read_checkpoint(killed / "checkpoints" / "last.pth.tar")
    assert state["epoch"] == 1
    assert set(state) >= {"net", "epoch", "optimizer", "scheduler", "rng"}

    run_cli(["--config", str(config), "--output", str(killed), "--resume", "auto"])
    straight, resumed = read_log(tmp_path / "straight" / "log.csv"), read_log(killed / "log.csv")
    assert [r["global_step"] for r in resumed] == [str(s) for s in range(1, 7)]
    for a, b in zip(straight, resumed, strict=True):
        for column in LOSS_COLUMNS + ("lr",):
            assert a[column] == b[column], (a["global_step"], column, a[column], b[column])
    final_straight = read_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pth.tar")["net"]
    final_resumed = read_checkpoint(killed / "checkpoints" / "last.pth.tar")["net"]
    assert all(torch.equal(final_straight[k], final_resumed[k]) for k in final_straight)


@pytest.mark.slow
def test_time_box_checkpoints_mid_epoch_and_resumes(tmp_path):
    config = tiny_config(tmp_path, train={"epochs": 2, "batch_size": 2, "num_threads": 1, "progress": False,
                                          "max_minutes": 1e-4}, data={"samples_per_epoch": 4})
    out = tmp_path / "boxed"
    run_cli(["--config", str(config), "--output", str(out)])
    state = read_checkpoint(out / "checkpoints" / "last.pth.tar")
    assert (state["epoch"], state["iteration"], state["global_step"]) == (0, 1, 1)
    run_cli(["--config", str(config), "--output", str(out), "--resume", "auto", "train.max_minutes=0"])
    state = read_checkpoint(out / "checkpoints" / "last.pth.tar")
    assert (state["epoch"], state["iteration"], state["global_step"]) == (2, 0, 4)


# --------------------------------------------------------------------------- config

def test_config_files_load_and_reject_typos(tmp_path):
    configs = sorted((REPO / "config").glob("train_*.yaml"))
    assert len(configs) >= 11
    for path in configs:
        assert load_config(path).data.datasets, path.name
    # The distractor-aware scene options are SceneConfig fields (RealSceneDataset builds it from them).
    from dptracker_core.data.real_scenes import SceneConfig

    scene = load_config(REPO / "config" / "train_distractor.yaml").data.datasets[0].options["scene"]
    assert SceneConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in scene.items()}).distractor_offset == (0.8, 2.0)
    scene = load_config(REPO / "config" / "train_negatives.yaml").data.datasets[0].options["scene"]
    assert SceneConfig(**scene).region_look_alike_probability == 0.8
    # The search crop's jitter reaches the pair sampler.
    from dptracker_core.train.trainer import pair_processing

    search = pair_processing(load_config(REPO / "config" / "train_scale.yaml", ["data.search_center_jitter=2.0"])).search
    assert (search.scale_jitter, search.center_jitter, search.factor) == (0.4, 2.0, 4.0)
    assert pair_processing(load_config(REPO / "config" / "train_distractor.yaml")).search.scale_jitter == 0.25
    t = load_config(REPO / "config" / "train_t.yaml", ["train.lr=1e-3"], ["got10k=/somewhere/GOT-10k"])
    assert t.train.lr == 1e-3 and t.mode == "prompt"
    assert [d.options["root"] for d in t.data.datasets if d.name == "got10k"] == ["/somewhere/GOT-10k"]
    with pytest.raises(ConfigError, match="lrr"):
        load_config(REPO / "config" / "train_t.yaml", ["train.lrr=1"])
    with pytest.raises(ConfigError, match="nosuch"):
        load_config(REPO / "config" / "train_t.yaml", [], ["nosuch=/x"])


def test_no_training_config_trains_on_evaluation_media():
    from dptracker_core.data.real_scenes import evaluation_only

    patterns = [(path.name, pattern) for path in sorted((REPO / "config").glob("train_*.yaml"))
                for dataset in load_config(path).data.datasets if dataset.name == "real_scenes"
                for pattern in dataset.options["backgrounds"] + dataset.options["objects"]]
    assert any("wesnoth" in pattern for _, pattern in patterns)
    assert [entry for entry in patterns if evaluation_only(entry[1])] == []


def test_missing_dataset_root_is_a_clear_error(tmp_path, capsys):
    from dptracker_core.train.cli import main

    assert main(["--config", str(REPO / "config" / "train_t.yaml"), "--root", f"lasot={tmp_path / 'absent'}",
                 "model.pretrained=null"]) == 2
    assert str(tmp_path / "absent") in capsys.readouterr().err
    assert main(["--config", str(REPO / "config" / "train_t.yaml"), f"model.pretrained={tmp_path / 'none.pth'}"]) == 2
    assert "none.pth" in capsys.readouterr().err


# --------------------------------------------------------------------------- inference files

def test_inference_file_of_several_checkpoints_holds_their_mean_weights(tmp_path):
    from dptracker_core.model import load_checkpoint, save_checkpoint

    nets = [build_model("t"), build_model("t")]
    with torch.no_grad():
        for value, net in zip((1.0, 3.0), nets, strict=True):
            for parameter in net.parameters():
                parameter.fill_(value)
    paths = [tmp_path / "ep1.pth.tar", tmp_path / "ep2.pth.tar"]
    for epoch, (net, path) in enumerate(zip(nets, paths, strict=True), 1):
        save_checkpoint(path, net, epoch=epoch)
    meta = export_inference_weights(paths, tmp_path / "mean.pth", dtype=torch.float32, tracker={"size_update_rate": 0.1})
    assert meta["epoch"] == 2 and meta["averaged_from"] == ["ep1.pth.tar", "ep2.pth.tar"]
    mean = build_model("t", mine=False)
    load_checkpoint(mean, tmp_path / "mean.pth")
    assert all(torch.equal(p, torch.full_like(p, 2.0)) for p in mean.parameters())
    # One checkpoint: its own weights, no averaging recorded.
    assert "averaged_from" not in export_inference_weights(paths[1], tmp_path / "one.pth", dtype=torch.float32)
    load_checkpoint(mean, tmp_path / "one.pth")
    assert all(torch.equal(p, torch.full_like(p, 3.0)) for p in mean.parameters())
    with pytest.raises(ValueError, match="no checkpoint"):
        export_inference_weights([], tmp_path / "none.pth")
