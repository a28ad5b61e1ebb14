"""The DPTracker per-frame tracker and its inference backends."""
from .backends import InferenceBackend, TorchBackend
from .tracker import (Tracker, TrackerConfig, TrackerInputError, TrackerNotInitializedError, TrackResult,
                      TrackState)

__all__ = ["InferenceBackend", "TorchBackend", "Tracker", "TrackerConfig", "TrackerInputError",
           "TrackerNotInitializedError", "TrackResult", "TrackState"]
