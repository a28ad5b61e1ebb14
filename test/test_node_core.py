"""dptracker_ros.core driven in-process with a fake tracker: no DDS, no network, every thread real."""
import dataclasses
import math
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from dptracker_core.tracker import ConfidenceConfig, TrackerInputError, TrackState
from dptracker_ros import core

FRAME = np.zeros((48, 64, 3), np.uint8)


class FakeTracker:
    """Boxes move by one pixel per frame; ``gate`` (when set) holds track() until released."""

    def __init__(self):
        self.confidence = ConfidenceConfig()
        self.box = None
        self.gate: threading.Event | None = None
        self.started = threading.Event()
        self.fail_with: Exception | None = None
        self.confidences_seen = []
        self.path = "fake"

    def switch_to_prepared_backend(self):
        return None

    def set_confidence(self, confidence):
        self.confidence = confidence

    def cancel_prepared_backend(self):
        self.prepared = None

    def initialize(self, image, box, color=None):
        if not all(math.isfinite(v) for v in box):
            raise TrackerInputError("non-finite box")
        self.box = list(box)

    def track(self, image, color=None):
        self.confidences_seen.append(self.confidence)
        self.started.set()
        if self.gate is not None:
            self.gate.wait(10)
        if self.fail_with is not None:
            raise self.fail_with
        self.box[0] += 1
        return SimpleNamespace(box=tuple(self.box), score=0.9, state=TrackState.TRACKING)


class Recorder:
    """core.Outputs that keeps what the core published."""

    def __init__(self):
        self.tracks, self.errors, self.logs = [], [], []
        self.published = threading.Condition()

    def publish_track(self, frame, image, color, output, settings):
        with self.published:
            self.tracks.append((frame.stamp_ns, output))
            self.published.notify_all()

    def publish_error(self, prediction, error):
        self.errors.append((prediction, error))

    def now_ns(self):
        return time.time_ns()

    def log(self, level, message):
        self.logs.append((level, message))

    def wait_tracks(self, count, timeout=10.0):
        with self.published:
            assert self.published.wait_for(lambda: len(self.tracks) >= count, timeout), self.tracks
        return self.tracks


SETTINGS = core.Settings(ConfidenceConfig(), cle_threshold=20.0, publish_debug_image=False)


def make_core(tracker, outputs, **kwargs):
    def decode(msg):
        if msg.data == "bad":
            raise core.InputError("undecodable test frame")
        return SimpleNamespace(image=FRAME, color="bgr")
    return core.TrackingCore(tracker, outputs, decode, SETTINGS, **kwargs)


@pytest.fixture
def running():
    tracker, outputs = FakeTracker(), Recorder()
    tracking = make_core(tracker, outputs, frame_buffer_size=5, frame_buffer_bytes=1000)
    tracking.start()
    yield tracking, tracker, outputs
    tracking.close()


def frame(stamp_ns, msg="frame", nbytes=100):
    return core.ReceivedFrame(stamp_ns, SimpleNamespace(header=f"header {stamp_ns}", data=msg), nbytes,
                              time.monotonic())


class Answers:
    def __init__(self):
        self.values = []
        self.done = threading.Condition()

    def __call__(self, value):
        with self.done:
            self.values.append(value)
            self.done.notify_all()

    def wait(self, count=1, timeout=10.0):
        with self.done:
            assert self.done.wait_for(lambda: len(self.values) >= count, timeout), self.values
        return self.values


def start_track(tracking, answers, stamp=1):
    """A track on (10, 10, 5, 5) of a new frame ``stamp``, once the worker has started it."""
    tracking.frame_received(frame(stamp))
    tracking.request_initialize(stamp, (10, 10, 5, 5), answers, "/image")
    assert answers.wait()[-1].success


def hold_worker_in_track(tracking, tracker, answers):
    """Track 1 starts on frame 1; then the worker is held inside track() of frame 2 until ``tracker.gate``."""
    start_track(tracking, answers)
    tracker.gate = threading.Event()
    tracking.frame_received(frame(2))
    assert tracker.started.wait(5)


def test_frames_arriving_while_the_worker_is_busy_replace_the_waiting_one(running):
    tracking, tracker, outputs = running
    hold_worker_in_track(tracking, tracker, Answers())
    for stamp in (3, 4, 5):                 # each replaces the waiting one: 3 and 4 dropped
        tracking.frame_received(frame(stamp))
    tracker.gate.set()
    tracks = outputs.wait_tracks(3)
    time.sleep(0.2)
    assert [stamp for stamp, _ in outputs.tracks] == [1, 2, 5]
    summary = tracking.stats.summary()
    assert (summary["frames_received"], summary["frames_dropped"], summary["frames_processed"]) == (5, 2, 3)
    assert tracks[0][1].box == (10, 10, 5, 5) and tracks[0][1].track_id == 1   # the init frame's own Track


