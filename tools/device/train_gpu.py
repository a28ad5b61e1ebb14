"""Continue training the bundled DPTracker-T on one CUDA GPU, in time-boxed, resumable calls.

    python3 tools/device/train_gpu.py --out DIR [--resume STATE_DIR] [--minutes 8] [--batch 128]

The objective, data mix and optimizer are those of config/train_bundled.yaml (full training on
real scenes and the synthetic city, AdamW with a cosine schedule), here with bf16 autocast, a
larger batch, DataLoader workers and a schedule of --total-steps spread over as many calls as it
takes. Every call starts from the bundled model or from --resume (an earlier call's output), trains
until --minutes have passed since it started, and leaves in --out: the fp16 inference file in parts
(``cat dptracker_t.pth.* > dptracker_t.pth``), the resume state (see resume_state.py), the training
log (JSON lines) and manifest.json. --dry-run: two steps of batch 2 on the CPU, through the same code.
"""
from __future__ import annotations

import argparse
import io
import json
import math
import os
import sys
import tempfile
import time
import zlib
from pathlib import Path

import cv2
import resume_state as rs
import torch

from dptracker_core.assets import bundled_checkpoint
from dptracker_core.data.pairs import worker_seed
from dptracker_core.model import read_checkpoint, save_checkpoint
from dptracker_core.model.config import SEARCH_SIZE, TEMPLATE_SIZE
from dptracker_core.train.config import load_config
from dptracker_core.train.trainer import (
    RankBatchSampler,
    Trainer,
    export_inference_weights,
    rng_state,
    seed_everything,
    set_rng_state,
    set_train_mode,
)

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "train_bundled.yaml"
INFERENCE = "dptracker_t.pth"
STATE = "state.pt.zlib"
LOG = "train_log.jsonl"
MINE_PREFIX = "global_stat_x."
# The dry run: tiny scenes and city, two steps of batch 2, so that it takes seconds on a CPU.
DRY_RUN = {"batch": 2, "steps": 2, "workers": 2, "total_steps": 50, "warmup_steps": 1}
DRY_RUN_OVERRIDES = ["data.datasets.0.options.scene={width: 192, height: 160, num_frames: 20}",
                     ("data.datasets.1.options={num_sequences: 2, seed: 1000, num_worlds: 1, "
                      "sequence: {width: 192, height: 160, num_frames: 20}}"),
                     "data.min_sequence_length=10", "data.max_gap=10",
                     # bf16 autocast on a CPU without bf16 arithmetic is emulated, ~5x slower.
                     "train.cpu_bf16=false"]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="an empty folder for what the call leaves")
    parser.add_argument("--resume", type=Path, help="the files an earlier call left in its --out")
    parser.add_argument("--images", type=Path, default=REPO / ".device_data" / "images",
                        help="tools/device/prepare_images.py's folder")
    parser.add_argument("--start", type=Path, default=bundled_checkpoint(), help="weights of a first call")
    parser.add_argument("--minutes", type=float, default=8.0,
                        help="stop training this long after the start (outputs take under a minute more)")
    parser.add_argument("--batch", type=int, default=128, help="pairs per step")
    parser.add_argument("--workers", type=int, default=14, help="DataLoader processes that make the pairs")
    parser.add_argument("--prerender-workers", type=int, default=15, help="processes that prerender the city")
    parser.add_argument("--lr", type=float, default=1e-4, help="peak learning rate (the bundled run's was 3e-4)")
    parser.add_argument("--warmup-steps", type=int, default=50)
    parser.add_argument("--total-steps", type=int, default=1500,
                        help="length of the whole cosine schedule, over as many calls as it takes")
    parser.add_argument("--steps", type=int, default=0, help="at most this many steps in this call (0: no limit)")
    parser.add_argument("--log-seconds", type=float, default=20.0, help="a log line this often")
    parser.add_argument("--seed", type=int, default=12, help="seed of the pair stream (the bundled run's: 11)")
    parser.add_argument("--dry-run", action="store_true", help="two steps of batch 2 on the CPU")
    args = parser.parse_args(argv)
    if args.dry_run:
        for key, value in DRY_RUN.items():
            setattr(args, key, value)
    return args


