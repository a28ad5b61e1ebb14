"""The official tracker's geometry: crops, normalisation, window and box mapping.

Each function reproduces ``lib/train/data/processing_utils.py`` and
``lib/test/tracker/dptrack_*.py`` of the official code, quirks included (they
are what the published results were computed with):

* the crop corner uses Python's round-half-even;
* the right/bottom padding is one pixel too large (``x2 - W + 1``), so the last
  image column/row is never used once the crop reaches that border;
* ``map_box_back`` assumes the crop is centred exactly on the previous centre,
  ignoring the rounding of the corner;
* the network box passes through float32 before the float64 mapping.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import cv2
import numpy as np
import torch

IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


class Crop(NamedTuple):
    """A square crop resized to the network input, and where it came from."""

    patch: np.ndarray          # output_size x output_size x 3 uint8, the input's colour order
    resize_factor: float       # output_size / crop_size
    crop_size: int
    x1: int
    y1: int


def sample_target(image: np.ndarray, box: Sequence[float], factor: float, output_size: int) -> Crop:
    """A square of side ceil(sqrt(w*h)*factor) around the box centre, zero-padded, resized."""
    x, y, w, h = box
    crop_size = math.ceil(math.sqrt(w * h) * factor)
    if crop_size < 1:
        raise ValueError(f"box {list(box)} is too small to crop")
    height, width = image.shape[:2]
    x1 = round(x + 0.5 * w - crop_size * 0.5)
    y1 = round(y + 0.5 * h - crop_size * 0.5)
    x2, y2 = x1 + crop_size, y1 + crop_size
    pad_left, pad_top = max(0, -x1), max(0, -y1)
    pad_right, pad_bottom = max(x2 - width + 1, 0), max(y2 - height + 1, 0)
    rows = slice(y1 + pad_top, y2 - pad_bottom)
    cols = slice(x1 + pad_left, x2 - pad_right)
    if rows.start < rows.stop and cols.start < cols.stop and rows.stop > 0 and cols.stop > 0:
        padded = cv2.copyMakeBorder(image[rows, cols], pad_top, pad_bottom, pad_left, pad_right,
                                    cv2.BORDER_CONSTANT)
    else:
        # The official code cannot get here (clip_box keeps the state on the
        # image); a crop wholly off the image is all padding.
        padded = np.zeros((crop_size, crop_size, image.shape[2]), dtype=image.dtype)
    patch = cv2.resize(padded, (output_size, output_size))
    return Crop(patch, output_size / crop_size, crop_size, x1, y1)


def normalize(patch: np.ndarray) -> torch.Tensor:
    """HxWx3 uint8 RGB -> 1x3xHxW float32, ImageNet-normalised, as the official Preprocessor."""
    tensor = torch.from_numpy(np.ascontiguousarray(patch)).float().permute(2, 0, 1).unsqueeze(0)
    return ((tensor / 255.0) - IMAGENET_MEAN) / IMAGENET_STD


def hann_window(size: int) -> torch.Tensor:
    """Centred 2-D cosine window (1, 1, size, size): w[k] = 0.5*(1 - cos(2*pi*k/(size+1))), k = 1..size."""
    taps = 0.5 * (1 - torch.cos((2 * math.pi / (size + 1)) * torch.arange(1, size + 1).float()))
    return taps.reshape(1, 1, -1, 1) * taps.reshape(1, 1, 1, -1)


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
