"""A checkpoint as the official trainer saves it; the reference case itself: dptracker_core.model.reference."""
from __future__ import annotations

import pathlib

import torch


class OfficialSettings:
    """Stands in for the official trainer's pickled ``settings`` object."""

    def __init__(self):
        self.script_name = "dptrack"
        self.env = {"workspace_dir": "/nonexistent"}


def write_official_checkpoint(path: pathlib.Path, state_dict: dict) -> pathlib.Path:
    torch.save({"net": state_dict, "epoch": 30, "settings": OfficialSettings(), "net_type": "DPTrack"}, path)
    return path
