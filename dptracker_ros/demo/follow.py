"""dptracker-demo --follow: the night flight filmed from a pan/tilt head that a controller turns towards the track.

The camera is the synthetic generator in this process: each frame of the flight is rendered through the
head's current pan and tilt (``NightSequence.frame(i, gimbal_view(pan, tilt))``) and published at
``--rate`` on ``/camera/image_raw`` with its CameraInfo on ``/camera/camera_info`` (the same header) and
the target's true box on ``/dptracker/ground_truth``. Between two frames the head turns by the newest
rate command of ``/gimbal/rate_cmd`` times the frame interval; a command older than COMMAND_TIMEOUT_S
counts as zero, as a gimbal's watchdog would have it. ``dptracker-node`` tracks and publishes
``~/target_direction``, and ``dptracker-follow-target`` (``follow_controller``) turns it into rate commands.

Open loop is the same flight with the head still: the generator's own boxes. The summary compares the
target's distance from the image centre in both, as a plot (``follow_distance.png``) and as the share
of frames within WITHIN_WIDTHS of the image width.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from dptracker_core.synthetic import NightSequence, NightSequenceConfig, generate_sequence
from dptracker_interfaces.msg import Track
from dptracker_interfaces.srv import InitTrack

from .. import bag_report
from ..conversions import frame_to_image, stamp_to_ns
from ..topics import GROUND_TRUTH_QOS
from .common import NODE_START_WAIT_S, DemoError, Monitor, executable, prepare_flight, stop

IMAGE_TOPIC = "/camera/image_raw"      # the node finds /camera/camera_info beside it
CAMERA_INFO_TOPIC = "/camera/camera_info"
RATE_TOPIC = "/gimbal/rate_cmd"
OPTICAL_FRAME = "camera_optical_frame"
COMMAND_TIMEOUT_S = 0.5
WITHIN_WIDTHS = 0.15
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def camera_info(sequence: NightSequence, header: Header) -> CameraInfo:
    """The generator's camera as a calibration: no distortion, K in OpenCV's pixel convention."""
    k = sequence.intrinsic.copy()
    k[:2, 2] -= 0.5   # the generator puts pixel centres at +0.5, OpenCV at integers
    width, height = sequence.config.width, sequence.config.height
    return CameraInfo(header=header, width=width, height=height, distortion_model="plumb_bob", d=[0.0] * 5,
                      k=k.ravel().tolist(), r=np.eye(3).ravel().tolist(),
                      p=np.column_stack([k, np.zeros(3)]).ravel().tolist())


def follow_sequence(frames: int, seed: int) -> NightSequence:
    """The follow demo's flight: the generator's 640x480 night sequence of that seed."""
    return generate_sequence(NightSequenceConfig(width=640, height=480, num_frames=frames, seed=seed))


def centre_distance(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """Distance of each box centre from the image centre, in image widths."""
    centres = boxes[:, :2] + boxes[:, 2:] / 2
    return np.hypot(centres[:, 0] - width / 2, centres[:, 1] - height / 2) / width


@dataclass
class Flight:
    """What the camera did: per frame the stamp, the true box as filmed, and the head's angles."""

    stamps_ns: list[int] = field(default_factory=list)
    boxes: list[np.ndarray] = field(default_factory=list)
    angles: list[tuple[float, float]] = field(default_factory=list)   # pan, tilt (rad)


