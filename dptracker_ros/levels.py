"""diagnostic_msgs/DiagnosticStatus levels as plain numbers, so that the ROS-free core can use them too."""

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