def test_a_newer_initialize_supersedes_a_waiting_one_and_a_stop_after_an_initialize_ends_it(running):
    tracking, tracker, outputs = running
    hold_worker_in_track(tracking, tracker, Answers())
    superseded, newer, stop, last = Answers(), Answers(), Answers(), Answers()
    tracking.request_initialize(1, (10, 10, 5, 5), superseded, "/image")
    tracking.request_initialize(1, (20, 20, 5, 5), newer, "/image")
    tracking.request_stop(stop)
    tracking.request_initialize(1, (30, 30, 5, 5), last, "/image")
    tracker.gate.set()
    assert superseded.wait()[0] == core.InitAnswer(False, "superseded by a newer initialize request", 0)
    assert newer.wait()[0].success and newer.values[0].track_id == 2
    assert stop.wait() == ["track 2 ended"]     # applied after the initialize sent before it
    assert last.wait()[0].track_id == 3          # a stop between two initializes: both apply
    tracking.request_stop(stop)
    assert stop.wait(2)[1] == "track 3 ended"
    tracking.frame_received(frame(3))
    assert outputs.wait_tracks(3)[-1] == (3, core.TrackOutput(0, TrackState.IDLE, core.IDLE_BOX, 0.0))


def test_initialize_matches_the_stamp_and_falls_back_to_the_latest_frame(running):
    tracking, _tracker, outputs = running
    answers = Answers()
    tracking.request_initialize(7, (1, 1, 5, 5), answers, "/cam/image")
    assert not answers.wait()[0].success and "no image received yet on /cam/image" in answers.values[0].message
    for stamp in (10, 20, 30):
        tracking.frame_received(frame(stamp))
    outputs.wait_tracks(1)
    tracking.request_initialize(20, (1, 1, 5, 5), answers, "/cam/image")
    assert answers.wait(2)[1].message == "tracking target 1 from frame 20 ns"
    tracking.request_initialize(25, (1, 1, 5, 5), answers, "/cam/image")
    assert answers.wait(3)[2].message.endswith("no frame with stamp 25 ns in the last 3 frames, used the latest "
                                               "(30 ns)")
    tracking.request_initialize(0, (1, 1, 5, 5), answers, "/cam/image")   # no stamp: the latest, no note
    assert answers.wait(4)[3].message == "tracking target 3 from frame 30 ns"


def test_the_frame_ring_is_bounded_in_count_and_bytes(running):
    tracking, _tracker, _outputs = running          # 5 frames, 1000 bytes
    for stamp in range(1, 9):
        tracking.frame_received(frame(stamp, nbytes=100))
    answers = Answers()
    tracking.request_initialize(3, (1, 1, 5, 5), answers, "/image")   # evicted: only 4..8 kept
    assert "in the last 5 frames" in answers.wait()[0].message
    tracking.frame_received(frame(9, nbytes=600))   # 600 + 100 + 100 + ... > 1000: older ones go
    tracking.frame_received(frame(10, nbytes=5000))   # larger than the budget alone: kept, as the newest
    tracking.request_initialize(9, (1, 1, 5, 5), answers, "/image")
    assert "no frame with stamp 9 ns in the last 1 frames, used the latest (10 ns)" in answers.wait(2)[1].message


def test_ground_truth_pairs_by_stamp_and_non_finite_boxes_are_ignored(running):
    tracking, _tracker, outputs = running
    start_track(tracking, Answers())
    tracking.ground_truth_received(2, (11, 10, 5, 5))     # before its frame
    tracking.ground_truth_received(3, (math.nan, 10, 5, 5))
    tracking.frame_received(frame(2))
    outputs.wait_tracks(2)
    tracking.frame_received(frame(3))
    outputs.wait_tracks(3)
    tracking.ground_truth_received(3, (15, 14, 5, 5))     # after its frame (prediction x 12)
    assert [round(error.cle, 6) for _, error in outputs.errors] == [0.0, 5.0]
    health = tracking.health()
    assert health.values["cle_mean_px"] == pytest.approx(2.5)
    assert health.values["ground_truth_ignored"] == 1
    assert any("non-finite" in message for _, message in outputs.logs)