class GimbalCamera:
    """The generator on a pan/tilt head, as a ROS camera; spun by the monitor's executor."""

    def __init__(self, monitor: Monitor, sequence: NightSequence):
        self.sequence = sequence
        self.node = monitor.node
        self.spin = monitor.spin
        self.image_publisher = self.node.create_publisher(Image, IMAGE_TOPIC, RELIABLE)
        self.info_publisher = self.node.create_publisher(CameraInfo, CAMERA_INFO_TOPIC, RELIABLE)
        self.truth_publisher = self.node.create_publisher(Track, "/dptracker/ground_truth", GROUND_TRUTH_QOS)
        self.init_client = self.node.create_client(InitTrack, "/dptracker/initialize")
        self.node.create_subscription(Vector3Stamped, RATE_TOPIC, self._on_command, 1)
        self._command: tuple[float, float, float] | None = None   # pan rate, tilt rate, received (monotonic)
        self._sent: tuple = ()   # (publisher, message) of the last frame, for ``_send_again``
        self.tracks = monitor.tracks

    def _on_command(self, msg: Vector3Stamped) -> None:
        self._command = (msg.vector.z, msg.vector.x, time.monotonic())

    def _rates(self) -> tuple[float, float]:
        if self._command is None or time.monotonic() - self._command[2] > COMMAND_TIMEOUT_S:
            return 0.0, 0.0
        return self._command[:2]

    def wait_for_peers(self, processes: list[subprocess.Popen], timeout_s: float) -> None:
        """The node and the monitor on the images, the node on CameraInfo and ground truth, the controller."""
        checks = {"two subscribers of " + IMAGE_TOPIC: lambda: self.image_publisher.get_subscription_count() >= 2,
                  "a subscriber of " + CAMERA_INFO_TOPIC: lambda: self.info_publisher.get_subscription_count() > 0,
                  "a subscriber of the ground truth": lambda: self.truth_publisher.get_subscription_count() > 0,
                  "/dptracker/initialize": self.init_client.service_is_ready,
                  "the controller": lambda: (self.node.count_publishers(RATE_TOPIC) > 0
                                             and self.node.count_subscribers("/dptracker/target_direction") > 0)}
        deadline = time.monotonic() + timeout_s
        for what, ready in checks.items():
            while not ready():
                if any(p.poll() is not None for p in processes):
                    raise DemoError(f"a process of the demo exited while waiting for {what}")
                if time.monotonic() > deadline:
                    raise DemoError(f"no {what} within {timeout_s:.0f} s")
                self.spin(0.05)

    def _publish(self, index: int, pan: float, tilt: float) -> tuple[Header, np.ndarray]:
        view = self.sequence.gimbal_view(pan, tilt)
        image, box = self.sequence.frame(index, view), self.sequence.box(index, view)
        header = Header(stamp=self.node.get_clock().now().to_msg(), frame_id=OPTICAL_FRAME)
        truth = Track(header=header, state=Track.STATE_TRACKING)
        truth.x, truth.y, truth.width, truth.height = (float(v) for v in box)
        self._sent = ((self.info_publisher, camera_info(self.sequence, header)),
                      (self.image_publisher, frame_to_image(image, "rgb", header)), (self.truth_publisher, truth))
        self._send_again()
        return header, box

    def _send_again(self) -> None:
        """Publish the last frame's messages (again)."""
        for publisher, message in self._sent:
            publisher.publish(message)

    def _initialize(self, header: Header, box: np.ndarray) -> None:
        """Start the track on the first frame once the node has it, as a ground station would."""
        stamp = stamp_to_ns(header.stamp)
        started = time.monotonic()
        resent = started
        while stamp not in self.tracks:
            if time.monotonic() > started + 30:
                raise DemoError("no Track of the first frame within 30 s")
            # The first frame can be lost while the node is still matching the camera's writer (seen
            # under load: the node's graph showed no image publisher), so it goes again each second,
            # as a camera keeps sending.
            if time.monotonic() > resent + 1.0:
                self._send_again()
                resent = time.monotonic()
            self.spin(0.02)
        request = InitTrack.Request(header=header)
        request.x, request.y, request.width, request.height = (float(v) for v in box)
        future = self.init_client.call_async(request)
        deadline = time.monotonic() + 10
        while not future.done():
            if time.monotonic() > deadline:
                raise DemoError("/dptracker/initialize did not answer within 10 s")
            self.spin(0.02)
        if not future.result().success:
            raise DemoError(f"/dptracker/initialize refused the first box: {future.result().message}")

    def fly(self, rate: float) -> Flight:
        flight, period = Flight(), 1.0 / rate
        pan = tilt = 0.0
        due = time.monotonic()
        for index in range(len(self.sequence)):
            if index:
                self.spin(max(0.0, due - time.monotonic()))
                pan_rate, tilt_rate = self._rates()
                pan, tilt = pan + pan_rate * period, tilt + tilt_rate * period
            header, box = self._publish(index, pan, tilt)
            flight.stamps_ns.append(stamp_to_ns(header.stamp))
            flight.boxes.append(box)
            flight.angles.append((pan, tilt))
            if index == 0:
                self._initialize(header, box)
                due = time.monotonic()
            due += period
        return flight


