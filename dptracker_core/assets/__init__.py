"""Package data: the bundled default model (DPTracker-T; see docs/model-card.md), its accuracy gate, and
the traced graphs of T and B (``traced/``, see ``dptracker_core/export/traced.py``)."""
from pathlib import Path


def bundled_checkpoint(variant: str = "t") -> Path:
    """Where the bundled checkpoint of ``variant`` is installed (only T ships; the file may be missing)."""
    return Path(__file__).with_name(f"dptracker_{variant}_bundled.pth")
