"""``dptracker-bench``: per-frame speed of each (variant, backend) against OpenCV CSRT and KCF.

All trackers run on the same synthetic 640x480 night sequence, each in its own
child process (so that its peak RSS and thread settings are its own), timing the
whole per-frame call: crop, network, box. Figures are medians and 95th
percentiles of milliseconds per frame; ``x_csrt`` is CSRT's median time divided
by the tracker's, from the same run. The roofline columns say how far each path is from the
hardware: its network's multiply-accumulates (counted once per variant on the first search crop,
with torch's FLOP counter) per second, against this machine's fp32 matrix-multiply rate on T's
block shapes with the path's thread count, sampled between the path's own frames (a shared machine's
speed drifts within seconds; both figures are medians). Reduced-precision runs also report their
largest box deviation from the fp32 run of the same variant and the largest
forward-output error against torch fp32 on the first search crop.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import pathlib
import sys
import tempfile
import time
from queue import Empty

import numpy as np

from .environment import cpu_description, spawned_child_ended

# "auto:auto" is the default path (tracker.paths): what Tracker.from_checkpoint and the node use.
DEFAULT_CONFIGS = ("t:auto:auto", "t:torch:fp32", "t:torch:bf16", "t:onnxruntime:fp32", "t:openvino:fp32",
                   "t:openvino:bf16", "b:auto:auto", "b:torch:fp32", "b:openvino:fp32", "b:openvino:bf16",
                   "opencv:csrt", "opencv:kcf")


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """One benchmarked tracker, written ``variant:backend:precision[@device]`` or ``opencv:csrt``."""

    spec: str

    @property
    def parts(self) -> list[str]:
        return self.spec.split("@")[0].split(":")

    @property
    def is_opencv(self) -> bool:
        return self.parts[0] == "opencv"

    @property
    def variant(self) -> str:
        return self.parts[0]

    @property
    def precision(self) -> str:
        return "fp32" if self.is_opencv else self.parts[2]

    @property
    def device(self) -> str:
        return self.spec.split("@")[1] if "@" in self.spec else "cpu"

    @property
    def fp32_twin(self) -> str:
        """The fp32 run its boxes are compared with: same backend, else torch."""
        return f"{self.variant}:{self.parts[1]}:fp32" + (f"@{self.device}" if "@" in self.spec else "")


@dataclasses.dataclass
class BenchResult:
    name: str
    median_ms: float
    p95_ms: float
    fps: float
    peak_rss_mb: float
    success_auc: float
    precision_20px: float
    max_box_deviation_px: float | None = None
    forward_max_error: float | None = None
    x_csrt: float | None = None
    path: str = ""                  # the backend and precision that ran (resolves "auto")
    threads: int = 1
    gflops: float | None = None            # the network's achieved GFLOP/s (2 FLOP per MAC)
    matmul_gflops: float | None = None     # the matmul rate, same threads, between its frames
    roofline_percent: float | None = None  # gflops as a share of matmul_gflops


GROUND_TRUTH_FILE = "groundtruth.txt"


def _write_sequence(directory: pathlib.Path, num_frames: int, seed: int) -> None:
    from .synthetic import NightSequenceConfig, generate_sequence, write_clip

    sequence = generate_sequence(NightSequenceConfig(width=640, height=480, num_frames=num_frames, seed=seed))
    write_clip(directory, sequence, directory / GROUND_TRUTH_FILE)


def _frames(directory: pathlib.Path):
    from .images import read_rgb

    for path in sorted(directory.glob("[0-9]*.png")):
        yield read_rgb(path)


def _accuracy(boxes: np.ndarray, ground_truth: np.ndarray) -> tuple[float, float]:
    from .eval.metrics import sequence_curves

    scores = sequence_curves(ground_truth, boxes).scores()
    return scores["success"], scores["precision"]


def _peak_rss_mb() -> float:
    """This process's peak resident memory since it started its program (VmHWM; ru_maxrss would
    include the parent's peak, inherited across fork and exec)."""
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


