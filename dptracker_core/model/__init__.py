"""The DPTracker network (B and T variants) and safe checkpoint loading."""
from .checkpoint import (
    CheckpointError,
    CheckpointMismatchError,
    UnsafeCheckpointError,
    read_checkpoint,
    save_checkpoint,
    state_dict_of,
)
from .config import DPTRACKER_B, DPTRACKER_T, DPTrackerConfig, variant_config
from .dptracker import DPTracker, ModelInputError, TokenStreams
from .factory import build_model, filter_state_dict, format_parameter_table, load_checkpoint, parameter_counts

__all__ = [
    "DPTRACKER_B",
    "DPTRACKER_T",
    "CheckpointError",
    "CheckpointMismatchError",
    "DPTracker",
    "DPTrackerConfig",
    "ModelInputError",
    "TokenStreams",
    "UnsafeCheckpointError",
    "build_model",
    "filter_state_dict",
    "format_parameter_table",
    "load_checkpoint",
    "parameter_counts",
    "read_checkpoint",
    "save_checkpoint",
    "state_dict_of",
    "variant_config",
]
