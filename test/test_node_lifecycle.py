"""dptracker as a managed node, driven over DDS through its lifecycle_msgs services."""
import contextlib

import pytest

from node_harness import TARGET_BOX, Lifecycle, NodeProcess, RosPeer, moving_block_frame

pytestmark = pytest.mark.ros


@contextlib.contextmanager
def managed_node(log_path, **parameters):
    """A node started with ``parameters``, a peer, and the node's lifecycle services ready; on leaving,
    the peer is closed and the node must stop cleanly."""
    with NodeProcess(log_path, **parameters) as node:
        peer = RosPeer()
        try:
            lifecycle = Lifecycle(peer)
            lifecycle.wait_ready(node)
            yield node, peer, lifecycle
        finally:
            peer.close()
        assert node.stop() == 0


def test_failed_configure_leaves_the_node_unconfigured_with_the_reason(tmp_path):
    missing = tmp_path / "missing.pth"
    with managed_node(tmp_path / "node.log", autostart=False, checkpoint=missing) as (node, peer, lifecycle):
        assert lifecycle.state(node) == "unconfigured"
        assert not lifecycle.change("CONFIGURE", node)
        assert lifecycle.state(node) == "unconfigured" and node.running()
        status = peer.wait_diagnostic("configure failed", node)
        assert status.level == status.ERROR
        assert status.message == f"unconfigured: configure failed: {missing}: no such checkpoint file"
        assert f"configure failed: {missing}: no such checkpoint file" in node.output()
        peer.spin_until(peer.init_client.service_is_ready, 10, "~/initialize", node)
        refused = peer.initialize(peer.image_message(moving_block_frame(0)).header, TARGET_BOX, node)
        assert not refused.success and "not active (unconfigured)" in refused.message


def _tracks_again(peer, node, frame_index=0):
    """Initialize on a fresh frame, then one more frame is tracked by that track."""
    first = peer.image_message(moving_block_frame(frame_index))
    peer.publish_and_wait_track(first, node)
    response = peer.initialize(first.header, TARGET_BOX, node)
    assert response.success, response.message
    track = peer.publish_and_wait_track(peer.image_message(moving_block_frame(frame_index + 1)), node)
    assert track.track_id == response.track_id and track.state != track.STATE_IDLE
    return response.track_id


def test_configure_activate_deactivate_activate_cleanup_round_trip(tiny_checkpoint, tmp_path):
    with managed_node(tmp_path / "node.log", autostart=False, checkpoint=tiny_checkpoint,
                      image_qos="reliable") as (node, peer, lifecycle):
        assert lifecycle.change("CONFIGURE", node) and lifecycle.state(node) == "inactive"
        assert lifecycle.change("ACTIVATE", node) and lifecycle.state(node) == "active"
        peer.wait_ready(node)
        first_track = _tracks_again(peer, node)

        assert lifecycle.change("DEACTIVATE", node) and lifecycle.state(node) == "inactive"
        peer.spin_until(lambda: peer.image_publisher.get_subscription_count() == 0, 10,
                        "the image subscription to go", node)
        stop = peer.call(peer.stop_client, peer.Trigger.Request(), node)
        assert not stop.success and "not active (inactive)" in stop.message
        assert "inactive" in peer.wait_diagnostic("inactive", node).message

        assert lifecycle.change("ACTIVATE", node) and lifecycle.state(node) == "active"
        peer.wait_ready(node)
        idle = peer.publish_and_wait_track(peer.image_message(moving_block_frame(3)), node)
        assert (idle.state, idle.track_id) == (idle.STATE_IDLE, 0)   # deactivate ended the track
        second_track = _tracks_again(peer, node, 2)
        assert second_track == first_track + 1

        assert lifecycle.change("DEACTIVATE", node) and lifecycle.change("CLEANUP", node)
        assert lifecycle.state(node) == "unconfigured"
        assert lifecycle.change("CONFIGURE", node) and lifecycle.change("ACTIVATE", node)
        peer.wait_ready(node)
        _tracks_again(peer, node, 4)
    assert "Traceback" not in node.output()


def test_autostart_reaches_active_and_the_shutdown_transition_closes_the_bag(tiny_checkpoint, tmp_path):
    from dptracker_ros.bag_report import read_bag

    bag = tmp_path / "bag"
    with managed_node(tmp_path / "node.log", checkpoint=tiny_checkpoint, bag_path=bag,
                      image_qos="reliable") as (node, peer, lifecycle):
        peer.wait_ready(node)
        assert lifecycle.state(node) == "active"
        msg = peer.image_message(moving_block_frame(0))
        peer.publish_and_wait_track(msg, node)
        assert lifecycle.change("ACTIVE_SHUTDOWN", node) and lifecycle.state(node) == "finalized"
        assert node.running()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert read_bag(bag).stamps_ns.tolist() == [stamp]   # closed while the process lives on


ALL_TRANSITION_IDS = sorted({value for name, value in vars(__import__("lifecycle_msgs.msg", fromlist=["Transition"])
                                                            .Transition).items() if name.startswith("TRANSITION_")})


def _refuses_every_unavailable_transition(lifecycle, peer, node, available: set[int], state: str) -> None:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    for transition_id in ALL_TRANSITION_IDS:
        if transition_id in available:
            continue
        response = peer.call(lifecycle.change_client, ChangeState.Request(transition=Transition(id=transition_id)),
                             node)
        assert not response.success, f"transition {transition_id} accepted in {state}"
        assert node.running() and lifecycle.state(node) == state
    bogus = peer.call(lifecycle.change_client, ChangeState.Request(transition=Transition(label="fly")), node)
    assert not bogus.success and lifecycle.state(node) == state


def test_no_transition_request_kills_the_node_and_a_track_goes_on(tiny_checkpoint, tmp_path):
    from lifecycle_msgs.msg import Transition as T

    with managed_node(tmp_path / "node.log", autostart=False, checkpoint=tiny_checkpoint,
                      image_qos="reliable") as (node, peer, lifecycle):
        _refuses_every_unavailable_transition(
            lifecycle, peer, node, {T.TRANSITION_CONFIGURE, T.TRANSITION_UNCONFIGURED_SHUTDOWN}, "unconfigured")
        assert lifecycle.change("CONFIGURE", node)
        _refuses_every_unavailable_transition(
            lifecycle, peer, node, {T.TRANSITION_ACTIVATE, T.TRANSITION_CLEANUP, T.TRANSITION_INACTIVE_SHUTDOWN},
            "inactive")
        assert lifecycle.change("ACTIVATE", node)
        peer.wait_ready(node)
        track_id = _tracks_again(peer, node)
        _refuses_every_unavailable_transition(
            lifecycle, peer, node, {T.TRANSITION_DEACTIVATE, T.TRANSITION_ACTIVE_SHUTDOWN}, "active")
        later = peer.publish_and_wait_track(peer.image_message(moving_block_frame(2)), node)
        assert later.track_id == track_id and later.state != later.STATE_IDLE
        assert lifecycle.change("ACTIVE_SHUTDOWN", node) and lifecycle.state(node) == "finalized"
        _refuses_every_unavailable_transition(lifecycle, peer, node, set(), "finalized")
    output = node.output()
    assert "Traceback" not in output and "refused lifecycle transition id 1: not available in state 'active'" in output
