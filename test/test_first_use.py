"""First use on an empty export cache: any kind of script exports, tracks and exits; an export child
that dies or is cancelled never hangs its caller, and leaves no process behind."""
import subprocess
import sys
import threading
import time

import psutil
import pytest

from dptracker_core.model.reference import reference_model
from dptracker_core.tracker import Tracker
from dptracker_core.tracker.registry import exported_graphs

pytestmark = pytest.mark.slow   # each first use exports T's graphs (about 25 s on one AVX2 core)

# docs/inference.md's first lines, as a user would write them: no `if __name__ == "__main__":` guard. Weights
# of their own (the bundled model's default path ships exported: it would need no export).
FIRST_USE = """\
import numpy as np
from dptracker_core.tracker import Tracker

tracker = Tracker.from_checkpoint({checkpoint!r}, variant="t")
frame = np.zeros((480, 640, 3), np.uint8)
frame[200:260, 300:380] = 200
tracker.initialize(frame, (300, 200, 80, 60))
print("first use:", tracker.path, tracker.track(frame).box)
"""


def export_children() -> list[psutil.Process]:
    return [p for p in psutil.Process().children(recursive=True)
            if "dptracker_core.tracker.export_process" in " ".join(p.cmdline())]


@pytest.fixture(scope="module")
def reference_checkpoint(tmp_path_factory):
    from dptracker_core.model import save_checkpoint

    path = tmp_path_factory.mktemp("checkpoint") / "reference_t.pth"
    save_checkpoint(path, reference_model("t"))
    return str(path)


@pytest.mark.parametrize("how", ["script", "stdin", "-c"])
def test_an_unguarded_first_use_exports_tracks_and_exits(tmp_path, monkeypatch, reference_checkpoint, how):
    monkeypatch.setenv("DPTRACKER_CACHE", str(tmp_path / "empty-cache"))
    code = FIRST_USE.format(checkpoint=reference_checkpoint)
    script = tmp_path / "first_use.py"
    script.write_text(code)
    command = {"script": [sys.executable, str(script)], "stdin": [sys.executable, "-"],
               "-c": [sys.executable, "-c", code]}[how]
    started = time.monotonic()
    done = subprocess.run(command, check=False, input=code if how == "stdin" else None, capture_output=True,
                          text=True, timeout=300, cwd=tmp_path)
    print(f"first use ({how}): {time.monotonic() - started:.1f} s")
    assert done.returncode == 0, done.stderr
    assert "first use: openvino fp32" in done.stdout or "first use: onnxruntime fp32" in done.stdout, done.stdout
    assert list((tmp_path / "empty-cache").glob("*/openvino/dptracker_checksums.json"))


@pytest.mark.parametrize("when_s", [0.0, 4.0], ids=["as-it-starts", "mid-export"])
def test_a_killed_export_child_raises_at_once_and_leaves_nothing(tmp_path, when_s):
    model = reference_model("t")
    failure = []

    def export():
        try:
            exported_graphs(model, "onnx", tmp_path / "cache")
        except RuntimeError as error:
            failure.append(error)

    caller = threading.Thread(target=export)
    caller.start()
    deadline = time.monotonic() + 60
    while not (children := export_children()) and time.monotonic() < deadline:
        time.sleep(0.005)
    assert children, "no export child started"
    time.sleep(when_s)
    children[0].kill()
    killed = time.monotonic()
    caller.join(10)
    assert not caller.is_alive() and time.monotonic() - killed < 10
    assert "killed by SIGKILL" in str(failure[0])
    assert export_children() == [] and list((tmp_path / "cache").iterdir()) == []


def test_cancelling_a_background_export_ends_its_child(tmp_path, monkeypatch, reference_checkpoint):
    """What the node's cleanup and shutdown do: the export child is gone when the call returns."""
    monkeypatch.setenv("DPTRACKER_CACHE", str(tmp_path / "cache"))
    tracker = Tracker.from_checkpoint(reference_checkpoint, variant="t", backend="openvino", precision="fp32",
                                      export_in_background=True)
    assert str(tracker.path) == "torch fp32" and "no DPTracker export" in tracker.path.reason
    deadline = time.monotonic() + 60
    while not export_children() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert export_children()
    started = time.monotonic()
    tracker.cancel_prepared_backend()
    assert time.monotonic() - started < 5 and export_children() == [] and tracker.prepared is None
    assert [p.name for p in (tmp_path / "cache").glob("*/*") if p.name != "traced"] == []


UNGUARDED_SPAWNS = {
    "evaluation workers": """\
import types
from dptracker_core.eval.runner import run_benchmark
run_benchmark([types.SimpleNamespace(name="one"), types.SimpleNamespace(name="two")], int, "{out}", workers=2)
""",
    "benchmark": """\
from dptracker_core.benchmark import run
run(["opencv:kcf"], num_frames=3, seed=0, threads=1, checkpoints={{}})
""",
}


@pytest.mark.parametrize("what", sorted(UNGUARDED_SPAWNS))
def test_spawned_workers_of_an_unguarded_script_end_in_one_clear_error(tmp_path, what):
    """Where a guard is truly needed (workers spawned by multiprocessing), its absence is an error, not a hang."""
    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED_SPAWNS[what].format(out=tmp_path / "results"))
    done = subprocess.run([sys.executable, str(script)], check=False, capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode != 0
    assert 'RuntimeError: ' in done.stderr and 'needs its top-level code under `if __name__ == "__main__":`' in done.stderr
