"""Helpers for the tests that run dptracker-node over DDS (no tests here; the checkpoint is conftest's
``tiny_checkpoint``).

``NodeProcess`` runs the console script as its own process and always reaps it;
``RosPeer`` is the test's side: an rclpy context of its own with publishers,
subscriptions and clients for the node's interfaces.
"""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

NODE_EXECUTABLE = Path(sys.prefix) / "bin" / "dptracker-node"
FRAME_SIZE = (480, 640)


def run_process_group(command, timeout: float) -> subprocess.CompletedProcess:
    """``subprocess.run`` (text, output captured) in a session of its own: on timeout the whole group is
    killed, so that a demo's node does not outlive its test and answer the next test's calls to a node
    of the same name."""
    with subprocess.Popen([str(c) for c in command], start_new_session=True, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True) as process:
        try:
            stdout, stderr = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
            raise
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def moving_block_frame(index: int, height: int = FRAME_SIZE[0], width: int = FRAME_SIZE[1]) -> np.ndarray:
    """A dark noisy bgr frame with a bright textured block moving right by 4 px per frame."""
    rng = np.random.default_rng(index)
    image = rng.integers(0, 50, (height, width, 3), dtype=np.uint8)
    x = 280 + 4 * index
    image[200:260, x:x + 60] = rng.integers(150, 255, (60, 60, 3), dtype=np.uint8)
    return image


TARGET_BOX = (280.0, 200.0, 60.0, 60.0)   # the block in frame 0
# What a clean start, track and stop must never print: tracebacks, Python warnings, OpenCV's warnings.
NOISE = re.compile(r"Traceback|\w+Warning:|\[ WARN:|^WARN:|imwrite_", re.MULTILINE)


def noise_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if NOISE.search(line)]


