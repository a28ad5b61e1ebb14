"""Latency of dptracker-node under a 640x480 camera (a benchmark, not a test).

Run inside the private network namespace, e.g.

    tools/netns_run.sh .venv/bin/python tools/bench_node_latency.py --seconds 60 --rate 30

It starts dptracker-node (random T weights unless --checkpoint is given),
publishes bgr8 frames stamped at publish time, and for every Track computes
latency = receive time - image stamp (an upper bound of the node's publish time
- stamp). Reported: median and p95 of that latency minus the tracker's own
median time (the node's inference_median_ms), the same with the time frames wait
for the busy worker also taken out per frame (the ROS layer alone), latency in the first
vs the last 10 s, frames dropped, and the node's RSS after init, at 5 s and after the run.
With --leaving (and the bundled model, --checkpoint bundled), the target leaves the view for 2 s every 10 s
and comes back elsewhere: also how soon each return is TRACKING on it again, e.g.

    tools/netns_run.sh .venv/bin/python tools/bench_node_latency.py --seconds 60 --rate 10 --leaving --checkpoint bundled
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Image

from dptracker_core.eval.confidence import on_target as frames_on_target
from dptracker_interfaces.msg import Track
from dptracker_interfaces.srv import InitTrack
from dptracker_ros.demo.leaving_target import PLACES, LeavingTarget

NODE = Path(sys.prefix) / "bin" / "dptracker-node"
HEIGHT, WIDTH = 480, 640
BOX = (280.0, 200.0, 60.0, 60.0)


def camera_frames(count: int = 30) -> list[bytes]:
    """bgr8 frames of a bright block moving over dark noise, rendered once."""
    frames = []
    for index in range(count):
        rng = np.random.default_rng(index)
        image = rng.integers(0, 50, (HEIGHT, WIDTH, 3), dtype=np.uint8)
        x = 280 + 2 * (index if index < count // 2 else count - index)
        image[200:260, x:x + 60] = rng.integers(150, 255, (60, 60, 3), dtype=np.uint8)
        frames.append(image.tobytes())
    return frames


class Bench:
    def __init__(self):
        self.node = rclpy.create_node("dptracker_latency_bench")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.samples: list[tuple[float, float]] = []   # (seconds since start, latency s)
        self.diagnostics: dict[str, str] = {}
        self.node.create_subscription(Track, "/dptracker/track", self._on_track, QoSProfile(depth=100))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, QoSProfile(depth=10))
        self.publisher = self.node.create_publisher(Image, "/image", QoSProfile(depth=5))
        self.init_client = self.node.create_client(InitTrack, "/dptracker/initialize")
        self.started = time.monotonic()
        self.last_stamp_ns = 0
        self.stamped_index: dict[int, int] = {}            # image stamp -> frame index, of the timed run
        self.indexed_tracks: list[tuple[int, Track]] = []   # (frame index, Track) of the timed run

    @staticmethod
    def stamp_ns(msg) -> int:
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def _on_track(self, msg: Track) -> None:
        stamp_ns = self.stamp_ns(msg)
        self.last_stamp_ns = stamp_ns
        if msg.track_id:
            now_ns = self.node.get_clock().now().nanoseconds
            self.samples.append((time.monotonic() - self.started, (now_ns - stamp_ns) * 1e-9))
            if stamp_ns in self.stamped_index:
                self.indexed_tracks.append((self.stamped_index[stamp_ns], msg))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith("dptracker"):
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def spin_until(self, done, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                raise SystemExit(f"timed out waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        until = time.monotonic() + seconds
        while time.monotonic() < until:
            self.executor.spin_once(timeout_sec=0.05)

    def publish(self, data: bytes) -> Image:
        msg = Image(height=HEIGHT, width=WIDTH, encoding="bgr8", step=WIDTH * 3)
        msg.data = data
        msg.header.frame_id = "bench_camera"
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(msg)
        return msg


def median_ms(values) -> float:
    return float(np.median(values) * 1e3) if len(values) else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--checkpoint", type=Path, help="weights (default: random T weights in a temp file; "
                        "'bundled': the bundled model)")
    parser.add_argument("--node-arg", action="append", default=[], metavar="NAME:=VALUE",
                        help="extra node parameter, e.g. --node-arg backend:=openvino")
    parser.add_argument("--leaving", action="store_true",
                        help="the target leaves the view for 2 s every 10 s and comes back elsewhere "
                             "(dptracker_ros.demo.leaving_target); also reports how soon each return is TRACKING")
    args = parser.parse_args()
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        raise SystemExit("run inside the namespace: tools/netns_run.sh .venv/bin/python tools/bench_node_latency.py")

    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = args.checkpoint
        if checkpoint == Path("bundled"):
            from dptracker_core.assets import bundled_checkpoint

            checkpoint = bundled_checkpoint("t")
        elif checkpoint is None:
            import torch

            from dptracker_core.model import build_model, save_checkpoint

            torch.manual_seed(0)
            checkpoint = Path(tmp) / "random_t.pth"
            save_checkpoint(checkpoint, build_model("t", mine=False))
        command = [str(NODE), "--ros-args", "-p", f"checkpoint:={checkpoint}"]
        for extra in args.node_arg:
            command += ["-p", extra]
        launched = time.monotonic()
        node = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        rclpy.init()
        bench = Bench()
        try:
            return run(bench, node, args, launched)
        finally:
            node.terminate()
            node.wait(30)
            bench.node.destroy_node()
            rclpy.try_shutdown()


def leaving_frames(rate: float) -> tuple[list[bytes], LeavingTarget]:
    """One cycle of the leaving target at ``rate``: in view for 8 s, away for 2 s."""
    scene = LeavingTarget(visible=round(8 * rate), away=round(2 * rate))
    cycle = (scene.visible + scene.away) * len(PLACES)
    return [scene.frame(index).tobytes() for index in range(cycle)], scene


def back_in_tracking(bench: Bench, scene: LeavingTarget, published: int, rate: float) -> list[float | None]:
    """Per return of the target: seconds until a TRACKING Track with its box on the target, None if never
    before it left again."""
    by_index = {index: track for index, track in bench.indexed_tracks}
    delays = []
    for back in scene.returns(published):
        found = None
        for index in range(back, min(published, back + scene.visible)):
            track, truth = by_index.get(index), scene.box(index)
            if track is not None and track.state == Track.STATE_TRACKING and truth is not None \
                    and on_target(track, truth):
                found = (index - back) / rate
                break
        delays.append(found)
    return delays


def timeline(bench: Bench, scene: LeavingTarget, published: int) -> str:
    by_index = {index: track for index, track in bench.indexed_tracks}
    marks = []
    for index in range(published):
        track, truth = by_index.get(index), scene.box(index)
        if track is None:
            marks.append(" ")
        elif truth is None:
            marks.append("_")
        elif track.state == Track.STATE_LOST:
            marks.append("L")
        else:
            marks.append("T" if on_target(track, truth) else "x")
    return "".join(marks)


def on_target(track: Track, truth) -> bool:
    """The evaluation's rule (IoU >= 0.3 with the ground truth), for one Track."""
    return bool(frames_on_target(np.array([truth]), np.array([[track.x, track.y, track.width, track.height]]))[0])


