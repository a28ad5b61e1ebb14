"""A camera stream whose target leaves the view and comes back elsewhere: for the re-detection's node
test and node benchmark (tools/bench_node_latency.py --leaving).

A textured square sways slowly over dark sensor noise (640x480 bgr8). Every cycle it is in view for
``visible`` frames, then away for ``away`` frames, then back at the next of ``PLACES``, each far outside
the search region around where it left.
"""
from __future__ import annotations

import math

import numpy as np

HEIGHT, WIDTH = 480, 640
SIDE = 56
PLACES = ((300, 200), (70, 360), (480, 60), (90, 80), (460, 330))   # top-left corners, in turn
SWAY_PX, SWAY_FRAMES = 60, 15   # it sways left and right by up to this much, in about 6 x this many frames


def target_texture() -> np.ndarray:
    cells = np.random.default_rng(7).integers(40, 256, (7, 7, 3), dtype=np.uint8)
    return np.kron(cells, np.ones((SIDE // 7, SIDE // 7, 1), np.uint8))


class LeavingTarget:
    def __init__(self, visible: int = 80, away: int = 20):
        self.visible, self.away = visible, away
        self._texture = target_texture()

    def corner(self, index: int) -> tuple[int, int] | None:
        """The target's top-left corner in frame ``index``; None while it is away."""
        cycle, phase = divmod(index, self.visible + self.away)
        if phase >= self.visible:
            return None
        x, y = PLACES[cycle % len(PLACES)]
        return x + round(SWAY_PX * math.sin(phase / SWAY_FRAMES)), y

    def box(self, index: int) -> tuple[float, float, float, float] | None:
        corner = self.corner(index)
        return None if corner is None else (float(corner[0]), float(corner[1]), float(SIDE), float(SIDE))

    def returns(self, count: int) -> list[int]:
        """The frames of the first ``count`` at which the target is back in view."""
        return [i for i in range(1, count) if self.corner(i) is not None and self.corner(i - 1) is None]

    def frame(self, index: int) -> np.ndarray:
        image = np.random.default_rng(1000 + index).integers(0, 45, (HEIGHT, WIDTH, 3), dtype=np.uint8)
        corner = self.corner(index)
        if corner is not None:
            image[corner[1]:corner[1] + SIDE, corner[0]:corner[0] + SIDE] = self._texture
        return image
