"""The node's camera-geometry outputs: ~/target_direction, ~/target_offset and ~/markers, per processed frame.

``CameraOutputs`` keeps the recent CameraInfos (``camera_info`` beside the image topic) and, for each
Track the node publishes, publishes with the image's header:

- ``~/target_direction`` (Vector3Stamped): the unit ray to the box centre in the optical frame, while
  the track is TRACKING, a usable CameraInfo came and it gives a meaningful ray at the box centre
  (``camera_geometry.direction``; /diagnostics says why when not);
- ``~/target_offset`` (PointStamped): the box centre from the principal point in half image sizes,
  while TRACKING (the image centre stands in for the principal point without a calibration);
- ``~/markers`` (ImageMarker): the box as a closed line strip while TRACKING (green) or LOST (orange;
  magenta while re-detection searches the whole frame), and a REMOVE of
  the last track's marker at the first IDLE frame after it.

Nothing is published towards a LOST or IDLE target, so a controller on these topics cannot act on a
box the tracker no longer vouches for.
"""
from __future__ import annotations

import threading

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, PointStamped, Vector3Stamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import ImageMarker

from dptracker_interfaces.msg import Track

from . import camera_geometry as geometry
from .conversions import stamp_to_ns
from .levels import ERROR, OK, WARN

TARGET_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
MARKER_NS = "dptracker"
MARKER_LIFETIME = Duration(sec=0, nanosec=500_000_000)   # a box vanishes soon after tracking stops
MARKER_LINE_PX = 2.0
MARKER_COLORS = {Track.STATE_TRACKING: ColorRGBA(r=0.0, g=0.86, b=0.0, a=1.0),   # as ~/debug_image draws
                 Track.STATE_LOST: ColorRGBA(r=1.0, g=0.55, b=0.0, a=1.0)}
SEARCHING_COLOR = ColorRGBA(r=0.9, g=0.0, b=0.9, a=1.0)   # LOST, re-detection searching the whole frame
TYPES = {"direction": "geometry_msgs/msg/Vector3Stamped", "offset": "geometry_msgs/msg/PointStamped",
         "markers": "visualization_msgs/msg/ImageMarker"}


def camera_info_topic(node, image_topic: str) -> str:
    """``camera_info`` remapped, else image_transport's sibling of the image: ``<image namespace>/camera_info``."""
    remapped = node.resolve_topic_name("camera_info")
    if remapped != node.resolve_topic_name("camera_info", only_expand=True):
        return remapped
    return image_topic.rsplit("/", 1)[0] + "/camera_info"


def box_marker(track: Track) -> ImageMarker:
    """The box of ``track`` as a closed LINE_STRIP in image pixels, coloured by its state (magenta while
    re-detection searches: the box is the last one, not where the target is)."""
    x0, y0 = track.x, track.y
    x1, y1 = x0 + track.width, y0 + track.height
    color = SEARCHING_COLOR if track.searching else MARKER_COLORS[track.state]
    return ImageMarker(header=track.header, ns=MARKER_NS, id=track.track_id, type=ImageMarker.LINE_STRIP,
                       action=ImageMarker.ADD, scale=MARKER_LINE_PX, outline_color=color, lifetime=MARKER_LIFETIME,
                       points=[Point(x=float(x), y=float(y)) for x, y in
                               ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0))])


