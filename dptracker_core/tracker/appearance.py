"""A template-matching prior on the score map, not part of the official tracker.

The network's centre scores are weak on targets that differ from their surroundings only in texture
(a patch of a photograph moving with the camera), where a correlation tracker such as CSRT holds on.
``AppearancePrior`` keeps the first frame's target in grey levels and, each frame, matches it
(OpenCV's normalised cross-correlation) against the search crop at the crop's scale of the tracked box;
the best match within each score-map cell multiplies the window that picks the peak. The network still
gives the box: the prior only helps choose the cell it is read at. ``best_scale`` uses the same
template for an optional scale search at the chosen box (``stages.Appearance`` runs both).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
import torch

# Templates are never resized below this many crop pixels a side: smaller ones match anything.
MIN_TEMPLATE_SIDE = 4


def grey_levels(image: np.ndarray) -> np.ndarray:
    """An HxWx3 uint8 image (a frame or a search crop) as the float32 grey levels the prior matches.
    The channel order does not matter, only that template and crop share it."""
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)


def box_region(image: np.ndarray, box: Sequence[float]) -> np.ndarray:
    """The whole pixels of ``image`` that ``box`` (x, y, w, h) covers, clipped to the image (maybe none)."""
    x, y, w, h = box
    height, width = image.shape[:2]
    x1, y1 = max(0, math.floor(x)), max(0, math.floor(y))
    x2, y2 = min(width, math.ceil(x + w)), min(height, math.ceil(y + h))
    return image[y1:max(y1, y2), x1:max(x1, x2)]


def _box_grey_levels(image: np.ndarray, box: Sequence[float]) -> np.ndarray:
    """The grey levels of the whole pixels ``box`` (x, y, w, h) covers on ``image``."""
    region = box_region(image, box)
    if region.size == 0:
        raise ValueError(f"box {list(box)} has no pixels on the {image.shape[1]}x{image.shape[0]} image")
    return grey_levels(region)


def match_template(image: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Normalised cross-correlation of ``template`` at every position in ``image``; -1 where either
    is flat (OpenCV gives NaN there)."""
    return np.nan_to_num(cv2.matchTemplate(image, template, cv2.TM_CCOEFF_NORMED), nan=-1.0)


def _resized(template: np.ndarray, size: tuple[float, float], limit: int) -> np.ndarray:
    width = min(limit, max(MIN_TEMPLATE_SIDE, round(size[0])))
    height = min(limit, max(MIN_TEMPLATE_SIDE, round(size[1])))
    return cv2.resize(template, (width, height), interpolation=cv2.INTER_AREA)


class AppearancePrior:
    """The target's look in its first frame, matched against each search crop."""

    def __init__(self, image: np.ndarray, box: Sequence[float], blur: float = 0.0):
        self.template = _box_grey_levels(image, box)
        # Gaussian sigma in crop pixels, on crop and template alike before they are matched: sensor
        # noise at night decorrelates single pixels, not the target's shape, so smoothing both makes
        # the match say more about where and how large the target is. 0 = matched as they are.
        self.blur = blur

    def crop_levels(self, patch: np.ndarray) -> np.ndarray:
        """A search crop (HxWx3 uint8) as the grey levels this prior matches against."""
        return self._smoothed(grey_levels(patch))

    def _smoothed(self, levels: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(levels, (0, 0), self.blur) if self.blur > 0.0 else levels

    def _template_at(self, size: tuple[float, float], limit: int) -> np.ndarray:
        return self._smoothed(_resized(self.template, size, limit))

    def cell_scores(self, crop: np.ndarray, box_size: tuple[float, float], grid: int) -> torch.Tensor:
        """(1, 1, grid, grid): for each cell of the score map of ``crop`` (a search crop's
        ``crop_levels``), the best correlation in [-1, 1] of the template, resized to ``box_size``
        (crop pixels), centred in that cell; 0 everywhere when the template cannot be matched at that
        size."""
        side = crop.shape[0]
        template = self._template_at(box_size, side)
        th, tw = template.shape
        if tw == side or th == side or float(template.std()) < 1e-3:
            return torch.zeros(1, 1, grid, grid)
        match = match_template(crop, template)
        # match[r, c] is the template centred at (c + tw/2, r + th/2); spread onto the crop's pixels.
        centred = np.full((side, side), -1.0, dtype=np.float32)
        top, left = th // 2, tw // 2
        centred[top:top + match.shape[0], left:left + match.shape[1]] = match
        cell = side // grid
        best = centred[:cell * grid, :cell * grid].reshape(grid, cell, grid, cell).max(axis=(1, 3))
        return torch.from_numpy(np.clip(best, -1.0, 1.0)).view(1, 1, grid, grid)

    def best_scale(self, crop: np.ndarray, centre: tuple[float, float], box_size: tuple[float, float],
                   scales: tuple[float, ...], reach: int = 4) -> tuple[float, float, tuple[float, float]]:
        """Of ``scales``, the one at which the template, resized to ``box_size`` times it (crop pixels),
        matches ``crop`` (a search crop's ``crop_levels``) best within ``reach`` pixels of ``centre``
        (the first of equal ones); that match; and where, at that scale, the template's centre matched
        best. (1, -1, ``centre``) when none can be matched."""
        side = crop.shape[0]
        best_match, best_scale, best_centre = -np.inf, 1.0, centre
        for scale in scales:
            template = self._template_at((box_size[0] * scale, box_size[1] * scale), side)
            th, tw = template.shape
            left, top = round(centre[0] - tw / 2), round(centre[1] - th / 2)   # the template at centre
            x1, y1 = max(0, left - reach), max(0, top - reach)
            region = crop[y1:min(side, top + th + reach), x1:min(side, left + tw + reach)]
            if region.shape[0] < th or region.shape[1] < tw or float(template.std()) < 1e-3:
                continue
            correlation = match_template(region, template)
            row, column = np.unravel_index(int(correlation.argmax()), correlation.shape)
            match = float(correlation[row, column])
            if match > best_match:
                best_match, best_scale = match, scale
                best_centre = (centre[0] + x1 + column - left, centre[1] + y1 + row - top)
        return best_scale, max(best_match, -1.0), best_centre
