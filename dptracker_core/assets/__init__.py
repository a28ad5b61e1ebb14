"""Package data: the bundled default model (DPTracker-T; see docs/model-card.md) and its accuracy gate."""
from pathlib import Path


def bundled_checkpoint(variant: str = "t") -> Path:
    """Where the bundled checkpoint of ``variant`` is installed (only T ships; the file may be missing)."""
    return Path(__file__).with_name(f"dptracker_{variant}_bundled.pth")
