"""The per-frame tracker: the official DPTracker inference procedure, a confidence state, and stages.

Official procedure (``lib/test/tracker/dptrack_{b,t}.py``): the template is cropped
once from the first frame (factor 2, 128 px); every frame is searched in a crop of
factor 4 (256 px) around the previous box; the score map is multiplied by a
centred Hann window, the box read at its peak, mapped back and clipped with a
10 px margin. ``TrackerConfig`` holds that procedure's settings, ``ConfidenceConfig`` the
TRACKING / LOST state's (which never changes a box); the stages (``stages``: size update, appearance
prior) change the boxes and run only where ``TrackerSettings.stages`` names them, as the settings
stored with the bundled weights do.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import enum
import math
import os
import threading
import time
import typing
from collections.abc import Callable, Mapping, Sequence

import cv2
import numpy as np
import torch

from ..crop import normalize, sample_target
from ..model import CheckpointError, DPTracker, build_model, load_checkpoint, read_checkpoint
from ..model.config import PATCH_SIZE, SEARCH_FACTOR, SEARCH_SIZE, TEMPLATE_FACTOR, TEMPLATE_SIZE
from .backends import InferenceBackend, TorchBackend
from .confidence import OnTargetModel, TargetEvidence
from .paths import AUTO, InferencePath, choose_path, inference_threads
from .postprocess import clip_box, hann_window, map_box_back
from .redetection import RedetectionConfig
from .registry import cache_folder, cache_problem, create_backend, graph_kind
from .stages import AppearanceConfig, Search, SizeUpdateConfig, StageConfig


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
    """The official procedure's settings."""

    template_factor: float = TEMPLATE_FACTOR
    template_size: int = TEMPLATE_SIZE
    search_factor: float = SEARCH_FACTOR
    search_size: int = SEARCH_SIZE
    clip_margin: int = 10

    def __post_init__(self):
        if self.clip_margin < 1:
            # A box clipped to no pixels has no size to search at next frame (nor a target for a stage).
            raise ValueError(f"clip_margin must be at least 1 pixel, got {self.clip_margin}")


@dataclasses.dataclass(frozen=True)
class ConfidenceConfig:
    """The confidence state: LOST after ``lost_frames`` frames whose confidence is below ``lost_score``,
    TRACKING again at the first frame whose confidence is at least ``found_score`` (hysteresis). The
    confidence is ``on_target``'s probability that the box is on the target (``confidence.OnTargetModel``)
    where there is one, else the official peak score."""

    lost_score: float = 0.25
    found_score: float = 0.4
    lost_frames: int = 3
    on_target: OnTargetModel | None = None

    def __post_init__(self):
        if self.lost_score > self.found_score:
            raise ValueError(f"lost_score {self.lost_score} must not exceed found_score {self.found_score} "
                             "(a track would flip between LOST and TRACKING)")
        if self.lost_frames < 1:
            raise ValueError(f"lost_frames must be at least 1, got {self.lost_frames}")


@dataclasses.dataclass(frozen=True)
class TrackerSettings:
    """Everything a tracker is built with: the official procedure, the confidence state, and the stages
    on top of the procedure in the order they run (stage configs: ``stages.SizeUpdateConfig``,
    ``stages.AppearanceConfig``; none = the official boxes)."""

    config: TrackerConfig = TrackerConfig()
    confidence: ConfidenceConfig = ConfidenceConfig()
    stages: tuple[StageConfig, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "stages", tuple(self.stages))   # so that stages given as a list compare equal


# The checkpoint entry with the tracker settings its weights were validated with, in the flat names
# below ({name: value}).
TRACKER_SETTINGS_KEY = "tracker"

# The flat names: TrackerConfig's and ConfidenceConfig's fields, and the stages' under the names of the
# single flat config the tracker had before its stages; checkpoints store these, and the evaluation's
# overrides use them.
_SIZE_UPDATE_NAMES = {"size_update_rate": "rate", "aspect_update_rate": "aspect_rate", "max_size_change": "max_change"}
_APPEARANCE_NAMES = {"appearance_weight": "weight", "appearance_blur": "blur", "appearance_scale_step": "scale_step",
                     "appearance_scale_min_match": "scale_min_match", "appearance_centre_rate": "centre_rate",
                     "appearance_centre_min_match": "centre_min_match"}
