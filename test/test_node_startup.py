"""dptracker-node at start: bad checkpoints stop it with one line; a bad bag path and no frames do not."""
import pytest

from node_harness import NodeProcess, RosPeer, moving_block_frame

pytestmark = pytest.mark.ros


def _corrupt(path):
    path.write_bytes(b"PK\x03\x04 truncated torch zip")
    return path


@pytest.mark.parametrize("make_checkpoint", [lambda d: d / "missing.pth", lambda d: _corrupt(d / "corrupt.pth")],
                         ids=["missing", "corrupt"])
def test_bad_checkpoint_exits_with_one_line_naming_the_file(make_checkpoint, tmp_path):
    checkpoint = make_checkpoint(tmp_path)
    with NodeProcess(tmp_path / "node.log", checkpoint=checkpoint) as node:
        returncode = node.wait_exit()
    lines = node.output().strip().splitlines()
    assert returncode != 0
    assert len(lines) == 1 and str(checkpoint) in lines[0] and "error" in lines[0], lines


def test_unwritable_bag_path_and_initialize_before_frames(tiny_checkpoint, tmp_path):
    not_a_folder = tmp_path / "plain_file"
    not_a_folder.write_text("")
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, bag_path=not_a_folder / "bag",
                     image_qos="reliable") as node:   # waits for a Track: no best-effort loss
        peer = RosPeer()
        try:
            peer.wait_ready(node)
            # Refused either way (no frame yet), so it may be sent again: the first request on a new
            # connection can lose its response.
            early = peer.initialize(peer.image_message(moving_block_frame(0)).header, (280, 200, 60, 60), node,
                                    attempts=3)
            assert not early.success and "no image received yet" in early.message, early.message

            status = peer.wait_diagnostic("not recording", node)
            assert "cannot create bag" in status.message and str(not_a_folder) in status.message
            assert status.level == status.WARN
            msg = peer.image_message(moving_block_frame(0))
            assert peer.publish_and_wait_track(msg, node).header.stamp == msg.header.stamp
            assert peer.initialize(msg.header, (280, 200, 60, 60), node).success
        finally:
            peer.close()
        assert node.stop() == 0
    assert node.output().count("not recording") == 1


@pytest.mark.parametrize("parameters, reason", [
    ({"num_threads": 0}, "num_threads must be 'auto' or a positive integer, got 0"),
    ({"score_threshold": "abc"}, "'score_threshold' to 'abc' of type 'STRING', expecting type 'DOUBLE'"),
    ({"device": "bogus"}, "device string: bogus"),
    ({"score_threshold": 0.5}, "score_threshold 0.5 must not exceed found_score_threshold 0.4"),
    ({"backend": "tensorrt"}, "backend='tensorrt' must be one of auto, torch, onnxruntime, openvino"),
], ids=["out-of-range", "wrong-type", "bad-device", "thresholds", "bad-choice"])
def test_invalid_start_parameters_exit_with_one_line(parameters, reason, tiny_checkpoint, tmp_path):
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, **parameters) as node:
        returncode = node.wait_exit()
    lines = node.output().strip().splitlines()
    assert returncode == 1
    assert len(lines) == 1 and lines[0].startswith("dptracker: error: ") and reason in lines[0], lines