def plot_distance(open_loop: np.ndarray, closed_loop: np.ndarray, title: str, path: Path) -> None:
    """Distance from the image centre per frame, head still and head following, with the 15 % line."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = np.arange(len(open_loop))
    figure, axis = plt.subplots(figsize=(10, 4), dpi=120)
    axis.axhspan(0, 100 * WITHIN_WIDTHS, color="tab:green", alpha=0.12, linewidth=0)
    for distance, color, name in ((open_loop, "tab:red", "open loop (head still)"),
                                  (closed_loop, "tab:blue", "closed loop (head following)")):
        axis.plot(frames, 100 * distance, color=color, linewidth=1.4,
                  label=f"{name}: {(distance <= WITHIN_WIDTHS).mean():.1%} of frames within")
    axis.axhline(100 * WITHIN_WIDTHS, color="black", linestyle="--", linewidth=1,
                 label=f"{WITHIN_WIDTHS:.0%} of the image width")
    axis.set_xlabel("frame")
    axis.set_ylabel("target from the image centre (% of width)")
    axis.set_xlim(-0.5, max(len(frames) - 0.5, 0.5))
    axis.set_ylim(bottom=0)
    axis.set_title(title, fontsize=10)
    axis.grid(alpha=0.3)
    axis.legend(loc="upper left", fontsize=8)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def run_flight(sequence: NightSequence, checkpoint: Path, out: Path, rate: float, backend: str,
               gain: float) -> tuple[Monitor, Flight, Path]:
    """Node + controller + the camera on its head; returns what the monitor saw, the flight and the bag."""
    bag = out / "bag"
    node = subprocess.Popen([executable("dptracker-node"), "--ros-args", "-r", f"image:={IMAGE_TOPIC}",
                             "-p", f"checkpoint:={checkpoint}", "-p", f"backend:={backend}",
                             "-p", f"bag_path:={bag}", "-p", "image_qos:=reliable"])
    controller = subprocess.Popen([executable("dptracker-follow-target"), "--ros-args", "-p", f"gain:={gain}"])
    monitor = Monitor()
    monitor.start(IMAGE_TOPIC)
    try:
        camera = GimbalCamera(monitor, sequence)
        print(f"demo: node and controller starting, then flying {len(sequence)} frames at {rate:g} Hz with the "
              f"camera following the track (gain {gain:g}/s)", flush=True)
        monitor.wait_for_track_publisher(node, NODE_START_WAIT_S)
        camera.wait_for_peers([node, controller], NODE_START_WAIT_S)
        flight = camera.fly(rate)
        # The last frame is never dropped (no newer one replaces it): once it has its Track, all are in.
        deadline = time.monotonic() + 30
        while flight.stamps_ns[-1] not in monitor.tracks and time.monotonic() < deadline and node.poll() is None:
            monitor.spin(0.2)
        monitor.spin(1.2)   # one more diagnostics message, with the last frames in it
    finally:
        for process in (controller, node):
            stop(process)
        monitor.stop()
    return monitor, flight, bag


def summarize(sequence: NightSequence, monitor: Monitor, flight: Flight, bag: Path, out: Path) -> dict:
    width, height = sequence.config.width, sequence.config.height
    open_loop = centre_distance(sequence.boxes, width, height)
    closed_loop = centre_distance(np.array(flight.boxes), width, height)
    plot_distance(open_loop, closed_loop, f"{sequence.name}, {len(sequence)} frames: the target's distance from "
                  "the image centre", out / "follow_distance.png")
    states = [monitor.tracks[s][1] for s in flight.stamps_ns if s in monitor.tracks]
    report = json.loads((out / "report" / "summary.json").read_text())
    return {
        "frames": len(flight.stamps_ns),
        "frames_tracking": states.count(Track.STATE_TRACKING),
        "frames_with_direction": report["frames_with_direction"],
        "processed_fps": monitor.processed_fps(),
        "within_widths": WITHIN_WIDTHS,
        "open_loop_within": float((open_loop <= WITHIN_WIDTHS).mean()),
        "closed_loop_within": float((closed_loop <= WITHIN_WIDTHS).mean()),
        "open_loop_distance": open_loop.tolist(),
        "closed_loop_distance": closed_loop.tolist(),
        "head_angles_rad": flight.angles,
        "cle_mean_px": report["cle_mean_px"],
        "bag": str(bag),
        "distance_plot": str(out / "follow_distance.png"),
        "bearing_plot": str(out / "report" / "bearing.png"),
        "cle_plot": str(out / "report" / "cle.png"),
    }


def print_summary(summary: dict) -> None:
    def stats(key):
        distance = 100 * np.array(summary[key])
        return f"mean {distance.mean():.1f} %, max {distance.max():.1f} %"

    print("\n=== DPTracker follow demo summary ===")
    print(f"frames: {summary['frames']} rendered, {summary['frames_tracking']} TRACKING, "
          f"{summary['frames_with_direction']} with a target direction; processed FPS {summary['processed_fps']:.1f}")
    print(f"target within {summary['within_widths']:.0%} of the image width from the centre: open loop "
          f"{summary['open_loop_within']:.1%} of frames, closed loop {summary['closed_loop_within']:.1%}")
    print(f"distance from the centre (of the width): open loop {stats('open_loop_distance')}; "
          f"closed loop {stats('closed_loop_distance')}")
    cle = summary["cle_mean_px"]
    print(f"CLE mean {'n/a' if cle is None else f'{cle:.1f} px'}")
    print(f"bag: {summary['bag']}\ndistance plot: {summary['distance_plot']}\nbearing plot: {summary['bearing_plot']}"
          f"\nCLE plot: {summary['cle_plot']}")


def run(args) -> int:
    """The follow demo with dptracker-demo's parsed arguments (frames, seed, rate, backend, checkpoint, out, gain)."""
    started = time.monotonic()
    try:
        prepare_flight(args.checkpoint, args.backend, args.out)
        sequence = follow_sequence(args.frames, args.seed)
        monitor, flight, bag = run_flight(sequence, args.checkpoint, args.out, args.rate, args.backend, args.gain)
        if bag_report.main([str(bag), "--out", str(args.out / "report")]) != 0:
            raise DemoError(f"the bag report of {bag} failed")
        summary = summarize(sequence, monitor, flight, bag, args.out)
    except DemoError as error:
        print(f"demo: error: {error}", file=sys.stderr)
        return 1
    summary["wall_time_s"] = time.monotonic() - started
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
    print_summary(summary)
    return 0
