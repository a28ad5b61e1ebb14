"""Backends by name, with exported graphs cached per weights."""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import io
import multiprocessing
import multiprocessing.util  # registers its exit handler now, so that ours below runs before it
import os
import pathlib
import shutil
import tempfile
import threading
import time

from ..environment import cache_root, restore_default_signals
from ..export.traced import export_code_signature
from ..model import DPTracker
from .backends import InferenceBackend, OnnxRuntimeBackend, OpenVinoBackend, OpenVinoSegmentedBackend, TorchBackend

BACKENDS = ("torch", "onnxruntime", "openvino")


def weights_fingerprint(model: DPTracker) -> str:
    """Identifies the configuration, weights, export code and library versions, so an export is
    reused only for the same network built by the same code with the same runtimes."""
    digest = hashlib.sha256(repr(model.config).encode())
    digest.update(export_code_signature())
    for key, tensor in model.state_dict().items():
        digest.update(key.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:20]


def _export_in_child(function, source, directory, extra) -> None:
    import torch

    restore_default_signals()
    # One thread: the export runs beside a tracker that may be using the other cores.
    torch.set_num_threads(1)
    function(source, directory, *extra)


# A process that exits must not wait for its exports: this handler (run before multiprocessing's own,
# which would join them) kills them, and no export child starts after it. SIGKILL, since a child
# started while the node was shutting down inherits its ignored SIGINT and SIGTERM.
_starting_children = threading.Lock()
_export_children: set = set()
_exiting = False


@atexit.register
def _end_exports_when_exiting() -> None:
    global _exiting
    with _starting_children:
        _exiting = True
        for child in _export_children:
            child.kill()


STALE_PARTIAL_S = 3600   # a partial export this old was left by a process that ended mid-export


def _remove_stale_partials(directory: pathlib.Path) -> None:
    for partial in directory.parent.glob(f".{directory.name}-*"):
        with contextlib.suppress(OSError):
            if time.time() - partial.stat().st_mtime > STALE_PARTIAL_S:
                shutil.rmtree(partial, ignore_errors=True)


def _export_once(directory: pathlib.Path, kind, function, source, *extra):
    """The export in ``directory``, made first by ``function(source, tmp_dir, *extra)`` if missing.

    The export runs in a child process: the tracking process must not keep the exporter's threads
    and memory (in dptracker-bench, a run that exported in-process tracked at 466-497 ms with 773 MB
    RSS; with the child, 114 ms and 483 MB, as a run from the cache). The child is spawned, not
    forked, since the caller may be tracking on other threads meanwhile (a fork copies their locks
    in whatever state they are); it is a daemon, so a process that ends mid-export ends it too.
    It writes to a private folder renamed into place, so processes exporting at once (a node and a
    test, two nodes) never see or write a half-finished export."""
    try:
        return kind.read(directory)
    except FileNotFoundError:
        pass
    directory.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_partials(directory)
    partial = pathlib.Path(tempfile.mkdtemp(prefix=f".{directory.name}-", dir=directory.parent))
    try:
        child = multiprocessing.get_context("spawn").Process(target=_export_in_child, daemon=True,
                                                             args=(function, source, partial, extra))
        with _starting_children:
            if _exiting:
                raise RuntimeError(f"not exporting {directory.name}: the process is exiting")
            child.start()
            _export_children.add(child)
        child.join()
        with _starting_children:
            _export_children.discard(child)
        if child.exitcode != 0:
            raise RuntimeError(f"exporting {directory.name} failed (exit code {child.exitcode}; its error is above)")
        try:
            os.rename(partial, directory)
        except OSError:   # another process finished first: use its export
            pass
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return kind.read(directory)


def _export_int8(segments, directory) -> None:
    from ..export.calibration import calibration_pairs
    from ..export.segments import export_segments_openvino

    # NNCF draws a progress bar on standard output for every calibration step (40 of them); the
    # tracker's output is no place for them. Its warnings still go to the log.
    with contextlib.redirect_stdout(io.StringIO()):
        export_segments_openvino(segments, directory, calibration_pairs())


