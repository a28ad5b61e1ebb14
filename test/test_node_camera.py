"""dptracker-node's camera geometry over DDS: ~/target_direction and ~/target_offset only while TRACKING,
with the image's header; ~/markers; camera_info beside the image topic; /diagnostics; the bag."""
import math

import cv2
import numpy as np
import pytest

from node_harness import TARGET_BOX, NodeProcess, RosPeer, moving_block_frame, noise_lines

pytestmark = pytest.mark.ros

K = [610.0, 0.0, 331.0, 0.0, 605.0, 228.5, 0.0, 0.0, 1.0]
D = [-0.28, 0.09, 0.0009, -0.0004, -0.012]
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def camera_info(header, model="plumb_bob", **fields):
    from sensor_msgs.msg import CameraInfo

    return CameraInfo(**{"header": header, "width": 640, "height": 480, "distortion_model": model, "d": D, "k": K,
                         "r": np.eye(3).ravel().tolist(), "p": [*K[:3], 0.0, *K[3:6], 0.0, *K[6:], 0.0], **fields})


class CameraPeer:
    """A RosPeer that also publishes CameraInfo and keeps what the node publishes about the target."""

    def __init__(self, camera_info_topic="/camera_info"):
        from geometry_msgs.msg import PointStamped, Vector3Stamped
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import CameraInfo
        from visualization_msgs.msg import ImageMarker

        self.peer = RosPeer()
        node, reliable = self.peer.node, QoSProfile(depth=50)
        self.directions, self.offsets, self.markers = [], [], []
        node.create_subscription(Vector3Stamped, "/dptracker/target_direction", self.directions.append, reliable)
        node.create_subscription(PointStamped, "/dptracker/target_offset", self.offsets.append, reliable)
        node.create_subscription(ImageMarker, "/dptracker/markers", self.markers.append, reliable)
        self.info_publisher = node.create_publisher(CameraInfo, camera_info_topic, QoSProfile(depth=5))

    def frame(self, index, node, info=True, **info_fields):
        """Publish frame ``index`` (with its CameraInfo, same header, ``info_fields`` set) and return its Track."""
        msg = self.peer.image_message(moving_block_frame(index))
        if info:
            self.info_publisher.publish(camera_info(msg.header, **info_fields))
        return self.peer.publish_and_wait_track(msg, node)

    def camera_value(self, text, node, timeout=10.0, level=None):
        """The first /diagnostics status from now on whose camera_info value contains ``text`` (at ``level``)."""
        start = len(self.peer.diagnostics)
        found = []

        def seen():
            found.extend(s for array in self.peer.diagnostics[start:] for s in array.status
                         if s.name.startswith("dptracker") and level in (None, s.level)
                         and text in {v.key: v.value for v in s.values}.get("camera_info", ""))
            return bool(found)
        self.peer.spin_until(seen, timeout, f"camera_info diagnostics containing {text!r}", node)
        return found[0]


def by_stamp(messages):
    return {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in messages}


def stamp_of(track):
    return track.header.stamp.sec, track.header.stamp.nanosec


def box_centre(track):
    """The Track's box centre in K's pixel convention (pixel centres at integers)."""
    return track.x + track.width / 2 - 0.5, track.y + track.height / 2 - 0.5


def expected_ray(u, v):
    x, y = cv2.undistortPoints(np.array([[[u, v]]]), np.reshape(K, (3, 3)), np.array(D), criteria=CRITERIA)[0, 0]
    return np.array([x, y, 1.0]) / math.hypot(x, y, 1.0)


def angle_deg(a, b):
    return math.degrees(math.acos(min(1.0, float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))))))


def set_parameters(peer, node, **values):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = peer.node.create_client(SetParameters, "/dptracker/set_parameters")
    peer.spin_until(client.service_is_ready, 10, "/dptracker/set_parameters", node)
    parameters = [Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
                            if isinstance(value, float) else
                            ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value))
                  for name, value in values.items()]
    results = peer.call(client, SetParameters.Request(parameters=parameters), node).results
    assert all(r.successful for r in results), [r.reason for r in results]


