"""A template-matching prior on the score map, not part of the official tracker.

The network's centre scores are weak on targets that differ from their surroundings only in texture
(a patch of a photograph moving with the camera), where a correlation tracker such as CSRT holds on.
``AppearancePrior`` keeps the first frame's target in grey levels (optionally blended, frame by frame,
with the target's current look) and, each frame, matches it (OpenCV's normalised cross-correlation)
against the search crop at the crop's scale of the tracked box; the best match within each score-map
cell multiplies the window that picks the peak. The network still gives the box: the prior only helps
choose the cell it is read at. ``best_scale`` uses the same template for an optional scale search at
the chosen box.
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


def _box_grey_levels(image: np.ndarray, box: Sequence[float]) -> np.ndarray:
    """The grey levels of the whole pixels ``box`` (x, y, w, h) covers on ``image``."""
    x, y, w, h = box
    height, width = image.shape[:2]
    x1, y1 = max(0, math.floor(x)), max(0, math.floor(y))
    x2, y2 = min(width, math.ceil(x + w)), min(height, math.ceil(y + h))
    if x2 - x1 < 1 or y2 - y1 < 1:
        raise ValueError(f"box {list(box)} has no pixels on the {width}x{height} image")
    return grey_levels(image[y1:y2, x1:x2])


def _correlation(image: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Normalised cross-correlation of ``template`` at every position in ``image``; -1 where either
    is flat (OpenCV gives NaN there)."""
    return np.nan_to_num(cv2.matchTemplate(image, template, cv2.TM_CCOEFF_NORMED), nan=-1.0)


def _resized(template: np.ndarray, size: tuple[float, float], limit: int) -> np.ndarray:
    width = min(limit, max(MIN_TEMPLATE_SIDE, round(size[0])))
    height = min(limit, max(MIN_TEMPLATE_SIDE, round(size[1])))
    return cv2.resize(template, (width, height), interpolation=cv2.INTER_AREA)


class AppearancePrior:
    """The target's look (its first frame's, unless ``learn`` blends in later ones), matched against
    each search crop."""

    def __init__(self, image: np.ndarray, box: Sequence[float]):
        self.template = _box_grey_levels(image, box)

    def learn(self, image: np.ndarray, box: Sequence[float], rate: float) -> None:
        """Blend the target as it looks now (``box`` on ``image``) into the template, at ``rate``: a
        correlation filter's learning rate, so that a look that changes slowly stays matched."""
        height, width = self.template.shape
        current = cv2.resize(_box_grey_levels(image, box), (width, height), interpolation=cv2.INTER_AREA)
        self.template = cv2.addWeighted(self.template, 1.0 - rate, current, rate, 0.0)

    def cell_scores(self, crop: np.ndarray, box_size: tuple[float, float], grid: int) -> torch.Tensor:
        """(1, 1, grid, grid): for each cell of the score map of ``crop`` (a search crop's
        ``grey_levels``), the best correlation in [-1, 1] of the template, resized to ``box_size``
        (crop pixels), centred in that cell; 0 everywhere when the template cannot be matched at that
        size."""
        side = crop.shape[0]
        template = _resized(self.template, box_size, side)
        th, tw = template.shape
        if tw == side or th == side or float(template.std()) < 1e-3:
            return torch.zeros(1, 1, grid, grid)
        match = _correlation(crop, template)
        # match[r, c] is the template centred at (c + tw/2, r + th/2); spread onto the crop's pixels.
        centred = np.full((side, side), -1.0, dtype=np.float32)
        top, left = th // 2, tw // 2
        centred[top:top + match.shape[0], left:left + match.shape[1]] = match
        cell = side // grid
        best = centred[:cell * grid, :cell * grid].reshape(grid, cell, grid, cell).max(axis=(1, 3))
        return torch.from_numpy(np.clip(best, -1.0, 1.0)).view(1, 1, grid, grid)

    def best_scale(self, crop: np.ndarray, centre: tuple[float, float], box_size: tuple[float, float],
                   scales: tuple[float, ...], reach: int = 4, margin: float = 0.0) -> tuple[float, float]:
        """Of ``scales``, the one at which the template, resized to ``box_size`` times it (crop pixels),
        matches ``crop`` (a search crop's ``grey_levels``) best within ``reach`` pixels of ``centre``,
        a scale other than 1 only where it matches by more than ``margin`` better; and the best match
        of any scale. (1, -1) when none can be matched."""
        side = crop.shape[0]
        best_match, best_score, best_scale = -1.0, -np.inf, 1.0
        for scale in scales:
            template = _resized(self.template, (box_size[0] * scale, box_size[1] * scale), side)
            th, tw = template.shape
            x1 = max(0, round(centre[0] - tw / 2) - reach)
            y1 = max(0, round(centre[1] - th / 2) - reach)
            region = crop[y1:min(side, y1 + th + 2 * reach), x1:min(side, x1 + tw + 2 * reach)]
            if region.shape[0] < th or region.shape[1] < tw or float(template.std()) < 1e-3:
                continue
            match = float(_correlation(region, template).max())
            best_match = max(best_match, match)
            score = match if scale == 1.0 else match - margin
            if score > best_score:
                best_score, best_scale = score, scale
        return best_scale, best_match
