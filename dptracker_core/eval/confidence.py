"""The tracker's confidence as a classifier of its own boxes.

Per frame, the peak score or the confidence (``Tracker.track``'s ``score`` and ``confidence``, saved by
the runner in ``<seq>_frames.txt``) against whether the box is on the target: **on target** is IoU >= ON_TARGET_IOU with a valid
ground-truth box; **off target** is a lower IoU, or the target absent (ground truth of no size or NaN,
as metrics.py has it), whatever the tracker reports. The first frame (initialisation, no score) is left
out; the frames of a set's sequences are pooled, each weighing the same.
"""
from __future__ import annotations

import numpy as np

from ..box_files import read_boxes
from ..geometry import overlap_ratio
from .results import ResultFileError, frames_path, read_frames, result_path

ON_TARGET_IOU = 0.3


def roc_auc(scores, positive) -> float:
    """Area under the ROC curve: the chance that a random positive frame outscores a random negative one,
    ties counting half; NaN without both. sklearn is not a dependency: this is the Mann-Whitney rank
    statistic, in numpy."""
    scores, positive = np.asarray(scores, np.float64), np.asarray(positive, bool)
    positives, negatives = int(positive.sum()), int((~positive).sum())
    if positives == 0 or negatives == 0:
        return float("nan")
    _, inverse, counts = np.unique(scores, return_inverse=True, return_counts=True)
    mean_ranks = np.cumsum(counts) - (counts - 1) / 2   # 1-based; tied scores share their mean rank
    rank_sum = mean_ranks[inverse][positive].sum()
    return float((rank_sum - positives * (positives + 1) / 2) / (positives * negatives))


def on_target(ground_truth, boxes) -> np.ndarray:
    """Per frame, whether the box has IoU >= ON_TARGET_IOU with a ground truth of positive size."""
    ground_truth, boxes = np.asarray(ground_truth, np.float64), np.asarray(boxes, np.float64)
    valid = (ground_truth[:, 2] > 0) & (ground_truth[:, 3] > 0)
    hits = np.zeros(len(ground_truth), bool)
    hits[valid] = overlap_ratio(ground_truth[valid], boxes[valid]) >= ON_TARGET_IOU
    return hits


def frame_values(sequences, results_dir, columns) -> tuple[np.ndarray, np.ndarray]:
    """Pooled ``(values (N, len(columns)), on_target (N,))`` of every frame but the first of the
    sequences with a frame record (``results.read_frames``)."""
    values, hits = [], []
    for sequence in sequences:
        frames = read_frames(results_dir, sequence.name)
        if frames is None:
            continue
        boxes = read_boxes(result_path(results_dir, sequence.name))
        if not len(frames[columns[0]]) == len(boxes) == len(sequence):
            raise ResultFileError(f"{frames_path(results_dir, sequence.name)}: {len(frames[columns[0]])} frames and "
                                  f"{len(boxes)} boxes for {len(sequence)} frames")
        values.append(np.stack([frames[column] for column in columns], axis=1)[1:])
        hits.append(on_target(sequence.ground_truth, boxes)[1:])
    if not values:
        return np.zeros((0, len(columns))), np.zeros(0, bool)
    return np.concatenate(values), np.concatenate(hits)


def confidence_frames(sequences, results_dir, column: str = "score") -> tuple[np.ndarray, np.ndarray]:
    """Pooled ``(values of column, on_target)`` of every frame but the first (``frame_values``)."""
    values, hits = frame_values(sequences, results_dir, (column,))
    return values[:, 0], hits


def confidence_auc(sequences, results_dir, column: str = "score") -> float:
    """ROC AUC of ``column`` (the peak score, or the ``confidence`` the state follows) as a classifier of
    on-target frames over ``sequences``; NaN without frame records."""
    return roc_auc(*confidence_frames(sequences, results_dir, column))