class NodeProcess:
    """dptracker-node with the given parameters, output to a log file; killed at exit if still running."""

    def __init__(self, log_path: Path, ros_args: tuple[str, ...] = (), env: dict | None = None,
                 wrapper: tuple[str, ...] = (), **parameters):
        # The torch path unless a test asks for another: "auto" exports graphs first (a minute).
        parameters.setdefault("backend", "torch")
        args = [*wrapper, str(NODE_EXECUTABLE), "--ros-args", *ros_args]
        for name, value in parameters.items():
            text = str(value).lower() if isinstance(value, bool) else str(value)
            args += ["-p", f"{name}:={text}"]
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115  open for the process's life, closed by close()
        env = dict(os.environ if env is None else env, RCUTILS_LOGGING_BUFFERED_STREAM="0", PYTHONUNBUFFERED="1")
        self.process = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT, env=env)

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def running(self) -> bool:
        return self.process.poll() is None

    def stop(self, sig=signal.SIGINT, timeout: float = 30.0) -> int:
        if self.running():
            self.process.send_signal(sig)
        try:
            return self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.close()
            pytest.fail(f"dptracker-node ignored {signal.Signals(sig).name} for {timeout} s:\n{self.output()}")

    def wait_exit(self, timeout: float = 60.0) -> int:
        try:
            return self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.close()
            pytest.fail(f"dptracker-node still running after {timeout} s:\n{self.output()}")

    def close(self) -> None:
        if self.running():
            self.process.kill()
        self.process.wait()
        self._log.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RosPeer:
    """The test's rclpy side: publishes images and ground truth, records what the node publishes."""

    def __init__(self, name: str = "dptracker_test_peer", namespace: str = ""):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import CompressedImage, Image
        from std_srvs.srv import Trigger

        from dptracker_interfaces.msg import Track, TrackError
        from dptracker_interfaces.srv import InitTrack

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.tracks, self.errors, self.diagnostics = [], [], []
        self.track_received_at = []
        reliable = QoSProfile(depth=50)
        self.namespace = namespace   # the node's, e.g. "/uav1"
        node = f"{namespace}/dptracker"
        self.node.create_subscription(Track, f"{node}/track", self._on_track, reliable)
        self.node.create_subscription(TrackError, f"{node}/error", self.errors.append, reliable)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, reliable)
        self.image_publisher = self.node.create_publisher(Image, f"{namespace}/image", QoSProfile(depth=5))
        self.compressed_publisher = self.node.create_publisher(CompressedImage, f"{namespace}/image/compressed",
                                                               QoSProfile(depth=5))
        self.ground_truth_publisher = self.node.create_publisher(Track, f"{node}/ground_truth", reliable)
        self.init_client = self.node.create_client(InitTrack, f"{node}/initialize")
        self.stop_client = self.node.create_client(Trigger, f"{node}/stop")
        self.InitTrack, self.Trigger = InitTrack, Trigger

    def _on_track(self, msg) -> None:
        self.tracks.append(msg)
        self.track_received_at.append(time.monotonic())

    def spin_until(self, predicate, timeout: float, what: str, node: NodeProcess | None = None,
                   fail: bool = True) -> bool:
        """Spin until ``predicate()`` holds; after ``timeout`` s fail the test, or return False."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if node is not None and not node.running():
                pytest.fail(f"dptracker-node exited ({node.process.returncode}) while waiting for {what}:\n"
                            f"{node.output()}")
            if time.monotonic() > deadline:
                if not fail:
                    return False
                pytest.fail(f"timed out after {timeout} s waiting for {what}"
                            + (f"; node output:\n{node.output()}" if node else ""))
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def wait_ready(self, node: NodeProcess, compressed: bool = False, timeout: float = 90.0) -> None:
        def ready():
            return (self.image_publisher.get_subscription_count() > 0
                    and (not compressed or self.compressed_publisher.get_subscription_count() > 0)
                    and self.ground_truth_publisher.get_subscription_count() > 0
                    and self.init_client.service_is_ready() and self.stop_client.service_is_ready()
                    and self.node.count_publishers(f"{self.namespace}/dptracker/track") > 0)
        self.spin_until(ready, timeout, "dptracker-node's topics and services", node)

    def stamp(self):
        return self.node.get_clock().now().to_msg()

    def image_message(self, image: np.ndarray, encoding: str = "bgr8"):
        from sensor_msgs.msg import Image

        msg = Image(height=image.shape[0], width=image.shape[1], encoding=encoding, is_bigendian=0,
                    step=image.shape[1] * image.itemsize * (image.shape[2] if image.ndim == 3 else 1))
        msg.header.stamp = self.stamp()
        msg.header.frame_id = "test_camera"
        msg.data = image.tobytes()
        return msg

    def publish_and_wait_track(self, msg, node: NodeProcess, publisher=None, timeout: float = 30.0):
        """Publish an image message and return the Track that carries its header."""
        (publisher or self.image_publisher).publish(msg)
        match = []

        def arrived():
            match.extend(t for t in self.tracks if t.header.stamp == msg.header.stamp)
            return bool(match)
        self.spin_until(arrived, timeout, f"the Track of frame {msg.header.stamp}", node)
        return match[0]

    def call(self, client, request, node: NodeProcess | None = None, timeout: float = 30.0, attempts: int = 1):
        """The service's response. With ``attempts`` > 1 (idempotent requests only) the request is sent
        again when no response came in timeout / attempts: a server that has not yet discovered the
        client's response reader drops the response ("failed to send response (timeout)")."""
        for attempt in range(1, attempts + 1):
            future = client.call_async(request)
            if self.spin_until(future.done, timeout / attempts, f"a response of {client.srv_name}", node,
                               fail=attempt == attempts):
                return future.result()
            client.remove_pending_request(future)

    def initialize(self, header, box, node: NodeProcess | None = None, attempts: int = 1):
        """``attempts`` > 1 only for a request that is refused whatever happens (see ``call``)."""
        request = self.InitTrack.Request(header=header)
        request.x, request.y, request.width, request.height = (float(v) for v in box)
        return self.call(self.init_client, request, node, attempts=attempts)

    def wait_diagnostic(self, text: str, node: NodeProcess, timeout: float = 10.0):
        """The first diagnostics status published from now on whose message contains ``text``."""
        start = len(self.diagnostics)
        found = []

        def seen():
            found.extend(s for array in self.diagnostics[start:] for s in array.status
                         if s.name.startswith("dptracker") and s.hardware_id == f"{self.namespace}/dptracker"
                         and text in s.message)
            return bool(found)
        self.spin_until(seen, timeout, f"a /diagnostics message containing {text!r}", node)
        return found[0]

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Lifecycle:
    """Clients of ~/change_state and ~/get_state of the node in ``peer``'s namespace."""

    def __init__(self, peer: RosPeer):
        from lifecycle_msgs.srv import ChangeState, GetState

        self.peer = peer
        base = f"{peer.namespace}/dptracker"
        self.change_client = peer.node.create_client(ChangeState, f"{base}/change_state")
        self.get_client = peer.node.create_client(GetState, f"{base}/get_state")

    def wait_ready(self, node: NodeProcess) -> None:
        self.peer.spin_until(lambda: self.change_client.service_is_ready() and self.get_client.service_is_ready(),
                             60, "the lifecycle services", node)

    def state(self, node: NodeProcess) -> str:
        from lifecycle_msgs.srv import GetState

        return self.peer.call(self.get_client, GetState.Request(), node, attempts=3).current_state.label

    def change(self, transition: str, node: NodeProcess) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        request = ChangeState.Request(transition=Transition(id=getattr(Transition, f"TRANSITION_{transition}")))
        return self.peer.call(self.change_client, request, node, timeout=120).success
