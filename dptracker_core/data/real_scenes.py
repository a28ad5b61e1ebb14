"""Tracking sequences made of real photographs: class-agnostic targets under UAV camera motion.

Each sequence films a real background photograph with a moving camera (drift that follows the
target, zoom, roll, slight perspective, shake, motion blur). The target is either a real object
cut-out (an RGBA image with its alpha) moving over the scene on its own smooth path, changing
scale and heading, or an object-like region of the photograph itself (the most textured of a set
of candidate boxes), which moves only with the camera: the still-image pairs of SiamFC / OSTrack
with the motions of a UAV camera. Look-alike distractors (the same cut-out, recoloured or not)
move nearby and an occluder may cross the target. Each sequence is lit as day, dusk or night
(``lowlight``: lights fixed in the scene, sensor noise per frame).

Everything derives from the library and the seed; any frame renders on its own. Boxes are the
tight boxes of the target's outline (its alpha's convex hull) in the frame, known without
rendering; a frame is visible when at least ``min_visible_fraction`` of the outline is inside
the frame and not covered by the occluder.
"""
from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..images import read_rgb
from ..synthetic import apply_homography, motion_blur_kernel, translation
from . import lowlight
from .datasets import DatasetError, SequenceInfo, TrackingDataset

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp")
# Media only evaluation may see, by their paths under the image root (docs/model-card.md): the
# Debian packages reserved for held-out evaluation, the held-out and the validation photographs, and
# Tux Paint's held-out stamp categories (top-level folders: stamps/military/vehicles/ is training data).
EVALUATION_ONLY_PACKAGES = ("python3-mecavideo", "node-opencv", "opencv-doc", "mate-backgrounds",
                            "lomiri-wallpapers-16.04", "lomiri-wallpapers-20.04")
EVALUATION_ONLY_STAMPS = tuple(Path("tuxpaint-stamps-default/usr/share/tuxpaint/stamps") / category
                               for category in ("vehicles", "people"))


def evaluation_only(relative: str | Path) -> bool:
    """Whether an image at ``relative`` (below the image root) is evaluation media."""
    relative = Path(relative)
    return relative.parts[0] in EVALUATION_ONLY_PACKAGES or any(relative.is_relative_to(s) for s in EVALUATION_ONLY_STAMPS)


# --------------------------------------------------------------------------- image library

@dataclass
class ImageLibrary:
    """Background photographs (RGB) and object cut-outs (RGBA, cropped to their alpha)."""

    backgrounds: list[np.ndarray] = field(default_factory=list)
    objects: list[np.ndarray] = field(default_factory=list)
    object_hulls: list[np.ndarray] = field(default_factory=list)   # (K, 2) convex hull of alpha > 0.5
    object_classes: list[str] = field(default_factory=list)        # each cut-out's folder: its class
    files: list[str] = field(default_factory=list)

    def same_class(self, index: int) -> list[int]:
        """The other cut-outs of cut-out ``index``'s class (empty if it is alone in it)."""
        return [k for k, name in enumerate(self.object_classes) if name == self.object_classes[index] and k != index]

    @classmethod
    def from_patterns(cls, root: str | Path, backgrounds: Sequence[str], objects: Sequence[str],
                      background_side: int = 1024, object_side: int = 256) -> ImageLibrary:
        """Images matched by glob `patterns` below `root` (e.g. the extracted Debian packages)."""
        root = Path(root).expanduser()
        if not root.is_dir():
            raise DatasetError(f"real_scenes: no image root {root} (tools/fetch_image_sources.sh makes it)")
        library = cls()
        for path in _matching(root, backgrounds, "backgrounds"):
            image = read_rgb(path)
            scale = background_side / max(image.shape[:2])
            if scale < 1:
                image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            library.backgrounds.append(image)
            library.files.append(str(path.relative_to(root)))
        for path in _matching(root, objects, "objects"):
            cutout = read_cutout(path, object_side)
            if cutout is not None:
                library.objects.append(cutout)
                alpha_points = cv2.findNonZero((cutout[..., 3] > 127).astype(np.uint8))
                library.object_hulls.append(cv2.convexHull(alpha_points).reshape(-1, 2).astype(np.float64) + 0.5)
                library.object_classes.append(str(path.parent.relative_to(root)))
                library.files.append(str(path.relative_to(root)))
        if not library.backgrounds or not library.objects:
            raise DatasetError(f"real_scenes: {len(library.backgrounds)} backgrounds and {len(library.objects)} "
                               f"object cut-outs under {root}; need at least one of each")
        return library