SEGMENTED_KINDS = ("openvino-int8", "openvino-segments")


def graph_kind(backend: str, precision: str, model: DPTracker) -> str | None:
    """The kind of exported graphs ``backend`` runs at ``precision`` for ``model`` (None: the eager
    torch model). A gated model (T) runs bf16 as a chain of fp32 segments compiled in bf16."""
    if backend == "torch":
        return None
    if backend == "openvino":
        if precision == "int8":
            return "openvino-int8"
        gated = model.config.gated_from_block is not None
        return "openvino-segments" if precision == "bf16" and gated else "openvino"
    return "onnx"


def cache_folder(model: DPTracker, cache_dir: str | os.PathLike | None = None) -> pathlib.Path:
    """Where ``model``'s exports are cached: ``cache_dir``, else its folder in the cache (the
    fingerprint hashes every weight: compute it once per start and pass it on as ``cache_dir``)."""
    return pathlib.Path(cache_dir) if cache_dir else cache_root() / weights_fingerprint(model)


def graphs_cached(model: DPTracker, kind: str, cache_dir: str | os.PathLike | None = None) -> bool:
    """Whether the graphs of ``kind`` for ``model`` are exported already (using them needs no export)."""
    from ..export import ExportedModel
    from ..export.segments import SegmentedExport

    reader = SegmentedExport if kind in SEGMENTED_KINDS else ExportedModel
    try:
        reader.read(cache_folder(model, cache_dir) / kind)
    except FileNotFoundError:
        return False
    return True


def exported_graphs(model: DPTracker, kind: str, cache_dir: str | os.PathLike | None = None):
    """The model's exported graphs of ``kind`` ("onnx", "openvino", or T's segments: "openvino-int8"
    calibrated, "openvino-segments" in fp32), exporting on first use."""
    from ..export import ExportedModel, export_onnx, export_openvino
    from ..export.segments import SegmentedExport, export_segments_onnx, export_segments_openvino

    root = cache_folder(model, cache_dir)
    if kind in SEGMENTED_KINDS:
        segments = _export_once(root / "segments-onnx", SegmentedExport, export_segments_onnx, model)
        convert = _export_int8 if kind == "openvino-int8" else export_segments_openvino
        return _export_once(root / kind, SegmentedExport, convert, segments)
    onnx_export = _export_once(root / "onnx", ExportedModel, export_onnx, model)
    if kind == "onnx":
        return onnx_export
    return _export_once(root / "openvino", ExportedModel, export_openvino, onnx_export)


def create_backend(name: str, model: DPTracker, device: str = "cpu", precision: str = "fp32",
                   num_threads: int | None = 1, cache_dir: str | os.PathLike | None = None) -> InferenceBackend:
    if name == "torch":
        return TorchBackend(model, device=device, precision=precision)
    if name == "onnxruntime":
        if precision != "fp32":
            raise ValueError("the onnxruntime backend runs fp32 only; use openvino for bf16")
        return OnnxRuntimeBackend(exported_graphs(model, "onnx", cache_dir), device=device, num_threads=num_threads)
    if name == "openvino" and precision == "int8":
        if model.config.gated_from_block is None:
            raise ValueError(f"openvino int8 runs gated models (T) only, not {model.config.name}")
        return OpenVinoSegmentedBackend(exported_graphs(model, "openvino-int8", cache_dir), num_threads=num_threads)
    if name == "openvino" and graph_kind(name, precision, model) == "openvino-segments":
        return OpenVinoSegmentedBackend(exported_graphs(model, "openvino-segments", cache_dir),
                                        num_threads=num_threads, precision=precision)
    if name == "openvino":
        return OpenVinoBackend(exported_graphs(model, "openvino", cache_dir), device=device, precision=precision,
                               num_threads=num_threads)
    raise ValueError(f"unknown backend {name!r}; expected one of {BACKENDS}")
