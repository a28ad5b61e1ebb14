"""Which inference path (backend + precision) a tracker uses when asked for ``auto``.

The paths, fastest first as measured by ``dptracker-bench`` on an Intel Xeon with AMX (one
thread; docs/benchmarks/): OpenVINO bf16, OpenVINO fp32, onnxruntime fp32, torch fp32. A reduced-precision path is a candidate only when

* the CPU has native bf16 arithmetic (``avx512_bf16`` or ``amx_bf16``; elsewhere a runtime would
  emulate it, slower than fp32), and
* it passed the accuracy gate for these weights: a ``<checkpoint>.gate.json`` beside the checkpoint,
  written by ``tools/eval_bundled_model.py --gate`` (success AUC on every held-out set within 1 point
  of torch fp32). Weights without a gate file never get a reduced path by default.

fp32 paths compute the same network (their boxes agree with torch to about 1e-4 px) and need
only their runtime to be importable. Explicit ``backend``/``precision`` settings always win.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import pathlib

# Fastest first (dptracker-bench, one thread; docs/benchmarks/).
PREFERENCE = (("openvino", "bf16"), ("openvino", "fp32"), ("onnxruntime", "fp32"), ("torch", "fp32"))
REDUCED_PRECISIONS = ("bf16", "fp16")
GATE_AUC_POINTS = 1.0
AUTO = "auto"


@dataclasses.dataclass(frozen=True)
class InferencePath:
    backend: str
    precision: str
    reason: str      # why this path, for logs and /diagnostics

    def __str__(self) -> str:
        return f"{self.backend} {self.precision}"


def cpu_flags(cpuinfo: str | os.PathLike = "/proc/cpuinfo") -> set[str]:
    try:
        text = pathlib.Path(cpuinfo).read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def has_native_bf16(flags: set[str]) -> bool:
    return bool({"avx512_bf16", "amx_bf16"} & flags)


def gate_path(checkpoint: str | os.PathLike) -> pathlib.Path:
    checkpoint = pathlib.Path(checkpoint)
    return checkpoint.with_name(checkpoint.stem + ".gate.json")


def passed_gate(checkpoint: str | os.PathLike, backend: str, precision: str) -> bool:
    """Whether ``checkpoint``'s gate file says this reduced path kept its accuracy."""
    path = gate_path(checkpoint)
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    entry = record.get("paths", {}).get(f"{backend}:{precision}", {})
    return bool(entry.get("passed"))


def runtime_available(backend: str) -> bool:
    return backend == "torch" or importlib.util.find_spec(backend) is not None


def choose_path(checkpoint: str | os.PathLike, backend: str = "auto", precision: str = "auto",
                device: str = "cpu", flags: set[str] | None = None) -> InferencePath:
    """Resolve ``auto`` in ``backend`` and/or ``precision`` for ``checkpoint`` on this CPU."""
    if backend != "auto" and precision != "auto":
        return InferencePath(backend, precision, "as configured")
    if device != "cpu":   # CUDA: torch, in fp32 unless asked otherwise
        return InferencePath("torch" if backend == "auto" else backend,
                             "fp32" if precision == "auto" else precision, f"device {device}")
    flags = cpu_flags() if flags is None else flags
    skipped = []
    for candidate_backend, candidate_precision in PREFERENCE:
        if backend not in ("auto", candidate_backend) or precision not in ("auto", candidate_precision):
            continue
        name = f"{candidate_backend} {candidate_precision}"
        if not runtime_available(candidate_backend):
            skipped.append(f"{name}: {candidate_backend} not installed")
            continue
        if candidate_precision in REDUCED_PRECISIONS:
            if not has_native_bf16(flags):
                skipped.append(f"{name}: no native bf16 on this CPU")
                continue
            if not passed_gate(checkpoint, candidate_backend, candidate_precision):
                skipped.append(f"{name}: no passed accuracy gate in {gate_path(checkpoint).name}")
                continue
        reason = "fastest path that passed the accuracy gate" if candidate_precision in REDUCED_PRECISIONS \
            else "fastest fp32 path available"
        if skipped:
            reason += f" (skipped {'; '.join(skipped)})"
        return InferencePath(candidate_backend, candidate_precision, reason)
    raise ValueError(f"no inference path fits backend={backend!r} precision={precision!r}: {'; '.join(skipped)}")


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity, which containers and ``taskset`` narrow)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):   # not Linux
        return os.cpu_count() or 1


def inference_threads(requested: int | str, backend: str, cpus: int | None = None) -> int:
    """Inference threads for ``requested`` (a count, or ``auto``) on ``backend``.

    ``auto``: OpenVINO and onnxruntime take every usable CPU up to two and leave one to the ROS side
    beyond that (measured in the node at 10 Hz on a 2-core AMD EPYC, docs/benchmarks/epyc-avx2.md: two
    threads kept up with every frame, one did not). torch's OpenMP threads spin-wait, so a
    torch thread that shares its core with anything else runs many times slower: torch leaves one
    CPU free whenever there is more than one."""
    if requested != AUTO:
        if isinstance(requested, bool) or not isinstance(requested, int) or requested < 1:
            raise ValueError(f"num_threads must be 'auto' or a positive integer, got {requested!r}")
        return requested
    cpus = usable_cpus() if cpus is None else cpus
    if backend == "torch":
        return max(1, cpus - 1)
    return cpus if cpus <= 2 else cpus - 1
