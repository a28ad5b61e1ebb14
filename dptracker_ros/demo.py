"""dptracker-demo: the whole mission in one command (``make demo``).

Inside the private network namespace that ``make demo`` provides, it starts
``dptracker-node`` with the bundled model (recording a bag), plays a night flight
with ``dptracker-play`` at 10 Hz (a synthetic clip made on the fly from a fixed
seed, with ground truth; or ``--video`` with ``--box``), lets the player call
``/dptracker/initialize`` with the first frame's box and stamp as a ground station
would, follows the tracks while they come, and at the end runs the bag report and
prints a summary: frames, processed FPS, latency, CLE, success rate, precision and
success AUC, and where the bag, the CLE plot and the contact sheet are.

With ``--follow`` the flight is filmed from a pan/tilt head that ``examples/follow_target.py``
turns towards the track, against the same flight with the head still (``dptracker_ros.follow``).
"""
from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from dptracker_core.assets import bundled_checkpoint
from dptracker_core.box_files import read_boxes
from dptracker_core.eval.metrics import sequence_curves
from dptracker_core.model import CheckpointError, build_model, load_checkpoint
from dptracker_core.synthetic import NightSequenceConfig, generate_sequence, write_clip
from dptracker_core.tracker.default_path import export_default_path
from dptracker_interfaces.msg import Track

from . import bag_report
from .console.main import DEFAULT_PORT as DEFAULT_CONSOLE_PORT
from .console.main import console_url
from .conversions import stamp_to_ns
from .play import read_frames

DEMO_SEED = 20260
CLIP_FRAMES = 150
RATE_HZ = 10.0
GROUND_TRUTH_FILE = "groundtruth.txt"

# How long the node may take to come up (load the model, subscribe) on a busy machine.
NODE_START_WAIT_S = 600


class DemoError(RuntimeError):
    """A demo step that cannot go on; said in one line."""


def check_model(checkpoint: Path):
    """The model of ``checkpoint``, loaded, or a DemoError saying why not."""
    if not checkpoint.is_file():
        raise DemoError(f"the default model {checkpoint} is missing (train it: tools/train_bundled_model.sh, "
                        "or pass --checkpoint)")
    model = build_model("t", mine=False)
    try:
        load_checkpoint(model, checkpoint)
    except CheckpointError as error:
        raise DemoError(f"the default model does not load: {error}") from None
    return model


def prepare_flight(checkpoint: Path, backend: str, out: Path, render=None):
    """What every demo flight needs first: a model that loads, its graphs (else the node would track on
    torch while it exports, and the flight's figures would be torch's), an output folder without an old
    bag. ``render()``, if given, runs meanwhile (the export runs in a child process, so a flight is
    rendered on the other core); its result is returned."""
    model = check_model(checkpoint)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("bag", "report"):
        shutil.rmtree(out / stale, ignore_errors=True)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        exporting = pool.submit(export_default_path, checkpoint, backend, model,
                                lambda line: print(f"demo: {line}", flush=True))
        rendered = render() if render else None
        exporting.result()
    return rendered


def write_synthetic_clip(directory: Path, frames: int, seed: int) -> Path:
    """A night flight from the generator as PNG frames (lossless) plus its ground truth."""
    sequence = generate_sequence(NightSequenceConfig(width=640, height=480, num_frames=frames, seed=seed))
    return write_clip(directory, sequence, directory / GROUND_TRUTH_FILE)


def read_clip(source: Path) -> list[np.ndarray]:
    """The clip's frames as RGB, as the player reads them."""
    return [cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) for bgr in read_frames(source)]


