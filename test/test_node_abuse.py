"""dptracker-node against an adversary, over DDS: each abuse is refused with a reason, memory stays bounded,
the node keeps tracking, and the bag keeps everything it published.

One node serves the module; the last test interrupts it while tracking and reads its bag.
"""
import io
import math
import signal
import time
from pathlib import Path

import pytest

from node_harness import TARGET_BOX, NodeProcess, RosPeer, moving_block_frame

pytestmark = pytest.mark.ros

PEAK_RSS_LIMIT_KB = 1536 * 1024   # 1.5 GiB
SECOND = 1_000_000_000


def peak_rss_kb(node: NodeProcess) -> int:
    """The node process's peak resident set size so far (VmHWM)."""
    status = Path(f"/proc/{node.process.pid}/status").read_text()
    return int(next(line.split()[1] for line in status.splitlines() if line.startswith("VmHWM:")))


@pytest.fixture(scope="module")
def running(tiny_checkpoint, tmp_path_factory):
    folder = tmp_path_factory.mktemp("abuse")
    with NodeProcess(folder / "node.log", checkpoint=tiny_checkpoint, subscribe_compressed=True,
                     image_qos="reliable", bag_path=folder / "bag") as node:
        peer = RosPeer()
        try:
            peer.wait_ready(node, compressed=True)
            yield node, peer, folder / "bag"
        finally:
            peer.close()


def _still_tracks(peer, node):
    """A new track starts on a fresh frame and follows the next one."""
    first = peer.image_message(moving_block_frame(0))
    peer.publish_and_wait_track(first, node)
    response = peer.initialize(first.header, TARGET_BOX, node)
    assert response.success, response.message
    track = peer.publish_and_wait_track(peer.image_message(moving_block_frame(1)), node)
    assert track.track_id == response.track_id and track.state != track.STATE_IDLE
    return response.track_id


def _wait_diagnostic_value(peer, node, key, predicate, timeout=10.0):
    found = []

    def seen():
        for array in peer.diagnostics:
            for status in array.status:
                values = {kv.key: kv.value for kv in status.values}
                if status.hardware_id == "/dptracker" and key in values and predicate(values[key]):
                    found.append(values)
        return bool(found)
    peer.spin_until(seen, timeout, f"diagnostics with {key} as expected", node)
    return found[-1]


@pytest.mark.parametrize("size", [(40000, 30000), (20000, 20000), (6000, 6000)],
                         ids=["bomb-1.2Gpx", "bomb-400Mpx", "36Mpx"])
def test_decompression_bombs_are_refused_before_decoding(running, size):
    import PIL.Image
    from sensor_msgs.msg import CompressedImage

    node, peer, _ = running
    png = io.BytesIO()
    PIL.Image.new("1", size).save(png, "PNG")   # a few hundred kB that decode to width x height x 3 bytes
    msg = CompressedImage(format="png", data=png.getvalue())
    msg.header.stamp = peer.stamp()
    peer.compressed_publisher.publish(msg)
    status = peer.wait_diagnostic("more than 16777216 pixels", node)
    assert status.level == status.ERROR
    _still_tracks(peer, node)
    assert peak_rss_kb(node) < PEAK_RSS_LIMIT_KB


@pytest.mark.parametrize("side", [1e6, 1e4], ids=["1e6px", "1e4px"])
def test_huge_boxes_are_refused_with_memory_bounded(running, side):
    node, peer, _ = running
    msg = peer.image_message(moving_block_frame(0))
    peer.publish_and_wait_track(msg, node)
    centred = (320 - side / 2, 240 - side / 2, side, side)   # centre inside the 640x480 frame
    started = time.monotonic()
    response = peer.initialize(msg.header, centred, node)
    assert not response.success and f"{side:g}x{side:g} is larger than the 640x480 image" in response.message
    assert time.monotonic() - started < 5
    _still_tracks(peer, node)
    assert peak_rss_kb(node) < PEAK_RSS_LIMIT_KB


