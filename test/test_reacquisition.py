"""dptracker_core.eval.reacquisition: returns, re-acquisitions within 1 s, look-alike re-acquisitions and the
time per frame while LOST, from the runner's result files."""
from types import SimpleNamespace

import numpy as np

from dptracker_core.eval.datasets import read_benchmark
from dptracker_core.eval.reacquisition import reacquisition, reacquisition_table
from dptracker_core.eval.runner import save_sequence_result, track_sequence
from dptracker_core.tracker import TrackState

from fixtures.eval.synthetic_benchmark import drifting_boxes, write_uav_benchmark

FRAMES = 40
GONE = range(5, 15)   # the target is away on these frames, back from 15 on


def ground_truth() -> np.ndarray:
    boxes = drifting_boxes(FRAMES)
    boxes[list(GONE)] = 0.0
    return boxes


class ScriptedTracker:
    """Follows the ground truth while it can; LOST while the target is away and for ``late`` frames after,
    then TRACKING on the target, or on a place ``offset`` px away."""

    def __init__(self, late: int, offset: float = 0.0):
        self.late, self.offset, self.truth = late, offset, ground_truth()

    def initialize(self, image, box):
        self.frame, self.last = 0, np.asarray(box, float)

    def track(self, image):
        self.frame += 1
        lost = self.frame in GONE or 15 <= self.frame < 15 + self.late
        if not lost and self.truth[self.frame, 2] > 0:
            self.last = self.truth[self.frame] + [self.offset * (self.frame >= 15), 0, 0, 0]
        state = TrackState.LOST if lost else TrackState.TRACKING
        return SimpleNamespace(box=tuple(self.last), score=0.5, confidence=0.5, state=state,
                               searching=lost, features=())


def run(tmp_path, name: str, tracker):
    sequences = read_benchmark("UAVDark135", tmp_path / "set")
    folder = tmp_path / name
    folder.mkdir()
    save_sequence_result(folder, "car1", *track_sequence(tracker, sequences[0]))
    return sequences, folder


def test_a_return_counts_as_re_acquired_only_on_target_and_within_a_second(tmp_path):
    write_uav_benchmark(tmp_path / "set", {"car1": ground_truth()})
    quick = reacquisition(*run(tmp_path, "quick", ScriptedTracker(late=3)))
    assert (quick.returns, quick.reacquired, quick.look_alike) == (1, 1, 0)
    assert len(quick.lost_seconds) == len(GONE) + 3 and len(quick.tracking_seconds) == FRAMES - 1 - len(GONE) - 3
    slow = reacquisition(*run(tmp_path, "slow", ScriptedTracker(late=12)))
    assert (slow.returns, slow.reacquired, slow.look_alike) == (1, 0, 0)
    elsewhere = reacquisition(*run(tmp_path, "elsewhere", ScriptedTracker(late=3, offset=200.0)))
    assert (elsewhere.returns, elsewhere.reacquired, elsewhere.look_alike) == (1, 0, 1)
    table = reacquisition_table("Set", read_benchmark("UAVDark135", tmp_path / "set"),
                                [tmp_path / "quick", tmp_path / "elsewhere"])
    assert "| quick | 1 | 1 (100%) | 0 |" in table and "| elsewhere | 1 | 0 (0%) | 1 |" in table
