"""The DPTracker per-frame tracker, its stages and its inference backends."""
from .backends import InferenceBackend, TorchBackend
from .stages import AppearanceConfig, SizeUpdateConfig, Stage
from .tracker import (
    ConfidenceConfig,
    PreparedBackend,
    Tracker,
    TrackerConfig,
    TrackerInputError,
    TrackerNotInitializedError,
    TrackerSettings,
    TrackResult,
    TrackState,
    set_torch_threads,
    stored_tracker_settings,
    tracker_settings_from_flat,
)

__all__ = [
    "AppearanceConfig",
    "ConfidenceConfig",
    "InferenceBackend",
    "PreparedBackend",
    "SizeUpdateConfig",
    "Stage",
    "TorchBackend",
    "TrackResult",
    "TrackState",
    "Tracker",
    "TrackerConfig",
    "TrackerInputError",
    "TrackerNotInitializedError",
    "TrackerSettings",
    "set_torch_threads",
    "stored_tracker_settings",
    "tracker_settings_from_flat",
]