def test_target_outputs_follow_the_track_state_and_land_in_the_bag(tiny_checkpoint, tmp_path):
    from visualization_msgs.msg import ImageMarker

    from dptracker_ros import bag_report

    bag = tmp_path / "bag"
    # Thresholds 0: every tracked frame stays TRACKING, whatever the random weights score.
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, image_qos="reliable", bag_path=bag,
                     score_threshold=0.0, found_score_threshold=0.0) as node:
        camera = CameraPeer()
        peer = camera.peer
        try:
            peer.wait_ready(node)
            peer.spin_until(lambda: camera.info_publisher.get_subscription_count() > 0, 30,
                            "the node's /camera_info subscription", node)
            none = camera.camera_value("none received on /camera_info (target_direction not published)", node)
            assert none.level != none.ERROR

            idle = camera.frame(0, node, info=False)
            assert idle.state == idle.STATE_IDLE
            response = peer.initialize(idle.header, TARGET_BOX, node)
            assert response.success, response.message
            uncalibrated = [camera.frame(i, node, info=False) for i in (1, 2)]
            camera.info_publisher.publish(camera_info(peer.image_message(moving_block_frame(0)).header))
            calibrated_status = camera.camera_value("plumb_bob, 640x480 on /camera_info", node)
            assert calibrated_status.level != calibrated_status.ERROR
            calibrated = [camera.frame(i, node) for i in (3, 4, 5)]

            set_parameters(peer, node, found_score_threshold=1.0, score_threshold=1.0, lost_frames=1)
            lost = camera.frame(6, node)
            assert lost.state == lost.STATE_LOST and lost.track_id == response.track_id
            assert peer.call(peer.stop_client, peer.Trigger.Request(), node).success
            stopped = camera.frame(7, node)
            assert stopped.state == stopped.STATE_IDLE

            bad = camera_info(peer.image_message(moving_block_frame(0)).header, model="fisheye_x")
            camera.info_publisher.publish(bad)
            error = camera.camera_value("unknown distortion model 'fisheye_x'", node)
            assert error.level == error.ERROR and "unusable CameraInfo on /camera_info" in error.message
            peer.spin_until(lambda: len(camera.markers) >= 7, 10, "the markers of every frame", node)
            peer.executor.spin_once(timeout_sec=0.5)
        finally:
            peer.close()
        assert node.stop() == 0

    tracking = uncalibrated + calibrated
    assert all(t.state == t.STATE_TRACKING for t in tracking)
    directions, offsets, markers = by_stamp(camera.directions), by_stamp(camera.offsets), by_stamp(camera.markers)
    # Only TRACKING frames with a calibration have a direction; every TRACKING frame an offset.
    assert set(directions) == {stamp_of(t) for t in calibrated}
    assert set(offsets) == {stamp_of(t) for t in tracking}
    for track in calibrated:
        direction = directions[stamp_of(track)]
        assert direction.header == track.header   # the image's stamp and optical frame
        ray = np.array([direction.vector.x, direction.vector.y, direction.vector.z])
        assert np.linalg.norm(ray) == pytest.approx(1.0, abs=1e-9)
        assert angle_deg(ray, expected_ray(*box_centre(track))) < 0.05
        pixel, _ = cv2.projectPoints(ray[None], np.zeros(3), np.zeros(3), np.reshape(K, (3, 3)), np.array(D))
        np.testing.assert_allclose(pixel.ravel(), box_centre(track), atol=1e-3)   # OpenCV's forward model agrees
    for track, principal_point in [(t, (319.5, 239.5)) for t in uncalibrated] + [(t, (K[2], K[5])) for t in calibrated]:
        offset = offsets[stamp_of(track)]
        u, v = box_centre(track)
        assert offset.header == track.header
        assert (offset.point.x, offset.point.y, offset.point.z) == pytest.approx(
            ((u - principal_point[0]) / 320, (v - principal_point[1]) / 240, 0.0), abs=1e-6)   # float32 boxes

    assert stamp_of(idle) not in markers
    for track in [*tracking, lost]:
        marker = markers[stamp_of(track)]
        assert (marker.header, marker.ns, marker.id) == (track.header, "dptracker", track.track_id)
        assert (marker.type, marker.action) == (ImageMarker.LINE_STRIP, ImageMarker.ADD)
        x0, y0, x1, y1 = track.x, track.y, track.x + track.width, track.y + track.height
        np.testing.assert_allclose([(p.x, p.y, p.z) for p in marker.points],
                                   [(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0), (x0, y0, 0)], atol=1e-4)
        assert (marker.lifetime.sec, marker.lifetime.nanosec) == (0, 500_000_000)
    green, orange = markers[stamp_of(calibrated[0])].outline_color, markers[stamp_of(lost)].outline_color
    assert green.g > green.r and orange.r > orange.g > orange.b
    removed = markers[stamp_of(stopped)]
    assert (removed.action, removed.ns, removed.id) == (ImageMarker.REMOVE, "dptracker", response.track_id)

    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/dptracker/target_direction"] == 3 and counts["/dptracker/target_offset"] == 5
    assert counts["/dptracker/markers"] == 7
    stamps, bearings = bag_report.read_bearings(bag)
    assert [(int(s) // 10**9, int(s) % 10**9) for s in stamps] == [stamp_of(t) for t in calibrated]
    for track, (azimuth, elevation) in zip(calibrated, bearings, strict=True):
        x, y, z = expected_ray(*box_centre(track))
        assert azimuth == pytest.approx(math.degrees(math.atan2(x, z)), abs=0.05)
        assert elevation == pytest.approx(math.degrees(math.atan2(-y, math.hypot(x, z))), abs=0.05)
    assert bag_report.main([str(bag), "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "bearing.png").read_bytes().startswith(b"\x89PNG")


def test_an_unusable_camera_info_gives_no_direction_and_says_why_until_a_good_one_comes(tiny_checkpoint, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import RegionOfInterest
    from std_msgs.msg import Header

    ok, warn, error = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
    good = "plumb_bob, 640x480 on /camera_info"
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, image_qos="reliable",
                     score_threshold=0.0, found_score_threshold=0.0) as node:
        camera = CameraPeer()
        peer = camera.peer

        def publish_good_info():
            camera.info_publisher.publish(camera_info(Header(stamp=peer.stamp(), frame_id="test_camera")))

        try:
            peer.wait_ready(node)
            peer.spin_until(lambda: camera.info_publisher.get_subscription_count() > 0, 30,
                            "the node's /camera_info subscription", node)
            # The size is checked without a track too, and a good CameraInfo clears it.
            idle = camera.frame(0, node, width=1280, height=960)
            assert idle.state == idle.STATE_IDLE
            camera.camera_value("CameraInfo is for 1280x960 images, the image is 640x480", node, level=error)
            publish_good_info()
            camera.camera_value(good, node, level=ok)

            response = peer.initialize(idle.header, TARGET_BOX, node)
            assert response.success, response.message
            # Accepted at arrival; the ray at the box centre says no.
            tracked = [camera.frame(1, node, distortion_model="rational_polynomial", d=[1e20] * 8)]
            camera.camera_value("rational_polynomial, 640x480 on /camera_info, but no target_direction at the last "
                                "tracked frame: camera_info gives no finite ray at the box centre", node, level=warn)
            tracked.append(camera.frame(2, node, d=[1e30, 1e30, 0.0, 0.0, 1e30]))
            camera.camera_value("camera_info distortion does not invert at the box centre (it stretches the image",
                                node, level=warn)
            # Refused at arrival.
            tracked.append(camera.frame(3, node, k=[1e-320, 0.0, 331.0, 0.0, 1e-320, 228.5, 0.0, 0.0, 1.0]))
            camera.camera_value("is too small to divide by (target_direction not published)", node, level=error)
            tracked.append(camera.frame(4, node, roi=RegionOfInterest(x_offset=4_000_000_000)))
            camera.camera_value("ROI 640x480 at (4000000000, 0) lies outside the 640x480 sensor", node, level=error)
            calibrated = camera.frame(5, node)
            camera.camera_value(good, node, level=ok)
            tracked.append(camera.frame(6, node, width=1280, height=960))
            camera.camera_value("CameraInfo is for 1280x960 images", node, level=error)

            # After a stop the error stays until a good CameraInfo comes, which clears it while IDLE.
            assert peer.call(peer.stop_client, peer.Trigger.Request(), node).success
            stopped = camera.frame(7, node, info=False)
            assert stopped.state == stopped.STATE_IDLE
            camera.camera_value("CameraInfo is for 1280x960 images", node, level=error)
            publish_good_info()
            camera.camera_value(good, node, level=ok)
            peer.executor.spin_once(timeout_sec=0.5)
        finally:
            peer.close()
        assert node.stop() == 0
    assert noise_lines(node.output()) == []   # no numpy warnings from the rays that fail

    assert all(t.state == t.STATE_TRACKING for t in [*tracked, calibrated])
    assert set(by_stamp(camera.directions)) == {stamp_of(calibrated)}
    assert set(by_stamp(camera.offsets)) == {stamp_of(t) for t in [*tracked, calibrated]}


@pytest.mark.parametrize("ros_args, topic", [
    (("-r", "image:=/cam/image_raw"), "/cam/camera_info"),
    (("-r", "image:=/cam/image_raw", "-r", "camera_info:=/calibration/info"), "/calibration/info"),
], ids=["beside-the-image", "remapped"])
def test_camera_info_topic_follows_the_image_remap(tiny_checkpoint, tmp_path, ros_args, topic):
    with NodeProcess(tmp_path / "node.log", ros_args=ros_args, checkpoint=tiny_checkpoint) as node:
        camera = CameraPeer(topic)
        try:
            camera.peer.spin_until(lambda: camera.info_publisher.get_subscription_count() > 0, 60,
                                   f"the node's subscription of {topic}", node)
            camera.camera_value(f"none received on {topic} (target_direction not published)", node)
        finally:
            camera.peer.close()
        assert node.stop() == 0