# Options that were measured and not taken: a setting of one still loads where it changed nothing.
REMOVED_OPTIONS = ("recovery", "recovery_factor", "scale_penalty", "size_rate_by_score", "window_power",
                   "template_update_interval", "template_update_score", "appearance_learning_rate",
                   "appearance_scale_margin", "appearance_max_score")
# The stages' and removed options' values that changed nothing (their defaults in the flat config).
_FLAT_OFF = {"size_update_rate": 1.0, "aspect_update_rate": 1.0, "max_size_change": 0.0,
             "appearance_weight": 0.0, "appearance_blur": 0.0, "appearance_scale_step": 0.0,
             "appearance_scale_min_match": -1.0, "appearance_centre_rate": 0.0, "appearance_centre_min_match": -1.0,
             "recovery": False, "recovery_factor": 2.0, "scale_penalty": 0.0, "size_rate_by_score": False,
             "window_power": 1.0, "template_update_interval": 0, "template_update_score": 0.5,
             "appearance_learning_rate": 0.0, "appearance_scale_margin": 0.0, "appearance_max_score": 1.0}
# Options that changed something only with another on; the flat config ignored them otherwise.
_FLAT_NEEDS = {"recovery_factor": "recovery", "template_update_score": "template_update_interval",
               "appearance_blur": "appearance_weight", "appearance_scale_step": "appearance_weight",
               "appearance_learning_rate": "appearance_weight", "appearance_max_score": "appearance_weight",
               "appearance_scale_min_match": "appearance_scale_step", "appearance_centre_rate": "appearance_scale_step",
               "appearance_scale_margin": "appearance_scale_step",
               "appearance_centre_min_match": "appearance_centre_rate"}
_CORE_NAMES = tuple(field.name for field in dataclasses.fields(TrackerConfig))
_CONFIDENCE_NAMES = ("lost_score", "found_score", "lost_frames")
# ConfidenceConfig.on_target's, flat: its weights (a list, one per confidence.FEATURE_NAMES) and bias.
_ON_TARGET_NAMES = ("on_target_weights", "on_target_bias")
# The Redetection stage: on where "redetection" is true, with these of its fields.
_REDETECTION_NAMES = {f"redetection_{field.name}": field.name for field in dataclasses.fields(RedetectionConfig)}
FLAT_NAMES = (*_CORE_NAMES, *_CONFIDENCE_NAMES, *_ON_TARGET_NAMES, *_SIZE_UPDATE_NAMES, *_APPEARANCE_NAMES,
              "redetection", *_REDETECTION_NAMES, *REMOVED_OPTIONS)


def _changes_something(flat: Mapping[str, object], name: str) -> bool:
    """Whether flat option ``name`` changed the flat config's boxes: it is off its default, and so is
    the option it needs."""
    if flat.get(name, _FLAT_OFF[name]) == _FLAT_OFF[name]:
        return False
    return name not in _FLAT_NEEDS or _changes_something(flat, _FLAT_NEEDS[name])