def _matching(root: Path, patterns: Sequence[str], what: str) -> list[Path]:
    paths = sorted({p for pattern in patterns for p in root.glob(pattern)
                    if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES})
    if not paths:
        raise DatasetError(f"real_scenes: no {what} images match {list(patterns)} under {root}")
    return paths


def read_cutout(path: Path, max_side: int) -> np.ndarray | None:
    """RGBA cut-out cropped to its alpha, or None when it has no real alpha (not a cut-out)."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 3 or image.shape[2] != 4:
        return None
    coverage = (image[..., 3] > 127).mean()
    if not 0.05 < coverage < 0.97:
        return None
    ys, xs = np.nonzero(image[..., 3] > 127)
    image = image[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    if min(image.shape[:2]) < 12:
        return None
    scale = max_side / max(image.shape[:2])
    if scale < 1:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    rgba = cv2.cvtColor(image, cv2.COLOR_BGRA2RGBA)
    rgba[rgba[..., 3] == 0, :3] = 0   # no colour bleeding in from fully transparent pixels
    return rgba


# --------------------------------------------------------------------------- geometry

def _similarity(scale: float, angle: float) -> np.ndarray:
    c, s = np.cos(angle) * scale, np.sin(angle) * scale
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float64)


def _smooth(rng: np.random.Generator, n: int, min_period: float, max_period: float) -> np.ndarray:
    """A smooth signal over n frames in about [-1, 1]: three sinusoids of random period and phase."""
    t = np.arange(n, dtype=np.float64)
    periods = np.exp(rng.uniform(np.log(min_period), np.log(max_period), 3))
    weights = rng.dirichlet(np.ones(3))
    return sum(w * np.sin(2 * np.pi * t / p + rng.uniform(0, 2 * np.pi)) for w, p in zip(weights, periods, strict=True))


def _recolouring(rng: np.random.Generator) -> np.ndarray:
    """A 3x3 colour mixing matrix that mixes the channels a little: a look-alike's new colours."""
    mix = rng.uniform(0.2, 0.7)
    return np.eye(3) * (1 - mix) + mix * rng.dirichlet(np.ones(3), 3)


