"""The console's ROS side: an rclpy node beside the tracker that relays what the operator needs.

It finds the tracker node (``dptracker`` of its own namespace) in the ROS graph and subscribes to
the image topic that node subscribes to, whatever it was remapped to, to its ``~/track`` and
``~/error`` and to ``/diagnostics``; it calls the node's ``~/initialize`` and ``~/stop``. Callbacks
run on the executor thread and only keep the newest image or hand a plain dict to ``on_event``;
the web side (another thread, an asyncio loop) takes it from there.
"""
from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.client import Client
from rclpy.node import Node, NodeNameNonExistentError
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from dptracker_interfaces.msg import Track, TrackError
from dptracker_interfaces.srv import InitTrack

from ..levels import LEVEL_NAMES
from ..topics import DIAGNOSTICS_QOS, STATE_NAMES
from .protocol import finite_or_none, stamp_dict

NODE_NAME = "dptracker_console"
IMAGE_TYPE = "sensor_msgs/msg/Image"
# Best effort matches reliable and best-effort cameras alike; depth 1: only the newest frame matters.
IMAGE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
TRACK_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
SERVICE_TIMEOUT_S = 30.0             # a live node may take a while to initialise a track
# A killed node's services stay in the DDS graph until its lease runs out (Fast DDS: 20 s), so each
# call goes with a question any live node answers at once; no answer to that this soon: given up.
PRESENCE_TIMEOUT_S = 1.5
GRAPH_CHECK_S = 1.0
# After its start the console gives discovery this long to find the node: it prints its URL once the
# node has answered, and a command that comes earlier waits for that. A service seen is not enough: the
# node may not have matched this console's reply reader yet and then drops its answer, so the console
# asks ~/get_parameters (asked again after DISCOVERY_ASK_S).
DISCOVERY_S = 5.0
DISCOVERY_POLL_S = 0.05
DISCOVERY_ASK_S = 0.5


class ServiceUnavailable(RuntimeError):
    """A tracker service that could not be called, with the reason."""