def test_stamps_going_back_start_a_new_time_base_logged_once(running):
    tracking, _tracker, outputs = running
    second = 1_000_000_000
    for stamp in (100 * second, 100 * second, 100 * second - 1000, 40 * second, 41 * second, 10 * second):
        tracking.frame_received(frame(stamp))
        time.sleep(0.05)
    outputs.wait_tracks(4)
    time.sleep(0.2)
    # The copy and the slightly late frame are skipped; each jump back starts over.
    assert [stamp // second for stamp, _ in outputs.tracks] == [100, 40, 41, 10]
    health = tracking.health()
    assert (health.values["time_base_resets"], health.values["frames_out_of_order"]) == (2, 1)
    assert sum("image stamps went back" in message for _, message in outputs.logs) == 1


def test_runtime_settings_take_effect_at_the_next_frame(running):
    tracking, tracker, outputs = running
    start_track(tracking, Answers())
    stricter = ConfidenceConfig(lost_score=0.5, found_score=0.6)
    tracking.update_settings(dataclasses.replace(SETTINGS, confidence=stricter))
    tracking.frame_received(frame(2))
    outputs.wait_tracks(2)
    assert tracker.confidences_seen == [stricter]


def test_bad_input_is_reported_and_a_failing_tracker_ends_the_track_not_the_worker(running):
    tracking, tracker, outputs = running
    tracking.frame_received(frame(1, msg="bad"))
    deadline = time.monotonic() + 5
    while tracking.stats.summary()["frames_rejected"] < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    health = tracking.health()
    assert health.level == core.ERROR and "undecodable test frame" in health.message

    start_track(tracking, Answers(), stamp=2)
    tracker.fail_with = RuntimeError("backend lost its device")
    tracking.frame_received(frame(3))
    deadline = time.monotonic() + 5
    # The counter is raised before the traceback is logged: wait for both (a busy machine came between them).
    while (tracking.health().values["worker_errors"] < 1
           or not any("Traceback" in message for level, message in outputs.logs if level == core.ERROR)) \
            and time.monotonic() < deadline:
        time.sleep(0.01)
    health = tracking.health()
    assert health.level == core.ERROR and "worker error, track ended: RuntimeError: backend lost" in health.message
    assert health.values["track_id"] == 0
    assert any("Traceback" in message for level, message in outputs.logs if level == core.ERROR)
    tracker.fail_with = None
    tracking.frame_received(frame(4))                          # the worker still serves
    assert outputs.wait_tracks(2)[-1] == (4, core.TrackOutput(0, TrackState.IDLE, core.IDLE_BOX, 0.0))


def test_a_frame_the_tracker_refuses_is_skipped_and_the_track_goes_on(running):
    tracking, tracker, outputs = running
    answers = Answers()
    start_track(tracking, answers, stamp=1)
    track_id = answers.values[-1].track_id
    outputs.wait_tracks(1)
    tracker.fail_with = TrackerInputError("frame size changed from 64x48 to 1x1; call initialize() again")
    tracking.frame_received(frame(2))
    deadline = time.monotonic() + 5
    while tracking.stats.summary()["frames_rejected"] < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    health = tracking.health()
    assert health.level == core.ERROR, health
    assert f"frame refused, track {track_id} goes on: frame size changed from 64x48 to 1x1" in health.message
    assert health.values["track_id"] == track_id
    tracker.fail_with = None
    tracking.frame_received(frame(3))
    stamp, output = outputs.wait_tracks(2)[-1]
    assert (stamp, output.track_id, output.state) == (3, track_id, TrackState.TRACKING)
    assert 2 not in [stamp for stamp, _output in outputs.tracks]


def test_requests_beyond_the_queue_depth_are_refused_at_once_as_busy():
    tracker, outputs = FakeTracker(), Recorder()
    tracking = make_core(tracker, outputs, request_queue_depth=2)
    tracking.start()
    try:
        start_track(tracking, Answers(), stamp=1)
        tracker.gate = threading.Event()
        tracking.frame_received(frame(2))
        assert tracker.started.wait(5)   # the worker is held in track()
        stops = Answers()
        assert tracking.request_stop(stops) is None and tracking.request_stop(stops) is None
        busy = tracking.request_stop(stops)
        assert busy.startswith("busy: 2 requests are waiting"), busy
        refused = Answers()
        tracking.request_initialize(2, (10, 10, 5, 5), refused, "/image")
        assert [(a.success, a.message) for a in refused.values] == [(False, busy)]
        tracker.gate.set()
        assert stops.wait(2) == ["track 1 ended", "no track was running"]
    finally:
        tracker.gate.set()
        tracking.close()


def test_boxes_larger_than_the_image_are_refused(running):
    tracking, _tracker, _outputs = running
    tracking.frame_received(frame(1))
    answers = Answers()
    tracking.request_initialize(1, (0, 0, 1e6, 1e6), answers, "/image")
    tracking.request_stop(lambda _: None)   # keeps the two initializes apart: no superseding
    tracking.request_initialize(1, (0, 0, 64, 48), answers, "/image")
    refused, accepted = answers.wait(2)
    assert not refused.success and "1e+06x1e+06 is larger than the 64x48 image" in refused.message
    assert accepted.success


def test_reset_refuses_pending_requests_and_ends_the_track(running):
    tracking, tracker, _outputs = running
    answers = Answers()
    hold_worker_in_track(tracking, tracker, answers)
    pending = Answers()
    tracking.request_initialize(2, (10, 10, 5, 5), pending, "/image")
    tracking.reset("the node was deactivated")
    assert pending.wait()[0] == core.InitAnswer(False, "not started: the node was deactivated", 0)
    tracker.gate.set()
    tracking.request_stop(answers)
    assert answers.wait(2)[1] == "no track was running"


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")   # on purpose
def test_a_worker_that_dies_anyway_is_restarted_and_reported(running):
    tracking, tracker, outputs = running
    start_track(tracking, Answers())
    tracker.fail_with = SystemExit("not an Exception: ends the thread")
    tracking.frame_received(frame(2))
    deadline = time.monotonic() + 5
    while not tracking.restart_worker_if_dead():
        assert time.monotonic() < deadline, "the worker did not die"
        time.sleep(0.01)
    health = tracking.health()
    assert health.level == core.ERROR and "worker thread had died and was restarted" in health.message
    assert (health.values["worker_restarts"], health.values["track_id"]) == (1, 0)
    tracker.fail_with = None
    tracking.frame_received(frame(3))
    assert outputs.wait_tracks(2)[-1][0] == 3
    assert not tracking.restart_worker_if_dead()


def test_a_backend_made_in_the_background_is_adopted_without_waiting_for_a_frame():
    from dptracker_core.tracker import PreparedBackend
    from dptracker_core.tracker.paths import InferencePath

    release = threading.Event()
    tracker, outputs = FakeTracker(), Recorder()
    exported = InferencePath("openvino", "fp32", "exported")
    tracker.path = InferencePath("torch", "fp32", "while openvino fp32 is exported")
    tracker.prepared = PreparedBackend(exported, lambda _cancel: release.wait(10) and "exported backend")
    adopted = []

    def switch():
        if tracker.prepared is None or not tracker.prepared.done():
            return None
        adopted.append(tracker.prepared.result())
        tracker.prepared, tracker.path = None, exported
        return tracker.path
    tracker.switch_to_prepared_backend = switch
    tracking = make_core(tracker, outputs)
    tracking.start()
    try:
        assert str(tracking.inference_path()) == "torch fp32"
        release.set()
        deadline = time.monotonic() + 5
        while not adopted and time.monotonic() < deadline:
            time.sleep(0.01)
        assert adopted == ["exported backend"] and tracking.inference_path() == exported
        deadline = time.monotonic() + 5
        while not outputs.logs and time.monotonic() < deadline:
            time.sleep(0.01)
        assert any("switched from torch fp32 to openvino fp32" in message for _, message in outputs.logs)
        assert outputs.tracks == []   # no frame was needed
    finally:
        tracking.close()


def test_a_failed_background_export_turns_health_to_warn_with_the_reason():
    from dptracker_core.tracker import PreparedBackend
    from dptracker_core.tracker.paths import InferencePath

    tracker, outputs = FakeTracker(), Recorder()
    tracker.path = InferencePath("torch", "fp32", "while openvino fp32 is exported")

    def failing(_cancel):
        raise RuntimeError("exporting /cache/x/openvino failed (killed by SIGKILL)")
    tracker.prepared = PreparedBackend(InferencePath("openvino", "fp32", "exported"), failing)

    def switch():
        prepared, tracker.prepared = tracker.prepared, None
        return prepared.result() if prepared is not None and prepared.done() else None
    tracker.switch_to_prepared_backend = switch
    tracking = make_core(tracker, outputs)
    assert tracking.health().level == core.OK
    tracking.start()
    try:
        deadline = time.monotonic() + 5
        while tracking.health().level == core.OK and time.monotonic() < deadline:
            time.sleep(0.01)
        health = tracking.health()
        assert health.level == core.WARN
        assert "inference path stays torch fp32: the export failed: exporting /cache/x/openvino failed " \
               "(killed by SIGKILL)" in health.message
    finally:
        tracking.close()
