"""Backends by name, with exported graphs cached per weights."""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time

from ..environment import cache_root
from ..export.integrity import export_damage, write_checksums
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


# A process that exits must not wait for its exports: this handler kills them, and no export child
# starts after it.
_starting_children = threading.Lock()
_export_children: set[subprocess.Popen] = set()
_exiting = False


@atexit.register
def _end_exports_when_exiting() -> None:
    global _exiting
    with _starting_children:
        _exiting = True
        for child in _export_children:
            child.kill()


class ExportCancelled(RuntimeError):
    """The export was cancelled (``cancel`` set) before it finished."""


STALE_PARTIAL_S = 3600   # a partial export this old was left by a process that ended mid-export


def _remove_stale_partials(directory: pathlib.Path) -> None:
    for partial in directory.parent.glob(f".{directory.name}-*"):
        with contextlib.suppress(OSError):
            if time.time() - partial.stat().st_mtime > STALE_PARTIAL_S:
                if partial.is_dir():
                    shutil.rmtree(partial, ignore_errors=True)
                else:
                    partial.unlink()


# Exports shipped with the package, by the fingerprint of their weights: the bundled model's default path,
# so that its first start needs no export (``tools/ship_traced_graphs.py`` makes them). Each is one
# xz-compressed tar of the export folder: its weights came from fp16, so they compress to about half.
SHIPPED_EXPORTS = pathlib.Path(__file__).resolve().parent.parent / "assets" / "exports"


def shipped_archive(directory: pathlib.Path) -> pathlib.Path:
    """Where the package's own export for ``directory`` (``<cache>/<fingerprint>/<kind>``) would be."""
    return SHIPPED_EXPORTS / directory.parent.name / f"{directory.name}.tar.xz"


def _install_shipped(directory: pathlib.Path) -> bool:
    """Unpack the package's own export for ``directory`` into place; False where it ships none."""
    archive = shipped_archive(directory)
    if not archive.is_file():
        return False
    directory.parent.mkdir(parents=True, exist_ok=True)
    partial = pathlib.Path(tempfile.mkdtemp(prefix=f".{directory.name}-", dir=directory.parent))
    try:
        with tarfile.open(archive, "r:xz") as tar:
            tar.extractall(partial, filter="data")
        with contextlib.suppress(OSError):   # another process installed it first
            os.rename(partial, directory)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return True


def _read_export(directory: pathlib.Path, kind):
    """The export in ``directory``; FileNotFoundError where there is none, or a damaged one (removed)."""
    exported = kind.read(directory)
    damage = export_damage(directory)
    if damage is not None:
        # Moved aside first, so that a reader never sees it half removed; then exported again.
        doomed = pathlib.Path(tempfile.mkdtemp(prefix=f".{directory.name}-damaged-", dir=directory.parent))
        with contextlib.suppress(OSError):
            os.rename(directory, doomed / directory.name)
        shutil.rmtree(doomed, ignore_errors=True)
        raise FileNotFoundError(f"the cached export was damaged and is removed: {damage}")
    return exported


def _cached_or_shipped(directory: pathlib.Path, kind):
    """The cached export in ``directory``, else the package's own unpacked there (about a second for the
    bundled model's: a caller that must not wait asks ``cache_problem`` first); FileNotFoundError where
    there is neither."""
    try:
        return _read_export(directory, kind)
    except FileNotFoundError:
        if not _install_shipped(directory):
            raise
    return _read_export(directory, kind)


def _failure(returncode: int, log: pathlib.Path) -> str:
    if returncode < 0:
        return f"killed by {signal.Signals(-returncode).name}"
    lines = [line for line in log.read_text(errors="replace").splitlines() if line.strip()] if log.exists() else []
    return f"exit code {returncode}: {lines[-1].strip()}" if lines else f"exit code {returncode}, no output"


def _run_export_process(step: str, source: pathlib.Path, out: pathlib.Path, target: pathlib.Path,
                        log: pathlib.Path, cancel: threading.Event | None) -> None:
    with _starting_children:
        if _exiting:
            raise RuntimeError(f"not exporting {target}: the process is exiting")
        with log.open("wb") as output:
            # Its own session: a Ctrl-C in the caller's terminal goes to the caller, which ends it.
            child = subprocess.Popen([sys.executable, "-m", "dptracker_core.tracker.export_process", step,
                                      str(source), str(out)], stdin=subprocess.PIPE, stdout=output,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     env={**os.environ, "OMP_NUM_THREADS": "1"})
        _export_children.add(child)
    try:
        while True:
            try:
                child.wait(timeout=0.1)
                break
            except subprocess.TimeoutExpired:
                if cancel is not None and cancel.is_set():
                    child.kill()
                    child.wait()
                    raise ExportCancelled(f"exporting {target} was cancelled") from None
    finally:
        with _starting_children:
            _export_children.discard(child)
        child.stdin.close()
    if child.returncode != 0:
        raise RuntimeError(f"exporting {target} failed ({_failure(child.returncode, log)})")


