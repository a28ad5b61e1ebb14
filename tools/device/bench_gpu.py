"""Per-frame speed of DPTracker-T and -B on one CUDA GPU: fp32, bf16 and fp16, CUDA graphs, torch.compile.

    python3 tools/device/bench_gpu.py --out DIR [--budget-s 270] [--configs t:eager:fp16 ...] [--dry-run]

Every configuration ``variant:mode:precision`` runs in a process of its own (forked; this process
never touches CUDA), so that a failed CUDA graph capture or a slow compile costs only that
configuration; a failure is recorded with its message and the next one runs. Modes: ``eager`` (the
project's torch backend), ``cudagraph`` (the search step captured once as a CUDA graph and
replayed), ``compile`` and ``compile-ro`` (torch.compile of the search step, the latter in
reduce-overhead mode: CUDA graphs of the compiled pieces).

The sequence is the official-code reference case (test/data/reference via dptracker_core.model.reference:
24 frames of 320x240) with its deterministic filled weights. Per configuration: the median and
95th percentile of the whole ``Tracker.track`` call and of the network forward (``predict``), and
the deviation of its boxes from the CPU fp32 tracker's over the sequence, closed loop. JSON to
``DIR/bench_gpu.json``. --dry-run: the same on the CPU with two frames per configuration
(torch.compile with its eager backend there, since the CPU has no CUDA graphs).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import queue
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from dptracker_core.images import read_rgb
from dptracker_core.model.head import HeadPeak
from dptracker_core.model.reference import reference_model, reference_path, run_sequence
from dptracker_core.tracker import TorchBackend, Tracker

REPO = Path(__file__).resolve().parents[2]

MODES = ("eager", "cudagraph", "compile", "compile-ro")
PRECISIONS = ("fp32", "bf16", "fp16")
# Cheapest first, so that a tight budget still measures every precision; compiles last.
DEFAULT_CONFIGS = ("t:eager:fp32", "t:eager:bf16", "t:eager:fp16", "b:eager:fp32", "b:eager:bf16", "b:eager:fp16",
                   "t:cudagraph:fp16", "b:cudagraph:fp16", "b:compile-ro:fp16", "t:compile-ro:fp16",
                   "b:compile:fp16", "t:compile:fp16")
# Seconds a configuration may take at most, and needs at least to be started.
LIMIT_S = {"eager": 40, "cudagraph": 40, "compile": 90, "compile-ro": 90}
NEEDS_S = {"eager": 10, "cudagraph": 10, "compile": 45, "compile-ro": 45}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for bench_gpu.json")
    parser.add_argument("--configs", nargs="+", default=list(DEFAULT_CONFIGS),
                        help=f"variant:mode:precision, modes {', '.join(MODES)}, precisions {', '.join(PRECISIONS)}")
    parser.add_argument("--budget-s", type=float, default=270.0, help="wall-clock budget of the whole run")
    parser.add_argument("--timed-frames", type=int, default=230, help="tracked frames timed per configuration")
    parser.add_argument("--dry-run", action="store_true", help="the CPU, two frames per configuration")
    args = parser.parse_args(argv)
    for spec in args.configs:
        parts = spec.split(":")
        if len(parts) != 3 or parts[0] not in ("t", "b") or parts[1] not in MODES or parts[2] not in PRECISIONS:
            parser.error(f"config {spec!r} is not variant:mode:precision")
    args.device = "cpu" if args.dry_run else "cuda"
    args.frames = 2 if args.dry_run else None       # None: the whole sequence
    if args.dry_run:
        args.timed_frames = 1
    return args


# --------------------------------------------------------------------------- backends

class CudaGraphBackend(TorchBackend):
    """The search step as one CUDA graph, captured at the first frame and replayed after: the
    template and the search crop are copied into the graph's own input tensors."""

    name = "torch-cudagraph"

    def __init__(self, model, device: str, precision: str):
        if not device.startswith("cuda"):
            raise RuntimeError("CUDA graphs need a CUDA device")
        super().__init__(model, device, precision)
        self.graph = None
        self.static_template = None

    def encode_template(self, template):
        streams = super().encode_template(template)
        if self.static_template is None:
            self.static_template = streams
        else:
            with torch.inference_mode():
                for target, source in zip(self.static_template, streams, strict=True):
                    if target is not None:
                        target.copy_(source)
        return self.static_template

    def predict(self, template, search, ce_template_mask, window):
        with torch.inference_mode():
            search = search.to(self.device, self.dtype)
            if self.graph is None:
                self._capture(search, ce_template_mask, window)
            self.static_search.copy_(search)
            self.graph.replay()
            return HeadPeak(*(t.float().cpu() for t in self.static_out))

    def _capture(self, search, ce_template_mask, window):
        self.static_search = search.clone()
        self.window = window.to(self.device, self.dtype)   # the tracker's, the same every frame
        mask = ce_template_mask.to(self.device) if ce_template_mask is not None else None
        step = lambda: self.model.track_peak(self.static_template, self.static_search, self.window, mask)
        side = torch.cuda.Stream()
        side.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(side):   # warm-up away from the capture: lazy initialisation, cuBLAS handles
            for _ in range(3):
                step()
        torch.cuda.current_stream().wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            self.static_out = step()
        self.graph = graph


