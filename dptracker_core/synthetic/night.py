"""Deterministic synthetic nighttime UAV tracking sequences.

A periodic city ground plane (roads with lane markings, roofs, parking lots, parks and
trees) is filmed by a pinhole camera whose altitude, yaw and tilt change over time while
it follows a car driving along the roads; similar cars drive alongside and towards it.
Night is rendered as albedo x (dim moonlight + street-light pools + headlight cones),
with flickering lamps, auto-exposure, emissive car lights, tree canopies that partly
occlude cars, motion blur on camera jerks, and shot + read sensor noise.

Everything derives from ``NightSequenceConfig.seed``: the same config renders the same
bytes, and any frame can be rendered on its own (``NightSequence.frame(i)``).

Box convention: pixel (row i, column j) covers [j, j+1) x [i, i+1); a box is x, y, w, h
(0-based) in that continuous frame, the tight box of the projected outline of the car.
"""
from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import cv2
import numpy as np

from ..box_files import write_boxes

BLOCK = 256            # road grid period, world units (about 0.15 m each)
BLOCKS = 6             # blocks per side of the periodic world
WORLD = BLOCK * BLOCKS
ROAD_HALF = 32         # four 16-unit lanes
LANE = 16
SIDEWALK = 8
LIGHT_STRIDE = 8       # world units per texel of the light maps
GRID_STRIDE = 8        # image pixels per sample of the per-frame illumination grid
NOISE_PAD = 64         # the sensor-noise bank is cropped at random offsets up to this
SPRITE_LENGTH = 64     # car sprite resolution along its length
FOCAL_WIDTHS = 0.9     # the camera's focal length, in image widths

PAINTS = np.array([[225, 225, 220], [175, 178, 182], [200, 40, 35], [35, 70, 170],
                   [230, 190, 40], [40, 120, 70], [120, 120, 125], [150, 30, 110]], np.float32)
TARGET_PAINTS = 5      # the target gets one of the first, brighter paints so it stays visible


@dataclass(frozen=True)
class NightSequenceConfig:
    width: int = 640
    height: int = 480
    num_frames: int = 200
    seed: int = 0
    target_size: tuple[float, float] = (20.0, 80.0)   # longest box side range, pixels
    num_distractors: int = 3
    mean_brightness: tuple[float, float] = (22.0, 36.0)  # per-sequence exposure target
    max_tilt_deg: float = 35.0
    world_seed: int | None = None   # the city; sequences may share one (it is cached), default: seed
    name: str | None = None

    @property
    def sequence_name(self) -> str:
        return self.name or f"synth_night_{self.seed:05d}"


