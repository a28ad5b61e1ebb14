#!/usr/bin/env python3
"""ground_station_client: start a track on the dptracker node, read its boxes, stop it (rclpy).

What a ground station does, in order:

1. waits for the node: its ``~/initialize`` and ``~/stop`` services, then an answer from its
   ``~/get_parameters`` (a service seen in the graph may still drop the first answers until it has
   matched this client's reply readers);
2. optionally sets runtime parameters through ``~/set_parameters`` (``--set NAME=VALUE``, the value
   read as YAML, as ``-p NAME:=VALUE`` is);
3. takes a frame from the camera topic the node subscribes to (found in the ROS graph, or
   ``--image-topic``), best effort, so that it matches reliable and best-effort cameras alike: the
   first one whose stamp comes back in a Track, so the node is known to hold it (a frame that
   reached this client may not have reached the node yet, which then answers "no image received
   yet"; over a slow link, a Track's header alone gives such a stamp, without the image);
4. calls ``~/initialize`` with that frame's header and a box in its pixels (``--box``; default a box
   a quarter of the image's size at its centre): the node starts on the frame with that stamp;
5. prints the next ``--tracks`` Tracks of the new track id, one line each;
6. calls ``~/stop`` and exits 0 (1 with one ``error:`` line when a step fails or times out).

With ``--tracks 0`` it stops after step 2: a way to set runtime parameters without the ``ros2`` command.

  python3 examples/ground_station_client.py --box 280,200,60,60 --tracks 20
  python3 examples/ground_station_client.py --node /uav1/dptracker --set score_threshold=0.3
  python3 examples/ground_station_client.py --set score_threshold=0.3 --set lost_frames=5 --tracks 0
  python3 examples/ground_station_client.py --image-topic /camera/image_raw --ros-args -r __node:=gcs2
"""
from __future__ import annotations

import argparse
import sys
import time

import rclpy
import yaml
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from dptracker_interfaces.msg import Track
from dptracker_interfaces.srv import InitTrack

PROG = "ground_station_client"
STATES = {Track.STATE_IDLE: "IDLE", Track.STATE_TRACKING: "TRACKING", Track.STATE_LOST: "LOST"}
TRACK_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
IMAGE_TYPE = "sensor_msgs/msg/Image"
ASK_EVERY_S = 0.5
KEPT_FRAMES = 30    # the node's default frame_buffer_size


class Failure(RuntimeError):
    """A step that did not succeed, with the reason."""


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--node", default="/dptracker", help="the tracker node's full name (default /dptracker)")
    parser.add_argument("--image-topic", help="camera topic to take the frame from (default: the Image topic "
                        "the node subscribes to)")
    parser.add_argument("--box", help="x,y,width,height in image pixels (default: a centred box a quarter of "
                        "the image's width and height)")
    parser.add_argument("--tracks", type=int, default=10, help="Tracks to read before stopping (default 10; "
                        "0: only set the --set parameters, start no track)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="set a runtime parameter of the node first (repeatable)")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds each step may take (default 30)")
    args = parser.parse_args(argv)
    if args.box is not None:
        try:
            args.box = [float(v) for v in args.box.split(",")]
        except ValueError:
            args.box = []
        if len(args.box) != 4:
            parser.error("--box needs four numbers: x,y,width,height")
    for setting in args.set:
        if "=" not in setting:
            parser.error(f"--set {setting!r}: expected NAME=VALUE")
    return args