# T's block products at batch 1: 64 + 256 tokens of 192 channels (qkv, projection, MLP in and out).
MATMUL_SHAPES = ((320, 192, 576), (320, 192, 192), (320, 192, 768), (320, 768, 192))
# A shared machine's speed drifts by tens of percent within seconds (two-thread rates of 75 and
# 113 GFLOP/s a minute apart on the AMD EPYC of docs/benchmarks/epyc-avx2.md), so the rate a path
# is compared with is sampled between its own frames: a burst after every few frames.
MATMUL_EVERY_FRAMES = 5
MATMUL_ROUNDS_PER_BURST = 5
# Before and after a burst: the time one runtime's idle workers spin before they sleep, so that
# torch's and the tracker's threads never compete for the cores.
MATMUL_SETTLE_S = 0.01


class MatmulProbe:
    """This CPU's fp32 matrix-multiply rate on ``MATMUL_SHAPES`` with ``threads`` threads (torch),
    sampled in bursts; ``gflops`` is the median over every timed round."""

    def __init__(self, threads: int):
        import torch

        torch.set_num_threads(threads)
        self._operands = [(torch.randn(m, k), torch.randn(k, n)) for m, k, n in MATMUL_SHAPES]
        self._flops = sum(2 * m * k * n for m, k, n in MATMUL_SHAPES)
        self.rates: list[float] = []
        self.burst()    # warm-up, not kept
        self.rates.clear()

    def burst(self) -> None:
        import torch

        time.sleep(MATMUL_SETTLE_S)
        for _ in range(MATMUL_ROUNDS_PER_BURST):
            start = time.perf_counter()
            for a, b in self._operands:
                torch.mm(a, b)
            self.rates.append(self._flops / (time.perf_counter() - start) / 1e9)
        time.sleep(MATMUL_SETTLE_S)

    @property
    def gflops(self) -> float:
        return float(np.median(self.rates))


def matmul_gflops(threads: int = 1, seconds: float = 1.0) -> float:
    """The median matrix-multiply rate of ``MatmulProbe`` over ``seconds`` of bursts, GFLOP/s."""
    probe = MatmulProbe(threads)
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        probe.burst()
    return probe.gflops