def compiled_backend(model, device: str, precision: str, mode: str) -> TorchBackend:
    """The torch backend with its network's search step compiled (its ``predict`` calls track_peak)."""
    backend = TorchBackend(model, device, precision)
    if device == "cpu":
        options = {"backend": "eager"}   # tracing only: no compiler toolchain on the dry run's CPU
    else:
        options = {"mode": "reduce-overhead"} if mode == "compile-ro" else {}
    backend.model.track_peak = torch.compile(backend.model.track_peak, dynamic=False, **options)
    backend.name = f"torch-{mode}"
    return backend


def make_backend(mode: str, model, device: str, precision: str):
    if mode == "eager":
        return TorchBackend(model, device, precision)
    if mode == "cudagraph":
        return CudaGraphBackend(model, device, precision)
    return compiled_backend(model, device, precision, mode)


class TimedBackend:
    """Records how long each ``predict`` takes; it returns CPU tensors, so the GPU work is done."""

    def __init__(self, backend):
        self.backend = backend
        self.name, self.precision = backend.name, backend.precision
        self.times_ms: list[float] = []

    def ce_template_mask(self):
        return self.backend.ce_template_mask()

    def encode_template(self, template):
        return self.backend.encode_template(template)

    def predict(self, template, search, ce_template_mask, window):
        start = time.perf_counter()
        peak = self.backend.predict(template, search, ce_template_mask, window)
        self.times_ms.append((time.perf_counter() - start) * 1000)
        return peak


# --------------------------------------------------------------------------- one configuration

def percentiles(values: list[float]) -> dict:
    return {"median": float(np.median(values)), "p95": float(np.percentile(values, 95))}


def deviation(boxes: np.ndarray, reference: np.ndarray) -> dict:
    """Per frame the largest coordinate difference (px); mean and max over the tracked frames."""
    per_frame = np.abs(boxes[1:] - reference[1:len(boxes)]).max(axis=1)
    return {"mean": float(per_frame.mean()), "max": float(per_frame.max())}


def timed_track(tracker: Tracker, timed: TimedBackend, frames, init_box, count: int) -> list[float]:
    """Whole ``track`` calls over the sequence, again and again, until ``count`` are timed."""
    timed.times_ms.clear()
    track_ms: list[float] = []
    while len(track_ms) < count:
        tracker.initialize(frames[0], init_box)
        for frame in frames[1:1 + count - len(track_ms)]:
            start = time.perf_counter()
            tracker.track(frame)
            track_ms.append((time.perf_counter() - start) * 1000)
    return track_ms


def measure(spec: str, models: dict, frames, init_box, reference: dict, args) -> dict:
    """One configuration, in its own process: setup with the first pass, deviation, then timing."""
    torch.set_num_threads(1)   # the network runs on the GPU; the crops are small
    cv2.setNumThreads(1)
    variant, mode, precision = spec.split(":")
    start = time.perf_counter()
    timed = TimedBackend(make_backend(mode, models[variant], args.device, precision))
    tracker = Tracker(backend=timed)
    boxes = run_sequence(tracker, frames, init_box)   # includes compiling and capturing
    setup_s = time.perf_counter() - start
    track_ms = timed_track(tracker, timed, frames, init_box, args.timed_frames)
    return {"status": "ok", "setup_s": round(setup_s, 2), "frames_timed": len(track_ms),
            "track_ms": percentiles(track_ms), "forward_ms": percentiles(timed.times_ms),
            "deviation_px": deviation(boxes, reference[variant])}


def cpu_reference(variant: str, models: dict, frames, init_box, threads: int) -> np.ndarray:
    torch.set_num_threads(threads)
    return run_sequence(Tracker(models[variant]), frames, init_box)


def device_info(device: str) -> dict:
    if not device.startswith("cuda"):
        return {"device_name": platform.processor() or "cpu", "cudnn": None, "capability": None}
    return {"device_name": torch.cuda.get_device_name(), "cudnn": torch.backends.cudnn.version(),
            "capability": ".".join(map(str, torch.cuda.get_device_capability()))}