# --------------------------------------------------------------------------- setup

def trainer_config(args: argparse.Namespace, start: Path, scratch: Path):
    """config/train_bundled.yaml with this call's device, batch, schedule and data settings."""
    device = "cpu" if args.dry_run else "cuda"
    overrides = [f"device={device}", f"output_dir={scratch}", f"seed={args.seed}",
                 f"model.pretrained={start}",
                 # One epoch spans the whole schedule: the pair stream continues across calls.
                 f"data.samples_per_epoch={args.total_steps * args.batch}", "data.datasets.0.prerender=none",
                 f"data.prerender_workers={0 if args.dry_run else args.prerender_workers}",
                 f"train.batch_size={args.batch}", f"train.lr={args.lr}", "train.epochs=1",
                 f"train.warmup_iters={args.warmup_steps}", "train.amp_dtype=bfloat16",
                 f"train.num_threads={1 if args.dry_run else 4}", "train.progress=false"]
    return load_config(CONFIG, overrides + (DRY_RUN_OVERRIDES if args.dry_run else []),
                       [f"real_scenes={args.images}"])


def start_weights(args: argparse.Namespace, state: dict | None, scratch: Path) -> Path:
    if state is None:
        return args.start
    path = scratch / INFERENCE
    manifest = state["manifest"]
    path.write_bytes(rs.read_parts(args.resume, manifest["inference_parts"], rs.digests(manifest)))
    return path


def load_state(folder: Path | None) -> dict | None:
    if folder is None:
        return None
    manifest = rs.read_manifest(folder)
    data = zlib.decompress(rs.read_parts(folder, manifest["state_parts"], rs.digests(manifest)))
    state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    return {**state, "manifest": manifest}


def restore(trainer: Trainer, state: dict) -> None:
    """Optimizer (second moments, step counts, groups), schedule, RNG and counters of an earlier call."""
    names = optimizer_names(trainer)
    if state["parameter_names"] != names:
        raise ValueError("the resume state was written for another network or optimizer layout")
    optimizer_state = {}
    for index, entry in state["moments"].items():
        v = rs.decode_second_moment(entry)   # load_state_dict moves it to its parameter's device
        optimizer_state[index] = {"step": torch.tensor(entry["step"], dtype=torch.float32),
                                  "exp_avg": torch.zeros_like(v), "exp_avg_sq": v}
    trainer.optimizer.load_state_dict({"state": optimizer_state, "param_groups": state["param_groups"]})
    trainer.scheduler.load_state_dict(state["scheduler"])
    set_rng_state(state["rng"], trainer.device)
    trainer.global_step = trainer.iteration = int(state["global_step"])


def optimizer_names(trainer: Trainer) -> list[str]:
    """Parameter names in the optimizer's index order."""
    by_id = {id(p): name for name, p in trainer.net.named_parameters()}
    return [by_id[id(p)] for group in trainer.optimizer.param_groups for p in group["params"]]


