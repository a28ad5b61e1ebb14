"""Scenes whose target disappears and comes back elsewhere (the ValGone and Gone sets of eval.bundled).

A GoneScene is the training scene generator's sequence (dptracker_core.data.real_scenes.SceneSequence:
its camera, target, look-alikes, occluder and light, the same for the same library, config and seed)
whose target is absent for a span of frames (10-30 by default: 1-3 s at 10 frames per second of
sequence time) and from the span's end on is shown at a fixed offset in the scene. It vanishes from one
frame to the next (it neither exits by an edge nor goes behind a drawn occluder): a cut-out target is
not drawn in the span and then follows its own path shifted by the offset; a photo-region target is
inpainted out of the photograph from the span on and blended back in at the offset when the span ends.
The offset puts the target, when it comes back, fully in the frame and clear of the search region
around its last box before the span (the tracker's crop: SEARCH_FACTOR times the square root of that
box's area), and keeps it visible (SceneSequence.visible) to the end. The camera keeps to its planned
path, which follows where the target would have been, so it gives no hint of where the target is.

Ground truth in the span is 0,0,0,0: a box of no size, which pysot and pytracking score as absent
(dptracker_core/eval/metrics.py).
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from ..data.real_scenes import ImageLibrary, SceneConfig, SceneSequence
from ..model.config import SEARCH_FACTOR
from ..synthetic import apply_homography, translation

ABSENT_FRAMES = (10, 30)


def _disjoint(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether boxes ``x0, y0, x1, y1`` a and b share no area."""
    return a[0] >= b[2] or b[0] >= a[2] or a[1] >= b[3] or b[1] >= a[3]


def _corners(box: np.ndarray) -> np.ndarray:
    return np.array([box[0], box[1], box[0] + box[2], box[1] + box[3]])


def _search_region(box: np.ndarray) -> np.ndarray:
    """``x0, y0, x1, y1`` of the tracker's square search crop around ``box`` (x, y, w, h)."""
    half = SEARCH_FACTOR * np.sqrt(box[2] * box[3]) / 2
    centre = box[:2] + box[2:] / 2
    return np.array([*(centre - half), *(centre + half)])


