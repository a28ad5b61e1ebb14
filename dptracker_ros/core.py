"""The node's tracking logic without ROS: frame slot, worker thread, ordered requests, ground-truth matching.

``TrackingCore`` owns every piece of state that the executor thread (callbacks)
and the worker thread share, behind one lock (``self._cond``). The executor
only stores: ``frame_received`` puts the newest frame in a one-frame slot (a
frame replaced before the worker took it counts as dropped, so latency stays
bounded when the camera is faster than the model) and in a ring of recent
frames bounded in count and bytes; ``request_initialize`` / ``request_stop``
append to one queue of requests that the worker applies in arrival order (a
stop sent right after an initialize ends that track; a full queue refuses at
once, as busy). Only the worker touches
the tracker, and runtime settings replaced by the executor take effect at the
next frame.

The ROS glue (``dptracker_ros.node``) passes in how to decode a message and an
``Outputs`` object that publishes; tests drive the core with a fake tracker.
"""
from __future__ import annotations

import collections
import dataclasses
import itertools
import math
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Protocol

from dptracker_core.tracker import ConfidenceConfig, TrackerInputError, TrackState

from .errors import InputError
from .levels import ERROR, OK, WARN
from .statistics import BoxError, GroundTruthMatcher, Prediction, TrackStatistics, box_error

INFO = OK     # a log line that is no problem
INPUT_ERROR_HOLD_S = 5.0        # health stays ERROR this long after a bad frame or a worker failure
LOG_REPEAT_S = 30.0             # the same error message is logged at most this often
TIME_BASE_JUMP_NS = 1_000_000_000   # stamps further back than this start a new time base (bag loop, restart)
IDLE_BOX = (0.0, 0.0, 0.0, 0.0)
REQUEST_QUEUE_DEPTH = 1000      # requests waiting for the worker; more are refused at once as busy


@dataclasses.dataclass(frozen=True)
class ReceivedFrame:
    stamp_ns: int
    msg: object          # the message as received; decoded by the worker only
    nbytes: int          # of the message's pixel data, for the ring's byte budget
    received_at: float   # time.monotonic() in the callback


@dataclasses.dataclass(frozen=True)
class Settings:
    """The runtime-settable parameters, replaced as a whole (never mutated) by the executor."""

    confidence: ConfidenceConfig
    cle_threshold: float
    publish_debug_image: bool


@dataclasses.dataclass(frozen=True)
class TrackOutput:
    track_id: int          # 0: no track (IDLE)
    state: TrackState
    box: tuple[float, float, float, float]
    score: float              # the network's peak score
    confidence: float = 0.0   # what the state follows (the tracker's TrackResult.confidence)
    searching: bool = False   # LOST, with re-detection searching the whole frame


@dataclasses.dataclass(frozen=True)
class InitAnswer:
    success: bool
    message: str
    track_id: int


Answer = Callable[[InitAnswer], None]


@dataclasses.dataclass(frozen=True)
class _Initialize:
    frame: ReceivedFrame
    box: tuple[float, float, float, float]
    note: str      # said in the answer, e.g. that the latest frame was used
    answer: Answer


@dataclasses.dataclass(frozen=True)
class _Stop:
    answer: Callable[[str], None]


@dataclasses.dataclass(frozen=True)
class Health:
    level: int
    message: str
    values: dict


class Outputs(Protocol):
    """What the core hands to ROS; called on the worker thread (errors also on the caller's)."""

    def publish_track(self, frame: ReceivedFrame, image, color: str, output: TrackOutput,
                      settings: Settings) -> None: ...

    def publish_error(self, prediction: Prediction, error: BoxError) -> None: ...

    def now_ns(self) -> int: ...

    def log(self, level: int, message: str) -> None: ...


