"""Re-detection: while a track is LOST, search the whole frame for its target, not only around its last box.

The official tracker searches only a crop of four times the target's size around its last box, so a
target that comes back elsewhere (out of view and back, behind a building) is never found again. While
LOST, ``Redetection`` has one frame in ``every`` searched around a candidate instead, once a frame
around the box scored below ``search_below`` (above it, the box is mostly still on its target):

1. **Candidates, cheaply**: the inner part of the first frame's target, in colour, matched (OpenCV's
   normalised cross-correlation) over the whole frame reduced so that the box's shorter side is
   ``match_side`` pixels, at a few sizes about the last TRACKING box wholly inside the image; the best
   places, one per box-sized neighbourhood, that neither the search around the last box covers nor a
   recent verification rejected. Where there is none, the next crop of a coarse grid over the frame.
2. **Verification by the network, twice**: that frame's search crop is centred on the candidate; where
   the on-target confidence of the box found there reaches ``found_score``, the next frame searches
   around that box, and only if its confidence reaches ``found_score`` too is the box taken and the
   track TRACKING again. Until then the box stays where it was: a look-alike that passes once does not
   pull a track off a target it was still following (a LOST track is often on its target, with a low
   confidence). A place that fails either pass is not tried again for ``retry_frames`` frames.

Each frame still runs the network once, so a LOST frame costs a tracking frame plus the matching.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import cv2
import numpy as np

from ..model.config import SEARCH_FACTOR
from .appearance import box_region, match_template
from .postprocess import resize_about_centre
from .stages import Stage


@dataclasses.dataclass(frozen=True)
class RedetectionConfig:
    """The whole-frame search while LOST (see the module's description)."""

    # While LOST, one frame in this many searches a candidate; the others search around the last box,
    # where a target that was only hidden for a moment comes back.
    every: int = 2
    # Template matches below this correlation are no candidates (the grid is searched instead).
    min_match: float = 0.3
    # The box's shorter side, in pixels of the reduced frame the template is matched over.
    match_side: int = 12
    # Sizes the template is matched at, as factors of the box's at the last TRACKING frame; a candidate
    # is searched for at the size it matched best at (a target comes back nearer or farther).
    scales: tuple[float, ...] = (0.5, 0.7, 1.0, 1.4, 2.0)
    # Frames during which a place the network rejected is not a candidate again.
    retry_frames: int = 10
    # While LOST, candidates are searched only after a frame around the box whose confidence fell below
    # this: a confidence between it and the LOST threshold is mostly a target still under the box, which
    # candidate frames (the box stands still on them) would lose if it moves fast.
    search_below: float = 0.25

    def __post_init__(self):
        object.__setattr__(self, "scales", tuple(float(s) for s in self.scales))
        if self.every < 1:
            raise ValueError(f"Redetection every must be at least 1, got {self.every}")
        if not -1.0 <= self.min_match <= 1.0:
            raise ValueError(f"Redetection min_match must be in [-1, 1], got {self.min_match}")
        if self.match_side < 4:
            raise ValueError(f"Redetection match_side must be at least 4 pixels, got {self.match_side}")
        if not self.scales or not all(0.2 <= s <= 5.0 for s in self.scales):
            raise ValueError(f"Redetection scales must be factors in [0.2, 5], got {self.scales}")
        if self.retry_frames < 0:
            raise ValueError(f"Redetection retry_frames must not be negative, got {self.retry_frames}")
        if not 0.0 <= self.search_below <= 1.0:
            raise ValueError(f"Redetection search_below must be a confidence in [0, 1], got {self.search_below}")

    def new_stage(self) -> Redetection:
        return Redetection(self)


def _peaks(correlation: np.ndarray, reach: int, floor: float, count: int) -> list[tuple[float, int, int]]:
    """Up to ``count`` (value, row, column) maxima of ``correlation`` at least ``floor``, each the best
    within ``reach`` cells of it."""
    dilated = cv2.dilate(correlation, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8))
    rows, columns = np.nonzero((correlation >= dilated) & (correlation >= floor))
    order = np.argsort(-correlation[rows, columns])[:count]
    return [(float(correlation[rows[i], columns[i]]), int(rows[i]), int(columns[i])) for i in order]


# The share of the first frame's box, about its centre, that is matched (its sides').
INNER = 0.7


