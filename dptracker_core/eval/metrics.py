"""One-pass-evaluation metrics, computed as pysot-toolkit computes them.

Reference: STVIR/pysot ``toolkit/utils/statistics.py`` (``overlap_ratio``,
``success_overlap``, ``success_error``) and ``toolkit/evaluation/ope_benchmark.py``
(``convert_bb_to_center``, ``convert_bb_to_norm_center``), which the
vision4robotics UAV toolkits (UDAT, SCT, ...) reuse unchanged.

* center of ``x,y,w,h`` = ``(x + (w-1)/2, y + (h-1)/2)``;
* precision: share of frames whose center error is ``<= t`` for
  ``t = 0, 1, ..., 50`` px, reported at 20 px;
* normalized precision: both centers divided by the ground-truth ``(w, h)``
  (plus 1e-16), thresholds ``0, 0.01, ..., 0.50``, reported at 0.20;
* success: share of frames with IoU ``> t`` for ``t`` in
  ``np.arange(0, 1.05, 0.05)``; the score (AUC) is the mean of those 21 values;
* every curve is computed per sequence and the curves are averaged over sequences.

The denominator is always the sequence's full frame count, including the first
(initialisation) frame and frames with invalid ground truth.  Invalid ground
truth, following pysot exactly:

* success: a frame whose ground truth has ``w <= 0`` or ``h <= 0`` (NaN included)
  gets IoU -1, so it is a failure at every threshold;
* (normalized) precision: a frame whose ground-truth center is not strictly
  positive in both coordinates (NaN included) gets error -1, which is ``<=``
  every threshold, so it counts as a hit.  A zero-size box at a positive
  position is *not* invalid here: its error is computed (normalized by 1e-16).

pytracking (``lib/test/analysis/extract_results.py``, used by DPTracker's own
``tracking/analysis_results.py``) differs: validity is ``w > 0 and h > 0`` of the
ground truth for all three metrics; invalid frames get IoU -1 (failure), center
error -1 on UAV datasets and +inf elsewhere, normalized error -1; and with
``exclude_invalid_frames=True`` they leave the denominator altogether (its mean
overlap always averages valid frames only).  Both toolkits agree whenever every
ground-truth box is valid.

Predicted boxes with zero or negative width/height (and NaN boxes) have IoU 0;
NaN predictions never count as precision hits.
"""

from dataclasses import dataclass

import numpy as np

from ..geometry import box_centers, cle, overlap_ratio

PRECISION_THRESHOLDS = np.arange(0, 51, 1)
NORM_PRECISION_THRESHOLDS = np.arange(0, 51, 1) / 100
SUCCESS_THRESHOLDS = np.arange(0, 1.05, 0.05)
PRECISION_REPORT_INDEX = 20
NORM_PRECISION_REPORT_INDEX = 20


def _share_of_frames(passes, frame_count):
    """``passes`` is frames x thresholds; the share of all frames passing each threshold."""
    return passes.sum(axis=0) / float(frame_count)


def success_curve(ground_truth, predicted):
    iou = np.full(len(ground_truth), -1.0)
    valid = (ground_truth[:, 2] > 0) & (ground_truth[:, 3] > 0)
    iou[valid] = overlap_ratio(ground_truth[valid], predicted[valid])
    return _share_of_frames(iou[:, None] > SUCCESS_THRESHOLDS[None, :], len(ground_truth))


def _error_curve(error, valid, thresholds):
    """Invalid frames get error -1, a hit at every threshold (pysot)."""
    error = np.where(valid, error, -1.0)
    return _share_of_frames(error[:, None] <= thresholds[None, :], len(error))


def precision_curve(ground_truth, predicted):
    valid = np.all(box_centers(ground_truth) > 0, axis=1)
    return _error_curve(cle(predicted, ground_truth), valid, PRECISION_THRESHOLDS)


def norm_precision_curve(ground_truth, predicted):
    ground_truth_size = ground_truth[:, 2:4] + 1e-16
    ground_truth_centers = box_centers(ground_truth) / ground_truth_size
    error = np.linalg.norm(ground_truth_centers - box_centers(predicted) / ground_truth_size, axis=1)
    return _error_curve(error, np.all(ground_truth_centers > 0, axis=1), NORM_PRECISION_THRESHOLDS)


@dataclass(frozen=True)
class Curves:
    """Precision, normalized-precision and success curves (fractions, not percent)."""

    precision: np.ndarray
    norm_precision: np.ndarray
    success: np.ndarray

    def scores(self):
        """The three reported numbers, in percent."""
        return {
            "precision": 100 * float(self.precision[PRECISION_REPORT_INDEX]),
            "norm_precision": 100 * float(self.norm_precision[NORM_PRECISION_REPORT_INDEX]),
            "success": 100 * float(np.mean(self.success)),
        }


def sequence_curves(ground_truth, predicted):
    ground_truth = np.asarray(ground_truth, dtype=np.float64)
    predicted = np.asarray(predicted, dtype=np.float64)
    if ground_truth.shape != predicted.shape:
        raise ValueError(f"{len(predicted)} predicted boxes for {len(ground_truth)} ground-truth frames")
    return Curves(
        precision_curve(ground_truth, predicted),
        norm_precision_curve(ground_truth, predicted),
        success_curve(ground_truth, predicted),
    )


def mean_curves(curves):
    """Average per-sequence curves over sequences (each sequence weighs the same)."""
    curves = list(curves)
    return Curves(*(np.mean([getattr(c, name) for c in curves], axis=0)
                    for name in ("precision", "norm_precision", "success")))
