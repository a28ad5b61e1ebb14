"""The night flight: ``dptracker-demo`` without ``--follow`` (``make demo``).

Inside the private network namespace that ``make demo`` provides, it starts
``dptracker-node`` with the bundled model (recording a bag), plays a night flight
with ``dptracker-play`` at 10 Hz (a synthetic clip made on the fly from a fixed
seed, with ground truth; or ``--video`` with ``--box``), lets the player call
``/dptracker/initialize`` with the first frame's box and stamp as a ground station
would, follows the tracks while they come, and at the end runs the bag report and
prints a summary: frames, processed FPS, latency, CLE, success rate, precision and
success AUC, and where the bag, the CLE plot and the contact sheet are.
"""
from __future__ import annotations

import json
import math
import os
import secrets
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from rclpy.executors import ExternalShutdownException

from dptracker_core.box_files import read_boxes
from dptracker_core.eval.metrics import sequence_curves
from dptracker_core.synthetic import NightSequenceConfig, generate_sequence, write_clip

from .. import bag_report
from ..console.main import console_url
from ..play import read_frames
from .common import NODE_START_WAIT_S, DemoError, Monitor, executable, prepare_flight, stop

GROUND_TRUTH_FILE = "groundtruth.txt"


def write_synthetic_clip(directory: Path, frames: int, seed: int) -> Path:
    """A night flight from the generator as PNG frames (lossless) plus its ground truth."""
    sequence = generate_sequence(NightSequenceConfig(width=640, height=480, num_frames=frames, seed=seed))
    return write_clip(directory, sequence, directory / GROUND_TRUTH_FILE)


def read_clip(source: Path) -> list[np.ndarray]:
    """The clip's frames as RGB, as the player reads them."""
    return [cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) for bgr in read_frames(source)]


def start_console(listening: socket.socket) -> subprocess.Popen:
    """dptracker-console for the demo's node, serving on ``listening`` (bound already: the URL works at once)."""
    token = secrets.token_urlsafe(24)   # chosen here, so that the demo can print the URL itself
    console = subprocess.Popen([executable("dptracker-console"), "--listen-fd", str(listening.fileno())],
                               pass_fds=(listening.fileno(),), env=dict(os.environ, DPTRACKER_CONSOLE_TOKEN=token))
    print(f"demo: console: open {console_url(*listening.getsockname()[:2], token)}", flush=True)
    return console


def run_mission(source: Path, ground_truth: Path | None, box: str | None, checkpoint: Path, out: Path,
                rate: float, console_socket: socket.socket | None = None,
                backend: str = "auto") -> tuple[Monitor, Path]:
    """Node + player + monitor (+ the console); returns what the monitor saw and the bag."""
    bag = out / "bag"
    node = subprocess.Popen([executable("dptracker-node"), "--ros-args", "-p", f"checkpoint:={checkpoint}",
                             "-p", f"backend:={backend}",
                             "-p", f"bag_path:={bag}", "-p", "image_qos:=reliable"])
    console = start_console(console_socket) if console_socket is not None else None
    monitor = Monitor()
    monitor.start("image")
    try:
        # Image subscribers: the node and this monitor, so that the monitor sees every frame (and the console).
        play_command = [executable("dptracker-play"), str(source), "--rate", str(rate), "--qos", "reliable",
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
            if process is not None:
                stop(process)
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


def run(args) -> int:
    """The night flight with dptracker-demo's parsed arguments."""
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

