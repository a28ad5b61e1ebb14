"""An evaluation-only generator: a textured target and a look-alike distractor over a dark, noisy
background. No training set uses it (it is not a reader of ``dptracker_core.data``), so it tests
whether a model learned tracking or learned its training generators.

A sequence: a background of dim low-frequency blobs plus sensor noise; the target, an ellipse
filled with a procedural texture (coloured gratings and blobs), moving on a Lissajous-like path
with a slowly changing size; a distractor with a texture drawn from the same family (same
colours, other phases) on its own path that passes close to the target; per-frame flicker and
noise. Everything derives from the seed. Boxes are the tight boxes of the target's ellipse.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class DistractorSceneConfig:
    seed: int = 0
    width: int = 640
    height: int = 480
    num_frames: int = 100
    noise_sigma: float = 8.0


def _texture(rng: np.random.Generator, size: int, palette: np.ndarray, frequencies: np.ndarray) -> np.ndarray:
    """size x size RGB texture: gratings at `frequencies` mixed into the two `palette` colours."""
    y, x = np.mgrid[:size, :size].astype(np.float32) / size
    field = np.zeros((size, size), np.float32)
    for fx, fy in frequencies:
        field += np.sin(2 * np.pi * (fx * x + fy * y) + rng.uniform(0, 2 * np.pi))
    blobs = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0), size / 10)
    field = field / len(frequencies) + 2.0 * blobs / (blobs.std() + 1e-6) * 0.3
    mix = (np.tanh(field * 1.5) + 1)[..., None] / 2
    return (palette[0] * mix + palette[1] * (1 - mix)).astype(np.float32)


class DistractorScene:
    def __init__(self, config: DistractorSceneConfig):
        self.config = config
        rng = np.random.default_rng([config.seed, 0xD157])
        n, w, h = config.num_frames, config.width, config.height
        low = cv2.resize(rng.uniform(0, 1, (h // 32 + 1, w // 32 + 1, 3)).astype(np.float32), (w, h),
                         interpolation=cv2.INTER_CUBIC)
        self.background = np.clip(8 + 40 * low, 0, 255).astype(np.float32)
        palette = rng.uniform(40, 200, (2, 3)).astype(np.float32)
        frequencies = rng.uniform(1, 5, (3, 2)) * rng.choice([-1, 1], (3, 2))
        self.sprite_size = 96
        self.target_texture = _texture(rng, self.sprite_size, palette, frequencies)
        self.distractor_texture = _texture(rng, self.sprite_size, palette * rng.uniform(0.85, 1.15, 3), frequencies)
        t = np.arange(n, dtype=np.float64)
        self.sizes = np.stack([rng.uniform(28, 70) * np.exp(0.2 * np.sin(2 * np.pi * t / rng.uniform(60, 200)
                                                                           + rng.uniform(0, 6.3))),
                               np.full(n, rng.uniform(0.6, 1.4))], 1)   # (width, aspect)

        def path(phase_rng):
            amplitude = phase_rng.uniform(0.15, 0.35, 2) * np.array([w, h])
            periods = phase_rng.uniform(60, 180, 2)
            phases = phase_rng.uniform(0, 2 * np.pi, 2)
            return np.array([w, h]) / 2 + amplitude * np.sin(2 * np.pi * t[:, None] / periods + phases)

        self.target_path = path(rng)
        self.distractor_path = path(rng)
        # The distractor passes the target: shift its path so the two meet at a random frame.
        meet = int(rng.integers(n // 4, 3 * n // 4))
        self.distractor_path += self.target_path[meet] - self.distractor_path[meet] \
            + rng.uniform(-1, 1, 2) * self.sizes[meet, 0] * 0.6
        self.flicker = 1 + 0.15 * np.sin(2 * np.pi * t / rng.uniform(20, 60))

    def _axes(self, i: int) -> np.ndarray:
        width, aspect = self.sizes[i]
        return np.array([width, width * aspect]) / 2

    @property
    def boxes(self) -> np.ndarray:
        boxes = []
        for i in range(self.config.num_frames):
            half = self._axes(i)
            boxes.append([*(self.target_path[i] - half), *(2 * half)])
        return np.asarray(boxes, np.float32)

    def __len__(self) -> int:
        return self.config.num_frames

    def _draw(self, canvas: np.ndarray, texture: np.ndarray, centre: np.ndarray, half: np.ndarray) -> None:
        x0, y0 = np.floor(centre - half).astype(int)
        x1, y1 = np.ceil(centre + half).astype(int)
        x0c, y0c = max(x0, 0), max(y0, 0)
        x1c, y1c = min(x1, canvas.shape[1]), min(y1, canvas.shape[0])
        if x1c <= x0c or y1c <= y0c:
            return
        patch = cv2.resize(texture, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32) + 0.5
        inside = ((xx - centre[0]) / half[0]) ** 2 + ((yy - centre[1]) / half[1]) ** 2
        alpha = np.clip((1 - inside) * max(half.min(), 1) / 1.5, 0, 1)[..., None]   # ~1.5 px soft edge
        sl = (slice(y0c - y0, y1c - y0), slice(x0c - x0, x1c - x0))
        region = canvas[y0c:y1c, x0c:x1c]
        region[:] = region * (1 - alpha[sl]) + patch[sl] * alpha[sl]

    def frame(self, i: int) -> np.ndarray:
        """Frame i, (H, W, 3) uint8 RGB."""
        if not 0 <= i < self.config.num_frames:
            raise IndexError(f"frame {i} outside 0..{self.config.num_frames - 1}")
        canvas = self.background.copy()
        self._draw(canvas, self.distractor_texture, self.distractor_path[i], self._axes(i) * 0.95)
        self._draw(canvas, self.target_texture, self.target_path[i], self._axes(i))
        rng = np.random.default_rng([self.config.seed, i, 0x4015E])
        canvas = canvas * self.flicker[i] + rng.standard_normal(canvas.shape, dtype=np.float32) * self.config.noise_sigma
        return np.clip(canvas, 0, 255).astype(np.uint8)
