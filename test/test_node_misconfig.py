"""A misconfigured node says so: a topic nobody publishes, misspelled parameters, a params file for
another node or none at all, weights of the other variant."""
import time

import pytest

from node_harness import NodeProcess, RosPeer, moving_block_frame

pytestmark = pytest.mark.ros


def test_frames_on_another_topic_turn_diagnostics_to_warn_naming_both(tiny_checkpoint, tmp_path):
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Image

    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint) as node:
        peer = RosPeer()
        try:
            peer.wait_ready(node)
            camera = peer.node.create_publisher(Image, "/camera/image_raw", QoSProfile(depth=5))
            started = time.monotonic()
            for index in range(40):
                camera.publish(peer.image_message(moving_block_frame(index)))
                peer.executor.spin_once(timeout_sec=0.05)
            status = peer.wait_diagnostic("no image on /image", node, timeout=5)
            assert time.monotonic() - started < 8
            assert status.level == status.WARN
            assert "image topics in the graph: /camera/image_raw" in status.message, status.message
            frames = peer.publish_and_wait_track(peer.image_message(moving_block_frame(0)), node)
            assert frames.state == frames.STATE_IDLE
            status = peer.wait_diagnostic("idle", node)
            assert status.level == status.OK and "no image" not in status.message
        finally:
            peer.close()
        assert node.stop() == 0
    assert node.output().count("no image on /image") == 1   # logged once, not every second


def test_unknown_parameters_and_a_params_file_for_another_node_are_warnings(tiny_checkpoint, tmp_path):
    other = tmp_path / "other.yaml"
    other.write_text("camera_driver:\n  ros__parameters:\n    frame_rate: 10\n")
    misspelled = tmp_path / "misspelled.yaml"
    misspelled.write_text("dptracker:\n  ros__parameters:\n    lost_frame: 5\n")
    ros_args = ("--params-file", str(other), "--params-file", str(misspelled), "-p", "score_treshold:=0.3")
    with NodeProcess(tmp_path / "node.log", ros_args=ros_args, checkpoint=tiny_checkpoint) as node:
        peer = RosPeer()
        try:
            peer.wait_ready(node)
        finally:
            peer.close()
        assert node.stop() == 0
    output = node.output()
    assert "unknown parameter 'score_treshold' ignored; did you mean 'score_threshold'?" in output
    assert "unknown parameter 'lost_frame' ignored; did you mean 'lost_frames'?" in output
    assert f"params file {other} sets nothing for node /dptracker: its sections are camera_driver" in output
    assert f"params file {misspelled} sets nothing" not in output


def test_two_nodes_of_the_same_name_both_warn_and_say_so_in_diagnostics(tiny_checkpoint, tmp_path):
    warning = "1 other node(s) named /dptracker in the graph"
    with NodeProcess(tmp_path / "first.log", checkpoint=tiny_checkpoint) as first, \
            NodeProcess(tmp_path / "second.log", checkpoint=tiny_checkpoint) as second:
        peer = RosPeer()
        try:
            peer.wait_ready(first)
            status = peer.wait_diagnostic(warning, first, timeout=60)
            assert status.level == status.WARN
            peer.spin_until(lambda: warning in first.output() and warning in second.output(), 10,
                            "the warning in both nodes' logs", second)
        finally:
            peer.close()
        assert first.stop() == 0 and second.stop() == 0
    for node in (first, second):
        assert node.output().count(warning) == 1, node.output()   # logged once, not every second


PARAMS_FILES = {   # content, and what the error line says after the file's name
    "binary_params_file": (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", " is not UTF-8 YAML text: invalid start byte"),
    "params_file_without_ros__parameters": (
        b"dptracker:\n  ros__parameters: 5\n",
        " is not a ROS parameters file: Cannot have a value before ros__parameters at line 2"),
}


@pytest.mark.parametrize("case", ["missing_params_file", *PARAMS_FILES, "other_variant"])
def test_start_errors_are_one_whole_line(case, tiny_checkpoint, tmp_path):
    if case == "missing_params_file":
        missing = tmp_path / "missing.yaml"
        node = NodeProcess(tmp_path / "node.log", ros_args=("--params-file", str(missing)), checkpoint=tiny_checkpoint)
        expected = f"dptracker: error: params file {missing}: No such file or directory"
    elif case in PARAMS_FILES:
        content, reason = PARAMS_FILES[case]
        params = tmp_path / "params.yaml"
        params.write_bytes(content)
        node = NodeProcess(tmp_path / "node.log", ros_args=("--params-file", str(params)), checkpoint=tiny_checkpoint)
        expected = f"dptracker: error: params file {params}{reason}"
    else:
        node = NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, variant="b")
        expected = "the keys fit build_model('t')"
    with node:
        assert node.wait_exit() == 1
    lines = node.output().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dptracker: error: ") and expected in lines[0], lines