def translation(dx: float, dy: float) -> np.ndarray:
    """The 3x3 homography of a shift by (dx, dy)."""
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def apply_homography(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    """h (..., 3, 3) applied to points (..., K, 2)."""
    p = np.einsum("...ij,...kj->...ki", h[..., :, :2], points) + h[..., None, :, 2]
    return p[..., :2] / p[..., 2:]


def _smooth_signal(rng: np.random.Generator, n: int, periods: tuple[float, float],
                   components: int = 3) -> np.ndarray:
    """A smooth random signal in [-1, 1]: a sum of sinusoids with random periods."""
    t = np.arange(n)[:, None]
    period = rng.uniform(*periods, size=components)
    phase = rng.uniform(0, 2 * np.pi, size=components)
    amplitude = rng.uniform(0.5, 1.0, size=components)
    return (amplitude * np.sin(2 * np.pi * t / period + phase)).sum(1) / amplitude.sum()


def _rgb(color) -> tuple[float, float, float]:
    """A colour as OpenCV drawing functions take it."""
    return tuple(float(c) for c in np.broadcast_to(color, 3))


def _periodic_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur with wrap-around borders, by FFT (the world is a torus)."""
    fy = np.fft.fftfreq(image.shape[0])[:, None]
    fx = np.fft.rfftfreq(image.shape[1])[None, :]
    kernel = np.exp(-2 * (np.pi * sigma) ** 2 * (fx ** 2 + fy ** 2))
    if image.ndim == 3:
        kernel = kernel[..., None]
    spectrum = np.fft.rfft2(image, axes=(0, 1)) * kernel
    return np.fft.irfft2(spectrum, s=image.shape[:2], axes=(0, 1)).astype(np.float32)


def _periodic_noise(rng: np.random.Generator, size: int, sigma: float, out_size: int) -> np.ndarray:
    """Smooth unit-variance periodic noise, made at `size` and upsampled to `out_size`."""
    noise = _periodic_blur(rng.standard_normal((size, size)), sigma)
    noise /= noise.std()
    pad = 2
    scale = out_size / size
    padded = np.pad(noise, pad, mode="wrap")
    big = cv2.resize(padded, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    offset = int(pad * scale)
    return big[offset:offset + out_size, offset:offset + out_size]


# --------------------------------------------------------------------------- cars

@dataclass
class _Sprite:
    """A flat object on the ground (a car or a tree canopy seen from above)."""
    rgba: np.ndarray        # (h, w, 4) uint8, albedo and coverage
    emissive: np.ndarray    # (h, w, 3) float32, light it emits (display units)
    outline: np.ndarray     # (K, 2) outline polygon, sprite corner coordinates
    length: float           # world units along the sprite's x axis
    width: float


def _car_sprite(rng: np.random.Generator, paint: np.ndarray, length: float, lights_on: bool) -> _Sprite:
    aspect = rng.uniform(0.42, 0.5)
    w, h = SPRITE_LENGTH, round(SPRITE_LENGTH * aspect)
    c = 0.1 * h
    outline = np.array([[c, 0], [w - c, 0], [w, c], [w, h - c], [w - c, h], [c, h], [0, h - c], [0, c]],
                       np.float64)
    body = np.empty((h, w, 3), np.float32)
    body[:] = np.clip(paint * rng.uniform(0.85, 1.1), 0, 255)
    shade = np.linspace(0.8, 1.0, h, dtype=np.float32)
    body *= np.minimum(shade, shade[::-1])[:, None, None] / 0.9   # rounded roof highlight
    glass = (25, 30, 38)
    cv2.rectangle(body, (int(0.62 * w), int(0.12 * h)), (int(0.78 * w), int(0.88 * h)), glass, -1)
    cv2.rectangle(body, (int(0.12 * w), int(0.15 * h)), (int(0.22 * w), int(0.85 * h)), glass, -1)
    body += rng.normal(0, 6, (h, w, 1)).astype(np.float32)
    alpha = np.zeros((h, w), np.uint8)
    cv2.fillPoly(alpha, [np.round(outline * 16).astype(np.int32)], 255, cv2.LINE_AA, shift=4)
    rgba = np.dstack([np.clip(body, 0, 255).astype(np.uint8), alpha])
    emissive = np.zeros((h, w, 3), np.float32)
    if lights_on:
        for v in (0.18 * h, 0.82 * h):
            cv2.circle(emissive, (w - 3, int(v)), 3, (260, 250, 220), -1, cv2.LINE_AA)
            cv2.circle(emissive, (2, int(v)), 2, (170, 15, 10), -1, cv2.LINE_AA)
    return _Sprite(rgba, emissive, outline, length, length * aspect)


def _sprite_to_world(sprite: _Sprite, poses: np.ndarray) -> np.ndarray:
    """Homographies (N, 3, 3): sprite corner coordinates -> world, for poses (N, 3) x, y, heading."""
    h, w = sprite.rgba.shape[:2]
    scale = np.diag([sprite.length / w, sprite.width / h, 1.0]) @ translation(-w / 2, -h / 2)
    cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    pose = np.zeros((len(poses), 3, 3))
    pose[:, 0, 0], pose[:, 0, 1], pose[:, 0, 2] = cos, -sin, poses[:, 0]
    pose[:, 1, 0], pose[:, 1, 1], pose[:, 1, 2] = sin, cos, poses[:, 1]
    pose[:, 2, 2] = 1.0
    return pose @ scale


# --------------------------------------------------------------------------- roads

class _RoadPath:
    """A smooth lane-following path over the road grid (unwrapped world coordinates)."""

    STEP = 2.0
    CORNER_WINDOW = 40   # moving-average samples that round each corner (radius ~ 40 units)

    def __init__(self, rng: np.random.Generator, length: float):
        directions = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])
        heading = rng.integers(4)
        node = rng.integers(0, BLOCKS, 2)
        nodes = [node]
        for _ in range(int(length // BLOCK) + 3):
            heading = (heading + rng.choice([0, 1, -1], p=[0.5, 0.25, 0.25])) % 4
            node = node + directions[heading]
            nodes.append(node)
        corners = np.array(nodes, np.float64) * BLOCK
        t = np.arange(0, BLOCK, self.STEP)[None, :, None] / BLOCK
        dense = (corners[:-1, None] + t * np.diff(corners, axis=0)[:, None]).reshape(-1, 2)
        padded = np.pad(dense, ((self.CORNER_WINDOW // 2,) * 2, (0, 0)), mode="edge")
        window = np.ones(self.CORNER_WINDOW + 1) / (self.CORNER_WINDOW + 1)
        self.centerline = np.stack([np.convolve(padded[:, k], window, "valid") for k in range(2)], 1)
        tangent = np.gradient(self.centerline, axis=0)
        self.tangent = tangent / np.linalg.norm(tangent, axis=1, keepdims=True)

    def lane(self, offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points, arc length and heading of the lane `offset` units right of the centerline."""
        right = np.stack([-self.tangent[:, 1], self.tangent[:, 0]], 1)
        points = self.centerline + offset * right
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        heading = np.unwrap(np.arctan2(self.tangent[:, 1], self.tangent[:, 0]))
        return points, arc, heading

    def poses(self, offset: float, arc_positions: np.ndarray, reverse: bool = False) -> np.ndarray:
        points, arc, heading = self.lane(-offset if reverse else offset)
        x = np.interp(arc_positions, arc, points[:, 0])
        y = np.interp(arc_positions, arc, points[:, 1])
        phi = np.interp(arc_positions, arc, heading) + (np.pi if reverse else 0.0)
        return np.stack([x, y, phi], 1)


# --------------------------------------------------------------------------- world

@dataclass
class _World:
    albedo: np.ndarray        # (WORLD, WORLD, 3) uint8
    canopy: np.ndarray        # (WORLD, WORLD, 4) uint8, tree canopies drawn over cars
    trees: np.ndarray         # (K, 3) x, y, radius
    albedo_low: np.ndarray    # albedo at LIGHT_STRIDE resolution, float32
    lamps: np.ndarray         # static street light, LIGHT_STRIDE resolution, float32 (h, w, 3)
    flicker_lamps: np.ndarray  # lamps whose brightness flickers


def _world_copies(x: float, y: float, reach: float) -> list[tuple[float, float]]:
    """Positions of the periodic copies of (x, y) that come within `reach` of the world."""
    return [(x + dx, y + dy) for dx in (-WORLD, 0, WORLD) for dy in (-WORLD, 0, WORLD)
            if -reach < x + dx < WORLD + reach and -reach < y + dy < WORLD + reach]


def _draw_roads(albedo: np.ndarray, rng: np.random.Generator) -> None:
    concrete = rng.uniform(110, 140)
    asphalt = rng.uniform(55, 80)
    for k in range(BLOCKS + 1):
        c = k * BLOCK
        for lo, hi, value in ((c - ROAD_HALF - SIDEWALK, c + ROAD_HALF + SIDEWALK, concrete),
                              (c - ROAD_HALF, c + ROAD_HALF, asphalt)):
            albedo[max(lo, 0):hi, :] = value
            albedo[:, max(lo, 0):hi] = value
    marks = np.zeros(albedo.shape[:2], np.float32)
    for k in range(BLOCKS + 1):
        c = k * BLOCK
        for offset in (-1.5, 1.5):   # double yellow centerline
            marks[int(c + offset) - 1:int(c + offset) + 1, :] = 1
            marks[:, int(c + offset) - 1:int(c + offset) + 1] = 1
        dash = (np.arange(WORLD) // 12) % 2 == 0
        for offset in (-LANE, LANE):
            marks[int(c + offset) - 1:int(c + offset) + 1, dash] = 2
            marks[dash, int(c + offset) - 1:int(c + offset) + 1] = 2
    for kx in range(BLOCKS + 1):   # no markings inside intersections
        for ky in range(BLOCKS + 1):
            marks[max(ky * BLOCK - ROAD_HALF, 0):ky * BLOCK + ROAD_HALF,
                  max(kx * BLOCK - ROAD_HALF, 0):kx * BLOCK + ROAD_HALF] = 0
    albedo[marks == 1] = (160, 135, 50)
    albedo[marks == 2] = (165, 165, 160)


def _paste_car(albedo: np.ndarray, sprite: _Sprite, pose: np.ndarray) -> None:
    to_world = translation(-0.5, -0.5) @ _sprite_to_world(sprite, pose[None])[0] @ translation(0.5, 0.5)
    _composite(albedo, sprite.rgba, to_world)


def _draw_blocks(albedo: np.ndarray, rng: np.random.Generator, trees: list) -> None:
    lo_off, hi_off = ROAD_HALF + SIDEWALK, BLOCK - ROAD_HALF - SIDEWALK
    for bx in range(BLOCKS):
        for by in range(BLOCKS):
            x0, y0 = bx * BLOCK + lo_off, by * BLOCK + lo_off
            x1, y1 = bx * BLOCK + hi_off, by * BLOCK + hi_off
            kind = rng.choice(["buildings", "parking", "park"], p=[0.55, 0.25, 0.2])
            if kind == "buildings":
                xs = np.sort(rng.uniform(x0 + 20, x1 - 20, rng.integers(0, 3)))
                cuts_x = np.concatenate([[x0], xs, [x1]]).astype(int)
                for xa, xb in itertools.pairwise(cuts_x):
                    roof = rng.uniform(50, 170) * rng.uniform(0.85, 1.15, 3)
                    cv2.rectangle(albedo, (xa + 3, y0 + 3), (xb - 3, y1 - 3), _rgb(roof * 0.7), -1)
                    cv2.rectangle(albedo, (xa + 6, y0 + 6), (xb - 6, y1 - 6), _rgb(roof), -1)
                    for _ in range(rng.integers(2, 7)):   # rooftop units
                        ux, uy = rng.uniform(xa + 10, max(xa + 11, xb - 24)), rng.uniform(y0 + 10, y1 - 24)
                        size = rng.uniform(6, 14, 2)
                        cv2.rectangle(albedo, (int(ux), int(uy)), (int(ux + size[0]), int(uy + size[1])),
                                      _rgb(roof * rng.uniform(0.6, 1.4)), -1)
            elif kind == "parking":
                albedo[y0:y1, x0:x1] = rng.uniform(60, 85)
                for row_y in range(y0 + 10, y1 - 40, 48):
                    for stall_x in range(x0 + 6, x1 - 18, 18):
                        cv2.rectangle(albedo, (stall_x, row_y), (stall_x + 18, row_y + 34), (170, 170, 165), 1)
                        if rng.random() < 0.55:
                            paint = PAINTS[rng.integers(len(PAINTS))]
                            sprite = _car_sprite(rng, paint, rng.uniform(26, 32), lights_on=False)
                            _paste_car(albedo, sprite, np.array([stall_x + 9, row_y + 17, np.pi / 2]))
            else:
                albedo[y0:y1, x0:x1] = (38, 62, 40) * rng.uniform(0.8, 1.2, 3)
                for _ in range(rng.integers(6, 16)):
                    trees.append((rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(12, 24)))


def _street_trees(rng: np.random.Generator, trees: list) -> None:
    """Trees on the sidewalks; their canopies reach into the outer lanes."""
    for k in range(BLOCKS):
        for side in (-1, 1):
            for along in np.arange(ROAD_HALF + 20, BLOCK - ROAD_HALF - 20, 36.0):
                for horizontal in (True, False):
                    if rng.random() < 0.4:
                        across = k * BLOCK + side * (ROAD_HALF + rng.uniform(2, 8))
                        a = rng.integers(BLOCKS) * BLOCK + along
                        trees.append((a, across, rng.uniform(12, 20)) if horizontal
                                     else (across, a, rng.uniform(12, 20)))


def _draw_canopy(canopy: np.ndarray, rng: np.random.Generator, x: float, y: float, r: float) -> None:
    """A tree crown: a darker rim around a lighter top, drawn into an RGBA image."""
    color = (25, 55, 28) * rng.uniform(0.7, 1.3, 3)
    center = (round(x * 16), round(y * 16))
    cv2.circle(canopy, center, int(r * 16), (*_rgb(color * 0.7), 255), -1, cv2.LINE_AA, shift=4)
    cv2.circle(canopy, center, int(r * 12), (*_rgb(color), 255), -1, cv2.LINE_AA, shift=4)


def _add_leaves(rng: np.random.Generator, canopy: np.ndarray) -> None:
    leaves = rng.normal(1.0, 0.25, canopy.shape[:2]).astype(np.float32)
    canopy[..., :3] = np.clip(canopy[..., :3] * leaves[..., None], 0, 255).astype(np.uint8)


def _draw_canopies(canopy: np.ndarray, rng: np.random.Generator, trees: np.ndarray) -> None:
    for x, y, r in trees:
        for cx, cy in _world_copies(x, y, r):
            _draw_canopy(canopy, rng, cx, cy, r)
    _add_leaves(rng, canopy)


def _canopy_sprite(rng: np.random.Generator, radius: float) -> _Sprite:
    size = 48
    rgba = np.zeros((size, size, 4), np.uint8)
    _draw_canopy(rgba, rng, size / 2, size / 2, size / 2 - 0.5)
    _add_leaves(rng, rgba)
    outline = size / 2 + (size / 2) * np.stack([np.cos(np.linspace(0, 2 * np.pi, 32)),
                                                np.sin(np.linspace(0, 2 * np.pi, 32))], 1)
    return _Sprite(rgba, np.zeros((size, size, 3), np.float32), outline, 2 * radius, 2 * radius)


def _lamp_map(positions: np.ndarray, sigma_world: float) -> np.ndarray:
    """Pools of light (h, w, 3) at LIGHT_STRIDE resolution for lamps (x, y, intensity, r, g, b)."""
    size = WORLD // LIGHT_STRIDE
    impulses = np.zeros((size, size, 3))
    cells = np.floor(positions[:, :2] / LIGHT_STRIDE).astype(int) % size
    np.add.at(impulses, (cells[:, 1], cells[:, 0]), positions[:, 2:3] * positions[:, 3:6])
    sigma = sigma_world / LIGHT_STRIDE
    return _periodic_blur(impulses, sigma) * (2 * np.pi * sigma ** 2)


def _street_lamps(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    sodium, led = np.array([1.0, 0.72, 0.38]), np.array([0.9, 0.95, 1.0])
    led_share = rng.uniform(0, 1)
    lamps = []
    for k in range(BLOCKS):
        for j in range(BLOCKS):
            for along, side in ((BLOCK * 0.3, -1), (BLOCK * 0.7, 1)):   # staggered, one per side
                across = k * BLOCK + side * (ROAD_HALF + 2)
                a = j * BLOCK + along
                color = led if rng.random() < led_share else sodium
                intensity = 0.0 if rng.random() < 0.2 else rng.uniform(1.2, 2.5)
                lamps.append((a, across, intensity, *color))
                lamps.append((across, a, intensity * rng.uniform(0.8, 1.2), *color))
    lamps = np.array(lamps)
    flickering = rng.random(len(lamps)) < 0.1
    return lamps[~flickering], lamps[flickering]


@lru_cache(maxsize=4)
def _build_world(world_seed: int) -> _World:
    """The city of `world_seed` (read-only; cached, since building it dominates a sequence's setup)."""
    rng = np.random.default_rng([world_seed, 0xC17])
    albedo = np.float32([45, 55, 40]) * (1 + 0.25 * _periodic_noise(rng, 96, 3, WORLD))[..., None]
    _draw_roads(albedo, rng)
    tree_list: list = []
    _draw_blocks(albedo, rng, tree_list)
    _street_trees(rng, tree_list)
    trees = np.array(tree_list).reshape(-1, 3)
    albedo *= (1 + 0.12 * rng.standard_normal(albedo.shape[:2], np.float32))[..., None]
    albedo *= (1 + 0.15 * _periodic_noise(rng, 192, 2, WORLD))[..., None]
    albedo = np.clip(albedo, 0, 255).astype(np.uint8)
    canopy = np.zeros((WORLD, WORLD, 4), np.uint8)
    _draw_canopies(canopy, rng, trees)
    _blend(albedo, canopy)
    static_lamps, flicker_lamps = _street_lamps(rng)
    area_lights = np.column_stack([rng.uniform(0, WORLD, (12, 2)), rng.uniform(0.15, 0.5, 12),
                                   np.tile([0.95, 0.85, 0.7], (12, 1))])
    lamps = _lamp_map(static_lamps, 26) + _lamp_map(area_lights, 90)
    size = WORLD // LIGHT_STRIDE
    world = _World(albedo=albedo, canopy=canopy, trees=trees,
                   albedo_low=cv2.resize(albedo, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32),
                   lamps=lamps, flicker_lamps=_lamp_map(flicker_lamps, 26))
    for array in vars(world).values():
        array.flags.writeable = False
    return world


# --------------------------------------------------------------------------- compositing

def _projected_roi(m: np.ndarray, src_shape: tuple, dst_shape: tuple) -> tuple[int, int, int, int] | None:
    h, w = src_shape[:2]
    corners = apply_homography(m, np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64))
    x0, y0 = np.floor(corners.min(0)).astype(int) - 1
    x1, y1 = np.ceil(corners.max(0)).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, dst_shape[1]), min(y1, dst_shape[0])
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def _warp_patch(src: np.ndarray, m: np.ndarray, roi: tuple[int, int, int, int],
                border: int = cv2.BORDER_CONSTANT) -> np.ndarray:
    x0, y0, x1, y1 = roi
    return cv2.warpPerspective(src, translation(-x0, -y0) @ m, (x1 - x0, y1 - y0),
                               flags=cv2.INTER_LINEAR, borderMode=border)


def _blend(dst: np.ndarray, patch_rgba: np.ndarray, light: np.ndarray | float = 1.0) -> None:
    """Alpha-blends an RGBA patch into dst; `light` scales the patch's albedo (frames are lit)."""
    alpha = patch_rgba[..., 3:].astype(np.float32) / 255
    dst[:] = (dst * (1 - alpha) + patch_rgba[..., :3] * (light * alpha)).astype(dst.dtype)


def _composite(dst: np.ndarray, rgba: np.ndarray, m: np.ndarray) -> tuple[int, int, int, int] | None:
    """Alpha-blends `rgba` warped by `m` (src index -> dst index coordinates) into `dst`."""
    roi = _projected_roi(m, rgba.shape, dst.shape)
    if roi is not None:
        x0, y0, x1, y1 = roi
        _blend(dst[y0:y1, x0:x1], _warp_patch(rgba, m, roi))
    return roi


def motion_blur_kernel(length: float, angle: float) -> np.ndarray:
    """A normalised anti-aliased line of ``length`` px at ``angle`` (radians): linear motion blur."""
    size = int(np.ceil(length)) | 1
    kernel = np.zeros((size, size), np.float32)
    c, d = size / 2 - 0.5, np.array([np.cos(angle), np.sin(angle)]) * (length - 1) / 2
    p0, p1 = np.round((c - d) * 16).astype(int), np.round((c + d) * 16).astype(int)
    cv2.line(kernel, tuple(p0), tuple(p1), 1.0, 1, cv2.LINE_AA, shift=4)
    return kernel / kernel.sum()


# --------------------------------------------------------------------------- sequence

@dataclass
class _Thing:
    sprite: _Sprite
    poses: np.ndarray   # (N, 3) x, y, heading in unwrapped world coordinates


class NightSequence:
    """A rendered-on-demand sequence: `boxes` (N, 4) x, y, w, h; frames by index or iteration."""

    def __init__(self, config: NightSequenceConfig):
        self.config = config
        self.name = config.sequence_name
        rng = np.random.default_rng([config.seed, 0x5EED])
        n = config.num_frames
        self._plan_cars(rng, n)
        self._plan_camera(rng, n)
        self._plan_light(rng, n)
        self._occluders = self._occluding_trees(rng)
        self._world = _build_world(config.seed if config.world_seed is None else config.world_seed)
        self.visible = self._visible_fraction()

    # planning -----------------------------------------------------------------

    def _plan_cars(self, rng: np.random.Generator, n: int) -> None:
        speed = rng.uniform(1.2, 3.0) * (1 + 0.3 * _smooth_signal(rng, n, (60, 240)))
        start = 1100.0   # path length behind the target, room for the distractors
        self._path = _RoadPath(rng, start * 2 + speed.sum())
        arc = start + np.cumsum(speed)
        target_lane = LANE * 1.5 if rng.random() < 0.7 else LANE * 0.5
        paint = PAINTS[rng.integers(TARGET_PAINTS)]
        self.target_length = rng.uniform(26, 34)
        target_sprite = _car_sprite(rng, paint, self.target_length, lights_on=rng.random() < 0.7)
        self._target = _Thing(target_sprite, self._path.poses(target_lane, arc))
        self._distractors = []
        for k in range(self.config.num_distractors):
            similar = k == 0 or rng.random() < 0.5
            color = np.clip(paint + rng.normal(0, 12, 3), 0, 255) if similar else PAINTS[rng.integers(len(PAINTS))]
            sprite = _car_sprite(rng, color, rng.uniform(26, 34), lights_on=rng.random() < 0.7)
            if k % 2 == 0:   # same direction, the other lane, overtaking or falling behind
                lane = LANE * 2 - target_lane
                arc_d = start + rng.uniform(-150, 150) + np.cumsum(speed * rng.uniform(0.75, 1.3))
                poses = self._path.poses(lane, arc_d)
            else:            # oncoming traffic
                arc_d = arc[0] + rng.uniform(100, 400) - np.cumsum(speed * rng.uniform(0.7, 1.3))
                poses = self._path.poses(rng.choice([0.5, 1.5]) * LANE, arc_d, reverse=True)
            self._distractors.append(_Thing(sprite, poses))

    def _plan_camera(self, rng: np.random.Generator, n: int) -> None:
        """World -> image homographies (N, 3, 3) of a camera that keeps the target in view."""
        cfg = self.config
        w, h = cfg.width, cfg.height
        focal = FOCAL_WIDTHS * w
        lo, hi = cfg.target_size
        # The box of a rotated, tilted car can exceed its projected length by about 12%.
        size = lo + (hi / 1.12 - lo) * (0.5 + 0.5 * _smooth_signal(rng, n, (80, 400), 2))
        distance = focal * self.target_length / size
        yaw = rng.uniform(0, 2 * np.pi) + 0.7 * _smooth_signal(rng, n, (100, 500))
        tilt = np.radians(cfg.max_tilt_deg) * (0.5 + 0.5 * _smooth_signal(rng, n, (100, 400)))
        offset = np.stack([0.28 * w * _smooth_signal(rng, n, (60, 300)),
                           0.28 * h * _smooth_signal(rng, n, (60, 300))], 1)
        shake = 1.5 * np.stack([_smooth_signal(rng, n, (3, 10)), _smooth_signal(rng, n, (3, 10))], 1)
        t = np.arange(n)
        for _ in range(rng.poisson(n / 80)):   # sudden jerks of the UAV: fast motion, then recovery
            center, width = rng.uniform(0, n), rng.uniform(2, 5)
            shake += rng.normal(0, 14, 2) * np.exp(-0.5 * ((t - center) / width) ** 2)[:, None]
        ground = self._target.poses[:, :2]
        homographies = np.empty((n, 3, 3))
        for i in range(n):
            cy, sy, ct, st = np.cos(yaw[i]), np.sin(yaw[i]), np.cos(tilt[i]), np.sin(tilt[i])
            # The ground point under the target lands on the image centre at depth `distance`;
            # the tilt makes the image top look farther away.
            rotation = np.array([[1, 0, 0], [0, ct, st], [0, -st, ct]]) @ np.array([[cy, sy, 0], [-sy, cy, 0], [0, 0, 1]])
            extrinsic = np.column_stack([rotation[:, 0], rotation[:, 1],
                                         np.array([0, 0, distance[i]]) - rotation[:, :2] @ ground[i]])
            intrinsic = np.array([[focal, 0, w / 2 + offset[i, 0] + shake[i, 0]],
                                  [0, focal, h / 2 + offset[i, 1] + shake[i, 1]], [0, 0, 1]])
            homographies[i] = intrinsic @ extrinsic
        self._homographies = homographies
        self.boxes = self._target_boxes()
        # Keep the whole box inside the image: shift the principal point where needed.
        margin = 1.0
        x, y, bw, bh = self.boxes.T
        dx = np.clip(0, margin - x, w - margin - (x + bw))
        dy = np.clip(0, margin - y, h - margin - (y + bh))
        self._homographies = np.einsum("nij,njk->nik", np.stack([translation(a, b) for a, b in zip(dx, dy, strict=True)]),
                                       homographies)
        self.boxes = self._target_boxes()
        center = np.array([w / 2, h / 2])
        previous = np.concatenate([self._homographies[:1], self._homographies[:-1]])
        moved = apply_homography(self._homographies @ np.linalg.inv(previous), center[None, None])[:, 0] - center
        self._blur = moved * 0.6   # exposure covers 60% of the frame interval

    def _plan_light(self, rng: np.random.Generator, n: int) -> None:
        cfg = self.config
        self._brightness = rng.uniform(*cfg.mean_brightness)
        mains = rng.uniform(0, 0.08) * np.sin(2 * np.pi * np.arange(n) / rng.uniform(2.2, 5.0))
        self._global_light = 1 + 0.12 * _smooth_signal(rng, n, (30, 150)) + mains
        broken = rng.random(n) < 0.3
        self._flicker = np.where(broken, rng.uniform(0, 0.3, n), rng.uniform(0.8, 1.1, n))
        self._ambient = np.array([0.09, 0.1, 0.13]) * rng.uniform(0.7, 1.4)
        self._shot_gain = rng.uniform(0.4, 1.2)
        self._read_noise = rng.uniform(1.5, 4.0)

    def _occluding_trees(self, rng: np.random.Generator) -> list[_Thing]:
        """A few canopies right beside the target's path, so it is partly hidden now and then."""
        n = self.config.num_frames
        count = rng.integers(1, 4)
        poses = self._target.poses[rng.integers(0, n, count)]
        radius = rng.uniform(14, 22, count)
        side = rng.choice([-1, 1], count) * rng.uniform(0.6, 1.2, count) * radius
        normal = np.stack([-np.sin(poses[:, 2]), np.cos(poses[:, 2])], 1)
        centers = poses[:, :2] + side[:, None] * normal
        return [_Thing(_canopy_sprite(rng, r), np.tile([x, y, 0.0], (n, 1))) for (x, y), r in zip(centers, radius, strict=True)]

    def _target_boxes(self) -> np.ndarray:
        sprite = self._target.sprite
        to_image = self._homographies @ _sprite_to_world(sprite, self._target.poses)
        outline = apply_homography(to_image, np.broadcast_to(sprite.outline, (len(to_image), *sprite.outline.shape)))
        lo, hi = outline.min(1), outline.max(1)
        return np.column_stack([lo, hi - lo])

    def _visible_fraction(self) -> np.ndarray:
        """Share of the target's footprint not under a tree canopy, per frame."""
        sprite = self._target.sprite
        h, w = sprite.rgba.shape[:2]
        u, v = np.meshgrid(np.linspace(1, w - 1, 16), np.linspace(1, h - 1, 8))
        samples = np.stack([u.ravel(), v.ravel()], 1)
        world = apply_homography(_sprite_to_world(sprite, self._target.poses),
                                  np.broadcast_to(samples, (len(self._target.poses), *samples.shape)))
        occluders = [(*tree.poses[0, :2], tree.sprite.length / 2) for tree in self._occluders]
        trees = np.concatenate([self._world.trees, np.reshape(occluders, (-1, 3))])
        reach = np.mod(self._target.poses[:, None, :2] - trees[None, :, :2] + WORLD / 2, WORLD) - WORLD / 2
        trees = trees[(np.linalg.norm(reach, axis=-1) < trees[:, 2] + self.target_length).any(0)]
        delta = np.mod(world[:, :, None, :] - trees[None, None, :, :2] + WORLD / 2, WORLD) - WORLD / 2
        covered = (np.linalg.norm(delta, axis=-1) < trees[:, 2]).any(-1)
        return 1 - covered.mean(1)

    # rendering ----------------------------------------------------------------

    def __len__(self) -> int:
        return self.config.num_frames

    def __iter__(self) -> Iterator[np.ndarray]:
        return (self.frame(i) for i in range(len(self)))

    @cached_property
    def frames(self) -> list[np.ndarray]:
        """All frames (rendered once and kept; iterate instead to stream them)."""
        return list(self)

    @property
    def intrinsic(self) -> np.ndarray:
        """The camera matrix without the flight's pointing offsets: focal FOCAL_WIDTHS x width, principal
        point at the image centre, in the box convention (a pixel's centre at +0.5)."""
        w, h = self.config.width, self.config.height
        focal = FOCAL_WIDTHS * w
        return np.array([[focal, 0.0, w / 2], [0.0, focal, h / 2], [0.0, 0.0, 1.0]])

    def gimbal_view(self, pan: float, tilt: float) -> np.ndarray:
        """The image homography of turning the camera on a pan-tilt head (radians): pan about its up axis,
        positive left, then tilt about its right axis, positive down; for ``frame(i, view)``."""
        cp, sp, ct, st = np.cos(pan), np.sin(pan), np.cos(tilt), np.sin(tilt)
        # Columns: the turned camera's axes (x right, y down, z forward) in the untilted camera's frame.
        turn = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]]) @ \
            np.array([[1.0, 0.0, 0.0], [0.0, ct, st], [0.0, -st, ct]])
        return self.intrinsic @ turn.T @ np.linalg.inv(self.intrinsic)

    def _camera(self, i: int, view: np.ndarray | None) -> np.ndarray:
        """World -> image homography of frame i, seen through the extra image homography ``view``."""
        return self._homographies[i] if view is None else view @ self._homographies[i]

    def box(self, i: int, view: np.ndarray | None = None) -> np.ndarray:
        """The target's box (x, y, w, h) in ``frame(i, view)``; without a view, ``boxes[i]``."""
        if view is None:
            return self.boxes[i]
        sprite = self._target.sprite
        outline = apply_homography(self._camera(i, view) @ _sprite_to_world(sprite, self._target.poses[i:i + 1])[0],
                                   sprite.outline)
        lo, hi = outline.min(0), outline.max(0)
        return np.concatenate([lo, hi - lo])

    def _world_to_index(self, i: int, camera: np.ndarray) -> np.ndarray:
        """World texel index -> image pixel index, for the periodic copy of the world nearest the target."""
        shift = np.floor(self._target.poses[i, :2] / WORLD) * WORLD
        return translation(-0.5, -0.5) @ camera @ translation(shift[0] + 0.5, shift[1] + 0.5)

    def _sprite_to_index(self, car: _Thing, i: int, camera: np.ndarray) -> np.ndarray:
        to_world = _sprite_to_world(car.sprite, car.poses[i:i + 1])[0]
        return translation(-0.5, -0.5) @ camera @ to_world @ translation(0.5, 0.5)

    def target_mask(self, i: int) -> np.ndarray:
        """Where the target is drawn in frame i (ignoring occlusion), bool (H, W)."""
        mask = np.zeros((self.config.height, self.config.width), np.uint8)
        sprite = self._target.sprite
        to_index = self._sprite_to_index(self._target, i, self._homographies[i])
        roi = _projected_roi(to_index, sprite.rgba.shape, mask.shape)
        if roi is not None:
            x0, y0, x1, y1 = roi
            mask[y0:y1, x0:x1] = _warp_patch(sprite.rgba[..., 3], to_index, roi)
        return mask > 127

    def _illumination(self, i: int, cars: list[_Thing], camera: np.ndarray) -> np.ndarray:
        """Light reaching the ground, sampled on a coarse image grid, (gh, gw, 3) float32."""
        cfg = self.config
        gw, gh = cfg.width // GRID_STRIDE, cfg.height // GRID_STRIDE
        gx, gy = np.meshgrid((np.arange(gw) + 0.5) * GRID_STRIDE, (np.arange(gh) + 0.5) * GRID_STRIDE)
        grid = np.stack([gx, gy], -1).reshape(1, -1, 2)
        world = apply_homography(np.linalg.inv(camera), grid)[0].reshape(gh, gw, 2)
        maps = (np.mod(world, WORLD) / LIGHT_STRIDE - 0.5).astype(np.float32)

        def sample(image: np.ndarray) -> np.ndarray:
            return cv2.remap(image, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)

        light = sample(self._world.lamps) + np.float32(self._flicker[i]) * sample(self._world.flicker_lamps)
        light += self._ambient.astype(np.float32)
        for car in cars:
            if car.sprite.emissive.any():
                x, y, phi = car.poses[i]
                delta = np.mod(world - (x, y) + WORLD / 2, WORLD) - WORLD / 2
                ahead = delta @ (np.cos(phi), np.sin(phi)) - car.sprite.length / 2
                across = delta @ (-np.sin(phi), np.cos(phi))
                cone = np.exp(-np.maximum(ahead, 0) / 70 - 0.5 * (across / (5 + 0.4 * np.maximum(ahead, 0))) ** 2)
                light += (1.6 * cone * (ahead > 0))[..., None].astype(np.float32) * np.float32([1.0, 0.97, 0.88])
        light *= np.float32(self._global_light[i])
        # Auto-exposure aims at the sequence's mean brightness; the global flicker stays visible.
        predicted = (sample(self._world.albedo_low) * light).mean()
        return light * np.float32(self._brightness * self._global_light[i] / max(predicted, 1e-3))

    def frame(self, i: int, view: np.ndarray | None = None) -> np.ndarray:
        """Frame i, (H, W, 3) uint8 RGB; ``view`` (3x3, e.g. ``gimbal_view``) moves the image after the
        flight's camera, as a camera turned on its head would see it (motion blur stays the flight's)."""
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} outside 0..{len(self) - 1}")
        cfg = self.config
        size = (cfg.width, cfg.height)
        camera = self._camera(i, view)
        world_to_index = self._world_to_index(i, camera)
        image = cv2.warpPerspective(self._world.albedo, world_to_index, size,
                                    flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        cars = [*self._distractors, self._target]
        drawn = [(car, m, roi) for car in cars
                 if (roi := _composite(image, car.sprite.rgba, m := self._sprite_to_index(car, i, camera))) is not None]
        illumination = cv2.resize(self._illumination(i, cars, camera), size, interpolation=cv2.INTER_LINEAR)
        signal = cv2.multiply(image, illumination, dtype=cv2.CV_32F)
        for car, m, (x0, y0, x1, y1) in drawn:
            signal[y0:y1, x0:x1] += _warp_patch(car.sprite.emissive, m, (x0, y0, x1, y1))
        # Tree crowns are above the cars and their lights: the city's over each car, then the occluders.
        overhead = [(self._world.canopy, world_to_index, roi, cv2.BORDER_WRAP) for _, _, roi in drawn]
        for tree in self._occluders:
            m = self._sprite_to_index(tree, i, camera)
            roi = _projected_roi(m, tree.sprite.rgba.shape, signal.shape)
            if roi is not None:
                overhead.append((tree.sprite.rgba, m, roi, cv2.BORDER_CONSTANT))
        for rgba, m, (x0, y0, x1, y1), border in overhead:
            _blend(signal[y0:y1, x0:x1], _warp_patch(rgba, m, (x0, y0, x1, y1), border),
                   illumination[y0:y1, x0:x1])
        blur = self._blur[i]
        if np.hypot(*blur) >= 1.5:
            signal = cv2.filter2D(signal, -1, motion_blur_kernel(np.hypot(*blur), np.arctan2(blur[1], blur[0])))
        # Shot noise (variance proportional to the signal) plus read noise; saturating cast to uint8.
        variance = cv2.addWeighted(signal, self._shot_gain, signal, 0, self._read_noise ** 2)
        noise = cv2.multiply(cv2.sqrt(variance), self._noise(i))
        return cv2.add(signal, noise, dtype=cv2.CV_8U)

    @cached_property
    def _noise_bank(self) -> np.ndarray:
        rng = np.random.default_rng([self.config.seed, 0x0015E])
        shape = (self.config.height + NOISE_PAD, self.config.width + NOISE_PAD, 3)
        return rng.standard_normal(shape, np.float32)

    def _noise(self, i: int) -> np.ndarray:
        """Unit Gaussian noise for frame i: a crop of the bank at a random offset."""
        oy, ox = np.random.default_rng([self.config.seed, i, 0x0015E]).integers(0, NOISE_PAD + 1, 2)
        return self._noise_bank[oy:oy + self.config.height, ox:ox + self.config.width]


def generate_sequence(config: NightSequenceConfig) -> NightSequence:
    return NightSequence(config)


def write_clip(frame_dir: str | Path, sequence: NightSequence, boxes_path: str | Path, suffix: str = ".png",
               jpeg_quality: int = 92) -> Path:
    """Writes ``frame_dir/00001<suffix>, ...`` (PNG is lossless) and the ground truth to ``boxes_path``
    (one ``x,y,w,h`` line per frame); returns ``frame_dir``."""
    frame_dir = Path(frame_dir)
    frame_dir.mkdir(parents=True, exist_ok=True)
    Path(boxes_path).parent.mkdir(parents=True, exist_ok=True)
    # OpenCV warns about a flag its encoder does not know: the quality goes to JPEG files only.
    flags = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if suffix.lower() in (".jpg", ".jpeg") else []
    for index, frame in enumerate(sequence, start=1):
        path = frame_dir / f"{index:05d}{suffix}"
        if not cv2.imwrite(str(path), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), flags):
            raise OSError(f"could not write {path}")
    write_boxes(boxes_path, sequence.boxes)
    return frame_dir


def write_uavdark_layout(root: str | Path, sequences: Iterable[NightSequence], jpeg_quality: int = 92) -> Path:
    """Writes root/data_seq/<name>/00001.jpg ... and root/anno/<name>.txt (x,y,w,h per line)."""
    root = Path(root)
    for sequence in sequences:
        write_clip(root / "data_seq" / sequence.name, sequence, root / "anno" / f"{sequence.name}.txt", ".jpg",
                   jpeg_quality)
    return root
