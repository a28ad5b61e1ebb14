"""One export step in a process of its own: ``python -m dptracker_core.tracker.export_process STEP SOURCE OUT``.

A fresh interpreter started by ``subprocess``, not ``multiprocessing``: it never imports its caller's
main module (so a caller's script needs no ``if __name__ == "__main__":`` guard, and standard input
or ``python -c`` work too), and its input is a file, so nothing is written to a pipe that a dying child
would leave unread. It runs at the lowest CPU priority (nice 19 and, on Linux, SCHED_IDLE) on one
thread, so that a tracker exporting in the background keeps its cores, and it ends when its caller
does (its standard input, a pipe the caller holds, reaches its end).

``SOURCE`` is a model file (``save_model``) for the steps that trace the network, else the folder of
the export the step converts.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import pathlib
import sys
import threading

from ..environment import restore_default_signals

# Steps that take the network itself; the others convert an earlier step's export.
MODEL_STEPS = ("onnx", "segments-onnx")
STEPS = (*MODEL_STEPS, "openvino", "openvino-segments", "openvino-int8")


def save_model(model, path: pathlib.Path) -> None:
    """``model``'s configuration and weights, as a file an export step reads (tensors and plain values only)."""
    import torch

    torch.save({"config": dataclasses.asdict(model.config), "state_dict": model.state_dict()}, path)


def load_model(path: pathlib.Path):
    import torch

    from ..model import DPTracker
    from ..model.config import DPTrackerConfig

    saved = torch.load(path, map_location="cpu", weights_only=True)
    model = DPTracker(DPTrackerConfig(**saved["config"])).eval()
    model.load_state_dict(saved["state_dict"])
    return model


def _export_int8(segments, directory) -> None:
    from ..export.calibration import calibration_pairs
    from ..export.segments import export_segments_openvino

    # NNCF draws a progress bar for every calibration step (40 of them); the export's output is no place for them.
    with contextlib.redirect_stdout(io.StringIO()):
        export_segments_openvino(segments, directory, calibration_pairs())


def run_step(step: str, source: pathlib.Path, out: pathlib.Path) -> None:
    from ..export import ExportedModel, export_onnx, export_openvino
    from ..export.segments import SegmentedExport, export_segments_onnx, export_segments_openvino

    if step == "onnx":
        export_onnx(load_model(source), out)
    elif step == "segments-onnx":
        export_segments_onnx(load_model(source), out)
    elif step == "openvino":
        export_openvino(ExportedModel.read(source), out)
    elif step == "openvino-segments":
        export_segments_openvino(SegmentedExport.read(source), out)
    elif step == "openvino-int8":
        _export_int8(SegmentedExport.read(source), out)
    else:
        raise ValueError(f"unknown export step {step!r}; expected one of {STEPS}")


def _end_with_the_caller() -> None:
    """Exit at once when the caller's end of standard input closes: the caller has ended (or was killed)."""
    # os.read, not sys.stdin: a thread blocked in a buffered read would stop the interpreter's own exit.
    while os.read(0, 4096):
        pass
    os._exit(3)


def main(argv: list[str] | None = None) -> int:
    step, source, out = argv if argv is not None else sys.argv[1:]
    # A caller that was shutting down hands on its ignored SIGINT and SIGTERM through exec.
    restore_default_signals()
    threading.Thread(target=_end_with_the_caller, name="caller-watch", daemon=True).start()
    os.nice(19)
    # Linux: run only on CPU time nothing else wants, so a tracker beside it is never slowed.
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    import torch

    torch.set_num_threads(1)
    run_step(step, pathlib.Path(source), pathlib.Path(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