class CameraOutputs:
    """Lifecycle publishers of the node (created at configure) and the CameraInfo ring."""

    def __init__(self, node, camera_info_topic: str, record):
        self.camera_info_topic = camera_info_topic
        self._record = record     # record(topic, msg): into the bag, when recording
        self.direction_publisher = node.create_lifecycle_publisher(Vector3Stamped, "~/target_direction", TARGET_QOS)
        self.offset_publisher = node.create_lifecycle_publisher(PointStamped, "~/target_offset", TARGET_QOS)
        self.marker_publisher = node.create_lifecycle_publisher(ImageMarker, "~/markers", TARGET_QOS)
        self.publishers = [self.direction_publisher, self.offset_publisher, self.marker_publisher]
        self._ring = geometry.CameraInfoRing()
        self._lock = threading.Lock()
        self._image_size: tuple[int, int] | None = None   # the last frame's, any track state (worker sets)
        # (calibration, why): the last TRACKING frame got no direction from that calibration (worker sets)
        self._ray_problem: tuple[geometry.Calibration, str] | None = None
        self._marker_id = 0                  # the last box marker's id, worker only; 0: none shown

    def recorded_topics(self) -> dict[str, str]:
        return {self.direction_publisher.topic_name: TYPES["direction"],
                self.offset_publisher.topic_name: TYPES["offset"],
                self.marker_publisher.topic_name: TYPES["markers"]}

    def camera_info_received(self, msg) -> None:
        try:
            entry = geometry.calibration_from_camera_info(msg)
        except geometry.CalibrationError as error:
            entry = error
        self._ring.add(stamp_to_ns(msg.header.stamp), entry)

    def status(self) -> tuple[int, str]:
        """Level and the ``camera_info`` value for /diagnostics."""
        latest = self._ring.latest()
        with self._lock:
            image_size, ray_problem = self._image_size, self._ray_problem
        if latest is None:
            return OK, f"none received on {self.camera_info_topic} (target_direction not published)"
        reason = str(latest) if isinstance(latest, geometry.CalibrationError) else None
        if reason is None and image_size is not None:
            try:
                geometry.check_image_size(latest, *image_size)
            except geometry.CalibrationError as error:
                reason = str(error)
        if reason is not None:
            return ERROR, f"unusable CameraInfo on {self.camera_info_topic}: {reason} (target_direction not published)"
        # Tied to the calibration, so that a new, different CameraInfo clears it, and a camera that
        # republishes the same one per frame does not.
        if ray_problem is not None and ray_problem[0] == latest:
            return WARN, (f"{latest.describe()} on {self.camera_info_topic}, but no target_direction at the last "
                          f"tracked frame: {ray_problem[1]}")
        return OK, f"{latest.describe()} on {self.camera_info_topic}"

    # worker thread ---------------------------------------------------------------------

    def publish(self, track: Track, width: int, height: int) -> None:
        """The outputs of ``track``, the Track of a ``width`` x ``height`` image."""
        self._publish_marker(track)
        with self._lock:
            self._image_size = (width, height)
        if track.state != Track.STATE_TRACKING:
            return
        calibration = self._calibration(stamp_to_ns(track.header.stamp), width, height)
        u, v = geometry.box_centre((track.x, track.y, track.width, track.height))
        principal_point = (calibration.principal_point() if calibration is not None
                           else geometry.image_centre(width, height))
        x, y = geometry.offset(u, v, width, height, principal_point)
        self._send(self.offset_publisher, PointStamped(header=track.header, point=Point(x=x, y=y, z=0.0)))
        ray_problem = None
        if calibration is not None:
            try:
                ray = geometry.direction(calibration, u, v)
            except geometry.CalibrationError as error:
                ray_problem = (calibration, str(error))
            else:
                msg = Vector3Stamped(header=track.header)
                msg.vector.x, msg.vector.y, msg.vector.z = (float(c) for c in ray)
                self._send(self.direction_publisher, msg)
        with self._lock:
            self._ray_problem = ray_problem

    def _calibration(self, stamp_ns: int, width: int, height: int) -> geometry.Calibration | None:
        """The frame's usable calibration, or None (none received, unusable, or for another image size)."""
        entry = self._ring.lookup(stamp_ns)
        if isinstance(entry, geometry.Calibration):
            try:
                geometry.check_image_size(entry, width, height)
            except geometry.CalibrationError:
                return None   # status() says why when it is the latest
            return entry
        return None

    def _publish_marker(self, track: Track) -> None:
        if track.state in MARKER_COLORS:
            self._marker_id = track.track_id
            self._send(self.marker_publisher, box_marker(track))
        elif self._marker_id:   # IDLE after a track: take its box off at once, not after the lifetime
            self._send(self.marker_publisher, ImageMarker(header=track.header, ns=MARKER_NS, id=self._marker_id,
                                                          action=ImageMarker.REMOVE))
            self._marker_id = 0

    def _send(self, publisher, msg) -> None:
        publisher.publish(msg)
        self._record(publisher.topic_name, msg)
