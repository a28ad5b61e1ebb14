"""Peer trackers behind the ``Tracker`` API (``initialize(image, box)``, ``track(image).box``, RGB in):
OpenCV's CSRT and KCF, and a static box. Used by the benchmark and the bundled model's evaluation."""
from __future__ import annotations

from typing import NamedTuple

import cv2

OPENCV_TRACKERS = {"csrt": cv2.TrackerCSRT_create, "kcf": cv2.TrackerKCF_create}


class BaselineResult(NamedTuple):
    box: tuple[float, float, float, float]   # x, y, w, h


class OpenCVTracker:
    """CSRT or KCF; a fresh OpenCV tracker per ``initialize`` (KCF asserts on a re-init with a new size).
    When OpenCV reports a failure the last box is kept."""

    def __init__(self, kind: str):
        if kind not in OPENCV_TRACKERS:
            raise ValueError(f"unknown OpenCV tracker {kind!r}; expected one of {sorted(OPENCV_TRACKERS)}")
        self.kind = kind
        self.box = None

    def initialize(self, image, box) -> None:
        self._tracker = OPENCV_TRACKERS[self.kind]()
        self.box = tuple(float(v) for v in box)
        self._tracker.init(cv2.cvtColor(image, cv2.COLOR_RGB2BGR), tuple(round(v) for v in box))

    def track(self, image) -> BaselineResult:
        ok, box = self._tracker.update(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        if ok:
            self.box = tuple(float(v) for v in box)
        return BaselineResult(self.box)


class StaticBox:
    """The first box, forever: the floor any tracker must beat."""

    def initialize(self, image, box) -> None:
        self.box = tuple(float(v) for v in box)

    def track(self, image) -> BaselineResult:
        return BaselineResult(self.box)
