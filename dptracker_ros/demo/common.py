"""What both demo flights share: the model check and export, the package's executables, the monitor."""
from __future__ import annotations

import concurrent.futures
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from dptracker_core.model import CheckpointError, build_model, load_checkpoint
from dptracker_core.tracker.default_path import export_default_path
from dptracker_interfaces.msg import Track

from ..conversions import stamp_to_ns

# How long the node may take to come up (load the model, subscribe) on a busy machine.
NODE_START_WAIT_S = 600


class DemoError(RuntimeError):
    """A demo step that cannot go on; said in one line."""


def executable(name: str) -> str:
    """The package's executable ``name``: beside the running one (a venv's bin/, a colcon install's
    lib/dptracker_ros/), else beside the interpreter (``python -m``)."""
    beside = Path(sys.argv[0]).parent / name
    return str(beside if beside.is_file() else Path(sys.executable).with_name(name))


def stop(process: subprocess.Popen) -> None:
    """SIGINT, as Ctrl-C would; killed when it has not ended 30 s later."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            raise DemoError(f"{process.args[0]} did not end within 30 s of SIGINT, killed") from None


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
