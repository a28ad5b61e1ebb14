"""Backends by name, with exported graphs cached per weights."""
from __future__ import annotations

import hashlib
import os
import pathlib
import shutil
import tempfile

from ..model import DPTracker
from .backends import InferenceBackend, OnnxRuntimeBackend, OpenVinoBackend, OpenVinoSegmentedBackend, TorchBackend

BACKENDS = ("torch", "onnxruntime", "openvino")


def cache_root() -> pathlib.Path:
    default = pathlib.Path(os.environ.get("XDG_CACHE_HOME", pathlib.Path.home() / ".cache")) / "dptracker"
    return pathlib.Path(os.environ.get("DPTRACKER_CACHE", default))


def _export_code_versions() -> bytes:
    """The source of everything an export depends on, and the versions of torch and the runtimes."""
    from importlib import metadata

    package = pathlib.Path(__file__).resolve().parent.parent
    # The int8 export also depends on its calibration crops: the scene generator and the crop code.
    sources = sorted([*(package / "model").glob("*.py"), *(package / "export").glob("*.py"),
                      *(package / "synthetic").glob("*.py"), package / "tracker" / "calibration.py",
                      package / "tracker" / "crop.py"])
    versions = []
    for name in ("torch", "onnx", "onnxruntime", "openvino"):
        try:
            versions.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name}=none")
    return b"".join(p.read_bytes() for p in sources) + ";".join(versions).encode()


def weights_fingerprint(model: DPTracker) -> str:
    """Identifies the configuration, weights, export code and library versions, so an export is
    reused only for the same network built by the same code with the same runtimes."""
    digest = hashlib.sha256(repr(model.config).encode())
    digest.update(_export_code_versions())
    for key, tensor in model.state_dict().items():
        digest.update(key.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:20]


def _export_once(directory: pathlib.Path, export, kind=None):
    """The export in ``directory``, made by ``export(tmp_dir)`` first if missing. Written to a
    private folder and renamed into place, so that processes exporting at once (a node and a test,
    two nodes) never see or write a half-finished export."""
    from ..export import ExportedModel

    kind = kind or ExportedModel
    try:
        return kind.read(directory)
    except FileNotFoundError:
        pass
    directory.parent.mkdir(parents=True, exist_ok=True)
    partial = pathlib.Path(tempfile.mkdtemp(prefix=f".{directory.name}-", dir=directory.parent))
    try:
        export(partial)
        try:
            os.rename(partial, directory)
        except OSError:   # another process finished first: use its export
            pass
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return kind.read(directory)


def exported_graphs(model: DPTracker, kind: str, cache_dir: str | os.PathLike | None = None):
    """The model's exported graphs of ``kind`` ("onnx", "openvino", or "openvino-int8": T's segments,
    calibrated), exporting on first use."""
    from ..export import export_onnx, export_openvino

    root = pathlib.Path(cache_dir) if cache_dir else cache_root() / weights_fingerprint(model)
    if kind == "openvino-int8":
        from ..export.segments import SegmentedExport, export_segments_onnx, export_segments_openvino
        from .calibration import calibration_pairs

        segments = _export_once(root / "segments-onnx", lambda directory: export_segments_onnx(model, directory),
                                SegmentedExport)
        return _export_once(root / kind, lambda directory: export_segments_openvino(
            segments, directory, calibration_pairs()), SegmentedExport)
    onnx_export = _export_once(root / "onnx", lambda directory: export_onnx(model, directory))
    if kind == "onnx":
        return onnx_export
    return _export_once(root / "openvino", lambda directory: export_openvino(onnx_export, directory))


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
    if name == "openvino":
        return OpenVinoBackend(exported_graphs(model, "openvino", cache_dir), device=device, precision=precision,
                               num_threads=num_threads)
    raise ValueError(f"unknown backend {name!r}; expected one of {BACKENDS}")