def _export_once(directory: pathlib.Path, kind, step: str, source, cancel: threading.Event | None = None):
    """The export in ``directory``, made first by the export step ``step`` of ``source`` (a model, or
    an earlier step's export) if missing or damaged.

    The step runs in a child process (``export_process``): the tracking process must not keep the
    exporter's threads and memory (in dptracker-bench, a run that exported in-process tracked at
    466-497 ms with 773 MB RSS; with the child, 114 ms and 483 MB, as a run from the cache), and the
    caller may be tracking on other threads meanwhile. Whatever ends the child, the caller gets one
    error at once. It writes to a private folder renamed into place with the checksums of its files,
    so processes exporting at once (a node and a test, two nodes) never see or write a half-finished
    export, and a damaged one is found and made again."""
    try:
        return _cached_or_shipped(directory, kind)
    except FileNotFoundError:
        pass
    directory.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_partials(directory)
    partial = pathlib.Path(tempfile.mkdtemp(prefix=f".{directory.name}-", dir=directory.parent))
    inputs = pathlib.Path(tempfile.mkdtemp(prefix=f".{directory.name}-inputs-", dir=directory.parent))
    try:
        if isinstance(source, DPTracker):
            # Imported here, not at the top: the child runs that module as __main__.
            from .export_process import save_model

            source_path = inputs / "model.pt"
            save_model(source, source_path)
        else:
            source_path = source.directory
        _run_export_process(step, source_path, partial, directory, inputs / "export.log", cancel)
        write_checksums(partial)
        try:
            os.rename(partial, directory)
        except OSError:   # another process finished first: use its export
            pass
    finally:
        shutil.rmtree(partial, ignore_errors=True)
        shutil.rmtree(inputs, ignore_errors=True)
    return _read_export(directory, kind)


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


def _reader(kind: str):
    from ..export import ExportedModel
    from ..export.segments import SegmentedExport

    return SegmentedExport if kind in SEGMENTED_KINDS else ExportedModel


def cache_problem(model: DPTracker, kind: str, cache_dir: str | os.PathLike | None = None) -> str | None:
    """Why using the graphs of ``kind`` for ``model`` needs an export first (none yet, or a damaged
    one, which this removes; also where the package ships them, still to be unpacked), or None when they
    are in the cache and intact."""
    try:
        _read_export(cache_folder(model, cache_dir) / kind, _reader(kind))
    except FileNotFoundError as missing:
        return str(missing)
    return None


def graphs_cached(model: DPTracker, kind: str, cache_dir: str | os.PathLike | None = None) -> bool:
    """Whether the graphs of ``kind`` for ``model`` are exported and intact (using them needs no export)."""
    return cache_problem(model, kind, cache_dir) is None


def exported_graphs(model: DPTracker, kind: str, cache_dir: str | os.PathLike | None = None,
                    cancel: threading.Event | None = None):
    """The model's exported graphs of ``kind`` ("onnx", "openvino", or T's segments: "openvino-int8"
    calibrated, "openvino-segments" in fp32), exporting on first use; ``cancel``, once set, ends a
    running export (``ExportCancelled``)."""
    root = cache_folder(model, cache_dir)
    with contextlib.suppress(FileNotFoundError):   # the earlier steps' exports are needed only to make it
        return _cached_or_shipped(root / kind, _reader(kind))
    if kind in SEGMENTED_KINDS:
        segments = _export_once(root / "segments-onnx", _reader(kind), "segments-onnx", model, cancel)
        return _export_once(root / kind, _reader(kind), kind, segments, cancel)
    onnx_export = _export_once(root / "onnx", _reader(kind), "onnx", model, cancel)
    if kind == "onnx":
        return onnx_export
    return _export_once(root / "openvino", _reader(kind), "openvino", onnx_export, cancel)


def create_backend(name: str, model: DPTracker, device: str = "cpu", precision: str = "fp32",
                   num_threads: int | None = 1, cache_dir: str | os.PathLike | None = None,
                   cancel: threading.Event | None = None) -> InferenceBackend:
    if name == "torch":
        return TorchBackend(model, device=device, precision=precision)
    if name == "onnxruntime":
        if precision != "fp32":
            raise ValueError("the onnxruntime backend runs fp32 only; use openvino for bf16")
        return OnnxRuntimeBackend(exported_graphs(model, "onnx", cache_dir, cancel), device=device, num_threads=num_threads)
    if name == "openvino" and precision == "int8":
        if model.config.gated_from_block is None:
            raise ValueError(f"openvino int8 runs gated models (T) only, not {model.config.name}")
        return OpenVinoSegmentedBackend(exported_graphs(model, "openvino-int8", cache_dir, cancel), num_threads=num_threads)
    if name == "openvino" and graph_kind(name, precision, model) == "openvino-segments":
        return OpenVinoSegmentedBackend(exported_graphs(model, "openvino-segments", cache_dir, cancel),
                                        num_threads=num_threads, precision=precision)
    if name == "openvino":
        return OpenVinoBackend(exported_graphs(model, "openvino", cache_dir, cancel), device=device, precision=precision,
                               num_threads=num_threads)
    raise ValueError(f"unknown backend {name!r}; expected one of {BACKENDS}")