def batches_in_flight(workers: int, batch: int, shm: Path = Path("/dev/shm")) -> tuple[int, int]:
    """(workers, batches each may have ready) that fit in the shared memory the batches pass
    through: a batch of 128 float32 pairs is 126 MB, and containers often have little of it."""
    if not workers or not shm.is_dir():
        return workers, 2
    stat = os.statvfs(shm)
    room = stat.f_bavail * stat.f_frsize // 2   # half of it: the pinned copies and torch's own margin
    batch_bytes = batch * 4 * 3 * (TEMPLATE_SIZE ** 2 + SEARCH_SIZE ** 2)
    prefetch = min(4, room // (workers * batch_bytes))
    if prefetch >= 1:
        return workers, prefetch
    return max(1, room // batch_bytes), 1


def make_loader(trainer: Trainer, args: argparse.Namespace) -> torch.utils.data.DataLoader:
    seed = trainer.config.seed
    workers, prefetch = batches_in_flight(args.workers, args.batch)
    if workers != args.workers or prefetch < 2:
        print(f"[train_gpu] shared memory holds few batches: {workers} workers, {prefetch} batch(es) each "
              "in flight", flush=True)
    last = args.total_steps if not args.steps else min(args.total_steps, trainer.global_step + args.steps)
    sampler = RankBatchSampler(args.batch, last, 0, 1, start=trainer.global_step)

    def start_worker(worker_id: int) -> None:
        seed_everything(worker_seed(seed, 0, worker_id, workers))
        cv2.setNumThreads(1)   # one process per core already

    return torch.utils.data.DataLoader(trainer.dataset, batch_sampler=sampler, num_workers=workers,
                                       worker_init_fn=start_worker if workers else None,
                                       pin_memory=trainer.device.type == "cuda",
                                       prefetch_factor=prefetch if workers else None)


# --------------------------------------------------------------------------- training

class Progress:
    """Pairs per second and the share of time spent waiting for data, per log interval."""

    def __init__(self, log_seconds: float, start: float):
        self.log_seconds, self.start = log_seconds, start
        self.mark, self.pairs, self.wait = time.monotonic(), 0, 0.0

    def due(self, now: float) -> bool:
        return now - self.mark >= self.log_seconds

    def row(self, now: float, step: int, status: dict) -> dict:
        span = max(now - self.mark, 1e-9)
        row = {"step": step, "elapsed_s": round(now - self.start, 1), "pairs_per_s": round(self.pairs / span, 1),
               "data_wait_share": round(self.wait / span, 3),
               **{k: (round(v, 6) if isinstance(v, float) else v) for k, v in status.items()}}
        if torch.cuda.is_initialized():   # for sizing the batch
            row["gpu_peak_memory_gb"] = round(torch.cuda.max_memory_allocated() / 2 ** 30, 2)
        self.mark, self.pairs, self.wait = now, 0, 0.0
        return row


def train(trainer: Trainer, args: argparse.Namespace, deadline: float, start: float, log_file) -> dict:
    """Steps until the deadline, the step limit or the end of the schedule; returns the outcome."""
    set_train_mode(trainer.net, trainer.config.mode, trainer.config.train.frozen_modules_eval)
    progress = Progress(args.log_seconds, start)
    loader = iter(make_loader(trainer, args))
    outcome, status = "steps done", {}
    while True:
        waited = time.monotonic()
        batch = next(loader, None)
        if batch is None:
            outcome = "schedule complete" if trainer.global_step >= args.total_steps else outcome
            break
        progress.wait += time.monotonic() - waited
        try:
            status = trainer.train_step(batch)
        except FloatingPointError as error:   # the weights are still those of the last good step
            outcome = f"stopped: {error}"
            break
        trainer.global_step += 1
        trainer.iteration += 1
        progress.pairs += args.batch
        now = time.monotonic()
        if progress.due(now) or now >= deadline:
            emit(progress.row(now, trainer.global_step, status), log_file)
        if now >= deadline:
            outcome = "time budget reached"
            break
    del loader   # ends the workers before the outputs are written
    if progress.pairs:
        emit(progress.row(time.monotonic(), trainer.global_step, status), log_file)
    return {"outcome": outcome, "global_step": trainer.global_step, **status}


def emit(row: dict, log_file) -> None:
    log_file.write(json.dumps(row) + "\n")
    log_file.flush()
    print(f"[train_gpu] step {row['step']}: {row['pairs_per_s']:.1f} pairs/s, waiting for data "
          f"{row['data_wait_share']:.0%} of the time, loss {row.get('loss/total', math.nan):.4f}, "
          f"iou {row.get('iou', math.nan):.3f}, lr {row.get('lr', math.nan):.2e}", flush=True)


# --------------------------------------------------------------------------- outputs

def write_outputs(trainer: Trainer, args: argparse.Namespace, start: Path, scratch: Path, summary: dict) -> dict:
    checkpoint = scratch / "last.pth.tar"
    save_checkpoint(checkpoint, trainer.net, epoch=0, iteration=trainer.global_step,
                    global_step=trainer.global_step, net_type=trainer.net_type, mode=trainer.config.mode)
    tracker_settings = read_checkpoint(start).get("tracker")   # the settings the start weights were chosen with
    inference = scratch / INFERENCE
    export_inference_weights(checkpoint, inference, variant="t", tracker=tracker_settings)
    inference_parts = rs.write_parts(inference.read_bytes(), args.out, INFERENCE)
    buffer = io.BytesIO()
    torch.save(resume_payload(trainer, args), buffer)
    # The one-byte moments compress by about a third; the inference file stays as the tracker reads it.
    state_parts = rs.write_parts(zlib.compress(buffer.getvalue(), 6), args.out, STATE)
    manifest = {"global_step": trainer.global_step, "total_steps": args.total_steps, "batch": args.batch,
                "inference_parts": inference_parts, "state_parts": state_parts, "log": LOG,
                "join": f"cat {INFERENCE}.* > {INFERENCE}", "summary": summary}
    manifest = rs.write_manifest(args.out, manifest)
    problems = rs.limit_problems(args.out)
    if problems:
        raise RuntimeError(f"{args.out} would not come back whole: {'; '.join(problems)}")
    return manifest


def resume_payload(trainer: Trainer, args: argparse.Namespace) -> dict:
    names = optimizer_names(trainer)
    saved = trainer.optimizer.state_dict()
    moments = {index: {**rs.encode_second_moment(entry["exp_avg_sq"]), "step": float(entry["step"])}
               for index, entry in saved["state"].items() if not names[index].startswith(MINE_PREFIX)}
    return {"global_step": trainer.global_step, "batch": args.batch, "seed": trainer.config.seed,
            "parameter_names": names, "param_groups": saved["param_groups"], "moments": moments,
            "scheduler": trainer.scheduler.state_dict(), "rng": rng_state(trainer.device)}


def carry_log(args: argparse.Namespace):
    """This call's log file, holding the earlier calls' lines first."""
    path = args.out / LOG
    if args.resume is not None and (args.resume / LOG).is_file():
        path.write_text((args.resume / LOG).read_text())
    return open(path, "a")


def check_out(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    if any(folder.iterdir()):
        raise SystemExit(f"train_gpu: {folder} is not empty; give an empty folder for this call's files")


def main(argv: list[str] | None = None) -> int:
    start = time.monotonic()
    args = parse_args(argv)
    deadline = start + 60 * args.minutes
    check_out(args.out)
    cv2.setNumThreads(1)   # the forked pair workers inherit it
    if not args.dry_run:
        torch.backends.cudnn.benchmark = True   # the crops have fixed sizes
        torch.backends.cuda.matmul.allow_tf32 = True
    state = load_state(args.resume)
    if state is not None and state["batch"] != args.batch:
        print(f"[train_gpu] the state was trained with batch {state['batch']}; the pair stream continues "
              f"at step {state['global_step']} x {args.batch}", flush=True)
    with tempfile.TemporaryDirectory(prefix="train_gpu_") as tmp:
        scratch = Path(tmp)
        weights = start_weights(args, state, scratch)
        trainer = Trainer(trainer_config(args, weights, scratch))
        if state is not None:
            restore(trainer, state)
        where = torch.cuda.get_device_name() if trainer.device.type == "cuda" else "the CPU"
        print(f"[train_gpu] step {trainer.global_step} of {args.total_steps} on {where}, batch {args.batch}, "
              f"set up in {time.monotonic() - start:.0f} s, training until {args.minutes:g} min", flush=True)
        with carry_log(args) as log_file:
            summary = train(trainer, args, deadline, start, log_file)
        summary["wall_s"] = round(time.monotonic() - start, 1)
        manifest = write_outputs(trainer, args, weights, scratch, summary)
    print(json.dumps({"out": str(args.out), **manifest["summary"], "files": manifest["files"]}), flush=True)
    return 0 if not summary["outcome"].startswith("stopped") else 1


if __name__ == "__main__":
    sys.exit(main())