class ConsoleBridge(Node):
    def __init__(self, target: str, image_topic: str | None, on_event: Callable[[dict], None],
                 on_image: Callable[[], None]):
        super().__init__(NODE_NAME)
        namespace = self.get_namespace().rstrip("/")
        self.target = target if target.startswith("/") else f"{namespace}/{target}"
        self._target_namespace, self._target_name = self.target.rsplit("/", 1)
        self._target_namespace = self._target_namespace or "/"
        self._fixed_image_topic = image_topic
        self._on_event, self._on_image_arrival = on_event, on_image
        self._image_lock = threading.Lock()
        self._newest_image: Image | None = None
        self.image_subscription = None
        self.cle_threshold: float | None = None
        self._asking_parameters = False
        self._status: dict | None = None
        self._discovery_ends = time.monotonic() + DISCOVERY_S
        self._node_answered = False

        self.create_subscription(Track, f"{self.target}/track", self._on_track, TRACK_QOS)
        self.create_subscription(TrackError, f"{self.target}/error", self._on_error, TRACK_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, DIAGNOSTICS_QOS)
        self.init_client = self.create_client(InitTrack, f"{self.target}/initialize")
        self.stop_client = self.create_client(Trigger, f"{self.target}/stop")
        # Created last: its reply reader is announced after the others, so the node that answers on it
        # has matched those too (discovery data arrives in order).
        self.parameters_client = self.create_client(GetParameters, f"{self.target}/get_parameters")
        self.create_timer(GRAPH_CHECK_S, self._watch_graph)
        self._watch_graph()

    # the tracker node in the graph ------------------------------------------------

    def _target_present(self) -> bool:
        return (self._target_name, self._target_namespace) in self.get_node_names_and_namespaces()

    def _target_image_topic(self) -> str | None:
        """The Image topic the tracker node subscribes to (its ``image``, after remapping)."""
        try:
            topics = self.get_subscriber_names_and_types_by_node(self._target_name, self._target_namespace)
        except NodeNameNonExistentError:   # it left between the two graph queries
            return None
        return next((topic for topic, types in topics if IMAGE_TYPE in types), None)

    def _watch_graph(self) -> None:
        present = self._target_present()
        topic = self._fixed_image_topic or (self._target_image_topic() if present else None)
        if topic and (self.image_subscription is None or self.image_subscription.topic_name != topic):
            if self.image_subscription is not None:
                self.destroy_subscription(self.image_subscription)
            self.image_subscription = self.create_subscription(Image, topic, self._on_image, IMAGE_QOS)
            self.get_logger().info(f"showing {topic}")
        if present and self.cle_threshold is None:
            self._ask_cle_threshold()
        status = {"type": "status", "node": self.target, "node_present": present,
                  "image_topic": self.image_subscription.topic_name if self.image_subscription else None,
                  "initialize_ready": self.init_client.service_is_ready()}
        if status != self._status:
            self._status = status
            self._on_event(status)

    def _ask_cle_threshold(self) -> None:
        if self._asking_parameters or not self.parameters_client.service_is_ready():
            return
        self._asking_parameters = True
        future = self.parameters_client.call_async(GetParameters.Request(names=["cle_threshold"]))
        future.add_done_callback(self._on_parameters)

    def _on_parameters(self, future) -> None:
        self._asking_parameters = False
        values = future.result().values if future.exception() is None else []
        if values and values[0].type == ParameterType.PARAMETER_DOUBLE:
            self.cle_threshold = values[0].double_value
            self._on_event({"type": "config", "cle_threshold": self.cle_threshold})

    # subscriptions: keep or hand over, nothing more -------------------------------------

    def _on_image(self, msg: Image) -> None:
        with self._image_lock:
            self._newest_image = msg
        self._on_image_arrival()

    def take_image(self) -> Image | None:
        """The newest image not taken yet, if any."""
        with self._image_lock:
            msg, self._newest_image = self._newest_image, None
        return msg

    def _on_track(self, msg: Track) -> None:
        self._on_event({"type": "track", "stamp": stamp_dict(msg.header.stamp), "track_id": msg.track_id,
                        "state": STATE_NAMES.get(msg.state, str(msg.state)),
                        "box": [finite_or_none(v) for v in (msg.x, msg.y, msg.width, msg.height)],
                        "score": finite_or_none(msg.score), "confidence": finite_or_none(msg.confidence),
                        "searching": bool(msg.searching)})

    def _on_error(self, msg: TrackError) -> None:
        self._on_event({"type": "error", "stamp": stamp_dict(msg.header.stamp), "track_id": msg.track_id,
                        "cle": finite_or_none(msg.cle), "iou": finite_or_none(msg.iou), "success": msg.success})

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == self.target:
                level = int.from_bytes(status.level, "little")
                self._on_event({"type": "diagnostics", "level": LEVEL_NAMES.get(level, str(level)),
                                "message": status.message, "values": {kv.key: kv.value for kv in status.values}})

    # services, awaited from the web side's loop ---------------------------------------

    async def initialize(self, stamp_ns: int, frame_id: str, box) -> InitTrack.Response:
        request = InitTrack.Request()
        request.header.stamp.sec, request.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        request.header.frame_id = frame_id
        request.x, request.y, request.width, request.height = (float(v) for v in box)
        return await self._call(self.init_client, request)

    async def stop(self) -> Trigger.Response:
        return await self._call(self.stop_client, Trigger.Request())

    async def wait_for_node(self) -> str | None:
        """None once the node has answered; else, DISCOVERY_S after the start, why not."""
        clients = (self.init_client, self.stop_client, self.parameters_client)
        while not self._node_answered:
            left = self._discovery_ends - time.monotonic()
            if left <= 0:
                if all(client.service_is_ready() for client in clients):
                    return f"{self.target} did not answer within {DISCOVERY_S:g} s"
                return f"{self.target} not found: its services did not appear in {DISCOVERY_S:g} s (is it running?)"
            if not all(client.service_is_ready() for client in clients):
                await asyncio.sleep(DISCOVERY_POLL_S)
                continue
            try:
                await asyncio.wait_for(self._send(self.parameters_client, GetParameters.Request()),
                                       min(left, DISCOVERY_ASK_S))
            except (TimeoutError, ServiceUnavailable):
                continue
            self._node_answered = True
        return None

    async def _call(self, client: Client, request):
        await self.wait_for_node()   # at once, but in the console's first DISCOVERY_S
        if not client.service_is_ready():
            raise ServiceUnavailable(f"{client.srv_name} is not available: is {self.target} running (and active)?")
        answer = self._send(client, request)
        # Any quick question shows that the node is there: its parameters, none named.
        ping = self.parameters_client.call_async(GetParameters.Request()) \
            if self.parameters_client.service_is_ready() else None
        try:
            return await asyncio.wait_for(asyncio.shield(answer), PRESENCE_TIMEOUT_S)
        except TimeoutError:
            if ping is not None and not ping.done():
                answer.cancel()
                raise ServiceUnavailable(f"{client.srv_name} is not available: {self.target} did not answer "
                                         f"within {PRESENCE_TIMEOUT_S:g} s (is it still running?)") from None
        finally:
            if ping is not None:
                self.parameters_client.remove_pending_request(ping)
        try:
            return await asyncio.wait_for(answer, SERVICE_TIMEOUT_S - PRESENCE_TIMEOUT_S)
        except TimeoutError:
            raise ServiceUnavailable(f"{client.srv_name} did not answer in {SERVICE_TIMEOUT_S:g} s") from None

    def _send(self, client: Client, request) -> asyncio.Future:
        """The answer to ``request`` as a future of the running loop; cancelling it forgets the request."""
        loop = asyncio.get_running_loop()
        answer = loop.create_future()
        future = client.call_async(request)

        def settle(done) -> None:   # on the loop's thread
            if answer.done():
                return
            if done.exception() is not None:
                answer.set_exception(ServiceUnavailable(f"{client.srv_name} failed: {done.exception()}"))
            else:
                answer.set_result(done.result())

        def forget(_) -> None:
            if answer.cancelled():
                client.remove_pending_request(future)

        future.add_done_callback(lambda done: loop.call_soon_threadsafe(settle, done))
        answer.add_done_callback(forget)
        return answer