def in_child(function, args: tuple, limit_s: float) -> dict:
    """``function(*args)`` in a forked process: its result, or what went wrong, within ``limit_s``."""
    context = multiprocessing.get_context("fork")
    replies = context.Queue()

    def target():
        try:
            replies.put({"result": function(*args)})
        except BaseException as error:   # noqa: BLE001 -- reported, the next configuration runs
            message = str(error).strip().splitlines()[0][:500] if str(error).strip() else ""
            replies.put({"error": f"{type(error).__name__}: {message}"})

    child = context.Process(target=target)   # not a daemon: torch.compile starts processes of its own
    child.start()
    reply = wait_for_reply(child, replies, time.monotonic() + limit_s)
    child.join(5)
    if child.is_alive():
        child.kill()
        child.join()
    return reply


def wait_for_reply(child, replies, deadline: float) -> dict:
    while True:
        try:
            return replies.get(timeout=1)
        except queue.Empty:
            if not child.is_alive():
                try:   # it may have replied just before it ended
                    return replies.get(timeout=1)
                except queue.Empty:
                    return {"error": f"process ended with code {child.exitcode} without a result"}
            if time.monotonic() > deadline:
                return {"status": "timeout", "error": "over its time limit"}


# --------------------------------------------------------------------------- the run

def load_sequence(count: int | None) -> tuple[list, list]:
    paths = sorted(reference_path("seq").glob("*.png"))[:count]
    init_box = np.loadtxt(reference_path("seq", "init.txt"), delimiter=",").tolist()
    return [read_rgb(p) for p in paths], init_box


def run(args) -> dict:
    start = time.monotonic()
    deadline = start + args.budget_s
    torch.set_num_threads(1)   # no OpenMP team in this process: the forked children start clean
    frames, init_box = load_sequence(args.frames)
    variants = sorted({spec.split(":")[0] for spec in args.configs})
    models = {v: reference_model(v) for v in variants}
    info = in_child(device_info, (args.device,), 60)
    threads = 1 if args.dry_run else os.cpu_count() or 1
    reference, official = {}, {}
    for variant in variants:
        reply = in_child(cpu_reference, (variant, models, frames, init_box, threads),
                         max(deadline - time.monotonic(), 1))
        if "result" not in reply:
            raise RuntimeError(f"CPU fp32 reference of {variant}: {reply['error']}")
        reference[variant] = reply["result"]
        expected = np.loadtxt(reference_path(f"track_{variant}.txt"), delimiter=",")[:len(frames)]
        official[variant] = float(np.abs(reference[variant] - expected).max())
    results = []
    for spec in args.configs:
        mode = spec.split(":")[1]
        left = deadline - time.monotonic()
        if left < NEEDS_S[mode]:
            entry = {"status": "skipped", "error": f"time budget: {left:.0f} s left"}
        else:
            reply = in_child(measure, (spec, models, frames, init_box, reference, args), min(left, LIMIT_S[mode]))
            entry = reply.get("result") or {"status": reply.get("status", "failed"), "error": reply["error"]}
        variant, _, precision = spec.split(":")
        results.append({"config": spec, "variant": variant, "mode": mode, "precision": precision, **entry})
        print(format_row(results[-1]), flush=True)
    return {"schema": 1, "dry_run": args.dry_run, "environment": environment(args, info),
            "reference": {"weights": "the reference case's fill rule (dptracker_core.model.reference filled_state_dict)",
                          "sequence": str(reference_path("seq").relative_to(REPO)),
                          "frames": len(frames), "cpu_fp32_vs_official_max_px": official},
            "budget_s": args.budget_s, "wall_s": round(time.monotonic() - start, 1), "configs": results}


def environment(args, info: dict) -> dict:
    """The versions and settings the figures depend on (``info``: the device, read in a child)."""
    return {"device": args.device, **info.get("result", {"device_name": None, "error": info.get("error")}),
            "torch": torch.__version__, "cuda": torch.version.cuda, "python": platform.python_version(),
            "opencv": cv2.__version__, "cpu_count": os.cpu_count(),
            "tf32_matmul": torch.backends.cuda.matmul.allow_tf32, "tf32_cudnn": torch.backends.cudnn.allow_tf32}


def format_row(r: dict) -> str:
    if r["status"] != "ok":
        return f"{r['config']:<20} {r['status']}: {r.get('error', '')}"
    return (f"{r['config']:<20} track {r['track_ms']['median']:7.2f} ms (p95 {r['track_ms']['p95']:7.2f}), "
            f"forward {r['forward_ms']['median']:7.2f} ms (p95 {r['forward_ms']['p95']:7.2f}), "
            f"box deviation mean {r['deviation_px']['mean']:.4f} max {r['deviation_px']['max']:.4f} px, "
            f"setup {r['setup_s']:.1f} s")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    report = run(args)
    (args.out / "bench_gpu.json").write_text(json.dumps(report, indent=1) + "\n")
    print(f"{args.out / 'bench_gpu.json'}: {sum(r['status'] == 'ok' for r in report['configs'])} of "
          f"{len(report['configs'])} configurations measured in {report['wall_s']:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
