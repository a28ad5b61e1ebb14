"""The DPTracker ROS 2 node (managed, name ``dptracker``): images in, one Track per processed frame out.

Lifecycle (REP-2002 managed node, as yolo_ros and Nav2): configure reads the
parameters, loads the model (exporting it for graph backends) and opens the
bag; activate subscribes the camera and ground truth and enables the
publishers; deactivate ends the track and the stream but keeps the model;
cleanup frees it; shutdown also closes the bag. With ``autostart`` (the
default) the node walks configure and activate itself at start.

This module is the ROS glue: parameters, QoS, subscriptions, services,
diagnostics and recording. The tracking itself (frame slot, worker thread,
ordered requests, ground-truth matching) is ``dptracker_ros.core``, which has
no ROS. Callbacks only hand messages to it; the worker publishes through the
``Outputs`` methods below.
"""
from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import re
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lifecycle_msgs.msg import State
from rcl_interfaces.msg import SetParametersResult
from rclpy._rclpy_pybind11 import RCLError
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.exceptions import ParameterException, ParameterNotDeclaredException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_srvs.srv import Trigger

from dptracker_core.assets import bundled_checkpoint
from dptracker_core.tracker import (
    ConfidenceConfig,
    Tracker,
    TrackerSettings,
    set_torch_threads,
    with_redetection,
)
from dptracker_core.tracker.paths import inference_threads
from dptracker_interfaces.msg import Track, TrackError
from dptracker_interfaces.srv import InitTrack

from . import core
from .camera_outputs import CameraOutputs, camera_info_topic
from .conversions import compressed_to_frame, frame_to_image, image_to_frame, stamp_to_ns
from .errors import StartupError
from .parameters import IMAGE_QOS, PARAMETERS, STORED
from .recorder import BagRecorder, RecordingError
from .topics import DIAGNOSTICS_QOS, GROUND_TRUTH_QOS, IMAGE_TOPIC, STATE_NAMES

NODE_NAME = "dptracker"
SHUTDOWN_FROM = (State.PRIMARY_STATE_UNCONFIGURED, State.PRIMARY_STATE_INACTIVE, State.PRIMARY_STATE_ACTIVE)

