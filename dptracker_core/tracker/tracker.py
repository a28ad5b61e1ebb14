"""The per-frame tracker: the official DPTracker inference procedure, plus a confidence state.

Official procedure (``lib/test/tracker/dptrack_{b,t}.py``): the template is cropped
once from the first frame (factor 2, 128 px); every frame is searched in a crop of
factor 4 (256 px) around the previous box; the score map is multiplied by a
centred Hann window, the box read at its peak, mapped back and clipped with a
10 px margin. With ``TrackerConfig``'s defaults nothing here changes those boxes; the options
that do (recovery, size damping, SiamRPN's scale penalty and score-weighted size rate, the
window's power, template update, the appearance prior) are off unless set, or stored with the
weights.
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

from ..crop import Crop, normalize, sample_target
from ..model import CheckpointError, DPTracker, build_model, load_checkpoint, read_checkpoint
from ..model.config import PATCH_SIZE, SEARCH_FACTOR, SEARCH_SIZE, TEMPLATE_FACTOR, TEMPLATE_SIZE
from .appearance import AppearancePrior
from .backends import InferenceBackend, TorchBackend
from .paths import AUTO, InferencePath, choose_path, inference_threads
from .postprocess import (
    bound_size,
    clip_box,
    damp_aspect,
    damp_size,
    hann_window,
    map_box_back,
    resize_about_centre,
    size_change_penalty,
)
from .registry import cache_folder, cache_problem, create_backend, graph_kind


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
    template_factor: float = TEMPLATE_FACTOR
    template_size: int = TEMPLATE_SIZE
    search_factor: float = SEARCH_FACTOR
    search_size: int = SEARCH_SIZE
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
    # 1 = the official boxes: the network's size every frame. Below 1 the size moves only that share
    # of the way to the network's (geometrically; ``postprocess.damp_size``), for weights whose size
    # branch is noisy: a size that runs away widens the search crop until the target is lost in it.
    size_update_rate: float = 1.0
    # SiamRPN's size update, off by default (0 and False): the rate above is also multiplied by
    # ``postprocess.size_change_penalty`` with this k (the more the network's box changes scale and
    # aspect ratio, the less of the change is taken) and, if ``size_rate_by_score``, by the peak's
    # score, so that a doubtful frame keeps the size it had.
    scale_penalty: float = 0.0
    size_rate_by_score: bool = False
    # 1 = the shape moves with the size, as above. Below 1 the aspect ratio alone moves only this share
    # of the way further (``postprocess.damp_aspect``; 0 keeps the first frame's shape), for weights
    # whose size branch pulls every box towards a square: their scale is right more often than
    # their shape.
    aspect_update_rate: float = 1.0
    # 0 = no bound. Otherwise the box's width and height each stay within 1/this .. this times the
    # first frame's (``postprocess.bound_size``, SiamFC's scale bounds): weights whose size branch
    # over-predicts grow the box a little every frame, and the damping only slows that down.
    max_size_change: float = 0.0
    # 1 = the official Hann window on the score map. The window is raised to this power
    # (``postprocess.hann_window``): above 1 a peak far from the last position is penalised more.
    window_power: float = 1.0
    # 0 = the official template: the first frame's, for the whole track. Otherwise every
    # ``template_update_interval`` frames the template is cropped again at the tracked box, if that
    # frame's score is at least ``template_update_score`` (a doubtful box would teach it the wrong
    # thing), so that a target whose look changes (night lighting, a person walking) stays matched.
    template_update_interval: int = 0
    template_update_score: float = 0.5
    # 0 = the official peak. Otherwise the window that picks the peak is also multiplied by
    # exp(weight * c), c in [-1, 1] the first frame's target matched against each score-map cell
    # (``appearance.AppearancePrior``), for targets the network's scores hardly tell from their
    # surroundings. The box is still the network's, read at the chosen cell; the score stays the
    # official peak's.
    appearance_weight: float = 0.0
    # 0 = the size stays the network's (damped as above). Otherwise, with the prior on, each frame the
    # box is also scaled by 1/(1+step), 1 or 1+step, whichever the first frame's target matches best
    # at the box (a scale search as DSST's), for weights whose size drifts on rigid targets.
    appearance_scale_step: float = 0.0
    # -1 = the scale search always steps. Otherwise it steps only where the template's best match at
    # the box is at least this correlation: where the target no longer looks like its first frame
    # (turned, lit otherwise), the match says little about its size, and the size stays the network's.
    appearance_scale_min_match: float = -1.0
    # 0 = the scale search steps to whichever size matches best. Otherwise a step must match by more
    # than this correlation better than the box's own size (SiamFC's and DSST's scale penalty): on a
    # noisy night frame the sizes' matches differ by noise, and each noisy step walks the size away.
    appearance_scale_margin: float = 0.0
    # 0 = the centre stays the network's. Otherwise, where the scale search steps (its match passes
    # the gate above), the box's centre also moves this share of the way to where the template matched
    # best, within 4 crop pixels of it: a correlation tracker's fine localisation on top of the
    # network's coarse one, for a network whose box lags behind a target that moves fast; below 1, a
    # wrong match moves the box less.
    appearance_centre_rate: float = 0.0
    # -1 = the centre moves wherever the scale search steps. Otherwise only where the template's best
    # match is also at least this: a wrong place costs more than a wrong size, so the centre may ask
    # for a surer match than the size does.
    appearance_centre_min_match: float = -1.0
    # 1 = the prior weighs in every frame. Below 1 it weighs in only after a frame whose official peak
    # score was below this: where the network is sure of its target (a car at night), the prior can
    # only pull the peak towards a look-alike; where it is not (a patch of a photograph), it helps.
    appearance_max_score: float = 1.0
    # 0 = the prior's template is the first frame's. Otherwise, after each frame, the target at the
    # tracked box is blended into it at this rate (a correlation filter's learning rate: CSRT's is
    # 0.02), so that a look that changes along the track (a car crossing light pools) stays matched.
    appearance_learning_rate: float = 0.0
    # 0 = the prior matches grey levels as they are. Otherwise crop and template are both smoothed
    # with a Gaussian of this sigma (search-crop pixels) first, so that night noise moves the match
    # less than the target does.
    appearance_blur: float = 0.0

    def __post_init__(self):
        if self.clip_margin < 1:
            # A box clipped to no pixels has no size to search at next frame (nor a target for the prior).
            raise ValueError(f"clip_margin must be at least 1 pixel, got {self.clip_margin}")
        if self.max_size_change != 0.0 and self.max_size_change < 1.0:
            raise ValueError(f"max_size_change must be 0 (no bound) or at least 1, got {self.max_size_change}")
        if not 0.0 <= self.aspect_update_rate <= 1.0:
            raise ValueError(f"aspect_update_rate must be in [0, 1], got {self.aspect_update_rate}")
        if not 0.0 < self.size_update_rate <= 1.0:
            raise ValueError(f"size_update_rate must be in (0, 1], got {self.size_update_rate}")
        if self.scale_penalty < 0.0:
            raise ValueError(f"scale_penalty must be >= 0, got {self.scale_penalty}")
        if self.window_power < 0.0:
            raise ValueError(f"window_power must be >= 0, got {self.window_power}")
        if self.template_update_interval < 0:
            raise ValueError(f"template_update_interval must be >= 0, got {self.template_update_interval}")
        if not 0.0 <= self.appearance_weight < 50.0:
            raise ValueError(f"appearance_weight must be in [0, 50), got {self.appearance_weight}")
        if not 0.0 <= self.appearance_scale_step < 1.0:
            raise ValueError(f"appearance_scale_step must be in [0, 1), got {self.appearance_scale_step}")
        if not -1.0 <= self.appearance_scale_min_match <= 1.0:
            raise ValueError(f"appearance_scale_min_match must be in [-1, 1], got {self.appearance_scale_min_match}")
        if not 0.0 <= self.appearance_scale_margin <= 2.0:
            raise ValueError(f"appearance_scale_margin must be in [0, 2], got {self.appearance_scale_margin}")
        if not 0.0 < self.appearance_max_score <= 1.0:
            raise ValueError(f"appearance_max_score must be in (0, 1], got {self.appearance_max_score}")
        if not 0.0 <= self.appearance_centre_rate <= 1.0:
            raise ValueError(f"appearance_centre_rate must be in [0, 1], got {self.appearance_centre_rate}")
        if not -1.0 <= self.appearance_centre_min_match <= 1.0:
            raise ValueError(f"appearance_centre_min_match must be in [-1, 1], got {self.appearance_centre_min_match}")
        if not 0.0 <= self.appearance_blur <= 10.0:
            raise ValueError(f"appearance_blur must be in [0, 10], got {self.appearance_blur}")
        if not 0.0 <= self.appearance_learning_rate <= 1.0:
            raise ValueError(f"appearance_learning_rate must be in [0, 1], got {self.appearance_learning_rate}")


# The checkpoint entry with the tracker settings its weights were validated with ({field: value}).
TRACKER_SETTINGS_KEY = "tracker"


def _stored_config(checkpoint: object, path: str | os.PathLike, **overrides) -> TrackerConfig:
    settings = checkpoint.get(TRACKER_SETTINGS_KEY, {}) if isinstance(checkpoint, Mapping) else {}
    known = {field.name for field in dataclasses.fields(TrackerConfig)}
    if not isinstance(settings, Mapping) or set(settings) - known:
        raise CheckpointError(f"{os.fspath(path)}: tracker settings {settings!r} are not TrackerConfig fields "
                              f"({', '.join(sorted(known))})")
    try:
        return TrackerConfig(**{**settings, **overrides})
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{os.fspath(path)}: tracker settings: {error}") from None


def stored_tracker_config(path: str | os.PathLike, **overrides) -> TrackerConfig:
    """The tracker settings saved with the weights at ``path`` (defaults where it has none; the
    official checkpoints have none), with ``overrides`` on top."""
    return _stored_config(read_checkpoint(path), path, **overrides)


class TrackTiming(typing.NamedTuple):
    """Where one ``track()`` spent its time, seconds."""

    crop_s: float      # crop, colour order and normalisation of the search region, appearance prior
    network_s: float   # the backend's forward pass
    box_s: float       # window, peak box mapped back, clipping, state, template update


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
    """

    def __init__(self, model: DPTracker | None = None, backend: InferenceBackend | None = None,
                 config: TrackerConfig = TrackerConfig(), color: str = "rgb"):
        if (model is None) == (backend is None):
            raise ValueError("give either a model or a backend")
        self.backend = backend or TorchBackend(model)
        self.config = config
        self.color = _check_color(color)
        self.window = hann_window(config.search_size // PATCH_SIZE, config.window_power)
        self.path = InferencePath(self.backend.name, self.backend.precision, "as constructed")
        self._template = None
        self._template_input = None   # the normalised template crop, for a backend adopted mid-track
        self._appearance: AppearancePrior | None = None
        self._ce_mask = None
        self.prepared: PreparedBackend | None = None
        self.timing: TrackTiming | None = None     # of the last track()
        self._image_shape = None
        self.state: list[float] | None = None
        self._initial_box: tuple[float, ...] | None = None   # the first frame's, for max_size_change
        self.track_state = TrackState.IDLE
        self._low_frames = 0
        self._frames_since_template = 0
        self._last_score = 0.0     # the previous frame's official peak score (0: none yet)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, variant: str = "t", backend: str = "auto",
                        device: str = "cpu", precision: str = "auto", num_threads: int | str = AUTO,
                        config: TrackerConfig | None = None, export_in_background: bool = False,
                        **kwargs) -> Tracker:
        """Build the network, load ``path`` and wrap it in the named backend.

        ``config`` defaults to the tracker settings stored with the weights (``stored_tracker_config``).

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
        config = config or _stored_config(checkpoint, path)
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
            tracker = cls(backend=TorchBackend(model, device=device), config=config, **kwargs)
            tracker.path = InferencePath("torch", "fp32", f"while {chosen} is exported ({chosen.reason}; {problem})")
            tracker.prepared = PreparedBackend(chosen, make)
            return tracker
        tracker = cls(backend=make(), config=config, **kwargs)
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
        self._set_template(image, box, color)
        self._appearance = (AppearancePrior(image, box, self.config.appearance_blur)
                            if self.config.appearance_weight > 0 else None)
        self._ce_mask = self.backend.ce_template_mask()
        self._image_shape = image.shape
        self.state = list(box)
        self._initial_box = tuple(box)
        self.track_state = TrackState.TRACKING
        self._low_frames = 0
        self._frames_since_template = 0
        self._last_score = 0.0

    def _set_template(self, image: np.ndarray, box: Sequence[float], color: str) -> None:
        crop = sample_target(image, box, self.config.template_factor, self.config.template_size)
        self._template_input = self.network_input(crop.patch, color)
        self._template = self.backend.encode_template(self._template_input)

    def _search_factor(self) -> float:
        lost = self.config.recovery and self.track_state == TrackState.LOST
        return self.config.search_factor * (self.config.recovery_factor if lost else 1.0)

    def track(self, image: np.ndarray, color: str | None = None) -> TrackResult:
        color = self.color if color is None else _check_color(color)
        if self._template is None:
            raise TrackerNotInitializedError("track() called before initialize(image, box)")
        self._check_image(image, color)
        height, width = image.shape[:2]
        started = time.perf_counter()
        crop = sample_target(image, self.state, self._search_factor(), self.config.search_size)
        search = self.network_input(crop.patch, color)
        grey = self._appearance.crop_levels(crop.patch) if self._appearance is not None else None
        window = self._peak_window(crop, grey)
        cropped = time.perf_counter()
        peak = self.backend.predict(self._template, search, self._ce_mask, window)
        predicted = time.perf_counter()
        chosen = int((window * peak.score_map).argmax())
        pred_box = (peak.box.view(-1, 4).mean(dim=0) * self.config.search_size / crop.resize_factor).tolist()
        box = map_box_back(self.state, pred_box, self.config.search_size, crop.resize_factor)
        # The official peak score, with or without the prior: LOST still means the network found
        # nothing it is sure of, not that the prior preferred another cell.
        score = float((self.window * peak.score_map).max())
        rate = self._size_rate(box, peak.score_map, chosen)
        if rate < 1.0:
            box = damp_size(self.state, box, rate)
        if self.config.aspect_update_rate < 1.0:
            box = damp_aspect(self.state, box, self.config.aspect_update_rate)
        if self._appearance is not None and self.config.appearance_scale_step > 0.0:
            box = self._rescaled_by_appearance(box, crop, grey)
        if self.config.max_size_change > 0.0:
            box = bound_size(self._initial_box, box, self.config.max_size_change)
        self.state = clip_box(box, height, width, margin=self.config.clip_margin)
        self._update_state(score)
        self._last_score = score
        if self._appearance is not None and self.config.appearance_learning_rate > 0.0:
            self._appearance.learn(image, self.state, self.config.appearance_learning_rate)
        self._maybe_update_template(image, score, color)
        self.timing = TrackTiming(cropped - started, predicted - cropped, time.perf_counter() - predicted)
        return TrackResult(tuple(self.state), score, self.track_state)

    def _peak_window(self, crop: Crop, grey: np.ndarray | None) -> torch.Tensor:
        """The window the peak is chosen through: the Hann window, times the appearance prior (matched
        against ``grey``, the crop's grey levels)."""
        if self._appearance is None or self._last_score >= self.config.appearance_max_score:
            return self.window
        box_size = (self.state[2] * crop.resize_factor, self.state[3] * crop.resize_factor)
        match = self._appearance.cell_scores(grey, box_size, self.window.shape[-1])
        return self.window * torch.exp(self.config.appearance_weight * match)

    def _rescaled_by_appearance(self, box: Sequence[float], crop: Crop, grey: np.ndarray) -> list[float]:
        """``box`` scaled about its centre by the step the appearance prior's template matches best in
        ``grey``, the crop's grey levels."""
        step = 1.0 + self.config.appearance_scale_step
        factor = crop.resize_factor
        centre = ((box[0] + 0.5 * box[2] - crop.x1) * factor, (box[1] + 0.5 * box[3] - crop.y1) * factor)
        scale, match, matched = self._appearance.best_scale(grey, centre, (box[2] * factor, box[3] * factor),
                                                            (1.0 / step, 1.0, step),
                                                            margin=self.config.appearance_scale_margin)
        if match < self.config.appearance_scale_min_match:
            return list(box)
        rescaled = resize_about_centre(box, box[2] * scale, box[3] * scale)
        rate = self.config.appearance_centre_rate if match >= self.config.appearance_centre_min_match else 0.0
        rescaled[0] += rate * (matched[0] - centre[0]) / factor
        rescaled[1] += rate * (matched[1] - centre[1]) / factor
        return rescaled

    def _size_rate(self, box: Sequence[float], score_map: torch.Tensor, chosen: int) -> float:
        """How far this frame's size moves to the network's (``TrackerConfig``'s size fields); the
        score is the network's, unwindowed, at the ``chosen`` cell."""
        config = self.config
        rate = config.size_update_rate
        if config.scale_penalty > 0.0:
            rate *= size_change_penalty(self.state, box, config.scale_penalty)
        if config.size_rate_by_score:
            rate *= float(score_map.flatten()[chosen])
        return rate

    def _maybe_update_template(self, image: np.ndarray, score: float, color: str) -> None:
        interval = self.config.template_update_interval
        if interval == 0:
            return
        self._frames_since_template += 1
        if self._frames_since_template >= interval and score >= self.config.template_update_score:
            self._set_template(image, self.state, color)
            self._frames_since_template = 0

    def _update_state(self, score: float) -> None:
        if score >= self.config.found_score:
            self.track_state, self._low_frames = TrackState.TRACKING, 0
        elif score < self.config.lost_score:
            self._low_frames += 1
            if self._low_frames >= self.config.lost_frames:
                self.track_state = TrackState.LOST