class Redetection(Stage):
    CANDIDATES_PER_SCALE = 8

    def __init__(self, config: RedetectionConfig):
        self.config = config
        self._template: np.ndarray | None = None   # the first frame's target's inner part, float colour
        self._template_size = (1.0, 1.0)           # and its width and height
        self._tracked_size = (1.0, 1.0)   # width and height of the last TRACKING box wholly inside the image
        self._lost_frames = 0
        self._rejected: list[tuple[float, float, int]] = []   # centre x, y and the frame it was rejected
        self._grid_index = 0
        self._frame = 0
        self._searched: tuple[float, float] | None = None   # the centre this frame's candidate search is at
        self._passed: tuple[tuple[float, float], list[float]] | None = None   # a first pass: centre, box

    def start(self, image: np.ndarray, box: Sequence[float]) -> None:
        x, y, w, h = box
        # The box's inner part: a box holds some background, which the target does not take with it.
        inner = (x + (1 - INNER) / 2 * w, y + (1 - INNER) / 2 * h, INNER * w, INNER * h)
        self._template = box_region(image, inner).astype(np.float32)
        self._template_size = (float(inner[2]), float(inner[3]))
        self._tracked_size = (float(box[2]), float(box[3]))
        self._lost_frames, self._rejected, self._grid_index, self._frame = 0, [], 0, 0
        self._searched = self._passed = None

    def choose_search(self, image: np.ndarray, box: Sequence[float], lost: bool,
                      confidence: float) -> Sequence[float] | None:
        self._frame += 1
        self._searched = None
        if not lost:
            self._lost_frames, self._passed = 0, None
            height, width = image.shape[:2]
            # A box at the frame's edge holds only the part of its target still in view.
            if box[0] > 0 and box[1] > 0 and box[0] + box[2] < width and box[1] + box[3] < height:
                self._tracked_size = (box[2], box[3])
            return None
        self._lost_frames += 1
        if self._passed is not None:   # the second pass: around the box the first one found
            self._searched = self._passed[0]
            return self._passed[1]
        if self._lost_frames % self.config.every or confidence >= self.config.search_below:
            return None
        self._rejected = [r for r in self._rejected if self._frame - r[2] <= self.config.retry_frames]
        # Candidates at the tracked size: a LOST box's size follows whatever the network sees in its crop.
        w, h = self._tracked_size
        sized = resize_about_centre(box, w, h)
        centre, scale = self._best_candidate(image, sized) or (self._next_grid_centre(image, sized), 1.0)
        self._searched = centre
        return [centre[0] - scale * w / 2, centre[1] - scale * h / 2, scale * w, scale * h]

    def verified(self, box: Sequence[float], confidence: float, found_score: float) -> bool:
        searched, self._searched = self._searched, None
        if searched is None:
            return False
        second, self._passed = self._passed is not None, None
        if confidence < found_score:
            self._rejected.append((*searched, self._frame))
            return False
        if second:
            return True
        self._passed = (searched, list(box))
        return False

    def _covered(self, centre: tuple[float, float], box: Sequence[float]) -> bool:
        """Whether ``centre`` lies in the search crop around ``box`` or near a rejected place."""
        size = math.sqrt(box[2] * box[3])
        half_crop = 0.4 * SEARCH_FACTOR * size   # 80 % of the crop's half side: its rim is barely searched
        if abs(centre[0] - box[0] - box[2] / 2) < half_crop and abs(centre[1] - box[1] - box[3] / 2) < half_crop:
            return True
        return any(math.hypot(centre[0] - x, centre[1] - y) < size for x, y, _ in self._rejected)

    def _best_candidate(self, image: np.ndarray, box: Sequence[float]) -> tuple[tuple[float, float], float] | None:
        """The best-matching place that no search covers, and the scale it matched at; None without one."""
        reduction = max(1.0, min(box[2], box[3]) / self.config.match_side)
        height, width = image.shape[:2]
        small = cv2.resize(image, (max(1, round(width / reduction)), max(1, round(height / reduction))),
                           interpolation=cv2.INTER_AREA).astype(np.float32)
        # The template at the last box's size: its shape is the first frame's, its scale the track's now.
        scale_now = INNER * math.sqrt(box[2] * box[3] / (self._template_size[0] * self._template_size[1]))
        candidates = []
        for scale in self.config.scales:
            tw = max(3, round(self._template_size[0] * scale_now * scale / reduction))
            th = max(3, round(self._template_size[1] * scale_now * scale / reduction))
            if tw >= small.shape[1] or th >= small.shape[0]:
                continue
            template = cv2.resize(self._template, (tw, th), interpolation=cv2.INTER_AREA)
            if float(template.std()) < 1e-3:
                continue
            correlation = match_template(small, template)
            for value, row, column in _peaks(correlation, max(1, min(tw, th) // 2), self.config.min_match,
                                             self.CANDIDATES_PER_SCALE):
                candidates.append((value, ((column + tw / 2) * reduction, (row + th / 2) * reduction), scale))
        for _, centre, scale in sorted(candidates, key=lambda c: -c[0]):
            if not self._covered(centre, box):
                return centre, scale
        return None

    def _next_grid_centre(self, image: np.ndarray, box: Sequence[float]) -> tuple[float, float]:
        """The next centre of a grid whose search crops (their inner 80 %) cover the frame, skipping the
        cells that the search around ``box`` or a recent rejection covers."""
        height, width = image.shape[:2]
        step = 0.8 * SEARCH_FACTOR * math.sqrt(box[2] * box[3])
        columns, rows = max(1, math.ceil(width / step)), max(1, math.ceil(height / step))
        for _ in range(columns * rows):   # the next cell the search around the box does not cover
            row, column = divmod(self._grid_index % (columns * rows), columns)
            self._grid_index += 1
            centre = (min(width, (column + 0.5) * step), min(height, (row + 0.5) * step))
            if not self._covered(centre, box):
                return centre
        return centre
