"""Bags written by dptracker-node read back with rosbags: after SIGINT, SIGTERM and kill -9."""
import signal
import time

import pytest

from node_harness import NodeProcess, RosPeer, moving_block_frame

pytestmark = [pytest.mark.ros, pytest.mark.slow]
# The tests wait for each frame's Track: best-effort images may be lost on a loaded machine.
RELIABLE_IMAGES = {"image_qos": "reliable"}


def read_tracks(bag_path):
    """{stamp ns: raw bytes} of the bag's /dptracker/track messages."""
    from rosbags.rosbag2 import Reader

    from dptracker_ros.bag_report import read_bag

    with Reader(bag_path) as reader:
        connections = [c for c in reader.connections if c.topic == "/dptracker/track"]
        raws = [raw for _, _, raw in reader.messages(connections=connections)]
    return raws, read_bag(bag_path).stamps_ns.tolist()


def stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_every_published_track_is_in_the_bag_after(sig, tiny_checkpoint, tmp_path):
    from rclpy.serialization import serialize_message

    from dptracker_ros.recorder import dptracker_typestore

    bag = tmp_path / "tracks_bag"
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, bag_path=bag, **RELIABLE_IMAGES) as node:
        peer = RosPeer()
        try:
            peer.wait_ready(node)
            first = peer.image_message(moving_block_frame(0))
            peer.publish_and_wait_track(first, node)
            assert peer.initialize(first.header, (280, 200, 60, 60), node).success
            for index in range(1, 4):
                peer.publish_and_wait_track(peer.image_message(moving_block_frame(index)), node)
        finally:
            peer.close()
        assert node.stop(sig) == 0, node.output()
    raws, stamps = read_tracks(bag)
    assert stamps == [stamp_ns(t) for t in peer.tracks]
    # The bag holds the messages that went over the wire, as CDR with the alignment padding zeroed (rclpy's
    # serialisation leaves there whatever its buffer held: canonical on both sides).
    typestore, track_type = dptracker_typestore(), "dptracker_interfaces/msg/Track"
    assert sorted(raws) == sorted(
        bytes(typestore.serialize_cdr(typestore.deserialize_cdr(serialize_message(t), track_type), track_type))
        for t in peer.tracks)
    assert not [p for p in bag.iterdir() if p.is_dir()], "an open storage file was left behind"


def test_kill_9_loses_at_most_the_last_second(tiny_checkpoint, tmp_path):
    bag = tmp_path / "crash_bag"
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, bag_path=bag, **RELIABLE_IMAGES) as node:
        peer = RosPeer()
        try:
            peer.wait_ready(node)
            # Without a track the node answers each frame at once (IDLE): 3 s of tracks at 20 Hz.
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                peer.publish_and_wait_track(peer.image_message(moving_block_frame(0)), node)
                time.sleep(0.05)
            node.process.send_signal(signal.SIGKILL)
            killed_at = time.monotonic()
            node.process.wait(10)
        finally:
            peer.close()
    _, stamps = read_tracks(bag)
    received = [(at, stamp_ns(t)) for at, t in zip(peer.track_received_at, peer.tracks, strict=True)]
    # 1 s of split period, plus scheduling slack on a busy machine.
    old_enough = {stamp for at, stamp in received if at < killed_at - 1.3}
    assert old_enough, "the test published too briefly"
    assert old_enough <= set(stamps), f"{len(old_enough - set(stamps))} tracks older than 1 s were lost"
    assert set(stamps) <= {stamp for _, stamp in received}
