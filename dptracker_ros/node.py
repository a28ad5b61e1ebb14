"""The DPTracker ROS 2 node (name ``dptracker``): images in, one Track per processed frame out.

Threads: the executor (one thread) runs the callbacks, which only store
messages and wake the worker; the worker thread converts the newest frame,
runs the network and publishes. Frames that arrive while the worker is busy
replace the waiting one and are counted as dropped, so latency stays bounded
when the camera is faster than the model. ``~/initialize`` is served by a
coroutine that hands the request to the worker and awaits its answer, so the
executor keeps spinning while the template is encoded.
"""
from __future__ import annotations

import collections
import dataclasses
import sys
import threading
import time
from pathlib import Path

import cv2
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.task import Future
from sensor_msgs.msg import CompressedImage, Image
from std_srvs.srv import Trigger

from dptracker_core.assets import bundled_checkpoint
from dptracker_core.model import CheckpointError
from dptracker_core.tracker import Tracker, TrackerConfig, TrackerInputError, TrackState, set_torch_threads
from dptracker_interfaces.msg import Track, TrackError
from dptracker_interfaces.srv import InitTrack

from .conversions import ImageConversionError, compressed_to_frame, frame_to_image, image_to_frame, stamp_to_ns
from .parameters import IMAGE_QOS, PARAMETERS
from .recorder import BagRecorder, RecordingError
from .statistics import GroundTruthMatcher, Prediction, TrackStatistics, box_error
from .topics import GROUND_TRUTH_QOS, STATE_NAMES

NODE_NAME = "dptracker"
INPUT_ERROR_HOLD_S = 5.0        # diagnostics stay ERROR this long after a bad frame
LOG_REPEAT_S = 30.0             # the same error message is logged at most this often

TRACK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# REP-2003: publishers of images use reliable (system default) QoS; keep one, the newest.
DEBUG_IMAGE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
RELIABLE_IMAGE_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


class StartupError(RuntimeError):
    """A configuration the node cannot start with, with the reason."""


@dataclasses.dataclass(frozen=True)
class ReceivedFrame:
    stamp_ns: int
    msg: Image | CompressedImage
    received_at: float   # time.monotonic() in the callback


@dataclasses.dataclass
class InitRequest:
    frame: ReceivedFrame
    box: tuple[float, float, float, float]
    note: str                 # said in the response, e.g. that the latest frame was used
    future: Future


def resolve_checkpoint(checkpoint: str, variant: str) -> Path:
    """The checkpoint parameter as a path; empty means the bundled model, which must be installed."""
    if checkpoint:
        return Path(checkpoint).expanduser()
    bundled = bundled_checkpoint(variant)
    if not bundled.is_file():
        raise StartupError(f"{bundled}: bundled default model not installed; set the checkpoint parameter "
                           f"(--ros-args -p checkpoint:=/path/to/weights.pth)")
    return bundled


