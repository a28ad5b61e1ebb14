"""Over DDS, the bundled model with re-detection: the target leaves the view, the track turns LOST and
searches, and once the target is back elsewhere the same track is TRACKING on it again."""
import math

import pytest

from dptracker_ros.demo.leaving_target import SIDE, LeavingTarget

from node_harness import NodeProcess, RosPeer

pytestmark = pytest.mark.ros

SCENE = LeavingTarget(visible=25, away=20)   # 25 frames tracked, 2 s away at 10 Hz, then back elsewhere
FRAMES = 70


def first_frame_tracked(peer: RosPeer, node: NodeProcess):
    """The first frame, sent again until its Track comes: the node's side of a new connection may still
    be matching its writer when the test's side already is."""
    for _ in range(10):
        first = peer.image_message(SCENE.frame(0))
        peer.image_publisher.publish(first)
        if peer.spin_until(lambda stamp=first.header.stamp: any(t.header.stamp == stamp for t in peer.tracks),
                           3.0, "the first frame's Track", node, fail=False):
            return first
    pytest.fail(f"no Track for the first frame in 30 s:\n{node.output()}")


def test_a_target_that_leaves_and_comes_back_elsewhere_is_found_again_by_the_same_track(tmp_path):
    with NodeProcess(tmp_path / "node.log", redetection=True) as node:   # the bundled model, on torch
        peer = RosPeer()
        try:
            peer.wait_ready(node)
            first = first_frame_tracked(peer, node)
            answer = peer.initialize(first.header, SCENE.box(0), node)
            assert answer.success, answer.message
            tracks = {}
            for index in range(1, FRAMES):
                tracks[index] = peer.publish_and_wait_track(peer.image_message(SCENE.frame(index)), node)
            peer.spin_until(lambda: False, 1.5, "the last diagnostics", node, fail=False)
        finally:
            peer.close()
        log = node.output()

    (back,) = SCENE.returns(FRAMES)
    assert all(track.track_id == answer.track_id for track in tracks.values())
    assert all(tracks[i].state == tracks[i].STATE_TRACKING for i in range(1, SCENE.visible)), log
    away = [tracks[i] for i in range(SCENE.visible, back)]
    assert sum(t.state == t.STATE_LOST for t in away) >= len(away) // 2, [(t.state, t.confidence) for t in away]
    assert all(t.searching == (t.state == t.STATE_LOST) for t in tracks.values())
    found = next((i for i in range(back, FRAMES) if tracks[i].state == tracks[i].STATE_TRACKING), None)
    assert found is not None and found - back < 10, [(i, t.state) for i, t in tracks.items()]   # within 1 s
    for index in range(found, FRAMES):
        track, (x, y, w, h) = tracks[index], SCENE.box(index)
        assert track.state == track.STATE_TRACKING
        assert math.hypot(track.x + track.width / 2 - x - w / 2, track.y + track.height / 2 - y - h / 2) < SIDE / 2
    messages = [s.message for array in peer.diagnostics for s in array.status if s.hardware_id == "/dptracker"]
    assert any("searching the whole frame" in m for m in messages), messages
    assert any(f"target {answer.track_id} found again after" in m for m in messages), messages
    assert f"target {answer.track_id} found again after" in log
