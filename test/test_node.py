"""dptracker-node as its own process over DDS: tracking equal to the Tracker API, and bad input.

One node serves the whole module (starting it costs seconds); each test
publishes its own frames and waits for each Track before the next frame, so
no frame is dropped.
"""
import math

import cv2
import numpy as np
import pytest

from node_harness import TARGET_BOX, NodeProcess, RosPeer, moving_block_frame

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def running(tiny_checkpoint, tmp_path_factory):
    log = tmp_path_factory.mktemp("node") / "node.log"
    with NodeProcess(log, checkpoint=tiny_checkpoint, subscribe_compressed=True, image_qos="reliable") as node:
        peer = RosPeer()
        try:
            peer.wait_ready(node, compressed=True)
            yield node, peer
        finally:
            peer.close()


def test_tracks_have_frame_headers_and_tracker_api_boxes(running, tiny_checkpoint):
    from std_msgs.msg import Header

    from dptracker_core.tracker import Tracker

    node, peer = running
    frames = [moving_block_frame(i) for i in range(6)]
    first = peer.image_message(frames[0])
    idle = peer.publish_and_wait_track(first, node)
    assert (idle.state, idle.track_id, idle.header.frame_id) == (0, 0, "test_camera")

    response = peer.initialize(first.header, TARGET_BOX, node)
    assert response.success, response.message
    track_id = response.track_id
    tracks = [peer.publish_and_wait_track(peer.image_message(frame), node) for frame in frames[1:]]

    reference = Tracker.from_checkpoint(tiny_checkpoint, variant="t", backend="torch", color="bgr", num_threads=1)
    reference.initialize(frames[0], TARGET_BOX)
    for frame, track in zip(frames[1:], tracks, strict=True):
        expected = reference.track(frame)
        assert track.track_id == track_id and track.header.frame_id == "test_camera"
        assert track.state == int(expected.state)
        np.testing.assert_allclose([track.x, track.y, track.width, track.height],
                                   np.float32(expected.box), rtol=0, atol=1e-3)
        assert track.score == pytest.approx(expected.score, abs=1e-5)

    again = peer.initialize(Header(), TARGET_BOX, node)   # zero stamp: the latest frame
    assert again.success and again.track_id == track_id + 1, again.message
    stopped = peer.call(peer.stop_client, peer.Trigger.Request(), node)
    assert stopped.success and str(track_id + 1) in stopped.message
    after_stop = peer.publish_and_wait_track(peer.image_message(frames[0]), node)
    assert (after_stop.state, after_stop.track_id) == (0, 0)


def test_compressed_frames_are_tracked(running):
    from sensor_msgs.msg import CompressedImage

    node, peer = running
    ok, jpeg = cv2.imencode(".jpg", moving_block_frame(0))
    assert ok
    msg = CompressedImage(format="jpeg", data=jpeg.tobytes())
    msg.header.stamp = peer.stamp()
    track = peer.publish_and_wait_track(msg, node, publisher=peer.compressed_publisher)
    assert track.header.stamp == msg.header.stamp


def _still_tracks(peer, node):
    msg = peer.image_message(moving_block_frame(1))
    assert peer.publish_and_wait_track(msg, node).header.stamp == msg.header.stamp


def test_unsupported_encoding_is_a_diagnostic_logged_once(running):
    node, peer = running
    for _ in range(3):
        peer.image_publisher.publish(peer.image_message(np.zeros((480, 640), np.float32), encoding="32FC1"))
    status = peer.wait_diagnostic("unsupported encoding '32FC1'", node)
    assert status.level == status.ERROR
    _still_tracks(peer, node)
    assert node.output().count("unsupported encoding '32FC1'") == 1


def test_diagnostics_and_log_name_the_inference_path(running):
    node, peer = running
    status = peer.wait_diagnostic("", node)
    values = {v.key: v.value for v in status.values}
    # The harness asks for the torch backend (precision auto): the path is said, with why it was taken.
    assert (values["inference_path"], values["inference_path_reason"]) == ("torch fp32", "fastest fp32 path available")
    assert "inference path torch fp32: fastest fp32 path available" in node.output()


def test_step_size_mismatch_is_a_diagnostic(running):
    node, peer = running
    msg = peer.image_message(moving_block_frame(0))
    msg.data = msg.data[:-640]
    peer.image_publisher.publish(msg)
    peer.wait_diagnostic("expected step 1920 x height 480", node)
    _still_tracks(peer, node)


def test_corrupt_compressed_data_is_a_diagnostic(running):
    from sensor_msgs.msg import CompressedImage

    node, peer = running
    msg = CompressedImage(format="jpeg", data=b"\xff\xd8 not a jpeg " * 50)
    msg.header.stamp = peer.stamp()
    peer.compressed_publisher.publish(msg)
    peer.wait_diagnostic("could not decode", node)
    _still_tracks(peer, node)


@pytest.mark.parametrize("box, reason", [
    ((700.0, 100.0, 40.0, 40.0), "centre outside"),
    ((100.0, 100.0, 0.0, 40.0), "positive width and height"),
    ((100.0, 100.0, -5.0, 40.0), "positive width and height"),
    ((math.nan, 100.0, 40.0, 40.0), "non-finite"),
], ids=["outside", "zero-width", "negative", "nan"])
def test_bad_initialize_box_is_refused(running, box, reason):
    node, peer = running
    msg = peer.image_message(moving_block_frame(0))
    peer.publish_and_wait_track(msg, node)
    response = peer.initialize(msg.header, box, node)
    assert not response.success and reason in response.message, response.message
    _still_tracks(peer, node)


def test_runtime_parameters_debug_image_and_read_only(running):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import Image

    node, peer = running
    debug_images = []
    peer.node.create_subscription(Image, "/dptracker/debug_image", debug_images.append, 5)
    client = peer.node.create_client(SetParameters, "/dptracker/set_parameters")
    peer.spin_until(client.service_is_ready, 10, "/dptracker/set_parameters", node)
    request = SetParameters.Request(parameters=[
        Parameter(name="publish_debug_image", value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                                   bool_value=True)),
        Parameter(name="variant", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="b")),
        Parameter(name="cle_threshold", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                             double_value=-1.0)),
    ])
    results = peer.call(client, request, node).results
    assert [r.successful for r in results] == [True, False, False]
    assert "read-only" in results[1].reason

    msg = peer.image_message(moving_block_frame(0))
    peer.publish_and_wait_track(msg, node)
    peer.spin_until(lambda: any(d.header.stamp == msg.header.stamp for d in debug_images), 10,
                    "the debug image", node)
    debug = next(d for d in debug_images if d.header.stamp == msg.header.stamp)
    assert (debug.encoding, debug.width, debug.height) == ("bgr8", 640, 480)