def draw_track(image, color: str, track: Track):
    """A bgr copy of ``image`` with the box, state, id and score of ``track`` drawn on it."""
    canvas = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if color == "rgb" else image.copy()
    if track.state != Track.STATE_IDLE:
        drawn = (0, 220, 0) if track.state == Track.STATE_TRACKING else (0, 140, 255)
        top_left = (round(track.x), round(track.y))
        bottom_right = (round(track.x + track.width), round(track.y + track.height))
        cv2.rectangle(canvas, top_left, bottom_right, drawn, 2)
    label = f"{STATE_NAMES[track.state]} id {track.track_id} score {track.score:.2f}"
    cv2.putText(canvas, label, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
    return canvas


class TrackerNode(Node):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameters("", [(spec.name, spec.default, spec.descriptor()) for spec in PARAMETERS])
        self._params = {spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS}
        for spec in PARAMETERS:
            if spec.choices and self._params[spec.name] not in spec.choices:
                raise StartupError(f"parameter {spec.name}={self._params[spec.name]!r} must be one of "
                                   f"{', '.join(spec.choices)}")
        self.add_post_set_parameters_callback(self._on_parameters_set)

        checkpoint = resolve_checkpoint(self._params["checkpoint"], self._params["variant"])
        set_torch_threads(self._params["num_threads"])
        self.tracker = Tracker.from_checkpoint(
            checkpoint, variant=self._params["variant"], backend=self._params["backend"],
            device=self._params["device"], precision=self._params["precision"],
            num_threads=self._params["num_threads"], config=self._tracker_config())
        self.get_logger().info(f"loaded {checkpoint} ({self._params['variant']}, {self._params['backend']}, "
                               f"{self._params['device']}, {self._params['precision']})")

        self.stats = TrackStatistics()
        self.matcher = GroundTruthMatcher()
        self._cond = threading.Condition()
        self._recent: collections.deque[ReceivedFrame] = collections.deque(maxlen=self._params["frame_buffer_size"])
        self._waiting_frame: ReceivedFrame | None = None
        self._init_request: InitRequest | None = None
        self._stopping = False
        self._track_id = 0          # of the running track; 0: none (IDLE)
        self._last_track_id = 0
        self._last_processed_stamp = -1
        self._last_state = TrackState.IDLE
        self._last_input_error: tuple[float, str] | None = None
        self._logged_at: dict[str, float] = {}

        image_qos = qos_profile_sensor_data if self._params["image_qos"] == IMAGE_QOS[0] else RELIABLE_IMAGE_QOS
        self.image_subscription = self.create_subscription(Image, "image", self._on_image, image_qos)
        self.compressed_subscription = (
            self.create_subscription(CompressedImage, "image/compressed", self._on_image, image_qos)
            if self._params["subscribe_compressed"] else None)
        self.ground_truth_subscription = self.create_subscription(
            Track, "~/ground_truth", self._on_ground_truth, GROUND_TRUTH_QOS)
        self.track_publisher = self.create_publisher(Track, "~/track", TRACK_QOS)
        self.error_publisher = self.create_publisher(TrackError, "~/error", TRACK_QOS)
        self.debug_image_publisher = self.create_publisher(Image, "~/debug_image", DEBUG_IMAGE_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        # A coroutine callback holds its callback group until it returns: initialize gets its own
        # group so images keep flowing while it awaits the worker, and the guard condition that
        # the worker triggers to wake the executor for the answer gets another.
        self.create_service(InitTrack, "~/initialize", self._on_initialize,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self._init_answered = self.create_guard_condition(lambda: None,
                                                          callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_timer(1.0, self._publish_diagnostics)

        self.recorder, self.recording_error = self._start_recorder()
        self._worker = threading.Thread(target=self._work, name="dptracker-worker", daemon=True)
        self._worker.start()
        self.get_logger().info(f"tracking {self.image_subscription.topic_name}"
                               + (f" and {self.compressed_subscription.topic_name}"
                                  if self.compressed_subscription else "")
                               + f"; publishing {self.track_publisher.topic_name}")

    # configuration --------------------------------------------------------------

    def _tracker_config(self) -> TrackerConfig:
        return TrackerConfig(lost_score=self._params["score_threshold"],
                             found_score=self._params["found_score_threshold"],
                             lost_frames=self._params["lost_frames"])

    def _on_parameters_set(self, parameters) -> None:
        for parameter in parameters:
            self._params[parameter.name] = parameter.value
        self.tracker.config = self._tracker_config()

    def _start_recorder(self) -> tuple[BagRecorder | None, str | None]:
        if not self._params["bag_path"]:
            return None, None
        topics = {self.track_publisher.topic_name: "dptracker_interfaces/msg/Track",
                  self.error_publisher.topic_name: "dptracker_interfaces/msg/TrackError"}
        if self._params["record_images"]:
            topics[self.image_subscription.topic_name] = "sensor_msgs/msg/Image"
            if self.compressed_subscription:
                topics[self.compressed_subscription.topic_name] = "sensor_msgs/msg/CompressedImage"
        try:
            recorder = BagRecorder(self._params["bag_path"], topics)
        except RecordingError as error:
            self._log_error(f"not recording: {error}")
            return None, str(error)
        self.get_logger().info(f"recording {', '.join(topics)} to {recorder.path}")
        return recorder, None

    # executor callbacks: store and wake, nothing more ---------------------------

    def _on_image(self, msg: Image | CompressedImage) -> None:
        frame = ReceivedFrame(stamp_to_ns(msg.header.stamp), msg, time.monotonic())
        with self._cond:
            self._recent.append(frame)
            replaced_unprocessed = self._waiting_frame is not None
            self._waiting_frame = frame
            self._cond.notify()
        self.stats.frame_received(replaced_unprocessed)
        if self.recorder is not None and self._params["record_images"]:
            topic = (self.image_subscription if isinstance(msg, Image) else self.compressed_subscription).topic_name
            self.recorder.record(topic, msg, self.get_clock().now().nanoseconds)

    def _on_ground_truth(self, msg: Track) -> None:
        if msg.width <= 0 or msg.height <= 0:   # target absent in this frame: nothing to compare
            return
        match = self.matcher.add_ground_truth(stamp_to_ns(msg.header.stamp), (msg.x, msg.y, msg.width, msg.height))
        if match is not None:
            self._publish_error(*match)

    async def _on_initialize(self, request: InitTrack.Request, response: InitTrack.Response):
        stamp_ns = stamp_to_ns(request.header.stamp)
        with self._cond:
            if not self._recent:
                response.success = False
                response.message = (f"no image received yet on {self.image_subscription.topic_name}: "
                                    "initialize needs a frame to take the target from")
                return response
            frame = next((f for f in reversed(self._recent) if f.stamp_ns == stamp_ns), None)
            note = ""
            if frame is None:
                frame = self._recent[-1]
                if stamp_ns:
                    note = (f"; no frame with stamp {stamp_ns} ns in the last {len(self._recent)} frames, "
                            f"used the latest ({frame.stamp_ns} ns)")
            if self._init_request is not None:
                self._init_request.future.set_result((False, "superseded by a newer initialize request", 0))
            future = Future()
            self._init_request = InitRequest(frame, (request.x, request.y, request.width, request.height), note,
                                             future)
            self._cond.notify()
        response.success, response.message, response.track_id = await future
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        with self._cond:
            stopped, self._track_id = self._track_id, 0
        response.success = True
        response.message = f"track {stopped} ended" if stopped else "no track was running"
        return response

    def _publish_diagnostics(self) -> None:
        summary = self.stats.summary()
        with self._cond:
            track_id = self._track_id
        state = self._last_state if track_id else TrackState.IDLE
        level, messages = DiagnosticStatus.OK, [state.name.lower()]
        if self._last_input_error and time.monotonic() - self._last_input_error[0] < INPUT_ERROR_HOLD_S:
            level = DiagnosticStatus.ERROR
            messages.append(f"input error: {self._last_input_error[1]}")
        recording_error = self.recording_error or (self.recorder.error if self.recorder else None)
        if recording_error:
            level = max(level, DiagnosticStatus.WARN)
            messages.append(f"not recording: {recording_error}")
        elif state == TrackState.LOST:
            level = max(level, DiagnosticStatus.WARN)
        values = {"state": state.name, "track_id": track_id, **summary,
                  "recording": (str(self.recorder.path) if self.recorder and not recording_error
                                else recording_error or "off")}
        if self.recorder is not None:
            values.update(bag_messages_written=self.recorder.messages_written,
                          bag_messages_dropped=self.recorder.messages_dropped)
        if self._last_input_error:
            values["last_input_error"] = self._last_input_error[1]
        status = DiagnosticStatus(
            level=level, name=f"{self.get_name()}: tracker", hardware_id=self.get_fully_qualified_name(),
            message="; ".join(messages),
            values=[KeyValue(key=key, value=f"{value:.3f}" if isinstance(value, float) else str(value))
                    for key, value in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)

    # worker thread ----------------------------------------------------------------

    def _work(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopping or self._init_request or self._waiting_frame)
                if self._stopping:
                    return
                init, self._init_request = self._init_request, None
                frame = None
                if init is None:
                    frame, self._waiting_frame = self._waiting_frame, None
            if init is not None:
                self._initialize(init)
            else:
                self._process(frame)

    def _convert(self, frame: ReceivedFrame):
        """The frame as an array, or None after reporting why it cannot be used."""
        try:
            if isinstance(frame.msg, Image):
                return image_to_frame(frame.msg)
            return compressed_to_frame(frame.msg)
        except ImageConversionError as error:
            self._report_input_error(str(error))
            return None

    def _initialize(self, init: InitRequest) -> None:
        converted = self._convert(init.frame)
        if converted is None:
            self._answer(init, False, f"frame {init.frame.stamp_ns} ns is unusable: {self._last_input_error[1]}",
                         0)
            return
        try:
            self.tracker.initialize(converted.image, init.box, color=converted.color)
        except TrackerInputError as error:
            self._answer(init, False, f"box refused: {error}", 0)
            return
        with self._cond:
            self._last_track_id += 1
            self._track_id = track_id = self._last_track_id
            # The init frame itself gets its Track (the given box) unless it was published already.
            publish_init_frame = self._waiting_frame is init.frame
            if publish_init_frame:
                self._waiting_frame = None
        self.stats.start_track()
        self._last_state = TrackState.TRACKING
        self._answer(init, True, f"tracking target {track_id} from frame {init.frame.stamp_ns} ns{init.note}",
                     track_id)
        if publish_init_frame:
            self._publish_track(init.frame, converted, track_id, TrackState.TRACKING, init.box, 1.0, None)

    def _answer(self, init: InitRequest, success: bool, message: str, track_id: int) -> None:
        init.future.set_result((success, message, track_id))
        self._init_answered.trigger()

    def _process(self, frame: ReceivedFrame) -> None:
        if frame.stamp_ns and frame.stamp_ns <= self._last_processed_stamp:
            # Out of order, or the same frame again (raw and compressed copies): one Track per stamp.
            return
        waited_s = time.monotonic() - frame.received_at   # for the worker, busy with the previous frame
        converted = self._convert(frame)
        if converted is None:
            self.stats.frame_rejected()
            return
        with self._cond:
            track_id = self._track_id
        if not track_id:
            self._publish_track(frame, converted, 0, TrackState.IDLE, (0.0, 0.0, 0.0, 0.0), 0.0, None, waited_s)
            return
        started = time.perf_counter()
        try:
            result = self.tracker.track(converted.image, color=converted.color)
        except TrackerInputError as error:
            self._report_input_error(f"track {track_id} ended: {error}")
            with self._cond:
                if self._track_id == track_id:
                    self._track_id = 0
            self._publish_track(frame, converted, 0, TrackState.IDLE, (0.0, 0.0, 0.0, 0.0), 0.0, None)
            return
        self._last_state = result.state
        self._publish_track(frame, converted, track_id, result.state, result.box, result.score,
                            time.perf_counter() - started, waited_s)

    def _publish_track(self, frame: ReceivedFrame, converted, track_id: int, state: TrackState, box,
                       score: float, inference_s: float | None, waited_s: float | None = None) -> None:
        track = Track(header=frame.msg.header, track_id=track_id, state=int(state), score=float(score))
        track.x, track.y, track.width, track.height = (float(v) for v in box)
        self.track_publisher.publish(track)
        now_ns = self.get_clock().now().nanoseconds
        self._last_processed_stamp = frame.stamp_ns
        self.stats.frame_processed((now_ns - frame.stamp_ns) * 1e-9, inference_s, score if track_id else None,
                                   waited_s)
        if self.recorder is not None:
            self.recorder.record(self.track_publisher.topic_name, track, now_ns)
        if self._params["publish_debug_image"]:
            self.debug_image_publisher.publish(
                frame_to_image(draw_track(converted.image, converted.color, track), "bgr", frame.msg.header))
        if track_id:
            match = self.matcher.add_prediction(frame.stamp_ns, Prediction(track_id, tuple(box), frame.msg.header))
            if match is not None:
                self._publish_error(*match)

    def _publish_error(self, prediction: Prediction, ground_truth) -> None:
        error = box_error(prediction.box, ground_truth, self._params["cle_threshold"])
        msg = TrackError(header=prediction.header, track_id=prediction.track_id, cle=error.cle, iou=error.iou,
                         success=error.success)
        self.error_publisher.publish(msg)
        if prediction.track_id == self._track_id:
            self.stats.error_measured(error)
        if self.recorder is not None:
            self.recorder.record(self.error_publisher.topic_name, msg, self.get_clock().now().nanoseconds)

    # errors and shutdown ----------------------------------------------------------

    def _log_error(self, message: str) -> None:
        """Logs ``message``, but the same message at most once per LOG_REPEAT_S."""
        now = time.monotonic()
        if now - self._logged_at.get(message, -LOG_REPEAT_S) >= LOG_REPEAT_S:
            self._logged_at[message] = now
            self.get_logger().error(message)

    def _report_input_error(self, message: str) -> None:
        self._last_input_error = (time.monotonic(), message)
        self._log_error(message)

    def destroy_node(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify()
        self._worker.join()
        if self.recorder is not None:
            self.recorder.close()
            if self.recorder.error:
                self.get_logger().error(self.recorder.error)
        super().destroy_node()


def main(args=None) -> int:
    rclpy.init(args=args)
    try:
        node = TrackerNode()
    except (CheckpointError, StartupError, ValueError) as error:
        print(f"{NODE_NAME}: error: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