def tracker_settings_from_flat(flat: Mapping[str, object]) -> TrackerSettings:
    """The settings a flat ``{name: value}`` gives (``FLAT_NAMES``; a stored checkpoint's, the
    evaluation's overrides), with the boxes the flat config gave: a stage where any of its options
    changes something (SizeUpdate, then Appearance), without the options that changed nothing. A
    removed option (``REMOVED_OPTIONS``) is refused where it would change something."""
    unknown = sorted(set(flat) - set(FLAT_NAMES))
    if unknown:
        raise ValueError(f"unknown tracker settings {', '.join(unknown)} (the names are {', '.join(FLAT_NAMES)})")
    removed = [f"{name}={flat[name]!r}" for name in REMOVED_OPTIONS if _changes_something(flat, name)]
    if removed:
        raise ValueError(f"removed options set where they would change the boxes: {', '.join(removed)} (they were "
                         "measured and not taken; only values that change nothing load)")
    stages = []
    for stage, names in ((SizeUpdateConfig, _SIZE_UPDATE_NAMES), (AppearanceConfig, _APPEARANCE_NAMES)):
        options = {field: flat[name] for name, field in names.items() if _changes_something(flat, name)}
        if options:
            stages.append(stage(**options))
    redetection = {field: flat[name] for name, field in _REDETECTION_NAMES.items() if name in flat}
    if flat.get("redetection", False):
        stages.append(RedetectionConfig(**redetection))
    elif redetection:
        raise ValueError(f"{', '.join(f'redetection_{name}' for name in redetection)} set without redetection=true")
    if ("on_target_weights" in flat) != ("on_target_bias" in flat):
        raise ValueError("on_target_weights and on_target_bias go together")
    on_target = OnTargetModel(flat["on_target_weights"], flat["on_target_bias"]) if "on_target_weights" in flat else None
    return TrackerSettings(TrackerConfig(**{name: flat[name] for name in _CORE_NAMES if name in flat}),
                           ConfidenceConfig(**{name: flat[name] for name in _CONFIDENCE_NAMES if name in flat},
                                            on_target=on_target),
                           tuple(stages))


def _stored_settings(checkpoint: object, path: str | os.PathLike, **overrides) -> TrackerSettings:
    settings = checkpoint.get(TRACKER_SETTINGS_KEY, {}) if isinstance(checkpoint, Mapping) else {}
    if not isinstance(settings, Mapping):
        raise CheckpointError(f"{os.fspath(path)}: tracker settings {settings!r} are not a mapping of names to values")
    try:
        return tracker_settings_from_flat({**settings, **overrides})
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{os.fspath(path)}: tracker settings: {error}") from None


def with_redetection(settings: TrackerSettings, on: bool) -> TrackerSettings:
    """``settings`` with the Redetection stage (its stored config, else the defaults) or without it."""
    others = tuple(stage for stage in settings.stages if not isinstance(stage, RedetectionConfig))
    if not on:
        return dataclasses.replace(settings, stages=others)
    stored = [stage for stage in settings.stages if isinstance(stage, RedetectionConfig)]
    return dataclasses.replace(settings, stages=(*others, stored[0] if stored else RedetectionConfig()))


def stored_tracker_settings(path: str | os.PathLike, **overrides) -> TrackerSettings:
    """The tracker settings saved with the weights at ``path`` (the official tracker where it has none;
    the official checkpoints have none), with ``overrides`` (flat names) on top."""
    return _stored_settings(read_checkpoint(path), path, **overrides)


class TrackTiming(typing.NamedTuple):
    """Where one ``track()`` spent its time, seconds."""

    crop_s: float      # crop, colour order and normalisation of the search region, the stages' windows
    network_s: float   # the backend's forward pass
    box_s: float       # peak box mapped back, the stages' boxes, clipping, confidence state


@dataclasses.dataclass(frozen=True)
class TrackResult:
    box: tuple[float, float, float, float]   # x, y, w, h in image pixels
    score: float                               # peak of the Hann-windowed score map
    state: TrackState
    confidence: float = math.nan               # what the state follows (ConfidenceConfig): on target, 0..1
    searching: bool = False                    # LOST with re-detection searching the whole frame
    features: tuple[float, ...] = ()           # confidence.FEATURE_NAMES, this frame's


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


def set_torch_threads(num_threads: int) -> None:
    """Run torch on ``num_threads`` intra-op threads in this whole process (``torch.set_num_threads``).

    A process-wide setting, so the tracker never makes it itself: the node and the benchmark
    call this for the torch backend, with ``paths.inference_threads``. The onnxruntime and
    OpenVINO backends take their own ``num_threads``.
    """
    if num_threads < 1:
        raise ValueError(f"num_threads must be at least 1, got {num_threads}")
    torch.set_num_threads(num_threads)