def _box_corners(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """The (4, 2) corners of an axis-aligned box, clockwise from its top-left, as outlines are kept."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)


def _polygon_area(points: np.ndarray) -> float:
    return float(cv2.contourArea(points.astype(np.float32)))


def _overlap_area(a: np.ndarray, b: np.ndarray) -> float:
    area, _ = cv2.intersectConvexConvex(a.astype(np.float32), b.astype(np.float32))
    return max(float(area), 0.0)


# --------------------------------------------------------------------------- sequences

@dataclass(frozen=True)
class SceneConfig:
    width: int = 640
    height: int = 480
    num_frames: int = 60
    light_levels: tuple = ("day", "dusk", "night")
    light_weights: tuple = (0.3, 0.2, 0.5)
    paste_probability: float = 0.7          # target is a cut-out (else a region of the photograph)
    distractor_probability: float = 0.5
    # Where look-alikes start, in target sizes from the target (the search crop reaches about 2), and
    # how often one that is not the target's twin is another cut-out of its class rather than any:
    # DaSiamRPN's finding is that trackers jump to look-alikes that training pairs rarely contain.
    distractor_offset: tuple = (1.5, 4.0)
    same_class_probability: float = 0.0
    occluder_probability: float = 0.3
    target_size: tuple = (14.0, 110.0)      # sqrt(area) of the target in the first frame, pixels
    min_visible_fraction: float = 0.5
    # A cut-out target that deforms (a walking person, a flapping bird): its width and height
    # stretch in opposite senses, area kept, by up to exp(+-amplitude), with periods of 8-40 frames.
    deform_amplitude: float = 0.0
    # Hard negatives for a target that is a region of the photograph: with this probability, one or
    # two look-alike patches of the same photograph are blended into the scene near it, either the
    # target region itself (its twin, recoloured or not) or the region of the photograph outside the
    # target's neighbourhood that matches it best (normalised cross-correlation).
    region_look_alike_probability: float = 0.0


@dataclass
class _Mover:
    """A cut-out on a path: object index, object -> scene transform per frame."""

    index: int
    transforms: np.ndarray     # (N, 3, 3)
    tint: np.ndarray | None = None   # 3x3 colour mixing matrix for look-alikes


class SceneSequence:
    """One sequence: a background, a camera path, a target and its company, a light level."""

    def __init__(self, library: ImageLibrary, config: SceneConfig, seed: int):
        self.library, self.config, self.seed = library, config, seed
        rng = np.random.default_rng([seed, 0x5CE7E])
        n = config.num_frames
        self.background = self._background(rng)
        self.level = str(rng.choice(config.light_levels, p=np.asarray(config.light_weights) / sum(config.light_weights)))
        self.light = lowlight.sample_params(rng, self.level)
        scene_h, scene_w = self.background.shape[:2]
        size0 = float(np.exp(rng.uniform(*np.log(config.target_size))))
        zoom = float(np.exp(rng.uniform(np.log(0.8), np.log(1.25)))) * np.exp(0.25 * _smooth(rng, n, 40, 200))
        self.target_is_cutout = bool(rng.random() < config.paste_probability)
        centre0 = np.array([scene_w, scene_h]) * rng.uniform(0.35, 0.65, 2)
        if not self.target_is_cutout:
            self.region = self._textured_region(rng, centre0, size0 / zoom[0])
            # A flat photograph (a plain sky, an abstract wallpaper) has no object-like region.
            self.target_is_cutout = self.region is None
        if self.target_is_cutout:
            self.target = self._mover(rng, int(rng.integers(len(library.objects))), centre0, size0 / zoom[0])
            path = self.target.transforms[:, :2, 2]
        else:
            path = np.repeat(self.region.mean(0)[None], n, 0)
        # The camera follows the target loosely, with its own drift, roll and shake.
        lag = rng.uniform(0.3, 1.0)
        follow = np.empty_like(path)
        follow[0] = path[0]
        for i in range(1, n):
            follow[i] = follow[i - 1] + lag * (path[i] - follow[i - 1])
        drift = np.stack([_smooth(rng, n, 30, 150), _smooth(rng, n, 30, 150)], 1) * rng.uniform(0, 0.25) \
            * np.array([config.width, config.height])
        shake = rng.standard_normal((n, 2)) * rng.uniform(0, 1.5)
        roll = rng.uniform(-np.pi, np.pi) * (rng.random() < 0.3) + rng.uniform(0, 0.3) * _smooth(rng, n, 50, 250)
        tilt = rng.uniform(-4e-4, 4e-4, 2) * (rng.random() < 0.5)
        camera_centre = follow + drift / zoom[:, None] + shake
        perspective = np.array([[1, 0, 0], [0, 1, 0], [tilt[0], tilt[1], 1]])
        self.cameras = np.stack([
            translation(config.width / 2, config.height / 2) @ perspective @ _similarity(zoom[i], roll[i])
            @ translation(*-camera_centre[i]) for i in range(n)])
        self.distractors = []
        if self.target_is_cutout and rng.random() < config.distractor_probability:
            for _ in range(int(rng.integers(1, 3))):
                self.distractors.append(self._look_alike(rng, path[0], size0 / zoom[0]))
        self.occluder = None
        if rng.random() < config.occluder_probability:
            self.occluder = self._crossing(rng, path, size0 / zoom[0])
        self._lamps(rng, scene_w, scene_h)
        if self.target_is_cutout and config.deform_amplitude > 0:
            self._deform(rng, self.target, config.deform_amplitude)
        self.region_look_alikes: list[np.ndarray] = []   # (4, 2) corners of each, as the region's
        if not self.target_is_cutout and config.region_look_alike_probability > 0 \
                and rng.random() < config.region_look_alike_probability:
            self._region_look_alikes(rng, int(rng.integers(1, 3)))
        self.boxes, self.visible = self._annotate()

    # ------------------------------------------------------------------ planning

    def _background(self, rng: np.random.Generator) -> np.ndarray:
        """A random region of a random photograph, big enough for the camera to roam."""
        photo = self.library.backgrounds[int(rng.integers(len(self.library.backgrounds)))]
        want = np.array([self.config.width, self.config.height], np.float64) * rng.uniform(1.3, 2.0)
        scale = max(want[0] / photo.shape[1], want[1] / photo.shape[0]) * rng.uniform(1.0, 1.6)
        image = cv2.resize(photo, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
        x0 = int(rng.integers(0, image.shape[1] - int(want[0]) + 1))
        y0 = int(rng.integers(0, image.shape[0] - int(want[1]) + 1))
        image = image[y0:y0 + int(want[1]), x0:x0 + int(want[0])]
        if rng.random() < 0.5:
            image = cv2.flip(image, 1)
        return np.ascontiguousarray(image)

    def _mover(self, rng: np.random.Generator, index: int, centre: np.ndarray, size: float,
               speed_range: tuple = (0.2, 6.0)) -> _Mover:
        n = self.config.num_frames
        hull = self.library.object_hulls[index]
        obj = self.library.objects[index]
        base_scale = size / np.sqrt(max(_polygon_area(hull), 1.0))
        scale = base_scale * np.exp(rng.uniform(0, 0.4) * _smooth(rng, n, 40, 200))
        speed = np.exp(rng.uniform(*np.log(speed_range)))
        heading = rng.uniform(0, 2 * np.pi) + rng.uniform(0, 2.5) * _smooth(rng, n, 40, 300)
        velocity = speed * np.stack([np.cos(heading), np.sin(heading)], 1)
        positions = centre + np.cumsum(velocity, 0) - velocity[0]
        spin = rng.uniform(-np.pi, np.pi) + rng.uniform(0, 0.6) * _smooth(rng, n, 40, 200)
        to_centre = translation(-obj.shape[1] / 2, -obj.shape[0] / 2)
        transforms = np.stack([translation(*positions[i]) @ _similarity(scale[i], spin[i]) @ to_centre
                               for i in range(n)])
        return _Mover(index, transforms)

    def _deform(self, rng: np.random.Generator, mover: _Mover, amplitude: float) -> None:
        """Stretch ``mover`` about its centre, area-preserving, along an axis of its own. (Drawn
        last, so that the rest of a scene is the same with and without deformation.)"""
        obj = self.library.objects[mover.index]
        stretch = np.exp(amplitude * _smooth(rng, self.config.num_frames, 8, 40))
        axis = rng.uniform(0, np.pi)
        to_centre = translation(-obj.shape[1] / 2, -obj.shape[0] / 2)
        from_centre = translation(obj.shape[1] / 2, obj.shape[0] / 2)
        for i, factor in enumerate(stretch):
            along = _similarity(1.0, axis) @ np.diag([factor, 1.0 / factor, 1.0]) @ _similarity(1.0, -axis)
            mover.transforms[i] = mover.transforms[i] @ from_centre @ along @ to_centre

    def _look_alike(self, rng: np.random.Generator, centre: np.ndarray, size: float) -> _Mover:
        same = rng.random() < 0.6
        index = self.target.index if same else int(rng.integers(len(self.library.objects)))
        if not same and self.config.same_class_probability > 0 and rng.random() < self.config.same_class_probability:
            index = int(rng.choice(self.library.same_class(self.target.index) or [self.target.index]))
        mover = self._mover(rng, index, centre + self._look_alike_offset(rng, size), size * rng.uniform(0.8, 1.25))
        if rng.random() < 0.5:   # a recoloured twin
            mover.tint = _recolouring(rng)
        return mover

    def _look_alike_offset(self, rng: np.random.Generator, size: float) -> np.ndarray:
        """Where a look-alike starts from the target: ``distractor_offset`` target sizes in a random direction."""
        distance = rng.uniform(*self.config.distractor_offset) * size
        angle = rng.uniform(0, 2 * np.pi)
        return distance * np.array([np.cos(angle), np.sin(angle)])

    def _region_look_alikes(self, rng: np.random.Generator, count: int, tries: int = 20) -> None:
        """Blend ``count`` look-alikes of the target region into the background (drawn last, so that the
        rest of a scene is the same with and without), each where it covers neither the target nor a
        look-alike already placed. The best match is sought in the photograph as it was, not among the
        look-alikes already blended in."""
        (x0, y0), (x1, y1) = self.region.min(0).astype(int), self.region.max(0).astype(int)
        w, h = x1 - x0, y1 - y0
        region = self.background[y0:y1, x0:x1]
        target = region.astype(np.float32)   # a copy: the background changes as look-alikes go in
        match = cv2.matchTemplate(self.background, region, cv2.TM_CCOEFF_NORMED)
        # Not the target itself, nor a region overlapping it by more than a third of its side.
        match[max(0, y0 - h // 3 * 2):y0 + h // 3 * 2 + 1, max(0, x0 - w // 3 * 2):x0 + w // 3 * 2 + 1] = -np.inf
        my, mx = np.unravel_index(int(np.argmax(match)), match.shape)
        best_match = self.background[my:my + h, mx:mx + w].astype(np.float32)
        # A feathered edge: no hard seam to tell a look-alike from the scene.
        feather = max(1.0, 0.08 * min(w, h))
        mask = np.zeros((h, w), np.float32)
        mask[int(feather):h - int(feather), int(feather):w - int(feather)] = 1
        mask = cv2.GaussianBlur(mask, (0, 0), feather)[..., None]
        for _ in range(count):
            if rng.random() < 0.5:
                patch = target
                if rng.random() < 0.5:   # recoloured, as the cut-outs' twins
                    patch = np.clip(patch @ _recolouring(rng).T.astype(np.float32), 0, 255)
            else:
                patch = best_match
            corners = self._free_region_spot(rng, w, h, tries)
            if corners is None:
                continue
            px, py = corners[0].astype(int)
            scene = self.background[py:py + h, px:px + w].astype(np.float32)
            self.background[py:py + h, px:px + w] = (scene * (1 - mask) + patch * mask).astype(np.uint8)
            self.region_look_alikes.append(corners)

    def _free_region_spot(self, rng: np.random.Generator, w: int, h: int, tries: int) -> np.ndarray | None:
        """The corners of a w x h box at a look-alike's offset from the target region, inside the
        background and over neither the region nor a look-alike already placed; None after ``tries``."""
        height, width = self.background.shape[:2]
        taken = [self.region, *self.region_look_alikes]
        for _ in range(tries):
            px, py = np.round(self.region.mean(0) + self._look_alike_offset(rng, np.sqrt(w * h))
                              - np.array([w, h]) / 2).astype(int)
            corners = _box_corners(px, py, px + w, py + h)
            inside = px >= 0 and py >= 0 and px + w <= width and py + h <= height
            if inside and all(_overlap_area(corners, other) == 0 for other in taken):
                return corners
        return None

    def _crossing(self, rng: np.random.Generator, path: np.ndarray, size: float) -> _Mover:
        """An occluder whose path crosses the target's at a random frame."""
        n = self.config.num_frames
        index = int(rng.integers(len(self.library.objects)))
        cross = int(rng.integers(n // 5, max(n // 5 + 1, 4 * n // 5)))
        mover = self._mover(rng, index, path[cross], size * rng.uniform(1.0, 2.5), speed_range=(2.0, 8.0))
        mover.transforms[:, :2, 2] += path[cross] - mover.transforms[cross, :2, 2]
        return mover

    def _textured_region(self, rng: np.random.Generator, centre: np.ndarray, size: float,
                         min_energy: float = 40.0) -> np.ndarray | None:
        """The corners (4, 2) of the most textured of 32 candidate boxes around `centre`, or None
        when none has a mean gradient magnitude of `min_energy` (Sobel, 8-bit grey levels)."""
        gray = cv2.cvtColor(self.background, cv2.COLOR_RGB2GRAY).astype(np.float32)
        energy = cv2.magnitude(cv2.Sobel(gray, cv2.CV_32F, 1, 0), cv2.Sobel(gray, cv2.CV_32F, 0, 1))
        integral = cv2.integral(energy)
        height, width = gray.shape
        best, best_score = None, -np.inf
        for _ in range(32):
            aspect = np.exp(rng.uniform(np.log(0.5), np.log(2.0)))
            w, h = size * np.sqrt(aspect), size / np.sqrt(aspect)
            cx, cy = centre + rng.uniform(-0.25, 0.25, 2) * np.array([width, height])
            x0, y0 = int(np.clip(cx - w / 2, 0, width - w - 1)), int(np.clip(cy - h / 2, 0, height - h - 1))
            x1, y1 = int(x0 + max(w, 4)), int(y0 + max(h, 4))
            inside = integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]
            ring = integral[min(y1 + int(h), height), min(x1 + int(w), width)] - integral[max(y0 - int(h), 0), min(x1 + int(w), width)] \
                - integral[min(y1 + int(h), height), max(x0 - int(w), 0)] + integral[max(y0 - int(h), 0), max(x0 - int(w), 0)]
            # Textured and different from its surroundings: an object-like region.
            energy_inside = inside / ((x1 - x0) * (y1 - y0))
            score = energy_inside - 0.3 * (ring - inside) / max(1.0, 8 * w * h)
            if score > best_score and energy_inside >= min_energy:
                best, best_score = _box_corners(x0, y0, x1, y1), score
        return best

    def _lamps(self, rng: np.random.Generator, scene_w: int, scene_h: int) -> None:
        count = int(rng.integers(0, 6)) if self.level != "day" else 0
        self.lamp_centres = rng.uniform(0, 1, (count, 2)) * np.array([scene_w, scene_h])
        self.lamp_radii = rng.uniform(50, 300, count)
        self.lamp_strengths = np.exp(rng.uniform(np.log(0.5), np.log(6.0), count))
        self.lamp_visible = rng.random(count) < 0.5    # the lamp head itself is in view: glare
        self.exposure_fraction = {"day": 0.2, "dusk": 0.4, "night": 0.7}[self.level] * rng.uniform(0.3, 1.0)

    # ------------------------------------------------------------------ annotation

    def _outline(self, i: int) -> np.ndarray:
        if self.target_is_cutout:
            hull = self.library.object_hulls[self.target.index]
            return apply_homography(self.cameras[i] @ self.target.transforms[i], hull)
        return apply_homography(self.cameras[i], self.region)

    def _annotate(self) -> tuple[np.ndarray, np.ndarray]:
        frame = np.array([[0, 0], [self.config.width, 0], [self.config.width, self.config.height],
                          [0, self.config.height]], np.float64)
        boxes, visible = [], []
        for i in range(self.config.num_frames):
            outline = self._outline(i)
            lo, hi = outline.min(0), outline.max(0)
            boxes.append([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])
            area = max(_polygon_area(outline), 1e-6)
            seen = _overlap_area(outline, frame)
            if self.occluder is not None and seen > 0:
                hull = apply_homography(self.cameras[i] @ self.occluder.transforms[i], self.library.object_hulls[self.occluder.index])
                seen -= _overlap_area(outline, hull)
            visible.append(seen / area >= self.config.min_visible_fraction)
        return np.asarray(boxes, np.float32), np.asarray(visible, bool)

    # ------------------------------------------------------------------ rendering

    def __len__(self) -> int:
        return self.config.num_frames

    def _paste(self, frame: np.ndarray, mover: _Mover, i: int) -> None:
        rgba = self.library.objects[mover.index]
        m = self.cameras[i] @ mover.transforms[i]
        corners = apply_homography(m, np.array([[0, 0], [rgba.shape[1], 0], [rgba.shape[1], rgba.shape[0]], [0, rgba.shape[0]]]))
        x0, y0 = np.maximum(np.floor(corners.min(0)).astype(int) - 1, 0)
        x1 = min(int(np.ceil(corners[:, 0].max())) + 2, frame.shape[1])
        y1 = min(int(np.ceil(corners[:, 1].max())) + 2, frame.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        patch = cv2.warpPerspective(rgba, translation(-x0, -y0) @ m, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR)
        colour = patch[..., :3].astype(np.float32)
        if mover.tint is not None:
            colour = np.clip(colour @ mover.tint.T.astype(np.float32), 0, 255)
        alpha = patch[..., 3:].astype(np.float32) / 255
        region = frame[y0:y1, x0:x1]
        region[:] = (region * (1 - alpha) + colour * alpha).astype(np.uint8)

    def _light_maps(self, i: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        if self.level == "day":
            return None, None
        stride = 8
        shape = (self.config.height // stride, self.config.width // stride)
        zoom = np.sqrt(abs(np.linalg.det(self.cameras[i][:2, :2])))
        centres = apply_homography(self.cameras[i], self.lamp_centres) if len(self.lamp_centres) else np.zeros((0, 2))
        size = (self.config.width, self.config.height)
        pools = lowlight.light_pools(shape, centres / stride, self.lamp_radii * zoom / stride, self.lamp_strengths,
                                     self.light.ambient)
        illumination = cv2.resize(pools, size, interpolation=cv2.INTER_LINEAR) / np.float32(self.light.ambient)
        glare = None
        if self.lamp_visible.any():
            heads = lowlight.light_pools(shape, centres[self.lamp_visible] / stride, np.full(self.lamp_visible.sum(), 0.6),
                                         self.lamp_strengths[self.lamp_visible] * 40, 0.0)
            glare = cv2.GaussianBlur(cv2.resize(heads, size, interpolation=cv2.INTER_LINEAR), (0, 0), 2.0)[..., None] \
                * np.asarray(self.light.cast, np.float32)
        return illumination, glare

    def frame(self, i: int) -> np.ndarray:
        """Frame i, (H, W, 3) uint8 RGB."""
        if not 0 <= i < self.config.num_frames:
            raise IndexError(f"frame {i} outside 0..{self.config.num_frames - 1}")
        size = (self.config.width, self.config.height)
        frame = cv2.warpPerspective(self.background, self.cameras[i], size, flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REFLECT101)
        movers = list(self.distractors) + ([self.target] if self.target_is_cutout else [])
        return self._composite(frame, i, movers, self._outline)

    def _composite(self, frame: np.ndarray, i: int, movers: list, outline) -> np.ndarray:
        """Frame i from its warped background: ``movers`` and the occluder pasted, motion blur along
        ``outline``'s image motion during the exposure, then the night's light and noise."""
        for mover in movers + ([self.occluder] if self.occluder is not None else []):
            self._paste(frame, mover, i)
        if i > 0:
            motion = outline(i).mean(0) - outline(i - 1).mean(0)
            length = float(np.hypot(*motion)) * self.exposure_fraction
            if length > 1.5:
                frame = cv2.filter2D(frame, -1, motion_blur_kernel(length, float(np.arctan2(motion[1], motion[0]))))
        illumination, glare = self._light_maps(i)
        rng = np.random.default_rng([self.seed, i, 0xF4A3E])
        return lowlight.render(frame, self.light, rng, illumination, glare)


# --------------------------------------------------------------------------- dataset

class RealSceneDataset(TrackingDataset):
    """`num_sequences` scene sequences (sequence k has seed `seed + k`) from one image library."""

    name = "real_scenes"

    def __init__(self, root: str | Path, backgrounds: Sequence[str], objects: Sequence[str],
                 num_sequences: int = 100000, seed: int = 0, scene: dict | None = None, cache_size: int = 64):
        if num_sequences < 1:
            raise DatasetError(f"real_scenes: num_sequences must be >= 1, got {num_sequences}")
        self.library = ImageLibrary.from_patterns(root, backgrounds, objects)
        if refused := [name for name in self.library.files if evaluation_only(name)]:
            raise DatasetError(f"real_scenes: {len(refused)} images are evaluation media, never trained on "
                               f"(first: {refused[0]}); narrow the patterns")
        self.config = SceneConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in (scene or {}).items()})
        self.num_sequences, self.seed, self.cache_size = num_sequences, seed, cache_size
        self._cache: OrderedDict[int, SceneSequence] = OrderedDict()

    def sequence_names(self) -> list[str]:
        return [f"real_scene_{self.seed + k}" for k in range(self.num_sequences)]

    def __len__(self) -> int:
        return self.num_sequences

    def sequence(self, seq_id: int) -> SceneSequence:
        if not 0 <= seq_id < self.num_sequences:
            raise IndexError(f"real_scenes sequence {seq_id} outside 0..{self.num_sequences - 1}")
        if seq_id not in self._cache:
            self._cache[seq_id] = SceneSequence(self.library, self.config, self.seed + seq_id)
            while len(self._cache) > self.cache_size:
                self._cache.popitem(last=False)
        self._cache.move_to_end(seq_id)
        return self._cache[seq_id]

    def sequence_info(self, seq_id: int) -> SequenceInfo:
        sequence = self.sequence(seq_id)
        return SequenceInfo(sequence.boxes, sequence.visible)

    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        return self.sequence(seq_id).frame(frame_id)
