"""examples/ground_station_client.py against the real node over DDS: it waits for the node, takes a
frame from the camera, initialises on that frame's stamp, prints the track's boxes, stops, exits 0."""
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from node_harness import TARGET_BOX, NodeProcess, RosPeer, moving_block_frame

pytestmark = pytest.mark.ros

CLIENT = Path(__file__).resolve().parent.parent / "examples" / "ground_station_client.py"
TRACK_LINE = re.compile(r"^track (\d+) (TRACKING|LOST) x=\S+ y=\S+ width=\S+ height=\S+ score=\S+ stamp=(\d+\.\d+)$",
                        re.MULTILINE)


def run_client_beside_camera(peer: RosPeer, node: NodeProcess, args: list[str], timeout: float = 150.0):
    """Runs the client while ``peer`` publishes a 10 Hz camera on /image; its CompletedProcess."""
    frame = moving_block_frame(0)
    with subprocess.Popen([sys.executable, str(CLIENT), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True) as client:
        deadline = time.monotonic() + timeout
        try:
            while client.poll() is None:
                if not node.running():
                    pytest.fail(f"dptracker-node exited ({node.process.returncode}):\n{node.output()}")
                if time.monotonic() > deadline:
                    pytest.fail(f"the client still runs after {timeout} s; node output:\n{node.output()}")
                peer.image_publisher.publish(peer.image_message(frame))
                peer.spin_until(lambda: False, 0.1, "", fail=False)
            stdout, stderr = client.communicate()
        finally:
            if client.poll() is None:
                client.kill()
                client.communicate()
    return subprocess.CompletedProcess(client.args, client.returncode, stdout, stderr)


def test_client_initializes_reads_tracks_and_stops(tiny_checkpoint, tmp_path):
    from rcl_interfaces.srv import GetParameters

    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint) as node:   # backend torch
        peer = RosPeer("camera")
        try:
            # Started with the node, not after it: the client's own wait is part of what is tested.
            result = run_client_beside_camera(peer, node, [
                "--box", ",".join(str(v) for v in TARGET_BOX), "--tracks", "5", "--set", "lost_frames=7",
                "--timeout", "120"])
            assert result.returncode == 0, f"{result.stdout}\n{result.stderr}\nnode:\n{node.output()}"
            out = result.stdout
            assert "set lost_frames=7" in out, out
            frame = re.search(r"^frame (\d+\.\d+) from /image$", out, re.MULTILINE)
            initialized = re.search(r"^initialized track (\d+): tracking target \1 from frame (\d+) ns", out,
                                    re.MULTILINE)
            assert frame and initialized, out
            sec, nanosec = frame[1].split(".")
            assert int(initialized[2]) == int(sec) * 10**9 + int(nanosec)   # the frame it took
            tracks = TRACK_LINE.findall(out)
            assert len(tracks) == 5, out
            assert {track_id for track_id, _, _ in tracks} == {initialized[1]}, out
            assert re.search(rf"^stopped: track {initialized[1]} ended$", out, re.MULTILINE), out

            # --tracks 0: parameters only, no track started.
            only_set = subprocess.run([sys.executable, str(CLIENT), "--set", "cle_threshold=15.0", "--tracks", "0"],
                                      check=False, capture_output=True, text=True, timeout=60)
            assert only_set.returncode == 0, only_set.stdout + only_set.stderr
            assert only_set.stdout.splitlines() == ["/dptracker is up", "set cle_threshold=15.0"], only_set.stdout

            client = peer.node.create_client(GetParameters, "/dptracker/get_parameters")
            peer.spin_until(client.service_is_ready, 10, "/dptracker/get_parameters", node)
            values = peer.call(client, GetParameters.Request(names=["lost_frames", "cle_threshold"]), node,
                               attempts=3).values
            assert (values[0].integer_value, values[1].double_value) == (7, 15.0)
            assert peer.publish_and_wait_track(peer.image_message(moving_block_frame(0)), node).track_id == 0
        finally:
            peer.close()
        assert node.stop() == 0, node.output()


def test_client_without_a_node_fails_with_one_line():
    result = subprocess.run([sys.executable, str(CLIENT), "--node", "/nobody_here", "--timeout", "2"],
                            check=False, capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        ("ground_station_client: error: timed out after 2 s waiting for the services of /nobody_here "
         "(is it running and active?)")], result.stderr
