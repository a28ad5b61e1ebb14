"""The size study measures how far a box's size follows the search crop."""
import cv2
import numpy as np
import pytest

from dptracker_core.eval.datasets import Sequence
from dptracker_core.eval.size_study import size_follow, size_study_table, study_sizes
from dptracker_core.model.reference import reference_model, reference_path
from dptracker_core.tracker import Tracker


class PriorTracker:
    """Returns the true centre and a size that is state^follow * truth^(1 - follow), geometrically:
    a network that repeats the crop's prior by the share ``follow``. Frame k is a grey image of value k."""

    def __init__(self, truth: np.ndarray, follow: float):
        self.truth, self.follow, self.state = truth, follow, None

    def initialize(self, image, box):
        self.state = list(box)

    def track(self, image):
        truth = self.truth[int(image[0, 0, 0])]
        size = np.asarray(self.state[2:]) ** self.follow * truth[2:] ** (1 - self.follow)
        centre = truth[:2] + truth[2:] / 2
        self.state = [*(centre - size / 2), *size]
        return type("Result", (), {"box": tuple(self.state)})


@pytest.fixture
def grey_sequence(tmp_path):
    truth = np.array([[100 + 3 * k, 80 + 2 * k, 40, 30] for k in range(13)], dtype=np.float64)   # moving, same size
    paths = []
    for k in range(len(truth)):
        paths.append(tmp_path / f"{k:04d}.png")
        cv2.imwrite(str(paths[-1]), np.full((240, 320, 3), k, np.uint8))
    return Sequence("grey", tuple(paths), truth)


@pytest.mark.parametrize("follow", [0.0, 0.6, 1.0])
def test_the_slope_is_the_share_of_the_crop_the_size_repeats(grey_sequence, follow):
    rows = study_sizes(PriorTracker(grey_sequence.ground_truth, follow), [grey_sequence], (0.5, 1.0, 2.0), step=1)
    assert [row.frames for row in rows] == [12, 12, 12]
    assert size_follow(rows) == pytest.approx(follow, abs=1e-9)
    assert all(row.centre_error < 1e-9 for row in rows)
    np.testing.assert_allclose([row.log_size_ratio for row in rows], follow * np.log([0.5, 1.0, 2.0]), atol=1e-9)
    assert f"size follow (0: the box measures the target, 1: it repeats the crop): {follow:.2f}" in \
        size_study_table("grey", rows)
    with pytest.raises(ValueError, match="two factors"):
        size_follow(rows[:1])


def test_a_real_tracker_is_studied_frame_by_frame():
    """The official tracker on the reference sequence (random weights): every third frame, three factors."""
    frames = tuple(sorted(reference_path("seq").glob("*.png")))
    truth = np.loadtxt(reference_path("seq", "init.txt"), delimiter=",", dtype=np.float64)
    # The reference sequence has only its first box: the study scales that one, held for every frame.
    sequence = Sequence("reference", frames, np.tile(truth, (len(frames), 1)))
    rows = study_sizes(Tracker(reference_model("t")), [sequence])
    assert [row.factor for row in rows] == [0.7, 1.0, 1.4]
    assert all(row.frames == len(range(1, len(frames), 3)) for row in rows)
    assert all(np.isfinite([row.log_size_ratio, row.centre_error]).all() for row in rows)