@dataclass
class Monitor:
    """Follows the run from outside the node, as an operator's screen would."""

    image_stamps: list[int] = field(default_factory=list)
    tracks: dict[int, tuple] = field(default_factory=dict)
    track_arrivals: list[float] = field(default_factory=list)
    diagnostics: dict[str, str] = field(default_factory=dict)

    def start(self, image_topic: str):
        rclpy.init()
        self.node = rclpy.create_node("dptracker_demo")
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Image, image_topic,
                                      lambda m: self.image_stamps.append(stamp_to_ns(m.header.stamp)), reliable)
        self.track_subscription = self.node.create_subscription(Track, "/dptracker/track", self._on_track, reliable)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def _on_track(self, msg) -> None:
        self.tracks[stamp_to_ns(msg.header.stamp)] = (msg.track_id, msg.state, (msg.x, msg.y, msg.width, msg.height))
        if msg.track_id:
            self.track_arrivals.append(time.monotonic())

    def processed_fps(self) -> float:
        arrivals = self.track_arrivals
        return (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else float("nan")

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name.startswith("dptracker"):
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def all_frames_handled(self) -> bool:
        """Whether the newest frame seen has its track: the node tracks frames in order and drops only a
        frame that a newer one replaced, so then it is done with every frame (some may have no track)."""
        return bool(self.image_stamps) and self.image_stamps[-1] in self.tracks

    def tracked_boxes(self) -> dict[int, tuple]:
        """Frame index (in sending order) -> tracked box, for the frames of a track."""
        index_of = {stamp: index for index, stamp in enumerate(self.image_stamps)}
        return {index_of[stamp]: box for stamp, (track_id, _, box) in self.tracks.items()
                if stamp in index_of and track_id != 0}

    def wait_for_track_publisher(self, node: subprocess.Popen, timeout_s: float) -> None:
        """Spin until the node's track publisher is matched: tracks sent before that would never arrive."""
        deadline = time.monotonic() + timeout_s
        while self.track_subscription.get_publisher_count() == 0:
            if node.poll() is not None:
                raise DemoError(f"dptracker-node exited with code {node.returncode}")
            if time.monotonic() > deadline:
                raise DemoError(f"dptracker-node published no tracks within {timeout_s:.0f} s")
            self.spin(0.1)

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def stop(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown()


def _executable(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def start_console(listening: socket.socket) -> subprocess.Popen:
    """dptracker-console for the demo's node, serving on ``listening`` (bound already: the URL works at once)."""
    token = secrets.token_urlsafe(24)   # chosen here, so that the demo can print the URL itself
    console = subprocess.Popen([_executable("dptracker-console"), "--listen-fd", str(listening.fileno())],
                               pass_fds=(listening.fileno(),), env=dict(os.environ, DPTRACKER_CONSOLE_TOKEN=token))
    print(f"demo: console: open {console_url(*listening.getsockname()[:2], token)}", flush=True)
    return console


def run_mission(source: Path, ground_truth: Path | None, box: str | None, checkpoint: Path, out: Path,
                rate: float, console_socket: socket.socket | None = None,
                backend: str = "auto") -> tuple[Monitor, Path]:
    """Node + player + monitor (+ the console); returns what the monitor saw and the bag."""
    bag = out / "bag"
    node = subprocess.Popen([_executable("dptracker-node"), "--ros-args", "-p", f"checkpoint:={checkpoint}",
                             "-p", f"backend:={backend}",
                             "-p", f"bag_path:={bag}", "-p", "image_qos:=reliable"])
    console = start_console(console_socket) if console_socket is not None else None
    monitor = Monitor()
    monitor.start("image")
    try:
        # Image subscribers: the node and this monitor, so that the monitor sees every frame (and the console).
        play_command = [_executable("dptracker-play"), str(source), "--rate", str(rate), "--qos", "reliable",
                        "--wait", str(NODE_START_WAIT_S), "--subscribers", str(2 if console is None else 3)]
        play_command += ["--ground-truth", str(ground_truth), "--init"] if ground_truth else ["--init-box", box]
        print(f"demo: node starting, then playing {source} at {rate:g} Hz", flush=True)
        monitor.wait_for_track_publisher(node, NODE_START_WAIT_S)
        player = subprocess.Popen(play_command)
        last_report = time.monotonic()
        while player.poll() is None:
            monitor.spin(0.2)
            if node.poll() is not None:
                raise DemoError(f"dptracker-node exited with code {node.returncode}")
            if time.monotonic() - last_report >= 2.0:
                last_report = time.monotonic()
                print(f"demo: {len(monitor.image_stamps)} frames sent, {len(monitor.tracks)} tracks received, "
                      f"{monitor.processed_fps():.1f} fps, CLE mean {monitor.diagnostics.get('cle_mean_px', '-')} px",
                      flush=True)
        if player.returncode != 0:
            raise DemoError(f"dptracker-play exited with code {player.returncode}")
        # The newest frames may still be in the tracker: wait for them, then stop the node at once (a node
        # left without frames warns that its camera is silent).
        deadline = time.monotonic() + 30
        while not monitor.all_frames_handled() and time.monotonic() < deadline and node.poll() is None:
            monitor.spin(0.2)
        monitor.spin(1.2)   # one more diagnostics message, with the last frames in it
    finally:
        for process in (node, console):
            if process is not None and process.poll() is None:
                process.send_signal(signal.SIGINT)
                process.wait(timeout=30)
        monitor.stop()
    return monitor, bag


def contact_sheet(frames: list[np.ndarray], predicted: dict[int, tuple], truth: np.ndarray | None,
                  path: Path, tiles: int = 8) -> None:
    """Tracked frames spread over the clip, predicted box red, ground truth green."""
    candidates = sorted(predicted) or list(range(len(frames)))
    indices = [candidates[i] for i in np.linspace(0, len(candidates) - 1, tiles).round().astype(int)]
    images = []
    for index in indices:
        image = cv2.cvtColor(frames[index], cv2.COLOR_RGB2BGR)
        if truth is not None:
            x, y, w, h = truth[index]
            cv2.rectangle(image, (int(x), int(y)), (int(x + w), int(y + h)), (0, 255, 0), 2)
        if index in predicted:
            x, y, w, h = predicted[index]
            cv2.rectangle(image, (int(x), int(y)), (int(x + w), int(y + h)), (0, 0, 255), 2)
        cv2.putText(image, f"frame {index + 1}", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 255), 2)
        images.append(cv2.resize(image, (320, 240)))
    rows = [np.hstack(images[i:i + 4]) for i in range(0, len(images), 4)]
    cv2.imwrite(str(path), np.vstack(rows))


def summarize(monitor: Monitor, truth: np.ndarray | None, bag: Path, report_dir: Path) -> dict:
    """The run's figures, from the bag report and what the monitor saw."""
    report = json.loads((report_dir / "summary.json").read_text())
    tracked = monitor.tracked_boxes()
    summary = {
        "frames": len(monitor.image_stamps),
        "frames_tracked": len(tracked),
        "processed_fps": monitor.processed_fps(),
        "latency_median_ms": float(monitor.diagnostics.get("latency_median_ms", "nan")),
        "latency_p95_ms": float(monitor.diagnostics.get("latency_p95_ms", "nan")),
        "cle_mean_px": report["cle_mean_px"],
        "success_rate": report["success_rate"],
        "bag": str(bag),
        "cle_plot": str(report_dir / "cle.png"),
    }
    if truth is not None and tracked:
        indices = sorted(tracked)
        scores = sequence_curves(truth[indices], np.array([tracked[i] for i in indices])).scores()
        summary.update(precision_20px=scores["precision"], success_auc=scores["success"])
    return summary


def print_summary(summary: dict) -> None:
    def fmt(key, spec, scale=1.0, unit=""):
        value = summary.get(key)
        return "n/a" if value is None or math.isnan(value) else f"{value * scale:{spec}}{unit}"

    print("\n=== DPTracker demo summary ===")
    print(f"frames: {summary['frames']} sent, {summary['frames_tracked']} tracked; "
          f"processed FPS {fmt('processed_fps', '.1f')}")
    print(f"latency (stamp to track): median {fmt('latency_median_ms', '.1f', unit=' ms')}, "
          f"p95 {fmt('latency_p95_ms', '.1f', unit=' ms')}")
    print(f"CLE mean {fmt('cle_mean_px', '.1f', unit=' px')}; success rate (CLE <= 20 px) "
          f"{fmt('success_rate', '.1f', 100, '%')}")
    print(f"precision @20 px {fmt('precision_20px', '.1f', unit='%')}; success AUC {fmt('success_auc', '.1f', unit='%')}")
    print(f"bag: {summary['bag']}\nCLE plot: {summary['cle_plot']}\ncontact sheet: {summary['contact_sheet']}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Track a night flight end to end through ROS 2.")
    parser.add_argument("--video", type=Path, help="your own clip (video file or image folder) instead of the "
                        "synthetic night flight")
    parser.add_argument("--box", help="X,Y,W,H of the target in the first frame of --video")
    parser.add_argument("--checkpoint", type=Path, default=bundled_checkpoint("t"))
    parser.add_argument("--frames", type=int, default=CLIP_FRAMES, help="length of the synthetic clip")
    parser.add_argument("--seed", type=int, default=DEMO_SEED)
    parser.add_argument("--rate", type=float, default=RATE_HZ)
    parser.add_argument("--backend", default="auto", help="the node's backend (default auto: its default path)")
    parser.add_argument("--out", type=Path, default=Path("demo_output"))
    parser.add_argument("--console", action="store_true", help="also start dptracker-console and print its URL")
    parser.add_argument("--console-port", type=int, default=DEFAULT_CONSOLE_PORT,
                        help="its port on 127.0.0.1 of the demo's own network namespace (without --console-fd)")
    parser.add_argument("--console-fd", type=int, help="serve the console on this inherited listening socket "
                        "(make demo CONSOLE=1: one bound outside the private network namespace, for your browser)")
    parser.add_argument("--follow", action="store_true", help="closed loop: a controller turns the synthetic "
                        "camera towards the track (examples/follow_target.py), compared with the camera still")
    parser.add_argument("--gain", type=float, default=1.5, help="with --follow: the controller's gain, 1/s")
    args = parser.parse_args(argv)
    if bool(args.video) != bool(args.box):
        parser.error("--video and --box go together")
    if args.follow and (args.video or args.console):
        parser.error("--follow renders its own flight and runs without the console: no --video, --console")
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        print("demo: error: run me through make demo (a private network namespace)", file=sys.stderr)
        return 2
    if args.follow:
        from . import follow  # builds on this module, so imported here
        return follow.main(args)
    started = time.monotonic()
    try:
        def render() -> Path:
            print(f"demo: rendering a {args.frames}-frame synthetic night flight (seed {args.seed})", flush=True)
            return write_synthetic_clip(args.out / "clip", args.frames, args.seed)
        rendered = prepare_flight(args.checkpoint, args.backend, args.out, None if args.video else render)
        source, ground_truth = (args.video, None) if args.video else (rendered, rendered / GROUND_TRUTH_FILE)
        console_socket = None
        if args.console:
            console_socket = (socket.socket(fileno=args.console_fd) if args.console_fd is not None
                              else socket.create_server(("127.0.0.1", args.console_port)))
        monitor, bag = run_mission(source, ground_truth, args.box, args.checkpoint, args.out, args.rate,
                                   console_socket, args.backend)
        if bag_report.main([str(bag), "--out", str(args.out / "report")]) != 0:
            raise DemoError(f"the bag report of {bag} failed")
        truth = read_boxes(ground_truth) if ground_truth else None
        summary = summarize(monitor, truth, bag, args.out / "report")
        frames = read_clip(source)
        if len(monitor.image_stamps) != len(frames):
            raise DemoError(f"saw {len(monitor.image_stamps)} of the {len(frames)} frames played: "
                            "cannot match tracks to frames")
        summary["contact_sheet"] = str(args.out / "contact_sheet.png")
        contact_sheet(frames, monitor.tracked_boxes(), truth, args.out / "contact_sheet.png")
    except DemoError as error:
        print(f"demo: error: {error}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):   # Ctrl-C, or SIGTERM through rclpy's handler
        print("demo: stopped before the end of the flight", file=sys.stderr)
        return 130
    summary["wall_time_s"] = time.monotonic() - started
    summary["image_stamps_ns"] = monitor.image_stamps   # frame order, to match the bag's stamps
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
    print_summary(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
