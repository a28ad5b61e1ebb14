"""dptracker_core.eval.confidence: the peak score as a classifier of on-target frames, and the runner's
score files it reads."""
from types import SimpleNamespace

import numpy as np
import pytest

from dptracker_core.eval.confidence import confidence_auc, confidence_frames, on_target, roc_auc
from dptracker_core.eval.datasets import read_benchmark
from dptracker_core.eval.results import frames_path, read_frames, time_path
from dptracker_core.eval.runner import save_sequence_result, track_sequence

from fixtures.eval.synthetic_benchmark import drifting_boxes, write_uav_benchmark


def test_roc_auc_of_perfect_inverted_tied_and_random_scores():
    positive = np.array([True, True, False, False, True])
    scores = np.array([0.9, 0.8, 0.1, 0.3, 0.7])
    assert roc_auc(scores, positive) == 1.0
    assert roc_auc(-scores, positive) == 0.0
    assert roc_auc(np.ones(5), positive) == 0.5
    rng = np.random.default_rng(0)
    assert roc_auc(rng.random(20000), rng.random(20000) < 0.3) == pytest.approx(0.5, abs=0.02)
    assert np.isnan(roc_auc(scores, np.ones(5, bool)))


def test_roc_auc_is_the_share_of_positive_negative_pairs_ordered_right_ties_half():
    rng = np.random.default_rng(1)
    scores, positive = rng.integers(0, 4, 40).astype(float), rng.random(40) < 0.4
    pairs = scores[positive][:, None] - scores[~positive][None, :]
    assert roc_auc(scores, positive) == pytest.approx(((pairs > 0).sum() + 0.5 * (pairs == 0).sum()) / pairs.size)


def test_on_target_needs_iou_of_0_3_and_a_present_target():
    ground_truth = np.array([[10, 10, 10, 10], [10, 10, 10, 10], [0, 0, 0, 0], [np.nan] * 4])
    boxes = np.array([[13, 10, 10, 10], [16, 10, 10, 10], [0, 0, 0, 0], [10, 10, 10, 10]])
    assert on_target(ground_truth, boxes).tolist() == [True, False, False, False]   # IoU 0.54, 0.25; absent twice


class ScoredTracker:
    """Reports a box that jumps off the target from frame 3 on, scoring 0.9 on it and 0.2 off it."""

    def initialize(self, image, box):
        self.box, self.frame = np.asarray(box, float), 0

    def track(self, image):
        self.frame += 1
        off = self.frame >= 3
        return SimpleNamespace(box=tuple(self.box + [150 * off + 3 * self.frame, 2 * self.frame, 0, 0]),
                               score=0.2 if off else 0.9)


class UnscoredTracker(ScoredTracker):
    def track(self, image):
        return SimpleNamespace(box=super().track(image).box)


def test_scores_are_saved_beside_the_boxes_and_read_back(tmp_path):
    write_uav_benchmark(tmp_path / "set", {"car1": drifting_boxes(5)})
    sequences = read_benchmark("UAVDark135", tmp_path / "set")
    results = tmp_path / "scored"
    results.mkdir()
    save_sequence_result(results, "car1", *track_sequence(ScoredTracker(), sequences[0]))
    saved = read_frames(results, "car1")["score"]
    assert np.isnan(saved[0]) and saved[1:].tolist() == [0.9, 0.9, 0.2, 0.2]
    scores, hits = confidence_frames(sequences, results)
    assert scores.tolist() == [0.9, 0.9, 0.2, 0.2] and hits.tolist() == [True, True, False, False]
    assert confidence_auc(sequences, results) == 1.0

    unscored = tmp_path / "unscored"
    unscored.mkdir()
    save_sequence_result(unscored, "car1", *track_sequence(UnscoredTracker(), sequences[0]))
    assert time_path(unscored, "car1").exists() and not frames_path(unscored, "car1").exists()
    assert np.isnan(confidence_auc(sequences, unscored))
