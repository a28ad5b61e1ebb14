"""dptracker-play: publish an image folder or a video as a camera, with its ground truth.

Frames go out as sensor_msgs/Image (bgr8 or rgb8) at ``--rate``; each frame's
ground-truth box (one ``x,y,w,h`` line per frame, e.g. UAVDark135's
``anno/<seq>.txt``) goes to the tracker's ``~/ground_truth`` topic as a Track
with the same stamp, so the tracker publishes its per-frame error. With
``--init`` the first frame's box and stamp are sent to the initialize service.
The player waits for the subscribers (and the service) before the first frame
and exits after the last.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from dptracker_core.box_files import read_boxes
from dptracker_interfaces.msg import Track
from dptracker_interfaces.srv import InitTrack

from .conversions import frame_to_image
from .topics import GROUND_TRUTH_QOS

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"}
RELIABLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


class PlayError(RuntimeError):
    """The sequence cannot be played, with the reason."""


def read_frames(source: Path) -> Iterator[np.ndarray]:
    """BGR frames of an image folder (sorted by name) or of a video file."""
    if source.is_dir():
        paths = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not paths:
            raise PlayError(f"{source}: no image files ({', '.join(sorted(IMAGE_SUFFIXES))})")
        for path in paths:
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise PlayError(f"{path}: cannot read image")
            yield image
        return
    capture = cv2.VideoCapture(str(source))
    if not capture.isOpened():
        raise PlayError(f"{source}: not an image folder or a readable video file")
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                return
            yield image
    finally:
        capture.release()


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="dptracker-play", description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="image folder or video file")
    parser.add_argument("--ground-truth", type=Path, help="x,y,w,h per line, one line per frame")
    parser.add_argument("--rate", type=float, default=30.0, help="frames per second (default 30)")
    parser.add_argument("--encoding", choices=("bgr8", "rgb8"), default="bgr8")
    parser.add_argument("--frame-id", default="camera")
    parser.add_argument("--image-topic", default="image")
    parser.add_argument("--ground-truth-topic", default="/dptracker/ground_truth")
    parser.add_argument("--init", action="store_true", help="initialize the tracker on the first frame's box")
    parser.add_argument("--init-box", type=_box_argument, metavar="X,Y,W,H",
                        help="initialize on this box of the first frame (implies --init; for clips without ground truth)")
    parser.add_argument("--init-service", default="/dptracker/initialize")
    parser.add_argument("--track-topic", default="/dptracker/track",
                        help="with --init: the first frame's Track here shows the tracker has the frame")
    parser.add_argument("--qos", choices=("reliable", "sensor_data"), default="reliable",
                        help="image publisher QoS (default reliable, as REP-2003 asks of camera drivers)")
    parser.add_argument("--max-frames", type=int, help="stop after this many frames")
    parser.add_argument("--wait", type=float, default=10.0, help="seconds to wait for subscribers (default 10)")
    parser.add_argument("--subscribers", type=int, default=1,
                        help="image subscribers to wait for before the first frame (default 1)")
    args = parser.parse_args(argv)
    args.init = args.init or args.init_box is not None
    if args.init and args.ground_truth is None and args.init_box is None:
        parser.error("--init needs --ground-truth or --init-box (the first frame's box)")
    if args.rate <= 0:
        parser.error("--rate must be positive")
    return args


def _box_argument(text: str) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,W,H, got {text!r}") from None
    return x, y, w, h


class Player:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.node = rclpy.create_node("dptracker_play")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        image_qos = RELIABLE_QOS if args.qos == "reliable" else qos_profile_sensor_data
        self.image_publisher = self.node.create_publisher(Image, args.image_topic, image_qos)
        self.ground_truth_publisher = (self.node.create_publisher(Track, args.ground_truth_topic, GROUND_TRUTH_QOS)
                                       if args.ground_truth else None)
        self.init_client = self.node.create_client(InitTrack, args.init_service) if args.init else None
        self.tracked_stamps: set[tuple[int, int]] = set()
        if args.init:
            self.node.create_subscription(Track, args.track_topic, self._on_track, RELIABLE_QOS)

    def _on_track(self, msg: Track) -> None:
        self.tracked_stamps.add((msg.header.stamp.sec, msg.header.stamp.nanosec))

    def _spin_until(self, done, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(remaining, 0.05))
        return True

    def wait_for_peers(self) -> None:
        peers = [(f"{self.args.subscribers} subscriber(s) of " + self.image_publisher.topic_name,
                  lambda: self.image_publisher.get_subscription_count() >= self.args.subscribers)]
        if self.ground_truth_publisher:
            peers.append(("a subscriber of " + self.ground_truth_publisher.topic_name,
                          lambda: self.ground_truth_publisher.get_subscription_count() > 0))
        if self.init_client:
            peers.append(("the service " + self.init_client.srv_name, self.init_client.service_is_ready))
        for what, ready in peers:
            if not self._spin_until(ready, self.args.wait):
                raise PlayError(f"no {what} after {self.args.wait:g} s")

    def initialize(self, header, box) -> None:
        # The request may overtake the (large) image on the wire: wait until the tracker has answered
        # for the frame, else it would refuse the box for want of a frame.
        stamp = (header.stamp.sec, header.stamp.nanosec)
        if not self._spin_until(lambda: stamp in self.tracked_stamps, 10.0):
            self.node.get_logger().warning(f"no Track of the first frame on {self.args.track_topic} within 10 s")
        request = InitTrack.Request(header=header)
        request.x, request.y, request.width, request.height = (float(v) for v in box)
        future = self.init_client.call_async(request)
        if not self._spin_until(future.done, 10.0):
            raise PlayError(f"{self.init_client.srv_name} did not answer within 10 s")
        response = future.result()
        if not response.success:
            raise PlayError(f"{self.init_client.srv_name} refused the first box: {response.message}")
        self.node.get_logger().info(f"initialized track {response.track_id}: {response.message}")

    def play(self) -> int:
        args = self.args
        boxes = read_boxes(args.ground_truth) if args.ground_truth else None
        self.wait_for_peers()
        color = args.encoding[:3]
        period = 1.0 / args.rate
        next_time = time.monotonic()
        count = 0
        for index, bgr in enumerate(read_frames(args.source)):
            if args.max_frames is not None and index >= args.max_frames:
                break
            self._spin_until(lambda due=next_time: time.monotonic() >= due, max(0.0, next_time - time.monotonic()))
            next_time += period
            image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if color == "rgb" else bgr
            header = Header(stamp=self.node.get_clock().now().to_msg(), frame_id=args.frame_id)
            msg = frame_to_image(image, color, header)
            self.image_publisher.publish(msg)
            box = boxes[index] if boxes is not None and index < len(boxes) else None
            if box is not None:
                self.ground_truth_publisher.publish(self._ground_truth(msg.header, box))
            if index == 0 and self.init_client:
                box = args.init_box or box
                if box is None or not all(math.isfinite(v) for v in box):
                    raise PlayError(f"{args.ground_truth}: no valid box for the first frame")
                self.initialize(msg.header, box)
            count += 1
        # Let reliable messages still in flight reach the subscribers before the process ends.
        self._spin_until(lambda: False, 0.5)
        self.node.get_logger().info(f"published {count} frames of {args.source}")
        return count

    @staticmethod
    def _ground_truth(header, box) -> Track:
        msg = Track(header=header)
        visible = all(math.isfinite(v) for v in box) and box[2] > 0 and box[3] > 0
        msg.state = Track.STATE_TRACKING if visible else Track.STATE_IDLE
        if visible:
            msg.x, msg.y, msg.width, msg.height = (float(v) for v in box)
        return msg


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    player = Player(args)
    try:
        player.play()
    except PlayError as error:
        print(f"dptracker-play: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        player.node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
