"""Per-track statistics and ground-truth matching of the node, free of ROS so they test without DDS."""
from __future__ import annotations

import collections
import threading
import time
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from dptracker_core.geometry import cle, overlap_ratio

Box = Sequence[float]   # x, y, w, h in pixels


class BoxError(NamedTuple):
    cle: float      # distance between box centres, px
    iou: float
    success: bool   # cle <= threshold


def box_error(predicted: Box, ground_truth: Box, cle_threshold: float) -> BoxError:
    """One frame's CLE and IoU, the numbers the evaluation toolkit computes (``dptracker_core.geometry``)."""
    distance = float(cle(predicted, ground_truth)[0])
    return BoxError(distance, float(overlap_ratio(ground_truth, predicted)[0]), distance <= cle_threshold)


def percentile_ms(samples, q: float) -> float:
    return float(np.percentile(samples, q) * 1e3) if len(samples) else float("nan")


class TrackStatistics:
    """Counters since start, timing over a sliding window, and CLE of the current track. Thread-safe."""

    def __init__(self, window: int = 300, clock=time.monotonic):
        self._clock = clock
        self._lock = threading.Lock()
        self.frames_received = 0
        self.frames_processed = 0
        self.frames_dropped = 0
        self.frames_rejected = 0
        self._processed_at = collections.deque(maxlen=window)
        self._latency = collections.deque(maxlen=window)
        self._inference = collections.deque(maxlen=window)
        self._queue_wait = collections.deque(maxlen=window)
        self._ros_overhead = collections.deque(maxlen=window)
        self._stages = collections.defaultdict(lambda: collections.deque(maxlen=window))
        self.score = float("nan")
        self._cle: list[float] = []
        self._successes = 0

    def frame_received(self, replaced_unprocessed: bool) -> None:
        with self._lock:
            self.frames_received += 1
            self.frames_dropped += replaced_unprocessed

    def frame_rejected(self) -> None:
        with self._lock:
            self.frames_rejected += 1

    def frame_processed(self, latency_s: float, inference_s: float | None, score: float | None,
                        waited_s: float | None = None, stages: dict[str, float] | None = None) -> None:
        """One published frame: ``latency_s`` from image stamp to publish, ``inference_s`` in the tracker,
        ``waited_s`` for the busy worker. ``inference_s``/``score`` are None without a track; the
        rest of the latency is the ROS layer's share (transport, conversion, publishing).
        ``stages``: seconds per step of the frame (decode, crop, network, box, publish)."""
        with self._lock:
            for stage, seconds in (stages or {}).items():
                self._stages[stage].append(seconds)
            self.frames_processed += 1
            self._processed_at.append(self._clock())
            self._latency.append(latency_s)
            if inference_s is not None:
                self._inference.append(inference_s)
            if waited_s is not None:
                self._queue_wait.append(waited_s)
                self._ros_overhead.append(latency_s - waited_s - (inference_s or 0.0))
            self.score = float("nan") if score is None else score

    def start_track(self) -> None:
        with self._lock:
            self._cle.clear()
            self._successes = 0

    def error_measured(self, error: BoxError) -> None:
        with self._lock:
            self._cle.append(error.cle)
            self._successes += error.success

    def fps(self) -> float:
        """Processed frames per second over the window (0 when the last frame is older than 2 s)."""
        with self._lock:
            stamps = list(self._processed_at)
        if len(stamps) < 2 or self._clock() - stamps[-1] > 2.0:
            return 0.0
        return (len(stamps) - 1) / max(stamps[-1] - stamps[0], 1e-9)

    def summary(self) -> dict[str, float | int]:
        fps = self.fps()
        with self._lock:
            return {
                "fps": fps,
                "latency_median_ms": percentile_ms(self._latency, 50),
                "latency_p95_ms": percentile_ms(self._latency, 95),
                "inference_median_ms": percentile_ms(self._inference, 50),
                "queue_wait_median_ms": percentile_ms(self._queue_wait, 50),
                "ros_overhead_median_ms": percentile_ms(self._ros_overhead, 50),
                "ros_overhead_p95_ms": percentile_ms(self._ros_overhead, 95),
                **{f"{stage}_median_ms": percentile_ms(seconds, 50) for stage, seconds in self._stages.items()},
                "frames_received": self.frames_received,
                "frames_processed": self.frames_processed,
                "frames_dropped": self.frames_dropped,
                "frames_rejected": self.frames_rejected,
                "score": self.score,
                "frames_with_ground_truth": len(self._cle),
                "cle_mean_px": float(np.mean(self._cle)) if self._cle else float("nan"),
                "success_rate": self._successes / len(self._cle) if self._cle else float("nan"),
            }


class Prediction(NamedTuple):
    track_id: int
    box: tuple[float, float, float, float]
    header: object   # std_msgs/Header of the frame


class GroundTruthMatcher:
    """Pairs predictions and ground-truth boxes that carry the same stamp, whichever arrives first.

    Both sides wait in bounded buffers (oldest evicted), so unmatched stamps cannot pile up.
    """

    def __init__(self, capacity: int = 300):
        self._capacity = capacity
        self._lock = threading.Lock()
        self._ground_truth: collections.OrderedDict[int, tuple] = collections.OrderedDict()
        self._predictions: collections.OrderedDict[int, Prediction] = collections.OrderedDict()

    def _store(self, buffer: collections.OrderedDict, stamp_ns: int, value) -> None:
        buffer[stamp_ns] = value
        while len(buffer) > self._capacity:
            buffer.popitem(last=False)

    def add_ground_truth(self, stamp_ns: int, box: Box) -> tuple[Prediction, tuple] | None:
        with self._lock:
            prediction = self._predictions.pop(stamp_ns, None)
            if prediction is None:
                self._store(self._ground_truth, stamp_ns, tuple(box))
                return None
            return prediction, tuple(box)

    def add_prediction(self, stamp_ns: int, prediction: Prediction) -> tuple[Prediction, tuple] | None:
        with self._lock:
            ground_truth = self._ground_truth.pop(stamp_ns, None)
            if ground_truth is None:
                self._store(self._predictions, stamp_ns, prediction)
                return None
            return prediction, ground_truth
