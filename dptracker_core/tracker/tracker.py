"""The per-frame tracker: the official DPTracker inference procedure, plus a confidence state.

Official procedure (``lib/test/tracker/dptrack_{b,t}.py``): the template is cropped
once from the first frame (factor 2, 128 px); every frame is searched in a crop of
factor 4 (256 px) around the previous box; the score map is multiplied by a
centred Hann window, the box read at its peak, mapped back and clipped with a
10 px margin. Nothing here changes those boxes unless ``recovery`` is enabled.
"""
from __future__ import annotations

import dataclasses
import enum
import math
import os
from typing import Sequence

import cv2
import numpy as np
import torch

from ..model import DPTracker, build_model, load_checkpoint
from ..model.head import box_at_peak
from .backends import InferenceBackend, TorchBackend
from .registry import create_backend
from .crop import clip_box, hann_window, map_box_back, normalize, sample_target


class TrackerInputError(ValueError):
    """An image or box the tracker cannot use, with the reason."""


class TrackerNotInitializedError(RuntimeError):
    """``track()`` was called before ``initialize()``."""


class TrackState(enum.IntEnum):
    """Values equal the Track message's STATE_* constants."""

    IDLE = 0
    TRACKING = 1
    LOST = 2


@dataclasses.dataclass(frozen=True)
class TrackerConfig:
    template_factor: float = 2.0
    template_size: int = 128
    search_factor: float = 4.0
    search_size: int = 256
    clip_margin: int = 10
    # Confidence state: LOST after ``lost_frames`` frames below ``lost_score``,
    # TRACKING again at the first frame above ``found_score`` (hysteresis).
    lost_score: float = 0.25
    found_score: float = 0.4
    lost_frames: int = 3
    # Off by default, since it changes the official boxes: while LOST, search
    # a region ``recovery_factor`` times larger.
    recovery: bool = False
    recovery_factor: float = 2.0


@dataclasses.dataclass(frozen=True)
class TrackResult:
    box: tuple[float, float, float, float]   # x, y, w, h in image pixels
    score: float                               # peak of the Hann-windowed score map
    state: TrackState


def _check_box(box: Sequence[float], width: int, height: int) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in box)
    except (TypeError, ValueError):
        raise TrackerInputError(f"box must be four numbers (x, y, w, h), got {box!r}") from None
    if not all(math.isfinite(v) for v in (x, y, w, h)):
        raise TrackerInputError(f"box {[x, y, w, h]} has a non-finite value")
    if w <= 0 or h <= 0:
        raise TrackerInputError(f"box {[x, y, w, h]} must have positive width and height")
    cx, cy = x + w / 2, y + h / 2
    if not (0 <= cx < width and 0 <= cy < height):
        raise TrackerInputError(f"box {[x, y, w, h]} has its centre outside the {width}x{height} image")
    return x, y, w, h


class Tracker:
    """Tracks one target: ``initialize(image, box)`` then ``track(image)`` per frame.

    Images are HxWx3 uint8 arrays in ``color`` order ("rgb", as the official
    dataset loader gives, or "bgr", as OpenCV and most cameras give: only the crop
    is converted, never the frame).
    """

    def __init__(self, model: DPTracker | None = None, backend: InferenceBackend | None = None,
                 config: TrackerConfig = TrackerConfig(), color: str = "rgb"):
        if (model is None) == (backend is None):
            raise ValueError("give either a model or a backend")
        if color not in ("rgb", "bgr"):
            raise ValueError(f"color must be 'rgb' or 'bgr', got {color!r}")
        self.backend = backend or TorchBackend(model)
        self.config = config
        self.color = color
        self.window = hann_window(config.search_size // 16)
        self._template = None
        self._ce_mask = None
        self._image_shape = None
        self.state: list[float] | None = None
        self.track_state = TrackState.IDLE
        self._low_frames = 0

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, variant: str = "t", backend: str = "torch",
                        device: str = "cpu", precision: str = "fp32", num_threads: int | None = 1,
                        **kwargs) -> "Tracker":
        """Build the network, load ``path`` and wrap it in the named backend."""
        if num_threads:
            torch.set_num_threads(num_threads)
        model = build_model(variant, mine=False)
        load_checkpoint(model, path)
        return cls(backend=create_backend(backend, model, device=device, precision=precision,
                                          num_threads=num_threads), **kwargs)

    def _check_image(self, image: np.ndarray) -> None:
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            raise TrackerInputError(f"image must be a uint8 numpy array, got "
                                    f"{getattr(image, 'dtype', type(image).__name__)}")
        if image.ndim != 3 or image.shape[2] != 3:
            raise TrackerInputError(f"image must be HxWx3 ({self.color}), got shape {image.shape}; convert "
                                    "grayscale or 4-channel images first (cv2.cvtColor)")
        if self._image_shape is not None and image.shape != self._image_shape:
            raise TrackerInputError(f"frame size changed from {self._image_shape[1]}x{self._image_shape[0]} to "
                                    f"{image.shape[1]}x{image.shape[0]}; call initialize() again")

    def network_input(self, patch: np.ndarray) -> torch.Tensor:
        """A crop in this tracker's colour order -> the normalised network input."""
        return normalize(cv2.cvtColor(patch, cv2.COLOR_BGR2RGB) if self.color == "bgr" else patch)

    def initialize(self, image: np.ndarray, box: Sequence[float]) -> None:
        """Start a new track on ``box`` (x, y, w, h, 0-based pixels) of ``image``."""
        self._image_shape = None
        self._check_image(image)
        box = _check_box(box, image.shape[1], image.shape[0])
        crop = sample_target(image, box, self.config.template_factor, self.config.template_size)
        self._template = self.backend.encode_template(self.network_input(crop.patch))
        self._ce_mask = self.backend.ce_template_mask()
        self._image_shape = image.shape
        self.state = list(box)
        self.track_state = TrackState.TRACKING
        self._low_frames = 0

    def _search_factor(self) -> float:
        lost = self.config.recovery and self.track_state == TrackState.LOST
        return self.config.search_factor * (self.config.recovery_factor if lost else 1.0)

    def track(self, image: np.ndarray) -> TrackResult:
        if self._template is None:
            raise TrackerNotInitializedError("track() called before initialize(image, box)")
        self._check_image(image)
        height, width = image.shape[:2]
        crop = sample_target(image, self.state, self._search_factor(), self.config.search_size)
        maps = self.backend.predict(self._template, self.network_input(crop.patch), self._ce_mask)
        response = self.window * maps.score_map
        box = box_at_peak(response, maps.size_map, maps.offset_map)
        pred_box = (box.view(-1, 4).mean(dim=0) * self.config.search_size / crop.resize_factor).tolist()
        self.state = clip_box(map_box_back(self.state, pred_box, self.config.search_size, crop.resize_factor),
                              height, width, margin=self.config.clip_margin)
        score = float(response.max())
        self._update_state(score)
        return TrackResult(tuple(self.state), score, self.track_state)

    def _update_state(self, score: float) -> None:
        if score >= self.config.found_score:
            self.track_state, self._low_frames = TrackState.TRACKING, 0
        elif score < self.config.lost_score:
            self._low_frames += 1
            if self._low_frames >= self.config.lost_frames:
                self.track_state = TrackState.LOST

