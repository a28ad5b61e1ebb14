"""The official tracker's post-processing: box mapping and clipping, and the box arithmetic of
``stages.SizeUpdate``. (The Hann window on the score map, ``hann_window``, is applied where the peak is
read: ``model.head``, re-exported here.)

Each function reproduces ``lib/test/tracker/dptrack_{b,t}.py`` and
``lib/utils/box_ops.py`` of the official code, quirks included:

* ``map_box_back`` assumes the crop is centred exactly on the previous centre,
  ignoring the rounding of the crop corner;
* the network box passes through float32 before the float64 mapping.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from ..model.head import hann_window

__all__ = ["clip_box", "damp_size", "hann_window", "map_box_back"]


def map_box_back(previous: Sequence[float], pred_box: Sequence[float], search_size: int,
                 resize_factor: float) -> list[float]:
    """Network box (cx, cy, w, h in crop pixels / resize_factor) -> image box (x, y, w, h)."""
    cx_prev = previous[0] + 0.5 * previous[2]
    cy_prev = previous[1] + 0.5 * previous[3]
    cx, cy, w, h = pred_box
    half_side = 0.5 * search_size / resize_factor
    cx_real = cx + (cx_prev - half_side)
    cy_real = cy + (cy_prev - half_side)
    return [cx_real - 0.5 * w, cy_real - 0.5 * h, w, h]


def clip_box(box: Sequence[float], height: int, width: int, margin: int = 10) -> list[float]:
    """Keep at least ``margin`` pixels of the box on the image, as the official clip_box."""
    x1, y1, w, h = box
    x2, y2 = x1 + w, y1 + h
    x1 = min(max(0, x1), width - margin)
    x2 = min(max(margin, x2), width)
    y1 = min(max(0, y1), height - margin)
    y2 = min(max(margin, y2), height)
    return [x1, y1, max(margin, x2 - x1), max(margin, y2 - y1)]


def resize_about_centre(box: Sequence[float], width: float, height: float) -> list[float]:
    """``box`` (x, y, w, h) with the size ``width`` x ``height`` and the same centre."""
    return [box[0] + 0.5 * (box[2] - width), box[1] + 0.5 * (box[3] - height), width, height]


def damp_size(previous: Sequence[float], box: Sequence[float], rate: float) -> list[float]:
    """``box`` with its centre, its width and height moved only ``rate`` of the way (in log scale)
    from ``previous``'s: SiamFC's scale damping, not part of the official tracker (rate 1 = ``box``)."""
    width = previous[2] ** (1.0 - rate) * box[2] ** rate
    height = previous[3] ** (1.0 - rate) * box[3] ** rate
    return resize_about_centre(box, width, height)


def damp_aspect(previous: Sequence[float], box: Sequence[float], rate: float) -> list[float]:
    """``box`` about its centre with its area kept and its aspect ratio (w/h) moved only ``rate`` of
    the way (in log scale) from ``previous``'s, so that the shape can settle slower than the scale
    (rate 1 = ``box``, 0 = ``previous``'s shape)."""
    area = box[2] * box[3]
    aspect = (previous[2] / previous[3]) ** (1.0 - rate) * (box[2] / box[3]) ** rate
    return resize_about_centre(box, math.sqrt(area * aspect), math.sqrt(area / aspect))


def bound_size(initial: Sequence[float], box: Sequence[float], factor: float) -> list[float]:
    """``box`` about its centre with its width and height each kept within 1/``factor`` .. ``factor``
    times ``initial``'s: SiamFC's bounds on the target's scale, relative to the first frame."""
    width = min(max(box[2], initial[2] / factor), initial[2] * factor)
    height = min(max(box[3], initial[3] / factor), initial[3] * factor)
    return resize_about_centre(box, width, height)

