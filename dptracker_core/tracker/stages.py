"""The stages a tracker may run on top of the official procedure; none is part of the official tracker.

``Tracker.track`` calls every stage, in the settings' order, at four points of each frame:
``choose_search`` on where to search (before the crop: re-detection searches elsewhere while LOST),
``adjust_window`` on the window that picks the score map's peak (before the network),
``adjust_box`` on the network's box mapped back to the image, and ``constrain_box`` once every stage
has adjusted the box (before the official clipping). A bound therefore holds whatever the stages
before it did, and each hook is one call per stage and frame.

A stage is written as its frozen config (``SizeUpdateConfig``, ``AppearanceConfig``, ``redetection.RedetectionConfig``), whose
``new_stage()`` makes the stage that keeps one track's state. A config that would change nothing is
refused: leave the stage out instead.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
import torch

from ..crop import Crop
from .appearance import AppearancePrior
from .postprocess import bound_size, damp_aspect, damp_size, resize_about_centre


class Search(NamedTuple):
    """What the stages know of one frame's search."""

    previous: Sequence[float]   # the box searched around (x, y, w, h): the last frame's
    crop: Crop                  # the search crop around it


class Stage:
    """A step on top of the official procedure; each hook leaves what it is given as it is unless overridden."""

    def start(self, image: np.ndarray, box: Sequence[float]) -> None:
        """A new track on ``box`` (x, y, w, h) of ``image``."""

    def adjust_window(self, window: torch.Tensor, search: Search) -> torch.Tensor:
        """The window (1, 1, grid, grid) that picks the peak, before the network."""
        return window

    def adjust_box(self, box: list[float], search: Search) -> list[float]:
        """The network's box (x, y, w, h, image pixels), as the stages before this one left it."""
        return box

    def constrain_box(self, box: list[float], search: Search) -> list[float]:
        """The box once every stage has adjusted it."""
        return box

    def choose_search(self, image: np.ndarray, box: Sequence[float], lost: bool,
                      confidence: float) -> Sequence[float] | None:
        """Before the crop: a box to search around this frame instead of the track's ``box`` (None: around
        ``box``, as the official tracker); ``confidence``: the on-target confidence of the frame the
        track's box came from. The first stage that names one verifies it."""
        return None

    def verified(self, box: Sequence[float], confidence: float, found_score: float) -> bool:
        """After the network, to the stage whose ``choose_search`` chose this frame's search: whether
        ``box``, found there with this on-target ``confidence``, is taken (the state's found threshold
        given); a taken box's frame sets the confidence state as a frame searched around the track's does."""
        return False


class StageConfig(Protocol):
    """A stage as settings name it: a frozen value that makes a fresh stage for each tracker."""

    def new_stage(self) -> Stage: ...


@dataclasses.dataclass(frozen=True)
class SizeUpdateConfig:
    """How far the box's size follows the network's, for weights whose size branch is noisy or drifts."""

    # 1: the network's size every frame. Below 1 the size moves only this share of the way to it
    # (geometrically; ``postprocess.damp_size``): a size that runs away widens the search crop until the
    # target is lost in it.
    rate: float = 1.0
    # 1: the shape moves with the size. Below 1 the aspect ratio alone moves only this share of the way
    # further (``postprocess.damp_aspect``; 0 keeps the first frame's shape), for a size branch that pulls
    # every box towards a square: its scale is right more often than its shape.
    aspect_rate: float = 1.0
    # None: no bound. Otherwise the box's width and height each stay within 1/this .. this times the
    # first frame's (``postprocess.bound_size``, SiamFC's scale bounds), whatever the stages did: weights
    # whose size branch over-predicts grow the box a little every frame, and damping only slows that down.
    max_change: float | None = None

    def __post_init__(self):
        if not 0.0 < self.rate <= 1.0:
            raise ValueError(f"SizeUpdate rate must be in (0, 1], got {self.rate}")
        if not 0.0 <= self.aspect_rate <= 1.0:
            raise ValueError(f"SizeUpdate aspect_rate must be in [0, 1], got {self.aspect_rate}")
        if self.max_change is not None and not self.max_change >= 1.0:
            raise ValueError(f"SizeUpdate max_change must be at least 1 (None: no bound), got {self.max_change}")
        if self.rate == 1.0 and self.aspect_rate == 1.0 and self.max_change is None:
            raise ValueError("SizeUpdate with rate 1, aspect_rate 1 and no max_change changes nothing: "
                             "leave the stage out")

    def new_stage(self) -> SizeUpdate:
        return SizeUpdate(self)


class SizeUpdate(Stage):
    def __init__(self, config: SizeUpdateConfig):
        self.config = config
        self._initial_box: tuple[float, ...] | None = None   # the first frame's, for max_change

    def start(self, image: np.ndarray, box: Sequence[float]) -> None:
        self._initial_box = tuple(box)

    def adjust_box(self, box: list[float], search: Search) -> list[float]:
        if self.config.rate < 1.0:
            box = damp_size(search.previous, box, self.config.rate)
        if self.config.aspect_rate < 1.0:
            box = damp_aspect(search.previous, box, self.config.aspect_rate)
        return box

    def constrain_box(self, box: list[float], search: Search) -> list[float]:
        if self.config.max_change is None:
            return box
        return bound_size(self._initial_box, box, self.config.max_change)