def run(bench: Bench, node: subprocess.Popen, args, launched: float) -> int:
    frames, scene = leaving_frames(args.rate) if args.leaving else (camera_frames(), None)
    bench.spin_until(lambda: bench.publisher.get_subscription_count() > 0 and bench.init_client.service_is_ready()
                     and bench.node.count_publishers("/dptracker/track") > 0, 120, "dptracker-node")
    process = psutil.Process(node.pid)
    # The node has a frame to initialize on once it answered for it (best effort may lose one: resend).
    for _ in range(20):
        first = bench.publish(frames[0])
        bench.spin_for(0.5)
        if bench.last_stamp_ns == first.header.stamp.sec * 1_000_000_000 + first.header.stamp.nanosec:
            break
    request = InitTrack.Request(header=first.header)
    request.x, request.y, request.width, request.height = scene.box(0) if scene else BOX
    future = bench.init_client.call_async(request)
    bench.spin_until(future.done, 30, "initialize")
    if not future.result().success:
        raise SystemExit(f"initialize refused: {future.result().message}")
    first_box_s = time.monotonic() - launched   # the answer comes with the init frame's box
    rss_before = process.memory_info().rss

    period = 1.0 / args.rate
    bench.samples.clear()
    bench.started = start = time.monotonic()
    published = 0
    rss_warm = None   # once the frame ring buffer is full and the allocators are warm
    while time.monotonic() - start < args.seconds:
        bench.stamped_index[bench.stamp_ns(bench.publish(frames[published % len(frames)]))] = published
        published += 1
        if rss_warm is None and time.monotonic() - start >= 5.0:
            rss_warm = process.memory_info().rss
        next_at = start + published * period
        while (remaining := next_at - time.monotonic()) > 0:
            bench.executor.spin_once(timeout_sec=remaining)
    bench.spin_for(2.5)   # the last Tracks, and a diagnostics message after the run
    rss_after = process.memory_info().rss

    at = np.array([s[0] for s in bench.samples])
    latency = np.array([s[1] for s in bench.samples])
    diagnostics = bench.diagnostics
    inference_ms = float(diagnostics.get("inference_median_ms", "nan"))
    wait_ms = float(diagnostics.get("queue_wait_median_ms", "nan"))
    first10, last10 = latency[at < 10], latency[at >= args.seconds - 10]

    print(f"camera: {published} frames of {WIDTH}x{HEIGHT} bgr8 at {args.rate:g} Hz for {args.seconds:g} s")
    print(f"tracks received: {len(latency)} ({len(latency) / args.seconds:.1f} fps); "
          f"node: received {diagnostics.get('frames_received')}, processed {diagnostics.get('frames_processed')}, "
          f"dropped {diagnostics.get('frames_dropped')} (replaced before the worker took them)")
    print(f"first box {first_box_s:.1f} s after launch; frames with a box: {len(latency)} of {published} "
          f"({100 * len(latency) / max(published, 1):.1f} %); inference path {diagnostics.get('inference_path')}")
    print(f"latency (receive - stamp): median {median_ms(latency):.2f} ms, "
          f"p95 {np.percentile(latency, 95) * 1e3:.2f} ms")
    print(f"tracker's own median time (inference_median_ms): {inference_ms:.2f} ms; "
          f"median wait for the busy worker: {wait_ms:.2f} ms")
    print(f"latency - tracker median: median {median_ms(latency) - inference_ms:.2f} ms, "
          f"p95 {np.percentile(latency, 95) * 1e3 - inference_ms:.2f} ms")
    print(f"per frame, stamp-to-publish latency - worker wait - inference (the ROS layer, node's last 300 "
          f"frames): median {diagnostics.get('ros_overhead_median_ms')} ms, "
          f"p95 {diagnostics.get('ros_overhead_p95_ms')} ms")
    stages = ("decode", "crop", "network", "box", "publish")
    print("per frame, medians in the node: " + ", ".join(
        f"{stage} {float(diagnostics.get(f'{stage}_median_ms', 'nan')):.2f} ms" for stage in stages))
    print(f"latency over time: first 10 s median {median_ms(first10):.2f} ms, "
          f"last 10 s median {median_ms(last10):.2f} ms")
    if scene is not None:
        delays = back_in_tracking(bench, scene, published, args.rate)
        states = [track.state for _, track in bench.indexed_tracks]
        print(f"target returns: {len(delays)}; back in TRACKING on it within 1 s: "
              f"{sum(d is not None and d <= 1.0 for d in delays)}; seconds each: "
              + ", ".join("never" if d is None else f"{d:.1f}" for d in delays))
        print(f"Tracks LOST: {states.count(Track.STATE_LOST)}, of them searching: "
              f"{sum(t.searching for _, t in bench.indexed_tracks)}; TRACKING: {states.count(Track.STATE_TRACKING)}")
        print("per frame (T: TRACKING on the target, x: TRACKING off it, L: LOST, _: the target away, "
              "' ': no Track): " + timeline(bench, scene, published))
    print(f"node RSS: {rss_before / 2**20:.1f} MiB after init, {(rss_warm or rss_after) / 2**20:.1f} MiB at 5 s "
          f"(frame buffer full), {rss_after / 2**20:.1f} MiB after the run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