class PreparedBackend:
    """A backend made on a thread of its own (an export in a child process, then compiling it),
    for a tracker that runs on another backend meanwhile. ``make(cancel)`` makes it; ``cancel()``
    ends a running export."""

    CANCEL_WAIT_S = 5.0

    def __init__(self, path: InferencePath, make: Callable[[threading.Event], InferenceBackend]):
        self.path = path
        self._future: concurrent.futures.Future = concurrent.futures.Future()
        self._cancel = threading.Event()
        # A daemon: a process that ends mid-export does not wait for it.
        self._thread = threading.Thread(target=self._make, args=(make,), name="dptracker-export", daemon=True)
        self._thread.start()

    def _make(self, make) -> None:
        try:
            self._future.set_result(make(self._cancel))
        except Exception as error:  # noqa: BLE001 -- handed to whoever adopts it
            self._future.set_exception(error)

    def cancel(self) -> None:
        """End the export (its child is killed) and wait briefly for it to be gone."""
        self._cancel.set()
        self._thread.join(self.CANCEL_WAIT_S)

    def done(self) -> bool:
        return self._future.done()

    def add_done_callback(self, callback: Callable[[], None]) -> None:
        """``callback()`` once the backend is made or has failed (at once if it already has), on the
        thread that made it."""
        self._future.add_done_callback(lambda _future: callback())

    def result(self, timeout: float | None = None) -> InferenceBackend:
        return self._future.result(timeout)


def _check_color(color: str) -> str:
    if color not in ("rgb", "bgr"):
        raise ValueError(f"color must be 'rgb' or 'bgr', got {color!r}")
    return color


