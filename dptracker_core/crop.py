"""The official tracker's crop and normalisation (the normalisation of the training pairs too).

``sample_target`` reproduces ``sample_target`` of the official
``lib/train/data/processing_utils.py``, quirks included (the published results
were computed with them; ``data.pairs.crop_around`` cuts the same square):

* the crop corner uses Python's round-half-even;
* the right/bottom padding is one pixel too large (``x2 - W + 1``), so the last
  image column/row is never used once the crop reaches that border.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import cv2
import numpy as np
import torch

# The one definition of the input normalisation (the ViT's ImageNet pretraining statistics, RGB).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
_MEAN = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
_STD = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)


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
    """HxWx3 RGB in [0, 255] (uint8, or float for brightness-jittered training crops) -> 1x3xHxW
    float32, ImageNet-normalised, as the official Preprocessor."""
    tensor = torch.from_numpy(np.ascontiguousarray(patch)).float().permute(2, 0, 1).unsqueeze(0)
    return ((tensor / 255.0) - _MEAN) / _STD
