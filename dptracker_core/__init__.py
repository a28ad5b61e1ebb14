"""DPTracker core: model, tracker, evaluation and training (pure Python, no ROS imports)."""
from .environment import keep_runtimes_offline

keep_runtimes_offline()
