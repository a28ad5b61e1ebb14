"""The CUDA-machine scripts of tools/device, through their CPU dry runs: the benchmark's JSON, the
training call's resume state within what comes back from such a machine, a second call resuming,
the inference file it leaves, the compact image folder, and that they import only what a bare
CUDA machine has (torch, numpy, OpenCV, PyYAML, tqdm, matplotlib, timm, the standard library)."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from dptracker_core.model import build_model, load_checkpoint
from dptracker_core.tracker import Tracker, stored_tracker_settings

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tools" / "device"))

import prepare_images
import resume_state

# What the target machine has besides the standard library, by import name.
AVAILABLE = ("torch", "numpy", "cv2", "yaml", "tqdm", "matplotlib", "timm")
PROJECT = ("dptracker_core", "resume_state", "bench_gpu", "train_gpu", "prepare_images")
# B runs the same code (its 95 M filled weights alone take seconds to make): T only, to stay quick.
BENCH_CONFIGS = ("t:eager:fp32", "t:eager:fp16", "t:cudagraph:fp32", "t:compile-ro:fp32")


# Written as sitecustomize.py ahead of the scripts: records which module imports which (absolute
# imports, by top-level name; lazy ones too) and, at exit, every top-level module that was loaded.
IMPORT_RECORDER = """
import atexit, builtins, json, os, sys
_import, _pairs = builtins.__import__, set()
def _recording(name, globals=None, locals=None, fromlist=(), level=0):
    if level == 0:
        _pairs.add(((globals or {}).get("__name__", "?").partition(".")[0], name.partition(".")[0]))
    return _import(name, globals, locals, fromlist, level)
builtins.__import__ = _recording
def _write():
    loaded = sorted({m.partition(".")[0] for m in sys.modules})
    with open(os.environ["IMPORT_LOG"], "w") as f:
        json.dump({"pairs": sorted(_pairs), "loaded": loaded}, f)
