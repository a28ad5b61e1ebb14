"""What both ends of the node's topics share: their QoS and the names of the Track states."""
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from dptracker_interfaces.msg import Track

# Ground truth comes in bursts from players; it must not be lost, so reliable with room.
GROUND_TRUTH_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)

STATE_NAMES = {Track.STATE_IDLE: "IDLE", Track.STATE_TRACKING: "TRACKING", Track.STATE_LOST: "LOST"}

# The camera topic of the bare node and of the launch file: relative, so it resolves in the node's namespace.
IMAGE_TOPIC = "image"
