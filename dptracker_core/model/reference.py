"""The official code's reference case (``test/data/reference`` of the source tree, see its PROVENANCE.md).

The weights are rebuilt from the manifest with the documented fill rule, so the checks (the tests,
tools/device/bench_gpu.py) run on any reference case of the same format: ``DPTRACKER_REFERENCE``
names another folder of that format.
"""
from __future__ import annotations

import json
import math
import os
import pathlib
import zlib

import numpy as np
import torch

from .factory import build_model

REFERENCE = pathlib.Path(os.environ.get("DPTRACKER_REFERENCE",
                                        pathlib.Path(__file__).resolve().parents[2] / "test" / "data" / "reference"))


def reference_path(*parts: str) -> pathlib.Path:
    path = REFERENCE.joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(f"reference data {path} is missing (set DPTRACKER_REFERENCE to its folder)")
    return path


def manifest(variant: str) -> dict:
    return json.loads(reference_path(f"manifest_{variant}.json").read_text())


def filled_tensor(key: str, shape: list[int], dtype: str) -> torch.Tensor:
    """The reference README's weight fill rule for one state-dict entry."""
    generator = torch.Generator().manual_seed(zlib.crc32(key.encode("utf-8")))
    numel = math.prod(shape)
    if "int" in dtype:
        value = torch.zeros(shape, dtype=torch.int64)
    elif key.endswith("running_var"):
        value = torch.rand(shape, generator=generator) * 0.5 + 0.75
    elif key.endswith("running_mean"):
        value = torch.randn(shape, generator=generator) * 0.05
    elif len(shape) <= 1 and key.endswith(".weight"):
        value = 1.0 + 0.1 * torch.randn(shape, generator=generator)
    elif key.endswith("bias"):
        value = 0.02 * torch.randn(shape, generator=generator)
    elif numel == 1:
        value = 0.3 * torch.randn(shape, generator=generator)
    else:
        value = torch.randn(shape, generator=generator) / math.sqrt(max(1, math.prod(shape[1:])))
    if key == "box_head.conv5_size.weight":
        value = value * 0.1
    if key == "box_head.conv5_size.bias":
        value = value + math.log(1.0 / 3.0)
    return value


def filled_state_dict(variant: str) -> dict[str, torch.Tensor]:
    return {key: filled_tensor(key, shape, dtype) for key, shape, dtype in manifest(variant)["entries"]}


def reference_model(variant: str):
    """The network of ``variant`` with the reference weights (no MINE network: it is training-only)."""
    model = build_model(variant, mine=False)
    model.load_state_dict({k: v for k, v in filled_state_dict(variant).items() if not k.startswith("global_stat_x")})
    return model


def run_sequence(tracker, frames, init_box, ground_truth=None) -> np.ndarray:
    """Boxes of ``tracker`` over ``frames`` (the first is ``init_box``); with ``ground_truth`` the state
    is reset to the previous frame's ground truth before each frame, as the reference's open-loop run."""
    tracker.initialize(frames[0], init_box)
    boxes = [list(init_box)]
    for k in range(1, len(frames)):
        if ground_truth is not None:
            tracker.state = [float(v) for v in ground_truth[k - 1]]
        boxes.append(list(tracker.track(frames[k]).box))
    return np.array(boxes)


def forward_reference(variant: str) -> dict[str, np.ndarray]:
    with np.load(reference_path(f"forward_{variant}.npz")) as data:
        return {k: data[k] for k in data.files}
