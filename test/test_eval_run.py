"""``dptracker-eval run``: parallel workers, official result format, resuming, then ``report``."""

import json
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from dptracker_core.box_files import read_boxes
from dptracker_core.eval.cli import build_parser, main, run_command
from dptracker_core.eval.datasets import read_benchmark
from dptracker_core.eval.metrics import mean_curves, sequence_curves
from dptracker_core.eval.runner import run_benchmark

from fixtures.eval.synthetic_benchmark import drifting_boxes, write_uav_benchmark

FRAMES = 6


class FrozenTracker:
    """Reports the initial box for every frame; checks it is fed RGB uint8 frames."""

    def initialize(self, image, box):
        assert image.dtype == np.uint8 and image.shape == (240, 320, 3)
        self.box = box

    def track(self, image):
        assert image.shape == (240, 320, 3)
        return SimpleNamespace(box=self.box, score=1.0)


@dataclass(frozen=True)
class FrozenTrackerFactory:
    """Module-level so that spawned workers can unpickle it."""

    def __call__(self):
        return FrozenTracker()


@pytest.fixture()
def uavdark135(tmp_path):
    ground_truth = {"car1": drifting_boxes(FRAMES), "person2": drifting_boxes(FRAMES, start=(50, 60, 30, 50))}
    return write_uav_benchmark(tmp_path / "UAVDark135", ground_truth, digits=5), ground_truth


@pytest.mark.slow
def test_run_writes_official_format_and_resumes(uavdark135, tmp_path):
    root, ground_truth = uavdark135
    sequences = read_benchmark("UAVDark135", root)
    results_dir = tmp_path / "frozen"
    assert run_benchmark(sequences, FrozenTrackerFactory(), results_dir, workers=2) == ["car1", "person2"]
    for name, boxes in ground_truth.items():
        np.testing.assert_allclose(read_boxes(results_dir / f"{name}.txt"), np.tile(boxes[0], (FRAMES, 1)))
        seconds = np.loadtxt(results_dir / f"{name}_time.txt")
        assert seconds.shape == (FRAMES,) and np.all(seconds >= 0)

    assert run_benchmark(sequences, FrozenTrackerFactory(), results_dir) == []
    (results_dir / "person2.txt").write_text("1,2,3,4\n")  # an interrupted, partial result
    assert run_benchmark(sequences, FrozenTrackerFactory(), results_dir) == ["person2"]
    assert len(read_boxes(results_dir / "person2.txt")) == FRAMES


@pytest.mark.slow
def test_run_then_report_through_the_cli(uavdark135, tmp_path):
    root = uavdark135[0]
    results_dir = tmp_path / "frozen"
    args = build_parser().parse_args(["run", "--dataset", "UAVDark135", "--root", str(root), "--checkpoint", "unused",
                                      "--variant", "t", "--out", str(results_dir), "--workers", "2"])
    run_command(args, tracker_factory=FrozenTrackerFactory())
    out = tmp_path / "report"
    assert main(["report", "--dataset", "UAVDark135", "--root", str(root), "--results", str(results_dir),
                 "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())["frozen"]
    assert metrics["sequences"] == 2 and set(metrics["per_sequence"]) == {"car1", "person2"}
    expected = mean_curves(sequence_curves(s.ground_truth, np.tile(s.ground_truth[0], (FRAMES, 1)))
                           for s in read_benchmark("UAVDark135", root)).scores()
    assert 0 < expected["success"] < 100   # the drifting target leaves the frozen box: a partial score
    for key in ("precision", "norm_precision", "success"):
        assert metrics[key] == pytest.approx(expected[key], abs=1e-6), key


@pytest.mark.slow
def test_run_then_report_with_a_real_tiny_checkpoint(uavdark135, tmp_path):
    """End to end with DPTracker-T built from ``dptracker_core.model`` (randomly initialised)."""
    from dptracker_core.model import build_model, save_checkpoint

    checkpoint = tmp_path / "dptracker_t.pth"
    save_checkpoint(checkpoint, build_model("t"))
    root = uavdark135[0]
    results_dir = tmp_path / "dptracker-t"
    assert main(["run", "--dataset", "UAVDark135", "--root", str(root), "--checkpoint", str(checkpoint),
                 "--variant", "t", "--backend", "torch", "--out", str(results_dir), "--workers", "2"]) == 0
    for name in ("car1", "person2"):
        boxes = read_boxes(results_dir / f"{name}.txt")
        assert boxes.shape == (FRAMES, 4) and np.all(np.isfinite(boxes))
        assert np.loadtxt(results_dir / f"{name}_time.txt").shape == (FRAMES,)
    out = tmp_path / "report"
    assert main(["report", "--dataset", "UAVDark135", "--root", str(root), "--results", str(results_dir),
                 "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())["dptracker-t"]
    assert metrics["sequences"] == 2
    expected = mean_curves(sequence_curves(s.ground_truth, read_boxes(results_dir / f"{s.name}.txt"))
                           for s in read_benchmark("UAVDark135", root)).scores()
    for key in ("precision", "norm_precision", "success"):
        assert metrics[key] == pytest.approx(expected[key], abs=1e-6), key
    assert (out / "success_plot.png").exists()


def test_run_with_a_corrupt_checkpoint_fails_at_once(uavdark135, tmp_path, capsys):
    checkpoint = tmp_path / "corrupt.pth"
    checkpoint.write_bytes(b"not a checkpoint")
    code = main(["run", "--dataset", "UAVDark135", "--root", str(uavdark135[0]), "--checkpoint", str(checkpoint),
                 "--variant", "t", "--out", str(tmp_path / "results"), "--workers", "2"])
    assert code == 2
    assert str(checkpoint) in capsys.readouterr().err