TRACK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# REP-2003: publishers of images use reliable (system default) QoS; keep one, the newest.
DEBUG_IMAGE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
RELIABLE_IMAGE_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# A request DDS drops is never answered: it must hold a burst until the executor takes it (one request a
# round), far beyond the core's own queue, which refuses the excess at once as busy.
SERVICE_QOS = QoSProfile(depth=10 * core.REQUEST_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
NO_FRAME_WARN_S = 3.0   # active without a frame this long while images go elsewhere: /diagnostics says so
QUIET_CAMERA_WARN_S = 10.0   # ... and this long when no image topic is published at all
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


def one_line(error: Exception) -> str:
    """The whole reason of ``error`` on one line (a checkpoint mismatch lists its keys on several)."""
    lines = [line.strip() for line in str(error).strip().splitlines() if line.strip()]
    text = "; ".join(lines) if lines else type(error).__name__
    known = (StartupError, ParameterException, ValueError, RuntimeError, OSError)
    return text if isinstance(error, known) else f"{type(error).__name__}: {text}"


def resolve_checkpoint(checkpoint: str, variant: str) -> Path:
    """The checkpoint parameter as a path; empty means the bundled model, which must be installed."""
    if checkpoint:
        return Path(checkpoint).expanduser()
    bundled = bundled_checkpoint(variant)
    if not bundled.is_file():
        raise StartupError(f"{bundled}: bundled default model not installed; set the checkpoint parameter "
                           f"(--ros-args -p checkpoint:=/path/to/weights.pth)")
    return bundled


def confidence_thresholds(params: dict, stored: ConfidenceConfig) -> tuple[float, float]:
    """The LOST and found thresholds: the parameters', or the checkpoint's where they are STORED."""
    return (stored.lost_score if params["score_threshold"] == STORED else params["score_threshold"],
            stored.found_score if params["found_score_threshold"] == STORED else params["found_score_threshold"])


def threshold_error(params: dict, stored: ConfidenceConfig) -> str | None:
    """Why the confidence thresholds are inconsistent, or None."""
    for name in ("score_threshold", "found_score_threshold"):
        if params[name] != STORED and not 0.0 <= params[name] <= 1.0:
            return f"{name} {params[name]:g} must be in 0-1, or -1 for the checkpoint's"
    lost, found = confidence_thresholds(params, stored)
    if lost > found:
        return (f"score_threshold {lost:g} must not exceed found_score_threshold {found:g} "
                "(a track would flip between LOST and TRACKING)")
    return None


def draw_track(image, color: str, track: Track):
    """A bgr copy of ``image`` with the box, state, id and score of ``track`` drawn on it."""
    canvas = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if color == "rgb" else image.copy()
    if track.state != Track.STATE_IDLE:
        drawn = (0, 220, 0) if track.state == Track.STATE_TRACKING else (0, 140, 255)
        top_left = (round(track.x), round(track.y))
        bottom_right = (round(track.x + track.width), round(track.y + track.height))
        cv2.rectangle(canvas, top_left, bottom_right, drawn, 2)
    state = "SEARCHING" if track.searching else STATE_NAMES[track.state]
    label = f"{state} id {track.track_id} confidence {track.confidence:.2f}"
    cv2.putText(canvas, label, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
    return canvas


def did_you_mean(name: str, known) -> str:
    """"; did you mean 'x'?" for the one of ``known`` closest to ``name``, or nothing."""
    close = difflib.get_close_matches(name, sorted(known), n=1)
    return f"; did you mean '{close[0]}'?" if close else ""


def params_files(argv: list[str]) -> list[str]:
    """The ``--params-file`` arguments among the ROS arguments of ``argv``."""
    files, in_ros_args = [], False
    for index, arg in enumerate(argv):
        if arg == "--ros-args":
            in_ros_args = True
        elif arg == "--":
            in_ros_args = False
        elif in_ros_args and arg == "--params-file" and index + 1 < len(argv):
            files.append(argv[index + 1])
    return files


def load_params_file(path: str):
    # Opened binary: PyYAML decodes it as rcl's libyaml does, a byte that is no text is a YAMLError,
    # and its errors name the file.
    with Path(path).open("rb") as file:
        return yaml.safe_load(file)


def params_file_error(path: str) -> str | None:
    """Why ``path`` cannot be a parameters file, in one line naming it, or None (rclpy.init would log a
    line of its own, then fail with rcl's source locations)."""
    try:
        load_params_file(path)
    except OSError as error:
        return f"params file {path}: {error.strerror}"
    except yaml.reader.ReaderError as error:
        return f"params file {path} is not UTF-8 YAML text: {error.reason} at position {error.position}"
    except yaml.YAMLError as error:
        return f"params file {path} is not YAML: {one_line(error)}"
    try:   # rcl's own parser, on this file alone: the structure and the values it accepts
        remove_ros_args(["dptracker", "--ros-args", "--params-file", path])
    except RCLError as error:
        reason = re.search(r"'\. Error: (.*?)\s*(?:, at /|$)", str(error), re.DOTALL)
        return f"params file {path} is not a ROS parameters file: {reason[1] if reason else one_line(error)}"
    return None


def params_file_sections(path: str, node_name: str) -> tuple[list[str], list[str]]:
    """The node sections of a parameters file that apply to ``node_name`` (fully qualified), and all of them."""
    try:
        content = load_params_file(path)
    except (OSError, yaml.YAMLError):
        return [], []
    sections = [str(key) for key in content] if isinstance(content, dict) else []
    # rcl's node patterns: names are absolute ('dptracker' is '/dptracker'), '*' and '**' are wildcards.
    applying = [key for key in sections
                if fnmatch.fnmatchcase(node_name, ("" if key.startswith("/") else "/") + key.replace("**", "*"))]
    return applying, sections


class TrackerNode(LifecycleNode):
    def __init__(self, params_files: tuple[str, ...] = (), **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameters("", [(spec.name, spec.default, spec.descriptor()) for spec in PARAMETERS])
        self._warn_misdirected_parameters(params_files)
        self._params = {spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS}
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        self.image_topic = self.resolve_topic_name(IMAGE_TOPIC)
        self._stored_confidence = ConfidenceConfig()   # the checkpoint's, once configured
        # As image_transport names it: relative to the (remapped) image topic.
        self.compressed_topic = self.image_topic.rstrip("/") + "/compressed"
        self.camera_info_topic = camera_info_topic(self, self.image_topic)
        self.camera: CameraOutputs | None = None
        self.tracking: core.TrackingCore | None = None
        self.recorder: BagRecorder | None = None
        self.recording_error: str | None = None
        self.configure_error: str | None = None
        self.log_configure_error = True     # main() prints it instead when autostart fails
        self._active = False
        self._last_frame_at = 0.0            # time.monotonic() of activation or of the last frame
        self._silence_logged = False
        self._namesake_logged = False
        self._subscriptions_live: list = []
        self._publishers_live: list = []

        # Lives in every lifecycle state, so that a failed configure is visible.
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.create_timer(1.0, self._publish_diagnostics)
        # Coroutine callbacks that await the worker: reentrant, so a burst is taken in arrival order
        # while earlier requests wait; the guard condition wakes the executor for the answers.
        services = ReentrantCallbackGroup()
        self.create_service(InitTrack, "~/initialize", self._on_initialize, qos_profile=SERVICE_QOS,
                            callback_group=services)
        self.create_service(Trigger, "~/stop", self._on_stop, qos_profile=SERVICE_QOS, callback_group=services)
        self._answered = self.create_guard_condition(lambda: None, callback_group=MutuallyExclusiveCallbackGroup())
        self._service_change_state.callback = self._refusing_invalid_transitions(self._service_change_state.callback)

    def _refusing_invalid_transitions(self, change_state: Callable) -> Callable:
        """``~/change_state`` that answers a transition the current state lacks with success false.

        rclpy 7.1 (Jazzy) raises inside the service callback instead, which ends the process
        (rclpy issue 1209; fixed upstream after the version pinned here)."""
        def guarded(request, response):
            transition = request.transition
            available = {t[0]: t[1] for t in self._state_machine.available_transitions}
            valid = transition.label in available.values() if transition.label else transition.id in available
            if valid:
                return change_state(request, response)
            asked = f"'{transition.label}'" if transition.label else f"id {transition.id}"
            self.get_logger().warning(
                f"refused lifecycle transition {asked}: not available in state '{self.lifecycle_state()[1]}' "
                f"(available: {', '.join(f'{label} ({tid})' for tid, label in available.items()) or 'none'})")
            response.success = False
            return response
        return guarded

    # parameters -------------------------------------------------------------------

    def _warn_misdirected_parameters(self, params_files: tuple[str, ...]) -> None:
        """Parameters set for this node that it does not have, and params files with no section for it."""
        declared = set(self._parameters)
        unknown = sorted(name for name in self._parameter_overrides
                         if name not in declared and not name.startswith("qos_overrides."))
        for name in unknown:
            self.get_logger().warning(f"unknown parameter '{name}' ignored{did_you_mean(name, declared)}")
        node_name = self.get_fully_qualified_name()
        for path in params_files:
            applying, sections = params_file_sections(path, node_name)
            if not applying:
                self.get_logger().warning(
                    f"params file {path} sets nothing for node {node_name}: its sections are "
                    f"{', '.join(sections) or 'none'} (the section is the node's name, e.g. '{NODE_NAME}:' "
                    f"or '/**:')")

    def _settings(self) -> core.Settings:
        return core.Settings(
            confidence=dataclasses.replace(self._stored_confidence, lost_frames=self._params["lost_frames"],
                                           **dict(zip(("lost_score", "found_score"),
                                                      confidence_thresholds(self._params, self._stored_confidence),
                                                      strict=True))),
            cle_threshold=self._params["cle_threshold"], publish_debug_image=self._params["publish_debug_image"])

    def _check_undeclared_parameters(self, parameter_list) -> None:
        # rclpy 7.1's own check names none: it lists the generator it has just used up.
        undeclared = [p.name for p in parameter_list if p.name not in self._parameters]
        if undeclared and not self._allow_undeclared_parameters:
            raise ParameterNotDeclaredException(
                ", ".join(f"'{name}'{did_you_mean(name, self._parameters)}" for name in undeclared))
        super()._check_undeclared_parameters(parameter_list)

    def _check_parameters(self, parameters) -> SetParametersResult:
        reason = threshold_error({**self._params, **{p.name: p.value for p in parameters}}, self._stored_confidence)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _on_parameters_set(self, parameters) -> None:
        for parameter in parameters:
            self._params[parameter.name] = parameter.value
        if self.tracking is not None:
            self.tracking.update_settings(self._settings())

    # lifecycle transitions ------------------------------------------------------

    def on_configure(self, state) -> TransitionCallbackReturn:
        self.configure_error = None
        try:
            self._configure()
        except Exception as error:  # noqa: BLE001 -- any reason fails the transition; the process stays up
            self._release()
            self.configure_error = f"configure failed: {one_line(error)}"
            if self.log_configure_error:
                self.get_logger().error(self.configure_error)
            return TransitionCallbackReturn.FAILURE
        return super().on_configure(state)

    def _configure(self) -> None:
        params = self._params
        for spec in PARAMETERS:
            if spec.choices and params[spec.name] not in spec.choices:
                raise StartupError(f"parameter {spec.name}={params[spec.name]!r} must be one of "
                                   f"{', '.join(spec.choices)}")
        checkpoint = resolve_checkpoint(params["checkpoint"], params["variant"])
        if params["redetection"] not in ("stored", True, False):
            raise StartupError(f"parameter redetection={params['redetection']!r} must be true, false or stored")

        def node_settings(stored: TrackerSettings) -> TrackerSettings:
            if (reason := threshold_error(params, stored.confidence)) is not None:
                raise StartupError(reason)
            return stored if params["redetection"] == "stored" else with_redetection(stored, params["redetection"])

        # The node owns its process: torch's process-wide threads are set here, once (also for the
        # torch path that tracks while the chosen path's graphs are exported).
        set_torch_threads(inference_threads(params["num_threads"], "torch"))
        tracker = Tracker.from_checkpoint(
            checkpoint, variant=params["variant"], backend=params["backend"], device=params["device"],
            precision=params["precision"], num_threads=params["num_threads"], adjust_settings=node_settings,
            export_in_background=True)
        # The thresholds are the node's parameters; the on-target model is the checkpoint's.
        self._stored_confidence = tracker.settings.confidence
        self.get_logger().info(f"loaded {checkpoint} (DPTracker-{params['variant'].upper()} on {params['device']}); "
                               f"inference path {tracker.path}: {tracker.path.reason}")
        self.track_publisher = self.create_lifecycle_publisher(Track, "~/track", TRACK_QOS)
        self.error_publisher = self.create_lifecycle_publisher(TrackError, "~/error", TRACK_QOS)
        self.debug_image_publisher = self.create_lifecycle_publisher(Image, "~/debug_image", DEBUG_IMAGE_QOS)
        self.camera = CameraOutputs(self, self.camera_info_topic, self._record)
        self._publishers_live = [self.track_publisher, self.error_publisher, self.debug_image_publisher,
                                 *self.camera.publishers]
        self.recorder, self.recording_error = self._start_recorder()
        max_pixels = params["max_image_pixels"]
        self.tracking = core.TrackingCore(
            tracker, self, lambda msg: (image_to_frame(msg, max_pixels) if isinstance(msg, Image)
                                        else compressed_to_frame(msg, max_pixels)),
            self._settings(), frame_buffer_size=params["frame_buffer_size"],
            frame_buffer_bytes=params["frame_buffer_megabytes"] << 20)
        self.tracking.start()

    def on_activate(self, state) -> TransitionCallbackReturn:
        image_qos = qos_profile_sensor_data if self._params["image_qos"] == IMAGE_QOS[0] else RELIABLE_IMAGE_QOS
        self._subscriptions_live = [self.create_subscription(Image, self.image_topic, self._on_image, image_qos)]
        if self._params["subscribe_compressed"]:
            self._subscriptions_live.append(
                self.create_subscription(CompressedImage, self.compressed_topic, self._on_image, image_qos))
        self._subscriptions_live.append(
            self.create_subscription(CameraInfo, self.camera_info_topic, self._on_camera_info, image_qos))
        self._subscriptions_live.append(
            self.create_subscription(Track, "~/ground_truth", self._on_ground_truth, GROUND_TRUTH_QOS))
        self._active = True
        self._last_frame_at, self._silence_logged = time.monotonic(), False
        self._namesakes()
        self.get_logger().info(f"tracking {self.image_topic}"
                               + (f" and {self.compressed_topic}" if self._params["subscribe_compressed"] else "")
                               + f"; publishing {self.track_publisher.topic_name}")
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._end_stream("the node was deactivated")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self.close()
        return TransitionCallbackReturn.SUCCESS

    def close(self) -> None:
        """End the stream and free everything, from any state (also one interrupted mid-transition)."""
        self._end_stream("the node is shutting down")
        self._release()

    def _end_stream(self, reason: str) -> None:
        for subscription in self._subscriptions_live:
            self.destroy_subscription(subscription)
        self._subscriptions_live = []
        self._active = False
        if self.tracking is not None:
            self.tracking.reset(reason)

    def _release(self) -> None:
        """Stop the worker, close the bag, free the model and publishers (cleanup, or a failed configure)."""
        if self.tracking is not None:
            self.tracking.close()
            self.tracking = None
        if self.recorder is not None:
            self.recorder.close()
            if self.recorder.error:
                self.get_logger().error(self.recorder.error)
            self.recorder = None
        self.camera = None
        for publisher in self._publishers_live:
            self.destroy_lifecycle_publisher(publisher)
        self._publishers_live = []

    def _start_recorder(self) -> tuple[BagRecorder | None, str | None]:
        if not self._params["bag_path"]:
            return None, None
        topics = {self.track_publisher.topic_name: "dptracker_interfaces/msg/Track",
                  self.error_publisher.topic_name: "dptracker_interfaces/msg/TrackError",
                  **self.camera.recorded_topics()}
        if self._params["record_images"]:
            topics[self.image_topic] = "sensor_msgs/msg/Image"
            topics[self.camera_info_topic] = "sensor_msgs/msg/CameraInfo"
            if self._params["subscribe_compressed"]:
                topics[self.compressed_topic] = "sensor_msgs/msg/CompressedImage"
        try:
            recorder = BagRecorder(self._params["bag_path"], topics)
        except RecordingError as error:
            self.get_logger().error(f"not recording: {error}")
            return None, str(error)
        self.get_logger().info(f"recording {', '.join(topics)} to {recorder.path}")
        return recorder, None

    # executor callbacks: hand over, nothing more -------------------------------------

    def _on_image(self, msg: Image | CompressedImage) -> None:
        self._last_frame_at = time.monotonic()
        self.tracking.frame_received(
            core.ReceivedFrame(stamp_to_ns(msg.header.stamp), msg, len(msg.data), time.monotonic()))
        if self.recorder is not None and self._params["record_images"]:
            topic = self.image_topic if isinstance(msg, Image) else self.compressed_topic
            self.recorder.record(topic, msg, self.get_clock().now().nanoseconds)

    def _on_camera_info(self, msg: CameraInfo) -> None:
        self.camera.camera_info_received(msg)
        if self._params["record_images"]:
            self._record(self.camera_info_topic, msg)

    def _on_ground_truth(self, msg: Track) -> None:
        self.tracking.ground_truth_received(stamp_to_ns(msg.header.stamp), (msg.x, msg.y, msg.width, msg.height))

    def _inactive_reason(self) -> str | None:
        if self._active:
            return None
        return f"{NODE_NAME} is not active ({self.lifecycle_state()[1]}): activate it through ~/change_state"

    def _answering(self) -> tuple[Future, Callable]:
        """A future for a worker's answer, and the function the worker answers through."""
        future = Future()

        def answer(result) -> None:
            future.set_result(result)
            self._answered.trigger()
        return future, answer

    async def _on_initialize(self, request: InitTrack.Request, response: InitTrack.Response):
        if (reason := self._inactive_reason()) is not None:
            response.success, response.message = False, reason
            return response
        future, answer = self._answering()
        self.tracking.request_initialize(stamp_to_ns(request.header.stamp),
                                         (request.x, request.y, request.width, request.height), answer,
                                         self.image_topic)
        result = await future
        response.success, response.message, response.track_id = result.success, result.message, result.track_id
        return response

    async def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        if (reason := self._inactive_reason()) is not None:
            response.success, response.message = False, reason
            return response
        future, answer = self._answering()
        if (busy := self.tracking.request_stop(answer)) is not None:
            response.success, response.message = False, busy
            return response
        response.success, response.message = True, await future
        return response

    def lifecycle_state(self) -> tuple[int, str]:
        """Id and label of the current lifecycle state (what ~/get_state answers)."""
        return self._state_machine.current_state

    def _publish_diagnostics(self) -> None:
        label = self.lifecycle_state()[1]
        if self.tracking is None:
            level, message, values = (core.ERROR, self.configure_error, {}) if self.configure_error else \
                (core.OK, label, {})
            if self.configure_error:
                message = f"{label}: {self.configure_error}"
        else:
            self.tracking.restart_worker_if_dead()
            health = self.tracking.health()
            level, values = health.level, health.values
            message = health.message if self._active else f"{label}; {health.message}"
        if (silence := self._silence()) is not None:
            level, message = max(level, core.WARN), f"{message}; {silence}"
        if (namesakes := self._namesakes()) is not None:
            level, message = max(level, core.WARN), f"{message}; {namesakes}"
        recording_error = self.recording_error or (self.recorder.error if self.recorder else None)
        if recording_error:
            level = max(level, core.WARN)
            message += f"; not recording: {recording_error}"
        if self.tracking is not None:
            path, upcoming = self.tracking.inference_path(), self.tracking.next_inference_path()
            values = {**values, "inference_path": str(path), "inference_path_reason": path.reason,
                      "inference_path_next": str(upcoming) if upcoming else "none"}
        values = {"lifecycle_state": label, **values,
                  "recording": (str(self.recorder.path) if self.recorder and not recording_error
                                else recording_error or "off")}
        if self.camera is not None:
            camera_level, values["camera_info"] = self.camera.status()
            if camera_level > core.OK:
                level, message = max(level, camera_level), f"{message}; {values['camera_info']}"
        if self.recorder is not None:
            values.update(bag_messages_written=self.recorder.messages_written,
                          bag_messages_dropped=self.recorder.messages_dropped)
        status = DiagnosticStatus(
            level=bytes([level]), name=f"{self.get_name()}: tracker", hardware_id=self.get_fully_qualified_name(),
            message=message,
            values=[KeyValue(key=key, value=f"{value:.3f}" if isinstance(value, float) else str(value))
                    for key, value in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)

    def _silence(self) -> str | None:
        """While active: why no frame came, naming the topic and the image topics that are published.

        After NO_FRAME_WARN_S when images go to other topics (a wrong remap), after QUIET_CAMERA_WARN_S
        when none does (a camera or player that has not started yet is no misconfiguration at first)."""
        silent_s = time.monotonic() - self._last_frame_at
        if not self._active or silent_s < NO_FRAME_WARN_S:
            self._silence_logged = False
            return None
        listening = [self.image_topic] + ([self.compressed_topic] if self._params["subscribe_compressed"] else [])
        own = f"{self.get_fully_qualified_name()}/"
        existing = sorted(name for name, types in self.get_topic_names_and_types()
                          if set(types) & set(IMAGE_TYPES) and name not in listening and not name.startswith(own)
                          and self.count_publishers(name) > 0)
        if not existing and silent_s < QUIET_CAMERA_WARN_S:
            return None
        reason = (f"no image on {' or '.join(listening)} for {silent_s:.0f} s; image topics in the graph: "
                  + (", ".join(existing) + " (remap with -r image:=TOPIC)" if existing else "none"))
        if not self._silence_logged:
            self._silence_logged = True
            self.get_logger().warning(reason)
        return reason

    def _namesakes(self) -> str | None:
        """While other nodes with this node's full name are in the graph: that they are (logged once)."""
        others = self.get_node_names_and_namespaces().count((self.get_name(), self.get_namespace())) - 1
        if others < 1:
            self._namesake_logged = False
            return None
        reason = (f"{others} other node(s) named {self.get_fully_qualified_name()} in the graph: they publish "
                  "the same topics and answer the same services; give each its own namespace "
                  "(-r __ns:=/uav2) or name (-r __node:=NAME)")
        if not self._namesake_logged:
            self._namesake_logged = True
            self.get_logger().warning(reason)
        return reason

    # core.Outputs: called on the worker thread -----------------------------------------

    def publish_track(self, frame: core.ReceivedFrame, image, color: str, output: core.TrackOutput,
                      settings: core.Settings) -> None:
        track = Track(header=frame.msg.header, track_id=output.track_id, state=int(output.state),
                      score=float(output.score), confidence=float(output.confidence), searching=output.searching)
        track.x, track.y, track.width, track.height = (float(v) for v in output.box)
        self.track_publisher.publish(track)
        if self.recorder is not None:
            self.recorder.record(self.track_publisher.topic_name, track, self.now_ns())
        self.camera.publish(track, image.shape[1], image.shape[0])
        if settings.publish_debug_image:
            self.debug_image_publisher.publish(
                frame_to_image(draw_track(image, color, track), "bgr", frame.msg.header))

    def publish_error(self, prediction, error) -> None:
        msg = TrackError(header=prediction.header, track_id=prediction.track_id, cle=error.cle, iou=error.iou,
                         success=error.success)
        self.error_publisher.publish(msg)
        if self.recorder is not None:
            self.recorder.record(self.error_publisher.topic_name, msg, self.now_ns())

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _record(self, topic: str, msg) -> None:
        if self.recorder is not None:
            self.recorder.record(topic, msg, self.now_ns())

    def log(self, level: int, message: str) -> None:
        # One call site per severity: rclpy refuses a call site whose severity changes.
        logger = self.get_logger()
        if level == core.ERROR:
            logger.error(message)
        elif level == core.WARN:
            logger.warning(message)
        else:
            logger.info(message)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def main(args=None) -> int:
    files = params_files(sys.argv if args is None else args)
    for path in files:
        if (reason := params_file_error(path)) is not None:
            print(f"{NODE_NAME}: error: {reason}", file=sys.stderr)
            return 1
    # rclpy's own handlers would invalidate the context under the running worker; ours stop it first.
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as error:   # a malformed ROS argument
        print(f"{NODE_NAME}: error: {one_line(error).removeprefix('RCLError: ')}", file=sys.stderr)
        return 1
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        node = TrackerNode(params_files=tuple(files))
    except (ParameterException, StartupError, ValueError) as error:
        print(f"{NODE_NAME}: error: {one_line(error)}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    try:
        if node.get_parameter("autostart").value:
            node.log_configure_error = False
            configured = node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            node.log_configure_error = True
            if not configured:
                print(f"{NODE_NAME}: error: {node.configure_error.removeprefix('configure failed: ')}",
                      file=sys.stderr)
                return 1
            node.trigger_activate()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # A second Ctrl-C must not cut the bag's closing short.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node.lifecycle_state()[0] in SHUTDOWN_FROM:
            node.trigger_shutdown()
        else:   # finalized already, or interrupted inside a transition
            node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