class Tracker:
    """Tracks one target: ``initialize(image, box)`` then ``track(image)`` per frame.

    Images are HxWx3 uint8 arrays in colour order ``color``: "rgb", as the official
    dataset loader gives, or "bgr", as OpenCV and most cameras give. The order given
    at construction is the default; ``initialize`` and ``track`` take a per-frame
    ``color`` for streams whose encoding can change. Only the crop is converted,
    never the frame.

    ``settings``: the official procedure, the confidence state and the stages on top
    (``TrackerSettings``; the default is the official tracker).
    """

    def __init__(self, model: DPTracker | None = None, backend: InferenceBackend | None = None,
                 settings: TrackerSettings = TrackerSettings(), color: str = "rgb"):
        if (model is None) == (backend is None):
            raise ValueError("give either a model or a backend")
        self.backend = backend or TorchBackend(model)
        self._settings = settings
        self.stages = [stage.new_stage() for stage in settings.stages]
        self.color = _check_color(color)
        # The official window: it picks the peak unless a stage adjusts it, and always gives the score.
        self.window = hann_window(settings.config.search_size // PATCH_SIZE)
        self.path = InferencePath(self.backend.name, self.backend.precision, "as constructed")
        self._template = None
        self._template_input = None   # the normalised template crop, for a backend adopted mid-track
        self._ce_mask = None
        self.prepared: PreparedBackend | None = None
        self.timing: TrackTiming | None = None     # of the last track()
        self._image_shape = None
        self.state: list[float] | None = None
        self.track_state = TrackState.IDLE
        self._low_frames = 0
        self._tracked_confidence = 1.0   # of the frame the track's box came from
        self._evidence: TargetEvidence | None = None
        self.redetects = any(isinstance(stage, RedetectionConfig) for stage in settings.stages)

    @property
    def settings(self) -> TrackerSettings:
        """Read-only: the stages and the window are built from it (``set_confidence`` changes the one part
        that can change between frames)."""
        return self._settings

    @property
    def config(self) -> TrackerConfig:
        """The official procedure's settings."""
        return self._settings.config

    def set_confidence(self, confidence: ConfidenceConfig) -> None:
        """The confidence state's thresholds, from the next frame on; the track goes on (its count of
        low-scoring frames included), and nothing else depends on them, so nothing is rebuilt."""
        self._settings = dataclasses.replace(self._settings, confidence=confidence)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, variant: str = "t", backend: str = "auto",
                        device: str = "cpu", precision: str = "auto", num_threads: int | str = AUTO,
                        settings: TrackerSettings | None = None, export_in_background: bool = False,
                        adjust_settings: Callable[[TrackerSettings], TrackerSettings] | None = None,
                        **kwargs) -> Tracker:
        """Build the network, load ``path`` and wrap it in the named backend.

        ``settings`` defaults to the tracker settings stored with the weights (``stored_tracker_settings``);
        ``adjust_settings`` turns those into the ones used (it may raise to refuse them), so that the file
        is read once.

        ``auto`` backend/precision: the fastest path that passed the accuracy gate for these
        weights on this CPU (``tracker.paths``); the choice and its reason are ``tracker.path``.
        ``num_threads`` (a count or ``auto``: ``paths.inference_threads``) is the onnxruntime /
        OpenVINO session's thread count; the torch backend runs on torch's process-wide setting,
        which this leaves alone (see ``set_torch_threads``).

        ``export_in_background``: when the chosen path's graphs are not exported yet, track on torch
        fp32 at once and export meanwhile; ``switch_to_prepared_backend`` moves to the chosen path
        between frames once it is ready (fp32 paths give the same boxes to about 1e-4 px).
        """
        model = build_model(variant, mine=False)
        checkpoint = load_checkpoint(model, path)
        if settings is None:
            settings = _stored_settings(checkpoint, path)
        if adjust_settings is not None:
            settings = adjust_settings(settings)
        chosen = choose_path(path, backend, precision, device)
        threads = inference_threads(num_threads, chosen.backend)
        kind = graph_kind(chosen.backend, chosen.precision, model)
        # The fingerprint hashes every weight: once, for the cache check and the backend both.
        cache = cache_folder(model) if kind is not None else None

        def make(cancel: threading.Event | None = None) -> InferenceBackend:
            return create_backend(chosen.backend, model, device=device, precision=chosen.precision,
                                  num_threads=threads, cache_dir=cache, cancel=cancel)

        problem = cache_problem(model, kind, cache) if export_in_background and kind is not None else None
        if problem is not None:
            tracker = cls(backend=TorchBackend(model, device=device), settings=settings, **kwargs)
            tracker.path = InferencePath("torch", "fp32", f"while {chosen} is exported ({chosen.reason}; {problem})")
            tracker.prepared = PreparedBackend(chosen, make)
            return tracker
        tracker = cls(backend=make(), settings=settings, **kwargs)
        tracker.path = chosen
        return tracker

    def cancel_prepared_backend(self) -> None:
        """End the background export, if one is running; the tracker stays on its backend."""
        prepared, self.prepared = self.prepared, None
        if prepared is not None:
            prepared.cancel()

    def switch_to_prepared_backend(self) -> InferencePath | None:
        """Between frames: move to the backend prepared in the background once it is ready; the
        track goes on (the new backend encodes the track's template again). Returns the new path,
        or None while there is nothing ready. A failed preparation raises here, once, and the
        tracker stays on its backend."""
        prepared = self.prepared
        if prepared is None or not prepared.done():
            return None
        self.prepared = None
        backend = prepared.result()
        if self._template_input is not None:
            self._template = backend.encode_template(self._template_input)
            self._ce_mask = backend.ce_template_mask()
        self.backend = backend
        self.path = prepared.path
        return prepared.path

    def _check_image(self, image: np.ndarray, color: str) -> None:
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            raise TrackerInputError(f"image must be a uint8 numpy array, got "
                                    f"{getattr(image, 'dtype', type(image).__name__)}")
        if image.ndim != 3 or image.shape[2] != 3:
            raise TrackerInputError(f"image must be HxWx3 ({color}), got shape {image.shape}; convert "
                                    "grayscale or 4-channel images first (cv2.cvtColor)")
        if self._image_shape is not None and image.shape != self._image_shape:
            raise TrackerInputError(f"frame size changed from {self._image_shape[1]}x{self._image_shape[0]} to "
                                    f"{image.shape[1]}x{image.shape[0]}; call initialize() again")
        if min(image.shape[:2]) < self.config.clip_margin:   # the clipped box would lie off the image
            raise TrackerInputError(f"image {image.shape[1]}x{image.shape[0]} is too small to track in: "
                                    f"width and height must be at least clip_margin ({self.config.clip_margin} px)")

    def network_input(self, patch: np.ndarray, color: str | None = None) -> torch.Tensor:
        """A crop in colour order ``color`` (default: the tracker's) -> the normalised network input."""
        color = self.color if color is None else _check_color(color)
        return normalize(cv2.cvtColor(patch, cv2.COLOR_BGR2RGB) if color == "bgr" else patch)

    def initialize(self, image: np.ndarray, box: Sequence[float], color: str | None = None) -> None:
        """Start a new track on ``box`` (x, y, w, h, 0-based pixels) of ``image``."""
        color = self.color if color is None else _check_color(color)
        self._image_shape = None
        self._check_image(image, color)
        box = _check_box(box, image.shape[1], image.shape[0])
        crop = sample_target(image, box, self.config.template_factor, self.config.template_size)
        self._template_input = self.network_input(crop.patch, color)
        self._template = self.backend.encode_template(self._template_input)
        for stage in self.stages:
            stage.start(image, box)
        self._evidence = TargetEvidence(image, box, color)
        self._ce_mask = self.backend.ce_template_mask()
        self._image_shape = image.shape
        self.state = list(box)
        self.track_state = TrackState.TRACKING
        self._low_frames = 0
        self._tracked_confidence = 1.0

    def track(self, image: np.ndarray, color: str | None = None) -> TrackResult:
        color = self.color if color is None else _check_color(color)
        if self._template is None:
            raise TrackerNotInitializedError("track() called before initialize(image, box)")
        self._check_image(image, color)
        height, width = image.shape[:2]
        started = time.perf_counter()
        around, chooser = self.state, None
        for stage in self.stages:
            if (chosen := stage.choose_search(image, self.state, self.track_state == TrackState.LOST,
                                              self._tracked_confidence)) is not None:
                around, chooser = list(chosen), stage
                break
        crop = sample_target(image, around, self.config.search_factor, self.config.search_size)
        search_input = self.network_input(crop.patch, color)
        search = Search(around, crop)
        window = self.window
        for stage in self.stages:
            window = stage.adjust_window(window, search)
        cropped = time.perf_counter()
        peak = self.backend.predict(self._template, search_input, self._ce_mask, window)
        predicted = time.perf_counter()
        pred_box = (peak.box.view(-1, 4).mean(dim=0) * self.config.search_size / crop.resize_factor).tolist()
        box = map_box_back(around, pred_box, self.config.search_size, crop.resize_factor)
        for stage in self.stages:
            box = stage.adjust_box(box, search)
        for stage in self.stages:
            box = stage.constrain_box(box, search)
        box = clip_box(box, height, width, margin=self.config.clip_margin)
        # The official peak score, whatever window chose the box: it says how sure the network is, not
        # that a stage preferred another cell.
        features = self._evidence.features(image, color, around, box, peak.score_map, self.window)
        score = float(features[0])
        on_target = self._settings.confidence.on_target
        confidence = on_target.confidence(features) if on_target is not None else score
        if chooser is None or chooser.verified(box, confidence, self._settings.confidence.found_score):
            self.state = box
            self._tracked_confidence = confidence
            self._update_confidence_state(confidence)
        self.timing = TrackTiming(cropped - started, predicted - cropped, time.perf_counter() - predicted)
        return TrackResult(tuple(self.state), score, self.track_state, confidence,
                           self.redetects and self.track_state == TrackState.LOST, tuple(features))

    def _update_confidence_state(self, confidence: float) -> None:
        thresholds = self._settings.confidence
        if confidence >= thresholds.found_score:
            self.track_state, self._low_frames = TrackState.TRACKING, 0
        elif confidence < thresholds.lost_score:
            self._low_frames += 1
            if self._low_frames >= thresholds.lost_frames:
                self.track_state = TrackState.LOST