def test_a_1x1_frame_is_refused_and_the_track_goes_on(running):
    import numpy as np

    node, peer, _ = running
    track_id = _still_tracks(peer, node)
    peer.image_publisher.publish(peer.image_message(np.zeros((1, 1, 3), np.uint8)))
    status = peer.wait_diagnostic("frame refused", node)
    assert status.level == status.ERROR
    assert f"track {track_id} goes on: frame size changed from 640x480 to 1x1" in status.message, status.message
    track = peer.publish_and_wait_track(peer.image_message(moving_block_frame(2)), node)
    assert track.track_id == track_id and track.state != track.STATE_IDLE


def test_initialize_then_stop_back_to_back_ends_idle(running):
    node, peer, _ = running
    for round_index in range(20):
        msg = peer.image_message(moving_block_frame(round_index % 4))
        peer.publish_and_wait_track(msg, node)
        request = peer.InitTrack.Request(header=msg.header)
        request.x, request.y, request.width, request.height = TARGET_BOX
        initialized = peer.init_client.call_async(request)
        stopped = peer.stop_client.call_async(peer.Trigger.Request())
        peer.spin_until(lambda i=initialized, s=stopped: i.done() and s.done(), 30, "both answers", node)
        assert initialized.result().success, initialized.result().message
        assert stopped.result().message == f"track {initialized.result().track_id} ended", round_index
        after = peer.publish_and_wait_track(peer.image_message(moving_block_frame(1)), node)
        assert (after.state, after.track_id) == (after.STATE_IDLE, 0), round_index


def test_bursts_of_requests_are_all_answered(running):
    from rclpy.qos import QoSProfile

    node, peer, _ = running
    deep = QoSProfile(depth=1000)   # the client's own response queue must hold the burst too
    init_client = peer.node.create_client(peer.InitTrack, "/dptracker/initialize", qos_profile=deep)
    stop_client = peer.node.create_client(peer.Trigger, "/dptracker/stop", qos_profile=deep)
    peer.spin_until(lambda: init_client.service_is_ready() and stop_client.service_is_ready(), 10, "clients", node)
    msg = peer.image_message(moving_block_frame(0))
    peer.publish_and_wait_track(msg, node)
    request = peer.InitTrack.Request(header=msg.header)
    request.x, request.y, request.width, request.height = TARGET_BOX
    inits = [init_client.call_async(request) for _ in range(50)]
    peer.spin_until(lambda: all(f.done() for f in inits), 60, "50 initialize answers", node)
    answers = [f.result() for f in inits]
    assert answers[-1].success, answers[-1].message   # the newest one wins; the others say why not
    assert all(a.success or a.message == "superseded by a newer initialize request" for a in answers)
    stops = [stop_client.call_async(peer.Trigger.Request()) for _ in range(100)]
    peer.spin_until(lambda: all(f.done() for f in stops), 60, "100 stop answers", node)
    messages = [f.result().message for f in stops]
    assert messages[0] == f"track {answers[-1].track_id} ended"
    assert messages[1:] == ["no track was running"] * 99


def test_a_burst_three_times_the_request_queue_is_answered_in_full(running):
    from rclpy.qos import QoSProfile

    node, peer, _ = running
    burst = 3000
    stop_client = peer.node.create_client(peer.Trigger, "/dptracker/stop", qos_profile=QoSProfile(depth=burst))
    peer.spin_until(stop_client.service_is_ready, 10, "the client", node)
    peer.call(stop_client, peer.Trigger.Request(), node, attempts=3)   # the node knows where to answer
    stops = [stop_client.call_async(peer.Trigger.Request()) for _ in range(burst)]
    peer.spin_until(lambda: all(f.done() for f in stops), 60, f"{burst} stop answers", node)
    answers = [f.result() for f in stops]
    assert all(a.success or a.message.startswith("busy: ") for a in answers), {a.message for a in answers}
    _still_tracks(peer, node)


