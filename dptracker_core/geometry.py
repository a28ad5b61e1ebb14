"""Box geometry: the bottom layer of ``dptracker_core`` (numpy only, imports nothing of ours).

Boxes are rows ``x, y, w, h`` in pixels (``xywh``; ``x, y`` the top-left corner) or
``x1, y1, x2, y2`` (``xyxy``). Centre, IoU and centre location error (CLE) follow
pysot-toolkit, so that the node's per-frame error, the bag report, the demo and the
benchmark metrics (``eval.metrics``) are the same numbers:

* the centre of ``x, y, w, h`` is ``(x + (w-1)/2, y + (h-1)/2)``;
* IoU takes ``x + w`` as the right edge; an empty (or NaN) predicted box has IoU 0.
"""
from __future__ import annotations

import numpy as np


def as_boxes(boxes) -> np.ndarray:
    """One box or a sequence of boxes -> an ``(N, 4)`` float64 array."""
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def xywh_to_xyxy(boxes) -> np.ndarray:
    boxes = as_boxes(boxes)
    return np.concatenate([boxes[:, :2], boxes[:, :2] + boxes[:, 2:]], axis=1)


def xyxy_to_xywh(boxes) -> np.ndarray:
    boxes = as_boxes(boxes)
    return np.concatenate([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]], axis=1)


def box_centers(boxes) -> np.ndarray:
    """``(N, 2)`` centres, pysot's convention."""
    boxes = as_boxes(boxes)
    return boxes[:, :2] + (boxes[:, 2:4] - 1) / 2


def overlap_ratio(ground_truth, predicted) -> np.ndarray:
    """IoU of matching rows; empty predictions give 0."""
    ground_truth, predicted = as_boxes(ground_truth), as_boxes(predicted)
    left = np.maximum(ground_truth[:, 0], predicted[:, 0])
    right = np.minimum(ground_truth[:, 0] + ground_truth[:, 2], predicted[:, 0] + predicted[:, 2])
    top = np.maximum(ground_truth[:, 1], predicted[:, 1])
    bottom = np.minimum(ground_truth[:, 1] + ground_truth[:, 3], predicted[:, 1] + predicted[:, 3])
    intersection = np.maximum(0, right - left) * np.maximum(0, bottom - top)
    union = ground_truth[:, 2] * ground_truth[:, 3] + predicted[:, 2] * predicted[:, 3] - intersection
    non_empty = (predicted[:, 2] > 0) & (predicted[:, 3] > 0)
    iou = np.divide(intersection, union, out=np.zeros_like(intersection), where=non_empty)
    return np.clip(iou, 0, 1)


def cle(predicted, ground_truth) -> np.ndarray:
    """Centre location error of matching rows, px: the distance between the box centres."""
    return np.linalg.norm(box_centers(predicted) - box_centers(ground_truth), axis=1)
