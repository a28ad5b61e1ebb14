"""What this package's runtimes may write and send: its own cache only, and nothing over the network.

Imported by ``dptracker_core/__init__``, so it takes effect before any entry point (the node, the
console, ``ros2 run``, colcon installs, the tools) imports OpenVINO, NNCF, onnxruntime or matplotlib.
"""
from __future__ import annotations

import atexit
import contextlib
import os
import pathlib
import shutil
import signal
import tempfile


def cache_root() -> pathlib.Path:
    """The project's cache: ``$DPTRACKER_CACHE``, else ``$XDG_CACHE_HOME/dptracker`` (``~/.cache/dptracker``)."""
    default = pathlib.Path(os.environ.get("XDG_CACHE_HOME", pathlib.Path.home() / ".cache")) / "dptracker"
    return pathlib.Path(os.environ.get("DPTRACKER_CACHE", default))


def keep_runtimes_offline() -> None:
    """Switch off the phone-home habits of the libraries on this package's paths.

    OpenVINO (and NNCF, which uses the same sender) posts usage events to an analytics service and
    keeps a client id in ``~/intel`` unless ``OPENVINO_TELEMETRY_OPTOUT=1`` is set before its import:
    set unconditionally, since a tracker on a ground station must not talk to anyone. matplotlib's
    font cache goes into the project's cache instead of ``~/.cache/matplotlib`` unless the user
    named a folder."""
    os.environ["OPENVINO_TELEMETRY_OPTOUT"] = "1"
    os.environ.setdefault("MPLCONFIGDIR", str(cache_root() / "matplotlib"))


def import_onnxruntime():
    """``onnxruntime``, imported so that it leaves no device id behind.

    At import it writes a persistent device id and a telemetry store under ``$XDG_CACHE_HOME``
    (``~/.cache/Microsoft/DeveloperTools``), with no switch to stop it in the pinned version: point
    it at a private folder for the import and remove that folder at exit, then turn its events off."""
    import sys

    if "onnxruntime" in sys.modules:
        return sys.modules["onnxruntime"]
    scratch = tempfile.mkdtemp(prefix="dptracker-ort-")
    atexit.register(shutil.rmtree, scratch, ignore_errors=True)
    previous = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = scratch
    try:
        import onnxruntime
    finally:
        if previous is None:
            del os.environ["XDG_CACHE_HOME"]
        else:
            os.environ["XDG_CACHE_HOME"] = previous
    onnxruntime.disable_telemetry_events()
    return onnxruntime


def restore_default_signals() -> None:
    """For a child process: the parent's handlers (the node's SIGTERM raises KeyboardInterrupt) would
    print tracebacks from the child and keep it from ending when told to."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError, OSError):   # not the main thread of the child
            signal.signal(signum, signal.SIG_DFL)


def spawned_child_ended(what: str, exitcode: int | None) -> RuntimeError:
    """The error for a ``multiprocessing`` spawn child that ended before it reported its result."""
    return RuntimeError(
        f"{what} ended{f' (exit code {exitcode})' if exitcode is not None else ''} before it reported. A spawned child starts by importing the "
        "caller's main script again: a script that calls this needs its top-level code under "
        "`if __name__ == \"__main__\":`, and cannot be read from standard input; otherwise its error is above")


def cpu_description(flags: set[str]) -> str:
    """lscpu's model name and whether ``flags`` (``tracker.paths.cpu_flags()``) have AMX, AVX-512, AVX-512
    VNNI and BF16 (speed depends on them)."""
    model = next((line.split(":", 1)[1].strip() for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("model name")), "unknown CPU")

    def has(flag):
        return "yes" if flag in flags else "no"
    return (f"{model}, AMX {has('amx_bf16')}, AVX512F {has('avx512f')}, AVX512-VNNI {has('avx512_vnni')}, "
            f"AVX512-BF16 {has('avx512_bf16')}")
