"""Template/search pair sampling and processing, as OSTrack and DPTracker train.

Sampling (OSTrack's causal mode): pick a dataset by weight, a sequence with enough visible
frames, a visible template frame and a visible search frame after it within ``max_gap``
frames. Still-image datasets give the same image for both.
Processing (OSTrack's STARK processing): jitter the box (search: centre x3, scale 0.25),
crop a square of side ceil(sqrt(w*h) * factor) (template 2 -> 128 px, search 4 -> 256 px,
zero padding), map the box into the crop (normalized x, y, w, h), draw the CenterNet
Gaussian heatmap on the 16x16 search feature grid, and augment (grayscale for the pair,
brightness per image, horizontal flip for the pair, ImageNet normalization).

Every sample's randomness comes from (seed, epoch, index) alone, so a sample is the same
whichever rank or DataLoader worker draws it: runs on 1 or N processes with the same
global batch see the same data, and a resumed run continues the same stream.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from ..crop import normalize
from ..model.config import PATCH_SIZE, SEARCH_FACTOR, SEARCH_SIZE, TEMPLATE_FACTOR, TEMPLATE_SIZE
from .datasets import TrackingDataset


@dataclass(frozen=True)
class SamplingConfig:
    samples_per_epoch: int = 60000
    max_gap: int = 200
    min_sequence_length: int = 20   # OSTrack skips shorter videos and ones with <= 4 visible frames
    min_visible_frames: int = 5
    max_attempts: int = 100


@dataclass(frozen=True)
class CropConfig:
    factor: float
    size: int
    center_jitter: float
    scale_jitter: float


@dataclass(frozen=True)
class ProcessingConfig:
    template: CropConfig = CropConfig(factor=TEMPLATE_FACTOR, size=TEMPLATE_SIZE, center_jitter=0.0, scale_jitter=0.0)
    search: CropConfig = CropConfig(factor=SEARCH_FACTOR, size=SEARCH_SIZE, center_jitter=3.0, scale_jitter=0.25)
    stride: int = PATCH_SIZE             # backbone stride: heatmap is search.size / stride square
    heatmap_min_overlap: float = 0.7     # CornerNet radius
    grayscale_probability: float = 0.05
    brightness_jitter: float = 0.2
    flip_probability: float = 0.5


def worker_seed(seed: int, rank: int, worker_id: int, num_workers: int) -> int:
    """Seed for a DataLoader worker's global RNGs (seed + rank * N + worker_id); samples themselves
    do not depend on it (see the module docstring)."""
    return seed + rank * max(num_workers, 1) + worker_id


# --------------------------------------------------------------------------- sampling

def sample_causal_pair(visible: np.ndarray, max_gap: int, rng: np.random.Generator) -> tuple[int, int] | None:
    """A visible template frame and a later visible search frame at most `max_gap` after it;
    like OSTrack, the gap grows in steps of 5 when no visible frame is that close."""
    visible_ids = np.flatnonzero(visible)
    if len(visible_ids) < 2:
        return None
    template = int(rng.choice(visible_ids[:-1]))
    later = visible_ids[visible_ids > template]
    gap = max_gap
    while not (later < template + gap).any():
        gap += 5
    return template, int(rng.choice(later[later < template + gap]))


# --------------------------------------------------------------------------- processing

def jitter_box(box: np.ndarray, crop: CropConfig, rng: np.random.Generator) -> np.ndarray:
    """OSTrack's box jitter: log-normal size change, centre shift up to jitter * sqrt(area) / 2."""
    size = box[2:] * np.exp(rng.standard_normal(2) * crop.scale_jitter)
    max_offset = np.sqrt(size.prod()) * crop.center_jitter
    center = box[:2] + box[2:] / 2 + max_offset * (rng.random(2) - 0.5)
    return np.concatenate([center - size / 2, size])


def crop_around(image: np.ndarray, box: np.ndarray, factor: float, size: int) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Square crop of side ceil(sqrt(w*h) * factor) centred on `box`, zero-padded, resized to `size`.

    Returns the crop, its origin (x1, y1) in the image and the resize factor; a point p of the
    image lands at (p - origin) * factor in the crop (continuous pixel-corner coordinates).
    The tracker's crop (``crop.sample_target``) of the same box has the same square, origin
    and factor; one affine warp here does crop, padding and resize in one pass, so pixel values
    agree up to interpolation rounding, and this crop also reads the image's last row and column,
    which the official crop drops at the right/bottom border (test_data_pairs checks both).
    """
    crop_size = np.ceil(np.sqrt(box[2] * box[3]) * factor)
    if not np.isfinite(crop_size) or crop_size < 1:
        return None
    origin = np.round(box[:2] + box[2:] / 2 - crop_size / 2)
    scale = size / crop_size
    # Same sampling grid as cv2.resize of the padded square.
    offset = (0.5 - origin) * scale - 0.5
    warp = np.array([[scale, 0, offset[0]], [0, scale, offset[1]]])
    crop = cv2.warpAffine(image, warp, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return crop, origin, scale


def shows_enough_image(origin: np.ndarray, scale: float, image_shape: tuple, size: int, stride: int) -> bool:
    """False when the crop is (nearly) all padding: less than one feature cell of image in it."""
    height, width = image_shape[:2]
    lo = np.clip(-origin * scale, 0, size)
    hi = np.clip((np.array([width, height]) - origin) * scale, 0, size)
    return bool(((hi - lo) >= stride).all())


def gaussian_radius(width: float, height: float, min_overlap: float) -> float:
    """CornerNet's radius, in the variant CenterNet and OSTrack use (the smallest of three roots)."""
    b1 = height + width
    c1 = width * height * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + np.sqrt(b1 ** 2 - 4 * c1)) / 2
    b2 = 2 * (height + width)
    c2 = (1 - min_overlap) * width * height
    r2 = (b2 + np.sqrt(b2 ** 2 - 16 * c2)) / 2
    a3 = 4 * min_overlap
    b3 = -2 * min_overlap * (height + width)
    c3 = (min_overlap - 1) * width * height
    r3 = (b3 + np.sqrt(b3 ** 2 - 4 * a3 * c3)) / 2
    return float(min(r1, r2, r3))


