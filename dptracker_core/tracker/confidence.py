"""Whether a frame's box is on the target: evidence per frame and a calibrated on-target confidence.

The official peak score says how sure the network is of the best cell in its search crop, not whether
that cell holds the target: on a target that looks like a patch of its surroundings it stays low while
the box is right, and on a look-alike it can be high while the box is wrong. ``TargetEvidence`` measures
a few cheap signs of both, every frame, and ``OnTargetModel`` (a logistic model fitted on the validation
sets by ``dptracker_core.eval.fit_confidence``) turns them into the probability that the box has
IoU >= 0.3 with the target. The signs (``FEATURE_NAMES``, in that order):

- ``peak``: the official peak score (the Hann-windowed score map's maximum);
- ``raw_peak``: the score map's maximum without the window (a stronger peak off centre);
- ``rival``: the highest windowed score outside the peak's 5x5 cells, over the peak (a look-alike in view);
- ``template_match``: the grey levels at the box against the first frame's (normalised cross-correlation);
- ``colour_match``: their hue-saturation histograms' correlation;
- ``size_change``: |log| of the box's area over the first frame's;
- ``jump``: how far the box's centre moved since the last frame, in box sizes.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import cv2
import numpy as np
import torch

from .appearance import box_region

FEATURE_NAMES = ("peak", "raw_peak", "rival", "template_match", "colour_match", "size_change", "jump")
# The side, pixels, both the box and the first frame's target are resized to before they are compared:
# small enough to cost nothing, large enough to keep a target's shape.
MATCH_SIDE = 16
# Hue and saturation bins of the colour histograms (OpenCV's 8-bit hue runs 0..179).
HISTOGRAM_BINS = (12, 8)
RIVAL_REACH = 2   # score-map cells either side of the peak that belong to it


def _box_pixels(image: np.ndarray, box: Sequence[float]) -> np.ndarray | None:
    """The box's pixels resized to MATCH_SIDE a side; None where it covers under 2x2 of them."""
    region = box_region(image, box)
    if min(region.shape[:2]) < 2:
        return None
    return cv2.resize(region, (MATCH_SIDE, MATCH_SIDE), interpolation=cv2.INTER_AREA)


def _grey(patch: np.ndarray, color: str) -> np.ndarray:
    return cv2.cvtColor(patch, cv2.COLOR_BGR2GRAY if color == "bgr" else cv2.COLOR_RGB2GRAY).astype(np.float32)


def _histogram(patch: np.ndarray, color: str) -> np.ndarray:
    hsv = cv2.cvtColor(patch, cv2.COLOR_BGR2HSV if color == "bgr" else cv2.COLOR_RGB2HSV)
    return cv2.calcHist([hsv], [0, 1], None, list(HISTOGRAM_BINS), [0, 180, 0, 256])


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Normalised cross-correlation of two same-sized grey patches; 0 where either is flat."""
    a, b = a - a.mean(), b - b.mean()
    norm = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / norm) if norm > 1e-6 else 0.0


def score_map_evidence(score_map: torch.Tensor, window: torch.Tensor) -> tuple[float, float, float]:
    """``peak``, ``raw_peak`` and ``rival`` of one frame's raw score map (1, 1, H, W) and the official window."""
    raw = score_map.reshape(score_map.shape[-2:])
    windowed = raw * window.reshape(raw.shape)
    peak = float(windowed.max())
    row, column = divmod(int(windowed.argmax()), windowed.shape[1])
    others = windowed.clone()
    others[max(0, row - RIVAL_REACH):row + RIVAL_REACH + 1, max(0, column - RIVAL_REACH):column + RIVAL_REACH + 1] = 0.0
    return peak, float(raw.max()), float(others.max()) / peak if peak > 0.0 else 1.0


class TargetEvidence:
    """One track's evidence of being on its target: the first frame's look, and each frame's signs."""

    def __init__(self, image: np.ndarray, box: Sequence[float], color: str):
        patch = _box_pixels(image, box)
        if patch is None:   # a box of under 2x2 pixels: compared as flat (correlations 0)
            patch = np.zeros((MATCH_SIDE, MATCH_SIDE, 3), np.uint8)
        self._grey = _grey(patch, color)
        self._histogram = _histogram(patch, color)
        self._area = box[2] * box[3]

    def features(self, image: np.ndarray, color: str, previous: Sequence[float], box: Sequence[float],
                 score_map: torch.Tensor, window: torch.Tensor) -> np.ndarray:
        """This frame's ``FEATURE_NAMES``: ``box`` tracked from ``previous`` with ``score_map``."""
        peak, raw_peak, rival = score_map_evidence(score_map, window)
        patch = _box_pixels(image, box)
        if patch is None:
            template_match = colour_match = 0.0
        else:
            template_match = _correlation(self._grey, _grey(patch, color))
            colour_match = float(cv2.compareHist(self._histogram, _histogram(patch, color), cv2.HISTCMP_CORREL))
        size_change = abs(math.log(max(box[2] * box[3], 1e-6) / self._area))
        size = math.sqrt(previous[2] * previous[3])
        jump = math.hypot(box[0] + box[2] / 2 - previous[0] - previous[2] / 2,
                          box[1] + box[3] / 2 - previous[1] - previous[3] / 2) / size
        return np.array([peak, raw_peak, rival, template_match, colour_match, size_change, jump], np.float64)


@dataclasses.dataclass(frozen=True)
class OnTargetModel:
    """P(on target) = sigmoid(bias + weights . features), one weight per ``FEATURE_NAMES``."""

    weights: tuple[float, ...]
    bias: float

    def __post_init__(self):
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))
        if len(self.weights) != len(FEATURE_NAMES):
            raise ValueError(f"an on-target model has {len(FEATURE_NAMES)} weights ({', '.join(FEATURE_NAMES)}), "
                             f"got {len(self.weights)}")
        if not all(math.isfinite(w) for w in (*self.weights, self.bias)):
            raise ValueError(f"on-target model weights must be finite, got {self.weights} and bias {self.bias}")

    def confidence(self, features: np.ndarray) -> float:
        logit = self.bias + float(np.dot(self.weights, features))
        return 1.0 / (1.0 + math.exp(-min(max(logit, -50.0), 50.0)))