atexit.register(_write)
"""
# Never on a bare CUDA machine (and not wanted there).
UNAVAILABLE = ("rclpy", "rosbags", "openvino", "onnxruntime", "onnx", "aiohttp", "nncf")


def python_env(tmp: Path, **extra) -> dict:
    """The scripts' environment: ``python3`` the venv's, PYTHONPATH=. and the import recorder."""
    (tmp / "recorder").mkdir(parents=True, exist_ok=True)
    (tmp / "recorder" / "sitecustomize.py").write_text(IMPORT_RECORDER)
    return {**os.environ, "PYTHON": sys.executable, "PYTHONPATH": f"{tmp / 'recorder'}{os.pathsep}.",
            "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
            "OMP_NUM_THREADS": "1", "IMPORT_LOG": str(tmp / "imports.json"), **extra}


def run_script(script: str, *args: str, out: Path) -> dict:
    """``bash tools/device/<script> --dry-run`` as on the machine (OUT set); returns the imports."""
    result = subprocess.run(["bash", f"tools/device/{script}", "--dry-run", *args], cwd=REPO,
                            env=python_env(out.parent, OUT=str(out)), capture_output=True, text=True,
                            timeout=240, check=False)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return json.loads((out.parent / "imports.json").read_text())


def foreign_imports(imports: dict) -> set[str]:
    """What the scripts or the project import beyond the standard library and the available
    libraries (what those libraries import themselves is theirs), and unavailable ones loaded at all."""
    ours = set(PROJECT) | {"__main__", "__mp_main__"}
    allowed = set(sys.stdlib_module_names) | set(PROJECT) | set(AVAILABLE)
    direct = {f"{importer} imports {name}" for importer, name in imports["pairs"]
              if importer in ours and name not in allowed}
    return direct | {f"{name} loaded" for name in imports["loaded"] if name in UNAVAILABLE}


def test_import_check_sees_a_foreign_import(tmp_path):
    code = "import json, yaml\nimport pytest\n"
    subprocess.run([sys.executable, "-c", code], env=python_env(tmp_path), check=True, cwd=REPO)
    assert foreign_imports(json.loads((tmp_path / "imports.json").read_text())) == {"__main__ imports pytest"}


# --------------------------------------------------------------------------- benchmark

def finite(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


@pytest.mark.slow
def test_bench_dry_run_writes_the_json_schema(tmp_path):
    out = tmp_path / "out"
    assert not foreign_imports(run_script("bench_gpu.sh", "--configs", *BENCH_CONFIGS, out=out))
    report = json.loads((out / "bench_gpu.json").read_text())
    assert report["dry_run"] is True and report["schema"] == 1
    environment = report["environment"]
    assert environment["torch"] == torch.__version__ and environment["device"] == "cpu"
    assert {"cuda", "device_name", "cudnn"} <= set(environment)
    assert report["reference"]["frames"] == 2
    assert all(v < 1e-3 for v in report["reference"]["cpu_fp32_vs_official_max_px"].values())
    configs = {c["config"]: c for c in report["configs"]}
    assert list(configs) == list(BENCH_CONFIGS)
    for name, entry in configs.items():
        if name == "t:cudagraph:fp32":
            assert entry["status"] == "failed" and "CUDA" in entry["error"]
            continue
        assert entry["status"] == "ok", entry
        for key in ("track_ms", "forward_ms"):
            assert finite(entry[key]["median"]) and 0 < entry[key]["median"] <= entry[key]["p95"]
        assert entry["forward_ms"]["median"] <= entry["track_ms"]["median"]
        assert all(finite(entry["deviation_px"][k]) and entry["deviation_px"][k] >= 0 for k in ("mean", "max"))
        assert entry["frames_timed"] >= 1 and finite(entry["setup_s"])
    # fp32 on the CPU is the reference's computation; fp16 moves the boxes, but a little.
    assert configs["t:eager:fp32"]["deviation_px"]["max"] < 1e-3
    assert configs["t:compile-ro:fp32"]["deviation_px"]["max"] < 1e-3
    assert configs["t:eager:fp16"]["deviation_px"]["max"] < 2.0


# --------------------------------------------------------------------------- images

def write_sources(root: Path) -> None:
    """A tiny stand-in for tools/fetch_image_sources.sh's folder, in the packages' layout."""
    rng = np.random.default_rng(5)

    def photo(path: Path, width: int, height: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        noise = rng.integers(0, 255, (height // 8, width // 8, 3), dtype=np.uint8)
        cv2.imwrite(str(path), cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC))

    def stamp(path: Path, alpha: np.ndarray | None) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        colour = rng.integers(0, 255, (*alpha.shape, 3) if alpha is not None else (60, 60, 3), dtype=np.uint8)
        cv2.imwrite(str(path), np.dstack([colour, alpha]) if alpha is not None else colour)

    disc = (np.hypot(*np.mgrid[-40:40, -30:30]) < 28).astype(np.uint8) * 255
    square = np.zeros((100, 100), np.uint8)
    square[10:90, 10:90] = 255   # opaque once cropped to its alpha
    photo(root / "plasma-workspace-wallpapers/usr/share/wallpapers/Test/contents/images/1024x768.jpg", 1024, 768)
    photo(root / "gnome-backgrounds/usr/share/backgrounds/gnome/test.png", 640, 400)
    photo(root / "mate-backgrounds/usr/share/backgrounds/mate/nature/held_out.jpg", 640, 400)
    stamps = root / "tuxpaint-stamps-default/usr/share/tuxpaint/stamps"
    stamp(stamps / "animals/disc.png", disc)
    stamp(stamps / "food/box.png", square)
    stamp(stamps / "military/vehicles/tank.png", disc)
    stamp(stamps / "plants/no_alpha.png", None)
    stamp(stamps / "vehicles/held_out.png", disc)


@pytest.fixture(scope="module")
def images(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sources")
    write_sources(root)
    output = tmp_path_factory.mktemp("device_data") / "images"
    summary = prepare_images.prepare(root, output)
    assert (summary["backgrounds"], summary["objects"], summary["skipped_without_alpha"]) == (2, 3, 1)
    return output


def test_image_folder_holds_only_training_media_in_the_library_sizes(images):
    from dptracker_core.data.real_scenes import ImageLibrary

    files = sorted(p.relative_to(images).as_posix() for p in images.rglob("*") if p.is_file())
    assert not [f for f in files if "held_out" in f or "mate-backgrounds" in f]
    assert "tuxpaint-stamps-default/usr/share/tuxpaint/stamps/military/vehicles/tank.png" in files
    assert "gnome-backgrounds/usr/share/backgrounds/gnome/test.jpg" in files
    backgrounds, objects = prepare_images.training_patterns(prepare_images.DEFAULT_CONFIG)
    library = ImageLibrary.from_patterns(images, backgrounds, objects)
    assert (len(library.backgrounds), len(library.objects)) == (2, 3)   # the opaque box survives the reader
    assert max(max(b.shape[:2]) for b in library.backgrounds) == 640
    assert max(max(o.shape[:2]) for o in library.objects) <= 128


@pytest.mark.parametrize("relative", ["mate-backgrounds/usr/share/backgrounds/mate/nature/a.jpg",
                                      "tuxpaint-stamps-default/usr/share/tuxpaint/stamps/people/a.png",
                                      "opencv-doc/usr/share/doc/opencv-doc/lena.jpg",
                                      "lomiri-wallpapers-16.04/usr/share/backgrounds/a.jpg"])
def test_held_out_media_are_refused(relative):
    with pytest.raises(prepare_images.PrepareError, match="held-out"):
        prepare_images.check_training_source(Path(relative))


def test_an_unknown_output_folder_is_not_replaced(tmp_path):
    (tmp_path / "mine.txt").write_text("keep")
    with pytest.raises(prepare_images.PrepareError, match="refusing"):
        prepare_images.fresh_output(tmp_path)
    assert (tmp_path / "mine.txt").exists()


# --------------------------------------------------------------------------- resume state

def test_second_moments_survive_in_one_byte_each():
    generator = torch.Generator().manual_seed(0)
    v = torch.exp(torch.randn(5000, generator=generator) * 3)   # some 30 octaves, as Adam's are
    v[:10] = 0
    decoded = resume_state.decode_second_moment(resume_state.encode_second_moment(v))
    assert torch.equal(decoded[:10], torch.zeros(10))
    assert float((decoded[10:] / v[10:] - 1).abs().max()) < 0.07
    # Far below the tensor's largest: raised to the floor, so its steps come out smaller, never larger.
    floor = resume_state.decode_second_moment(resume_state.encode_second_moment(torch.tensor([1.0, 2.0 ** -80])))
    assert float(floor[1]) == pytest.approx(2.0 ** -resume_state.LOG_SPAN, rel=1e-4)
    zeros = resume_state.decode_second_moment(resume_state.encode_second_moment(torch.zeros(3, 4)))
    assert torch.equal(zeros, torch.zeros(3, 4))


def test_parts_join_and_a_damaged_part_is_refused(tmp_path):
    data = bytes(range(256)) * (resume_state.PART_BYTES // 256 + 3)
    parts = resume_state.write_parts(data, tmp_path, "blob")
    assert parts == ["blob.00", "blob.01"]
    digests = {p: resume_state.sha256((tmp_path / p).read_bytes()) for p in parts}
    assert resume_state.read_parts(tmp_path, parts, digests) == data
    (tmp_path / "blob.01").write_bytes(b"short")
    with pytest.raises(ValueError, match="do not match"):
        resume_state.read_parts(tmp_path, parts, digests)


def within_return_limits(folder: Path) -> None:
    sizes = [p.stat().st_size for p in folder.rglob("*") if p.is_file()]
    assert len(sizes) <= 8 and max(sizes) <= 16 * 2 ** 20 and sum(sizes) <= 64 * 2 ** 20, sizes


def log_steps(folder: Path) -> list[int]:
    return [json.loads(line)["step"] for line in (folder / "train_log.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_train_dry_run_resumes_and_leaves_an_inference_file(tmp_path, images):
    first, second = tmp_path / "first" / "out", tmp_path / "second" / "out"
    assert not foreign_imports(run_script("train_gpu.sh", "--images", str(images), out=first))
    within_return_limits(first)
    manifest = json.loads((first / "manifest.json").read_text())
    assert manifest["global_step"] == 2 and log_steps(first) == [2]
    run_script("train_gpu.sh", "--images", str(images), "--resume", str(first), out=second)
    within_return_limits(second)
    manifest = json.loads((second / "manifest.json").read_text())
    assert manifest["global_step"] == 4 and manifest["summary"]["outcome"] == "steps done"
    assert log_steps(second) == [2, 4]
    weights = tmp_path / "dptracker_t.pth"
    weights.write_bytes(b"".join((second / p).read_bytes() for p in manifest["inference_parts"]))
    load_checkpoint(build_model("t", mine=False), weights)   # strict: every key, no MINE network
    tracker = Tracker.from_checkpoint(weights, backend="torch", precision="fp32")
    assert tracker.settings == stored_tracker_settings(REPO / "dptracker_core/assets/dptracker_t_bundled.pth")
    frame = np.full((160, 192, 3), 90, np.uint8)
    frame[60:100, 80:120] = 200
    tracker.initialize(frame, (80, 60, 40, 40))
    assert all(math.isfinite(v) for v in tracker.track(frame).box)


# --------------------------------------------------------------------------- trainer hooks

def test_prerendering_in_processes_gives_the_same_frames():
    from dptracker_core.data.registry import build_dataset
    from dptracker_core.synthetic import NightSequenceConfig
    from dptracker_core.train.trainer import PrerenderedDataset

    source = build_dataset("synthetic", num_sequences=3, seed=77, num_worlds=1,
                           sequence=NightSequenceConfig(width=96, height=80, num_frames=4))
    alone, pooled = PrerenderedDataset(source), PrerenderedDataset(source, workers=2)
    for seq_id in range(3):
        np.testing.assert_array_equal(alone.sequence_info(seq_id).boxes, pooled.sequence_info(seq_id).boxes)
        for frame_id in range(4):
            np.testing.assert_array_equal(alone.load_frame(seq_id, frame_id), pooled.load_frame(seq_id, frame_id))


def test_amp_dtype_is_checked(tmp_path):
    from dptracker_core.train.config import ConfigError, load_config

    config = REPO / "config" / "train_bundled.yaml"
    assert load_config(config, ["train.amp_dtype=bfloat16"]).train.amp_dtype == "bfloat16"
    with pytest.raises(ConfigError, match="amp_dtype"):
        load_config(config, ["train.amp_dtype=float32"])