def gaussian_heatmap(box: np.ndarray, size: int, min_overlap: float = 0.7) -> np.ndarray:
    """CenterNet target on a size x size grid for a box (x, y, w, h) normalized to [0, 1]:
    a Gaussian of sigma = (2r + 1) / 6 at the rounded box centre, r the CornerNet radius."""
    scaled = box * size
    radius = max(int(gaussian_radius(scaled[2], scaled[3], min_overlap)), 0)
    cx, cy = np.round(scaled[:2] + scaled[2:] / 2).astype(int)
    sigma = (2 * radius + 1) / 6
    y, x = np.ogrid[:size, :size]
    heatmap = np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma ** 2))
    heatmap[(np.abs(x - cx) > radius) | (np.abs(y - cy) > radius)] = 0   # the drawn patch is (2r+1)^2
    heatmap[heatmap < np.finfo(np.float64).eps] = 0
    return heatmap.astype(np.float32)


def to_normalized_tensor(image: np.ndarray, brightness: float) -> torch.Tensor:
    """Brightness-jittered (saturating at 255), then the tracker's normalisation; 3xHxW."""
    return normalize(np.clip(image.astype(np.float32) * brightness, 0.0, 255.0))[0]


def process_pair(frames: Sequence[np.ndarray], boxes: np.ndarray, config: ProcessingConfig,
                 rng: np.random.Generator) -> dict[str, torch.Tensor] | None:
    """Template frame/box and search frame/box -> network inputs and labels; None if unusable."""
    frames = list(frames)
    boxes = np.asarray(boxes, np.float64).copy()
    if rng.random() < config.grayscale_probability:
        frames = [cv2.cvtColor(cv2.cvtColor(f, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB) for f in frames]
    if rng.random() < config.flip_probability:
        for k, frame in enumerate(frames):
            boxes[k, 0] = frame.shape[1] - boxes[k, 0] - boxes[k, 2]
            frames[k] = cv2.flip(frame, 1)
    sample = {}
    for role, crop_config, frame, box in zip(("template", "search"), (config.template, config.search), frames, boxes,
                                             strict=True):
        cropped = crop_around(frame, jitter_box(box, crop_config, rng), crop_config.factor, crop_config.size)
        if cropped is None:
            return None
        crop, origin, scale = cropped
        if not shows_enough_image(origin, scale, frame.shape, crop_config.size, config.stride):
            return None
        brightness = rng.uniform(max(0.0, 1 - config.brightness_jitter), 1 + config.brightness_jitter)
        sample[f"{role}_images"] = to_normalized_tensor(crop, brightness)
        in_crop = np.concatenate([(box[:2] - origin) * scale, box[2:] * scale]) / crop_config.size
        sample[f"{role}_anno"] = torch.from_numpy(in_crop.astype(np.float32))
    sample["heatmap"] = torch.from_numpy(gaussian_heatmap(
        sample["search_anno"].numpy(), config.search.size // config.stride, config.heatmap_min_overlap))
    return sample


# --------------------------------------------------------------------------- dataset

class TrackingPairDataset(torch.utils.data.Dataset):
    """Training pairs drawn from weighted datasets; item i of epoch e is fixed by (seed, e, i)."""

    def __init__(self, datasets: Sequence[TrackingDataset], weights: Sequence[float] | None = None,
                 sampling: SamplingConfig = SamplingConfig(), processing: ProcessingConfig = ProcessingConfig(),
                 seed: int = 0):
        if not datasets:
            raise ValueError("TrackingPairDataset needs at least one dataset")
        weights = np.asarray(weights if weights is not None else [len(d) for d in datasets], np.float64)
        if len(weights) != len(datasets) or (weights < 0).any() or weights.sum() <= 0:
            raise ValueError(f"dataset weights {weights.tolist()} do not fit {len(datasets)} datasets")
        self.datasets = list(datasets)
        self.weights = weights / weights.sum()
        self.sampling = sampling
        self.processing = processing
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.sampling.samples_per_epoch

    def _frame_ids(self, dataset: TrackingDataset, visible: np.ndarray, rng: np.random.Generator):
        if not dataset.is_video:
            return (0, 0) if visible[0] else None
        if len(visible) < self.sampling.min_sequence_length or visible.sum() < self.sampling.min_visible_frames:
            return None
        return sample_causal_pair(visible, self.sampling.max_gap, rng)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} outside 0..{len(self) - 1}")
        rng = np.random.default_rng([self.seed, self.epoch, index])
        for _ in range(self.sampling.max_attempts):
            dataset = self.datasets[rng.choice(len(self.datasets), p=self.weights)]
            seq_id = int(rng.integers(len(dataset)))
            frame_ids = self._frame_ids(dataset, dataset.sequence_info(seq_id).visible, rng)
            if frame_ids is None:
                continue
            frames, boxes, _ = dataset.get_frames(seq_id, frame_ids)
            sample = process_pair(frames, boxes, self.processing, rng)
            if sample is not None:
                return sample
        raise RuntimeError(f"no usable training pair in {self.sampling.max_attempts} attempts "
                           f"(datasets: {', '.join(d.name for d in self.datasets)})")