@dataclasses.dataclass(frozen=True)
class AppearanceConfig:
    """The first frame's target matched against each search crop (``appearance.AppearancePrior``), for
    targets the network's scores hardly tell from their surroundings."""

    # The window that picks the peak is multiplied by exp(weight * c), c in [-1, 1] the template's best
    # match in each score-map cell. The box is still the network's, read at the chosen cell; the score
    # stays the official peak's.
    weight: float
    # 0: crop and template are matched as they are. Otherwise both are smoothed with a Gaussian of this
    # sigma (search-crop pixels) first, so that night noise moves the match less than the target does.
    blur: float = 0.0
    # 0: the size is left to the network (and SizeUpdate). Otherwise the box is also scaled by 1/(1+step),
    # 1 or 1+step, whichever the template matches best at the box (a scale search as DSST's), for weights
    # whose size drifts on rigid targets.
    scale_step: float = 0.0
    # -1: the scale search always steps. Otherwise only where the template's best match at the box is at
    # least this correlation: where the target no longer looks like its first frame (turned, lit
    # otherwise), the match says little about its size.
    scale_min_match: float = -1.0
    # 0: the centre stays the network's. Otherwise, where the scale search steps, the box's centre also
    # moves this share of the way to where the template matched best, within 4 crop pixels of it: a
    # correlation tracker's fine localisation on top of the network's coarse one; below 1, a wrong match
    # moves the box less.
    centre_rate: float = 0.0
    # -1: the centre moves wherever the scale search steps. Otherwise only where the match is also at
    # least this: a wrong place costs more than a wrong size.
    centre_min_match: float = -1.0

    def __post_init__(self):
        if not 0.0 < self.weight < 50.0:
            raise ValueError(f"Appearance weight must be in (0, 50), got {self.weight} "
                             "(without the prior, leave the stage out)")
        if not 0.0 <= self.blur <= 10.0:
            raise ValueError(f"Appearance blur must be in [0, 10], got {self.blur}")
        if not 0.0 <= self.scale_step < 1.0:
            raise ValueError(f"Appearance scale_step must be in [0, 1), got {self.scale_step}")
        if not -1.0 <= self.scale_min_match <= 1.0:
            raise ValueError(f"Appearance scale_min_match must be in [-1, 1], got {self.scale_min_match}")
        if not 0.0 <= self.centre_rate <= 1.0:
            raise ValueError(f"Appearance centre_rate must be in [0, 1], got {self.centre_rate}")
        if not -1.0 <= self.centre_min_match <= 1.0:
            raise ValueError(f"Appearance centre_min_match must be in [-1, 1], got {self.centre_min_match}")
        if self.scale_step == 0.0 and (self.scale_min_match != -1.0 or self.centre_rate != 0.0):
            raise ValueError("Appearance scale_min_match and centre_rate act where the scale search steps: "
                             "they need scale_step > 0")
        if self.centre_rate == 0.0 and self.centre_min_match != -1.0:
            raise ValueError("Appearance centre_min_match gates the centre's move: it needs centre_rate > 0")

    def new_stage(self) -> Appearance:
        return Appearance(self)


class Appearance(Stage):
    def __init__(self, config: AppearanceConfig):
        self.config = config
        self._prior: AppearancePrior | None = None
        # This frame's crop as the prior matches it: made for the window, matched again for the box.
        self._levels: np.ndarray | None = None

    def start(self, image: np.ndarray, box: Sequence[float]) -> None:
        self._prior = AppearancePrior(image, box, self.config.blur)

    def adjust_window(self, window: torch.Tensor, search: Search) -> torch.Tensor:
        self._levels = self._prior.crop_levels(search.crop.patch)
        factor = search.crop.resize_factor
        box_size = (search.previous[2] * factor, search.previous[3] * factor)
        match = self._prior.cell_scores(self._levels, box_size, window.shape[-1])
        return window * torch.exp(self.config.weight * match)

    def adjust_box(self, box: list[float], search: Search) -> list[float]:
        """``box`` scaled about its centre by the step the template matches best, its centre moved
        towards where it matched."""
        config = self.config
        if config.scale_step == 0.0:
            return box
        step = 1.0 + config.scale_step
        crop, factor = search.crop, search.crop.resize_factor
        centre = ((box[0] + 0.5 * box[2] - crop.x1) * factor, (box[1] + 0.5 * box[3] - crop.y1) * factor)
        scale, match, matched = self._prior.best_scale(self._levels, centre, (box[2] * factor, box[3] * factor),
                                                       (1.0 / step, 1.0, step))
        if match < config.scale_min_match:
            return box
        rescaled = resize_about_centre(box, box[2] * scale, box[3] * scale)
        rate = config.centre_rate if match >= config.centre_min_match else 0.0
        rescaled[0] += rate * (matched[0] - centre[0]) / factor
        rescaled[1] += rate * (matched[1] - centre[1]) / factor
        return rescaled