class GroundStation(Node):
    def __init__(self, target: str):
        super().__init__("ground_station")
        self.target = target.rstrip("/")
        self.spinner = SingleThreadedExecutor(context=self.context)
        self.spinner.add_node(self)
        self.tracks: list[Track] = []
        self.create_subscription(Track, f"{self.target}/track", self.tracks.append, TRACK_QOS)
        self.init_client = self.create_client(InitTrack, f"{self.target}/initialize")
        self.stop_client = self.create_client(Trigger, f"{self.target}/stop")
        self.set_client = self.create_client(SetParameters, f"{self.target}/set_parameters")
        # Created last: once the node answers on it, it has matched the reply readers created before.
        self.get_client = self.create_client(GetParameters, f"{self.target}/get_parameters")

    def spin_until(self, done, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                raise Failure(f"timed out after {timeout:g} s waiting for {what}")
            self.spinner.spin_once(timeout_sec=0.05)

    def call(self, client, request, timeout: float):
        future = client.call_async(request)
        try:
            self.spin_until(future.done, timeout, f"an answer of {client.srv_name}")
        except Failure:
            client.remove_pending_request(future)
            raise
        return future.result()

    def wait_for_node(self, timeout: float) -> None:
        """Returns once the node's services are up and it has answered this client."""
        clients = (self.init_client, self.stop_client, self.set_client, self.get_client)
        self.spin_until(lambda: all(c.service_is_ready() for c in clients), timeout,
                        f"the services of {self.target} (is it running and active?)")
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.call(self.get_client, GetParameters.Request(), min(ASK_EVERY_S, deadline - time.monotonic()))
                return
            except Failure:
                if time.monotonic() > deadline:
                    raise Failure(f"{self.target} did not answer within {timeout:g} s") from None

    def set_parameters(self, settings: list[str], timeout: float) -> None:
        parameters = []
        for setting in settings:
            name, text = setting.split("=", 1)
            parameters.append(Parameter(name, value=yaml.safe_load(text)).to_parameter_msg())
        results = self.call(self.set_client, SetParameters.Request(parameters=parameters), timeout).results
        for setting, result in zip(settings, results, strict=True):
            if not result.successful:
                raise Failure(f"{self.target} refused {setting}: {result.reason}")
            print(f"set {setting}", flush=True)

    def image_topic(self, timeout: float) -> str:
        """The camera topic the node subscribes to (its ``image``, after remapping), from the ROS graph.

        Its services answering does not mean its subscriptions have been discovered yet, so this waits
        for the graph to show the node with an image subscription.
        """
        namespace, name = self.target.rsplit("/", 1)
        namespace = namespace or "/"
        found: list[str] = []

        def subscribed_image_topic() -> bool:
            if (name, namespace) not in self.get_node_names_and_namespaces():
                return False
            topics = self.get_subscriber_names_and_types_by_node(name, namespace)
            found.extend(topic for topic, types in topics if IMAGE_TYPE in types)
            return bool(found)
        self.spin_until(subscribed_image_topic, timeout,
                        f"{self.target} to subscribe to an image topic (is it active?)")
        return found[0]

    def frame_the_node_has(self, topic: str, timeout: float) -> Image:
        """A frame from ``topic`` that the node has received too: one whose stamp is on a Track."""
        frames: dict[tuple[int, int], Image] = {}
        found: list[Image] = []

        def on_frame(msg: Image) -> None:
            frames[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg
            while len(frames) > KEPT_FRAMES:
                del frames[next(iter(frames))]

        def node_has_one() -> bool:
            found.extend(frames[stamp] for stamp in
                         ((t.header.stamp.sec, t.header.stamp.nanosec) for t in self.tracks) if stamp in frames)
            return bool(found)
        subscription = self.create_subscription(Image, topic, on_frame, qos_profile_sensor_data)
        try:
            self.spin_until(node_has_one, timeout, f"a frame on {topic} that {self.target} tracked too")
        finally:
            self.destroy_subscription(subscription)
        return found[-1]


def run(station: GroundStation, args) -> None:
    station.wait_for_node(args.timeout)
    print(f"{station.target} is up", flush=True)
    if args.set:
        station.set_parameters(args.set, args.timeout)
    if args.tracks <= 0:
        return
    topic = args.image_topic or station.image_topic(args.timeout)
    frame = station.frame_the_node_has(topic, args.timeout)
    stamp = frame.header.stamp
    box = args.box or [frame.width * 3 / 8, frame.height * 3 / 8, frame.width / 4, frame.height / 4]
    print(f"frame {stamp.sec}.{stamp.nanosec:09d} from {topic}", flush=True)

    request = InitTrack.Request(header=frame.header)
    request.x, request.y, request.width, request.height = (float(v) for v in box)
    station.tracks.clear()
    answer = station.call(station.init_client, request, args.timeout)
    if not answer.success:
        raise Failure(f"initialize refused: {answer.message}")
    print(f"initialized track {answer.track_id}: {answer.message}", flush=True)

    seen = 0

    def print_new_tracks() -> bool:
        nonlocal seen
        while station.tracks and seen < args.tracks:
            track = station.tracks.pop(0)
            if track.track_id != answer.track_id:   # the last Tracks of a previous stream
                continue
            seen += 1
            print(f"track {track.track_id} {STATES.get(track.state, track.state)} x={track.x:.1f} "
                  f"y={track.y:.1f} width={track.width:.1f} height={track.height:.1f} score={track.score:.3f} "
                  f"stamp={track.header.stamp.sec}.{track.header.stamp.nanosec:09d}", flush=True)
        return seen >= args.tracks
    station.spin_until(print_new_tracks, args.timeout, f"{args.tracks} Tracks of track {answer.track_id}")

    stopped = station.call(station.stop_client, Trigger.Request(), args.timeout)
    if not stopped.success:
        raise Failure(f"stop refused: {stopped.message}")
    print(f"stopped: {stopped.message}", flush=True)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    station = GroundStation(args.node)
    try:
        run(station, args)
    except Failure as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        station.spinner.shutdown()
        station.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
