"""dptracker-follow-target: a proportional pan/tilt rate controller on the tracker's target direction.

Subscribes /dptracker/target_direction (geometry_msgs/Vector3Stamped: the unit ray to the target in
the camera's optical frame, which dptracker publishes only while the track is TRACKING) and publishes
/gimbal/rate_cmd (geometry_msgs/Vector3Stamped, stamped with the image it answers; remap either):

- ``x``: tilt rate, rad/s, positive tilts the camera down;
- ``y``: 0;
- ``z``: pan rate, rad/s, positive pans left (counter-clockwise seen from above).

The law is rates = -gain * (azimuth, elevation), each clipped to ``max_rate``: a target right of the
optical axis pans the camera right, one above it tilts it up. When no direction came for
``timeout`` seconds (the target LOST, the track stopped, the tracker gone) it commands zero once.

  ros2 run dptracker_ros dptracker-follow-target --ros-args -p gain:=1.5 \
      -r /dptracker/target_direction:=/uav1/dptracker/target_direction

The follow demo (``dptracker-demo --follow``) runs it; a starting point for a real gimbal.
"""
from __future__ import annotations

import sys

import rclpy
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..camera_geometry import bearing

GAIN = 1.5       # rad/s of rate per rad of bearing
MAX_RATE = 1.0   # rad/s per axis

# The newest command is the one that counts.
COMMAND_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
DIRECTION_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def rate_command(azimuth: float, elevation: float, gain: float, max_rate: float) -> tuple[float, float]:
    """Pan and tilt rates (rad/s) for a target at this bearing (rad): -gain times it, each clipped to max_rate."""
    def clip(rate: float) -> float:
        return min(max(rate, -max_rate), max_rate)
    return clip(-gain * azimuth), clip(-gain * elevation)


class FollowTarget(Node):
    def __init__(self):
        super().__init__("follow_target")
        self.declare_parameter("gain", GAIN, ParameterDescriptor(description="rad/s of rate per rad of bearing"))
        self.declare_parameter("max_rate", MAX_RATE, ParameterDescriptor(description="rate limit per axis, rad/s"))
        self.declare_parameter("timeout", 0.5, ParameterDescriptor(
            description="seconds without a direction before commanding zero"))
        self.publisher = self.create_publisher(Vector3Stamped, "/gimbal/rate_cmd", COMMAND_QOS)
        self.create_subscription(Vector3Stamped, "/dptracker/target_direction", self._on_direction, DIRECTION_QOS)
        self._last_direction_at = None    # clock time of the last direction; None: commanded zero since
        self.create_timer(0.1, self._stop_when_stale)

    def _on_direction(self, msg: Vector3Stamped) -> None:
        gain, limit = self.get_parameter("gain").value, self.get_parameter("max_rate").value
        azimuth, elevation = bearing(msg.vector.x, msg.vector.y, msg.vector.z)
        command = Vector3Stamped()
        command.header.stamp, command.header.frame_id = msg.header.stamp, "gimbal"
        command.vector.z, command.vector.x = rate_command(azimuth, elevation, gain, limit)
        self.publisher.publish(command)
        self._last_direction_at = self.get_clock().now()

    def _stop_when_stale(self) -> None:
        if self._last_direction_at is None:
            return
        if (self.get_clock().now() - self._last_direction_at).nanoseconds * 1e-9 > self.get_parameter("timeout").value:
            command = Vector3Stamped()
            command.header.stamp, command.header.frame_id = self.get_clock().now().to_msg(), "gimbal"
            self.publisher.publish(command)
            self._last_direction_at = None


def main(args=None) -> int:
    rclpy.init(args=args)
    node = FollowTarget()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