def test_stamps_jumping_back_60_s_are_still_tracked(running):
    from builtin_interfaces.msg import Time

    node, peer, _ = running
    track_id = _still_tracks(peer, node)
    now = peer.stamp()
    for index in range(3):   # a bag played with --loop: its stamps start over, 60 s earlier
        msg = peer.image_message(moving_block_frame(2 + index))
        msg.header.stamp = Time(sec=now.sec - 60, nanosec=index * 1000)
        track = peer.publish_and_wait_track(msg, node)
        assert track.track_id == track_id and track.state != track.STATE_IDLE
    _wait_diagnostic_value(peer, node, "time_base_resets", lambda value: int(value) >= 1)
    assert node.output().count("image stamps went back") == 1


def test_nan_ground_truth_is_ignored(running):
    from dptracker_interfaces.msg import Track

    node, peer, _ = running
    _still_tracks(peer, node)
    errors_before = len(peer.errors)
    for box in ((math.nan, 200.0, 60.0, 60.0), (284.0, 200.0, 60.0, 60.0)):
        msg = peer.image_message(moving_block_frame(2))
        peer.publish_and_wait_track(msg, node)
        truth = Track(header=msg.header, track_id=1, state=Track.STATE_TRACKING)
        truth.x, truth.y, truth.width, truth.height = box
        peer.ground_truth_publisher.publish(truth)
    peer.spin_until(lambda: len(peer.errors) > errors_before, 10, "the TrackError of the valid box", node)
    values = _wait_diagnostic_value(peer, node, "frames_with_ground_truth", lambda value: value == "1")
    assert math.isfinite(float(values["cle_mean_px"])) and int(values["ground_truth_ignored"]) >= 1
    assert len(peer.errors) == errors_before + 1


def test_score_threshold_above_found_score_threshold_is_rejected(running):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    node, peer, _ = running
    client = peer.node.create_client(SetParameters, "/dptracker/set_parameters")
    peer.spin_until(client.service_is_ready, 10, "/dptracker/set_parameters", node)

    def double(name, value):
        return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
    result = peer.call(client, SetParameters.Request(parameters=[double("score_threshold", 0.9)]), node).results[0]
    assert not result.successful
    assert "score_threshold 0.9 must not exceed found_score_threshold 0.4" in result.reason
    _still_tracks(peer, node)


def test_a_misspelt_parameter_is_refused_naming_it_and_its_close_match(running):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    node, peer, _ = running
    client = peer.node.create_client(SetParameters, "/dptracker/set_parameters")
    peer.spin_until(client.service_is_ready, 10, "/dptracker/set_parameters", node)
    misspelt = Parameter(name="score_treshold",
                         value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.3))
    result = peer.call(client, SetParameters.Request(parameters=[misspelt]), node).results[0]
    assert not result.successful
    assert "'score_treshold'; did you mean 'score_threshold'?" in result.reason, result.reason


def test_sigint_while_tracking_exits_cleanly_and_the_bag_holds_every_track(running):
    from dptracker_ros.bag_report import read_bag

    node, peer, bag = running
    _still_tracks(peer, node)
    started = time.monotonic()
    index = 0
    while time.monotonic() - started < 1.5:   # frames stream in while the signal arrives
        peer.image_publisher.publish(peer.image_message(moving_block_frame(index % 8)))
        peer.executor.spin_once(timeout_sec=0.03)
        index += 1
        if index == 20:
            node.process.send_signal(signal.SIGINT)
        elif index == 25:
            node.process.send_signal(signal.SIGINT)   # impatient: a second one while it closes the bag
    assert node.wait_exit() == 0
    output = node.output()
    assert "Traceback" not in output and "context is invalid" not in output, output
    received = {t.header.stamp.sec * SECOND + t.header.stamp.nanosec for t in peer.tracks}
    assert received <= set(read_bag(bag).stamps_ns.tolist())