class GoneScene(SceneSequence):
    """A SceneSequence whose target is absent in frames ``vanish_frame`` .. ``return_frame - 1``."""

    # Where the target is shown from ``return_frame`` on: its planned place until the return is planned.
    offset = np.zeros(2)   # scene pixels
    return_frame = 0

    def __init__(self, library: ImageLibrary, config: SceneConfig, seed: int,
                 absent_frames: tuple[int, int] = ABSENT_FRAMES, tries: int = 200):
        super().__init__(library, config, seed)
        rng = np.random.default_rng([seed, 0x60E])
        planned_boxes, planned_visible = self.boxes, self.visible
        n = config.num_frames
        margin = max(1, n // 5)   # frames tracked before and after the span, at least
        if n - absent_frames[1] - margin < margin:
            raise ValueError(f"{n} frames leave no room for {absent_frames[1]} absent frames with tracking around them")
        for _ in range(tries):
            length = int(rng.integers(absent_frames[0], absent_frames[1] + 1))
            vanish = int(rng.integers(margin, n - length - margin + 1))
            if not planned_visible[vanish - 1]:
                continue
            self.return_frame = vanish + length
            self.offset = self._offset_to(rng.uniform(0, 1, 2) * [config.width, config.height],
                                          planned_boxes[self.return_frame])
            boxes, visible = self._annotate()
            if self._comes_back_clear(planned_boxes[vanish - 1], boxes, visible):
                break
        else:
            raise ValueError(f"seed {seed}: no place found in {tries} tries for the target to come back")
        self.vanish_frame = vanish
        boxes[vanish:self.return_frame] = 0
        visible[vanish:self.return_frame] = False
        self.boxes, self.visible = boxes, visible
        if self.target_is_cutout:
            self.returned_target = dataclasses.replace(self.target,
                                                       transforms=translation(*self.offset) @ self.target.transforms)
            self._backgrounds = (self.background,) * 3
        else:
            self._backgrounds = (self.background, *self._region_backgrounds())

    def _offset_to(self, point: np.ndarray, box: np.ndarray) -> np.ndarray:
        """The scene offset that moves the centre of ``box`` (frame ``return_frame``) to image ``point``;
        whole pixels for a region, which is pasted."""
        to_scene = np.linalg.inv(self.cameras[self.return_frame])
        offset = np.diff(apply_homography(to_scene, np.array([box[:2] + box[2:] / 2, point])), axis=0)[0]
        return offset if self.target_is_cutout else np.round(offset)

    def _comes_back_clear(self, last_box: np.ndarray, boxes: np.ndarray, visible: np.ndarray) -> bool:
        """Whether the target comes back fully in the frame, clear of the search region around ``last_box``,
        and stays visible; a region also inside the photograph and over neither its old place nor a look-alike."""
        returned = _corners(boxes[self.return_frame])
        in_frame = returned[0] >= 0 and returned[1] >= 0 and returned[2] <= self.config.width \
            and returned[3] <= self.config.height
        if not (in_frame and _disjoint(returned, _search_region(last_box)) and visible[self.return_frame:].all()):
            return False
        if self.target_is_cutout:
            return True
        moved = self.region + self.offset
        height, width = self.background.shape[:2]
        box = np.array([*moved.min(0), *moved.max(0)])
        return box[0] >= 0 and box[1] >= 0 and box[2] <= width and box[3] <= height and all(
            _disjoint(box, np.array([*other.min(0), *other.max(0)])) for other in (self.region, *self.region_look_alikes))

    def _region_backgrounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The photograph without the target region, and without it but with the region at the offset."""
        (x0, y0), (x1, y1) = self.region.min(0).astype(int), self.region.max(0).astype(int)
        mask = np.zeros(self.background.shape[:2], np.uint8)
        mask[y0:y1, x0:x1] = 255
        hidden = cv2.inpaint(self.background, mask, 5, cv2.INPAINT_TELEA)
        dx, dy = self.offset.astype(int)
        w, h = x1 - x0, y1 - y0
        # A feathered edge, as the region look-alikes have: no hard seam to give the target away.
        feather = max(1.0, 0.08 * min(w, h))
        alpha = np.zeros((h, w), np.float32)
        alpha[int(feather):h - int(feather), int(feather):w - int(feather)] = 1
        alpha = cv2.GaussianBlur(alpha, (0, 0), feather)[..., None]
        returned = hidden.copy()
        under = returned[y0 + dy:y1 + dy, x0 + dx:x1 + dx].astype(np.float32)
        region = self.background[y0:y1, x0:x1].astype(np.float32)
        returned[y0 + dy:y1 + dy, x0 + dx:x1 + dx] = (under * (1 - alpha) + region * alpha).astype(np.uint8)
        return hidden, returned

    def _outline(self, i: int) -> np.ndarray:
        camera = self.cameras[i] @ translation(*self.offset) if i >= self.return_frame else self.cameras[i]
        if self.target_is_cutout:
            return apply_homography(camera @ self.target.transforms[i], self.library.object_hulls[self.target.index])
        return apply_homography(camera, self.region)

    def frame(self, i: int) -> np.ndarray:
        """Frame i, (H, W, 3) uint8 RGB: SceneSequence.frame with the target absent or moved."""
        if not 0 <= i < self.config.num_frames:
            raise IndexError(f"frame {i} outside 0..{self.config.num_frames - 1}")
        phase = 0 if i < self.vanish_frame else 1 if i < self.return_frame else 2
        size = (self.config.width, self.config.height)
        frame = cv2.warpPerspective(self._backgrounds[phase], self.cameras[i], size, flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REFLECT101)
        movers = list(self.distractors)
        if self.target_is_cutout and phase != 1:
            movers.append(self.target if phase == 0 else self.returned_target)
        # The blur of the planned path's motion: none from the jump.
        return self._composite(frame, i, movers, super()._outline)