class TrackingCore:
    """Runs ``tracker`` (a dptracker_core Tracker or anything with its initialize/track/set_confidence, colour given
    per call)."""

    def __init__(self, tracker, outputs: Outputs, decode: Callable[[object], object], settings: Settings,
                 frame_buffer_size: int = 30, frame_buffer_bytes: int = 256 << 20,
                 request_queue_depth: int = REQUEST_QUEUE_DEPTH):
        self.tracker = tracker
        self.stats = TrackStatistics()
        self.matcher = GroundTruthMatcher()
        self._outputs = outputs
        self._decode = decode
        self._buffer_size = frame_buffer_size
        self._buffer_bytes = frame_buffer_bytes
        self._request_queue_depth = request_queue_depth
        self._cond = threading.Condition()
        # Everything below is guarded by self._cond.
        self._settings = settings
        self._recent: collections.deque[ReceivedFrame] = collections.deque()
        self._recent_bytes = 0
        self._waiting_frame: ReceivedFrame | None = None
        self._requests: collections.deque[_Initialize | _Stop] = collections.deque()
        self._stopping = False
        self._track_id = 0            # of the running track; 0: none
        self._last_track_id = 0
        self._last_state = TrackState.IDLE
        self._searching = False                  # the last frame's: LOST with re-detection searching
        self._lost_since = 0.0                   # monotonic time the track last turned LOST
        self._last_reacquired: tuple[float, str] | None = None   # when, and the message
        self._last_error: tuple[float, str] | None = None
        self._logged_at: dict[str, float] = {}
        self._counters = collections.Counter()   # time_base_resets, frames_out_of_order, worker_errors, ...
        self._worker = threading.Thread(target=self._work, name="dptracker-worker", daemon=True)
        self._last_processed_stamp = -1       # worker only
        # A backend exported in the background wakes the worker, which adopts it even without frames.
        self._backend_ready = False
        self._path_error: str | None = None   # why the prepared inference path was not adopted
        if (prepared := getattr(tracker, "prepared", None)) is not None:
            prepared.add_done_callback(self._wake_for_backend)

    # lifetime ---------------------------------------------------------------------

    def start(self) -> None:
        self._worker.start()

    def restart_worker_if_dead(self) -> bool:
        """Start a new worker when the last one ended unexpectedly (a BaseException); True when it did."""
        with self._cond:
            if self._stopping or self._worker.ident is None or self._worker.is_alive():
                return False
            reason = "the worker thread had died and was restarted; track ended"
            self._track_id = 0
            self._counters["worker_restarts"] += 1
            self._last_error = (time.monotonic(), reason)
            self._worker = threading.Thread(target=self._work, name="dptracker-worker", daemon=True)
            self._worker.start()
        self._log(ERROR, reason)
        return True

    def close(self) -> None:
        """Stop the worker after the item in hand; pending requests are answered as refused."""
        self.reset("the tracker is shutting down")
        with self._cond:
            self._stopping = True
            self._cond.notify()
        if self._worker.is_alive():
            self._worker.join()
        self.tracker.cancel_prepared_backend()

    def reset(self, reason: str) -> None:
        """End the stream: forget frames, refuse pending requests with ``reason``, end the track."""
        with self._cond:
            pending, self._requests = list(self._requests), collections.deque()
            self._recent.clear()
            self._recent_bytes = 0
            self._waiting_frame = None
            self._requests.append(_Stop(lambda _message: None))
            self._cond.notify()
        for request in pending:
            if isinstance(request, _Initialize):
                request.answer(InitAnswer(False, f"not started: {reason}", 0))
            else:
                request.answer(f"stopped: {reason}")

    # executor side: store and wake ----------------------------------------------

    def _wake_for_backend(self) -> None:
        with self._cond:
            self._backend_ready = True
            self._cond.notify()

    def update_settings(self, settings: Settings) -> None:
        with self._cond:
            self._settings = settings

    def frame_received(self, frame: ReceivedFrame) -> None:
        with self._cond:
            self._recent.append(frame)
            self._recent_bytes += frame.nbytes
            # Bounded in count and bytes; the newest frame always stays.
            while len(self._recent) > 1 and (len(self._recent) > self._buffer_size
                                             or self._recent_bytes > self._buffer_bytes):
                self._recent_bytes -= self._recent.popleft().nbytes
            replaced_unprocessed = self._waiting_frame is not None
            self._waiting_frame = frame
            self._cond.notify()
        self.stats.frame_received(replaced_unprocessed)

    def request_initialize(self, stamp_ns: int, box: Sequence[float], answer: Answer, topic: str) -> None:
        """Queue a new track on ``box`` of the frame stamped ``stamp_ns`` (0 or unknown: the latest)."""
        with self._cond:
            if not self._recent:
                refused = InitAnswer(False, f"no image received yet on {topic}: initialize needs a frame to "
                                            "take the target from", 0)
            else:
                frame = next((f for f in reversed(self._recent) if f.stamp_ns == stamp_ns), None)
                note = ""
                if frame is None:
                    frame = self._recent[-1]
                    if stamp_ns:
                        note = (f"; no frame with stamp {stamp_ns} ns in the last {len(self._recent)} frames, "
                                f"used the latest ({frame.stamp_ns} ns)")
                busy = self._enqueue(_Initialize(frame, tuple(float(v) for v in box), note, answer))
                refused = InitAnswer(False, busy, 0) if busy else None
        if refused is not None:
            answer(refused)

    def request_stop(self, answer: Callable[[str], None]) -> str | None:
        """Queue the end of the track; ``answer`` gets what was stopped once the worker applied it.
        Returns instead why it was refused (the queue is full), unanswered."""
        with self._cond:
            return self._enqueue(_Stop(answer))

    def _enqueue(self, request: _Initialize | _Stop) -> str | None:
        """``request`` queued for the worker, or (the queue full) why not; the lock held."""
        if len(self._requests) >= self._request_queue_depth:
            return (f"busy: {len(self._requests)} requests are waiting for the tracker (the most it queues); "
                    "try again later")
        self._requests.append(request)
        self._cond.notify()
        return None

    def ground_truth_received(self, stamp_ns: int, box: Sequence[float]) -> None:
        if not all(math.isfinite(v) for v in box):   # a NaN would poison the track's CLE mean for good
            self._count("ground_truth_ignored")
            self._log(WARN, f"ignoring ground truth with a non-finite box {tuple(box)}")
            return
        if box[2] <= 0 or box[3] <= 0:   # target absent in this frame: nothing to compare
            return
        match = self.matcher.add_ground_truth(stamp_ns, tuple(box))
        if match is not None:
            self._measured(*match)

    def inference_path(self):
        """The tracker's inference path now (it changes once the background export is adopted)."""
        return self.tracker.path

    def next_inference_path(self):
        """The path being exported in the background, to be adopted once ready; None when there is none."""
        prepared = getattr(self.tracker, "prepared", None)
        return prepared.path if prepared is not None else None

    def health(self) -> Health:
        """Level, message and key values for /diagnostics."""
        summary = self.stats.summary()
        with self._cond:
            track_id, last_state, last_error = self._track_id, self._last_state, self._last_error
            searching, reacquired = self._searching and track_id, self._last_reacquired
            counters = dict(self._counters)
        state = last_state if track_id else TrackState.IDLE
        level, messages = OK, [state.name.lower() + (", searching the whole frame" if searching else "")]
        if state == TrackState.TRACKING and reacquired and time.monotonic() - reacquired[0] < INPUT_ERROR_HOLD_S:
            messages.append(reacquired[1])
        if last_error and time.monotonic() - last_error[0] < INPUT_ERROR_HOLD_S:
            level = ERROR
            messages.append(last_error[1])
        elif state == TrackState.LOST:
            level = WARN
        if self._path_error is not None:
            level = max(level, WARN)
            messages.append(self._path_error)
        values = {"state": state.name, "track_id": track_id, "searching": bool(searching), **summary,
                  **{name: counters.get(name, 0) for name in
                     ("reacquisitions", "frames_out_of_order", "time_base_resets", "ground_truth_ignored",
                      "worker_errors", "worker_restarts")}}
        if last_error:
            values["last_error"] = last_error[1]
        return Health(level, "; ".join(messages), values)

    # worker thread ----------------------------------------------------------------

    def _work(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopping or self._requests or self._waiting_frame
                                    or self._backend_ready)
                if self._stopping:
                    return
                self._backend_ready = False
                request, frame, superseded = None, None, False
                if self._requests:
                    request = self._requests.popleft()
                    # An initialize followed by another before any stop would only be replaced by it.
                    superseded = isinstance(request, _Initialize) and any(
                        isinstance(r, _Initialize)
                        for r in itertools.takewhile(lambda r: not isinstance(r, _Stop), self._requests))
                elif self._waiting_frame is not None:
                    frame, self._waiting_frame = self._waiting_frame, None
            if superseded:
                request.answer(InitAnswer(False, "superseded by a newer initialize request", 0))
                continue
            self._adopt_prepared_backend()
            if request is None and frame is None:   # woken for the backend only
                continue
            try:
                if isinstance(request, _Initialize):
                    self._initialize(request)
                elif isinstance(request, _Stop):
                    self._stop(request)
                else:
                    self._process(frame)
            except Exception as error:  # noqa: BLE001 -- a bug or a backend failure: say so, end the track, keep serving
                self._worker_failed(error, request)

    def _adopt_prepared_backend(self) -> None:
        """Between two items: the backend exported in the background, once ready (the track goes on)."""
        previous = self.tracker.path
        try:
            path = self.tracker.switch_to_prepared_backend()
        except Exception as error:  # noqa: BLE001 -- any export failure: keep tracking on the current path
            self.tracker.path = dataclasses.replace(previous, reason=f"the export failed: {error}")
            self._path_error = f"inference path stays {previous}: the export failed: {error}"
            self._log(ERROR, self._path_error)
            return
        if path is not None:
            self._log(INFO, f"inference path switched from {previous} to {path} between frames: {path.reason}")

    def _worker_failed(self, error: Exception, request) -> None:
        reason = f"worker error, track ended: {type(error).__name__}: {error}"
        with self._cond:
            self._track_id = 0
            self._counters["worker_errors"] += 1
            self._last_error = (time.monotonic(), reason)
        self._log_once(ERROR, reason, "".join(traceback.format_exception(error)).rstrip())
        if isinstance(request, _Initialize):
            request.answer(InitAnswer(False, reason, 0))
        elif isinstance(request, _Stop):
            request.answer("no track was running")

    def _convert(self, frame: ReceivedFrame):
        """The frame decoded, or None after reporting why it cannot be used."""
        try:
            return self._decode(frame.msg)
        except InputError as error:
            self._report_error(f"input error: {error}")
            return None

    def _apply_settings(self) -> Settings:
        with self._cond:
            settings = self._settings
        self.tracker.set_confidence(settings.confidence)
        return settings

    def _stop(self, request: _Stop) -> None:
        with self._cond:
            stopped, self._track_id = self._track_id, 0
        request.answer(f"track {stopped} ended" if stopped else "no track was running")

    def _initialize(self, request: _Initialize) -> None:
        settings = self._apply_settings()
        converted = self._convert(request.frame)
        if converted is None:
            request.answer(InitAnswer(False, f"frame {request.frame.stamp_ns} ns is unusable: "
                                             f"{self._last_error[1]}", 0))
            return
        height, width = converted.image.shape[:2]
        box_w, box_h = request.box[2], request.box[3]
        if box_w > width or box_h > height:   # the crops scale with the box: bound them by the image
            request.answer(InitAnswer(False, f"box refused: {box_w:g}x{box_h:g} is larger than the "
                                             f"{width}x{height} image", 0))
            return
        try:
            self.tracker.initialize(converted.image, request.box, color=converted.color)
        except TrackerInputError as error:
            request.answer(InitAnswer(False, f"box refused: {error}", 0))
            return
        with self._cond:
            self._last_track_id += 1
            self._track_id = track_id = self._last_track_id
            self._last_state = TrackState.TRACKING
            # The init frame itself gets its Track (the given box) unless it was published already.
            publish_init_frame = self._waiting_frame is request.frame
            if publish_init_frame:
                self._waiting_frame = None
        self.stats.start_track()
        request.answer(InitAnswer(True, f"tracking target {track_id} from frame {request.frame.stamp_ns} ns"
                                        f"{request.note}", track_id))
        if publish_init_frame:
            self._publish(request.frame, converted, TrackOutput(track_id, TrackState.TRACKING, request.box, 1.0, 1.0),
                          settings, None, None)

    def _new_in_time(self, stamp_ns: int) -> bool:
        """False for a copy of the last processed frame (raw and compressed) or a slightly late frame."""
        last = self._last_processed_stamp
        if not stamp_ns or stamp_ns > last:
            return True
        if stamp_ns == last:
            return False
        if last - stamp_ns <= TIME_BASE_JUMP_NS:
            self._count("frames_out_of_order")
            return False
        self._count("time_base_resets")
        self._log_once(WARN, "image stamps went back", f"image stamps went back {(last - stamp_ns) * 1e-9:.3f} s "
                       f"(from {last} to {stamp_ns} ns): starting a new time base (bag loop or camera restart)")
        return True

    def _process(self, frame: ReceivedFrame) -> None:
        if not self._new_in_time(frame.stamp_ns):
            return
        waited_s = time.monotonic() - frame.received_at   # for the worker, busy with the previous frame
        settings = self._apply_settings()
        decode_started = time.perf_counter()
        converted = self._convert(frame)
        decode_s = time.perf_counter() - decode_started
        if converted is None:
            self.stats.frame_rejected()
            return
        with self._cond:
            track_id = self._track_id
        if not track_id:
            self._publish(frame, converted, TrackOutput(0, TrackState.IDLE, IDLE_BOX, 0.0), settings, None,
                          waited_s)
            return
        started = time.perf_counter()
        try:
            result = self.tracker.track(converted.image, color=converted.color)
        except TrackerInputError as error:   # the tracker checks before it changes: one bad frame is skipped
            self._report_error(f"input error: frame refused, track {track_id} goes on: {error}")
            self.stats.frame_rejected()
            return
        inference_s = time.perf_counter() - started
        found_again = None
        with self._cond:
            if self._last_state == TrackState.LOST and result.state == TrackState.TRACKING:
                found_again = self._reacquired(track_id)
            elif self._last_state != TrackState.LOST and result.state == TrackState.LOST:
                self._lost_since = time.monotonic()
            self._last_state, self._searching = result.state, bool(getattr(result, "searching", False))
        if found_again is not None:
            self._log(INFO, found_again)
        stages = {"decode": decode_s}
        if (timing := getattr(self.tracker, "timing", None)) is not None:
            stages.update(crop=timing.crop_s, network=timing.network_s, box=timing.box_s)
        self._publish(frame, converted, TrackOutput(track_id, result.state, tuple(result.box), result.score,
                                                    getattr(result, "confidence", result.score), self._searching),
                      settings, inference_s, waited_s, stages)

    def _reacquired(self, track_id: int) -> str:
        """A LOST track is TRACKING again (under self._cond): counted, kept for the health; the message."""
        now = time.monotonic()
        self._counters["reacquisitions"] += 1
        self._last_reacquired = (now, f"target {track_id} found again after {now - self._lost_since:.1f} s lost")
        return self._last_reacquired[1]

    def _publish(self, frame: ReceivedFrame, converted, output: TrackOutput, settings: Settings,
                 inference_s: float | None, waited_s: float | None, stages: dict[str, float] | None = None) -> None:
        publish_started = time.perf_counter()
        self._outputs.publish_track(frame, converted.image, converted.color, output, settings)
        if stages is not None:
            stages["publish"] = time.perf_counter() - publish_started   # the Track, debug image, bag
        self._last_processed_stamp = frame.stamp_ns
        self.stats.frame_processed((self._outputs.now_ns() - frame.stamp_ns) * 1e-9, inference_s,
                                   output.score if output.track_id else None, waited_s, stages)
        if output.track_id:
            match = self.matcher.add_prediction(frame.stamp_ns,
                                                Prediction(output.track_id, output.box, frame.msg.header))
            if match is not None:
                self._measured(*match)

    def _measured(self, prediction: Prediction, ground_truth) -> None:
        with self._cond:
            cle_threshold = self._settings.cle_threshold
            current = prediction.track_id == self._track_id
        error = box_error(prediction.box, ground_truth, cle_threshold)
        if current:
            self.stats.error_measured(error)
        self._outputs.publish_error(prediction, error)

    # errors -------------------------------------------------------------------------

    def _log_once(self, level: int, key: str, message: str) -> None:
        """Logs ``message``, but one with the same ``key`` at most once per LOG_REPEAT_S."""
        now = time.monotonic()
        with self._cond:
            if now - self._logged_at.get(key, -LOG_REPEAT_S) < LOG_REPEAT_S:
                return
            self._logged_at[key] = now
        self._outputs.log(level, message)

    def _log(self, level: int, message: str) -> None:
        self._log_once(level, message, message)

    def _count(self, name: str) -> None:
        with self._cond:
            self._counters[name] += 1

    def _report_error(self, message: str) -> None:
        """``message`` into the health for INPUT_ERROR_HOLD_S, and into the log."""
        with self._cond:
            self._last_error = (time.monotonic(), message)
        self._log(ERROR, message)
