"""The DPTracker per-frame tracker and its inference backends."""
from .backends import InferenceBackend, TorchBackend
from .tracker import (
    PreparedBackend,
    Tracker,
    TrackerConfig,
    TrackerInputError,
    TrackerNotInitializedError,
    TrackResult,
    TrackState,
    set_torch_threads,
    stored_tracker_config,
)

__all__ = [
    "InferenceBackend",
    "PreparedBackend",
    "TorchBackend",
    "TrackResult",
    "TrackState",
    "Tracker",
    "TrackerConfig",
    "TrackerInputError",
    "TrackerNotInitializedError",
    "set_torch_threads",
    "stored_tracker_config",
]
