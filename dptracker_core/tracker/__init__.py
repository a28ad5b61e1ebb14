"""The DPTracker per-frame tracker, its stages and its inference backends."""
from .backends import InferenceBackend, TorchBackend
from .confidence import FEATURE_NAMES, OnTargetModel
from .redetection import RedetectionConfig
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
    with_redetection,
)

__all__ = [
    "FEATURE_NAMES",
    "AppearanceConfig",
    "ConfidenceConfig",
    "InferenceBackend",
    "OnTargetModel",
    "PreparedBackend",
    "RedetectionConfig",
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
    "with_redetection",
]