def search_flops(variant: str, checkpoint: str, directory: pathlib.Path) -> float:
    """FLOPs (2 per multiply-accumulate) of one search forward on the sequence's first frame."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from .box_files import read_boxes
    from .tracker import Tracker

    tracker = Tracker.from_checkpoint(checkpoint, variant=variant, backend="torch")
    box = read_boxes(directory / GROUND_TRUTH_FILE)[0]
    tracker.initialize(next(_frames(directory)), box)
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        tracker.track(next(_frames(directory)))
    return float(counter.get_total_flops())


def _threads_for(requested: int | str, config: BenchConfig) -> int:
    from .tracker.paths import inference_threads

    # OpenCV trackers get the count of the default path, so that they compete on equal terms.
    return inference_threads(requested, "openvino" if config.is_opencv else config.parts[1])


def _run_config(spec: str, directory: str, checkpoints: dict, requested_threads: int | str, queue) -> None:
    """Child process: track the whole sequence with one configuration."""
    import cv2

    from .box_files import read_boxes

    config = BenchConfig(spec)
    threads = _threads_for(requested_threads, config)
    cv2.setNumThreads(threads)
    directory = pathlib.Path(directory)
    ground_truth = read_boxes(directory / GROUND_TRUTH_FILE)
    frames = _frames(directory)
    first = next(frames)
    if config.is_opencv:
        from .baselines import OpenCVTracker

        tracker = OpenCVTracker(config.parts[1])
    else:
        from .tracker import Tracker, set_torch_threads

        set_torch_threads(threads)
        tracker = Tracker.from_checkpoint(checkpoints[config.variant], variant=config.variant,
                                          backend=config.parts[1], device=config.device,
                                          precision=config.precision, num_threads=requested_threads)
        threads = _threads_for(requested_threads, BenchConfig(f"{config.variant}:{tracker.path.backend}:fp32"))
    # The hardware limit of a CPU network, measured between its frames with its thread count.
    probe = MatmulProbe(threads) if not config.is_opencv and config.device == "cpu" else None
    tracker.initialize(first, ground_truth[0])
    times, boxes = [], [list(ground_truth[0])]
    for index, image in enumerate(frames):
        start = time.perf_counter()
        boxes.append(list(tracker.track(image).box))
        times.append((time.perf_counter() - start) * 1000)
        if probe and index % MATMUL_EVERY_FRAMES == MATMUL_EVERY_FRAMES - 1:
            probe.burst()
    boxes = np.array(boxes, dtype=np.float64)
    success, precision = _accuracy(boxes, ground_truth)
    peak_rss_mb = _peak_rss_mb()
    forward_error = None
    path = "" if config.is_opencv else str(tracker.path)
    if not config.is_opencv and tracker.path.precision != "fp32":
        forward_error = _forward_error(tracker, first, ground_truth[0], checkpoints[config.variant], config.variant)
    median = float(np.median(times))
    if probe and not probe.rates:
        probe.burst()
    queue.put((BenchResult(spec, median, float(np.percentile(times, 95)), 1000 / median, peak_rss_mb, success,
                           precision, forward_max_error=forward_error, path=path, threads=threads,
                           matmul_gflops=probe.gflops if probe else None), boxes))


def _forward_error(tracker, image, box, checkpoint, variant) -> float:
    """Largest difference of the head maps from torch fp32 on the first search crop."""
    from .crop import sample_target
    from .model import build_model, load_checkpoint
    from .tracker.backends import TorchBackend

    model = build_model(variant, mine=False)
    load_checkpoint(model, checkpoint)
    reference = TorchBackend(model)
    config = tracker.config
    search = tracker.network_input(sample_target(image, box, config.search_factor, config.search_size).patch)
    template = tracker.network_input(sample_target(image, box, config.template_factor, config.template_size).patch)
    ours = tracker.backend.predict(tracker.backend.encode_template(template), search, tracker.backend.ce_template_mask(),
                                   tracker.window)
    ref = reference.predict(reference.encode_template(template), search, reference.ce_template_mask(), tracker.window)
    return float(max((a - b).abs().max() for a, b in zip(ours, ref, strict=True)))


def _default_checkpoint(variant: str, directory: pathlib.Path) -> str:
    """The bundled T model, else (and for B) deterministic random weights: speed does not depend on them."""
    from .assets import bundled_checkpoint
    from .model import build_model, save_checkpoint

    if variant == "t":
        bundled = bundled_checkpoint()
        if bundled.is_file():
            return str(bundled)
    import torch

    torch.manual_seed(0)
    path = directory / f"random_{variant}.pth"
    save_checkpoint(path, build_model(variant, mine=False))
    return str(path)


def run(configs, num_frames: int, seed: int, threads: int | str, checkpoints: dict) -> tuple[list[BenchResult], dict]:
    """The results of ``configs``, and this machine's matmul rates (GFLOP/s by thread count) after
    them: one thread, and every thread count a network ran with. Each path's roofline share is
    against the rate sampled between its own frames (``BenchResult.matmul_gflops``)."""
    context = multiprocessing.get_context("spawn")
    results, boxes, flops = [], {}, {}
    with tempfile.TemporaryDirectory(prefix="dptracker_bench_") as tmp:
        directory = pathlib.Path(tmp)
        _write_sequence(directory, num_frames, seed)
        for variant in {BenchConfig(c).variant for c in configs} - {"opencv"}:
            checkpoints.setdefault(variant, _default_checkpoint(variant, directory))
            flops[variant] = search_flops(variant, checkpoints[variant], directory)
        for spec in configs:
            queue = context.Queue()
            child = context.Process(target=_run_config, args=(spec, tmp, checkpoints, threads, queue))
            child.start()
            while True:
                try:
                    result, boxes[spec] = queue.get(timeout=1)
                    break
                except Empty:
                    if not child.is_alive():
                        raise spawned_child_ended(f"the benchmark's process for {spec}", child.exitcode) from None
            child.join()
            print(format_row(result), flush=True)
            results.append(result)
    # Measured after the networks, in this process: the machine's rates, for the record.
    rates = {count: matmul_gflops(count) for count in sorted({1, *(r.threads for r in results)})}
    for count, rate in rates.items():
        print(f"fp32 matrix multiply, {count} thread(s), T's block shapes: {rate:.1f} GFLOP/s", flush=True)
    by_name = {r.name: r for r in results}
    csrt = by_name.get("opencv:csrt")
    for result in results:
        if csrt:
            result.x_csrt = csrt.median_ms / result.median_ms
        config = BenchConfig(result.name)
        if not config.is_opencv and config.device == "cpu":
            result.gflops = flops[config.variant] / (result.median_ms / 1000) / 1e9
            result.roofline_percent = 100 * result.gflops / result.matmul_gflops
        fp32 = config.fp32_twin if config.fp32_twin in boxes else f"{config.variant}:torch:fp32"
        if result.path and not result.path.endswith("fp32") and fp32 in boxes:
            result.max_box_deviation_px = float(np.abs(boxes[result.name] - boxes[fp32]).max())
    return results, rates


HEADER = (f"{'tracker':<22}{'path':<18}{'thr':>4}{'median ms':>10}{'p95 ms':>9}{'FPS':>8}{'RSS MB':>8}{'AUC %':>7}"
          f"{'P@20 %':>8}{'x CSRT':>8}{'GFLOP/s':>8}{'mm GF/s':>8}{'% roof':>7}{'box dev px':>11}{'fwd err':>9}")


def format_row(r: BenchResult) -> str:
    def optional(value, width, fmt):
        return f"{value:>{width}{fmt}}" if value is not None else f"{'-':>{width}}"

    return (f"{r.name:<22}{r.path:<18}{r.threads:>4}{r.median_ms:>10.2f}{r.p95_ms:>9.2f}{r.fps:>8.1f}"
            f"{r.peak_rss_mb:>8.0f}{r.success_auc:>7.1f}{r.precision_20px:>8.1f}{optional(r.x_csrt, 8, '.2f')}"
            f"{optional(r.gflops, 8, '.1f')}{optional(r.matmul_gflops, 8, '.1f')}{optional(r.roofline_percent, 7, '.0f')}"
            f"{optional(r.max_box_deviation_px, 11, '.3f')}{optional(r.forward_max_error, 9, '.2e')}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=None,
                        help="variant:backend:precision[@device] or opencv:csrt|kcf "
                             "(default: a CPU set, plus torch on CUDA if present)")
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--threads", type=lambda v: v if v == "auto" else int(v), default="auto",
                        help="inference threads: auto (as the node: dptracker_core.tracker.paths) or a count")
    parser.add_argument("--checkpoint-t")
    parser.add_argument("--checkpoint-b")
    parser.add_argument("--json", type=pathlib.Path, help="also write the figures to this file")
    args = parser.parse_args(argv)
    import torch

    from .tracker.paths import cpu_flags

    configs = list(args.configs or DEFAULT_CONFIGS)
    if args.configs is None and torch.cuda.is_available():
        configs += ["t:torch:fp32@cuda", "b:torch:fp32@cuda"]
    checkpoints = {k: v for k, v in (("t", args.checkpoint_t), ("b", args.checkpoint_b)) if v}
    cpu = cpu_description(cpu_flags())
    print(f"{args.frames} frames of 640x480, threads {args.threads}, {cpu}\n{HEADER}", flush=True)
    results, rates = run(configs, args.frames, args.seed, args.threads, checkpoints)
    print("\nwith ratios to CSRT and deviations from fp32:\n" + HEADER)
    for result in results:
        print(format_row(result))
    if args.json:
        args.json.write_text(json.dumps({"cpu": cpu, "command": "dptracker-bench " + " ".join(argv or sys.argv[1:]),
                                         "matmul_gflops_one_thread": rates[1],
                                         "matmul_gflops_by_threads": {str(k): v for k, v in rates.items()},
                                         "results": [dataclasses.asdict(r) for r in results]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
