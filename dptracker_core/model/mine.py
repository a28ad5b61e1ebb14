"""AVTrack's MINE statistics network (DPTracker-T): a training-only loss term.

It scores (template feature map, aligned search feature map) pairs for a
Jensen-Shannon mutual-information estimate. Inference never calls it; the model
has it only when built with ``mine=True`` so that training checkpoints round-trip.
"""
from __future__ import annotations

import torch
from torch import nn


class GlobalStatisticsNetwork(nn.Module):
    def __init__(self, feature_map_size: int, channels: int, hidden: int = 512):
        super().__init__()
        self.dense1 = nn.Linear(2 * channels * feature_map_size ** 2, hidden)
        self.dense2 = nn.Linear(hidden, hidden)
        self.dense3 = nn.Linear(hidden, 1)

    def forward(self, feature_map: torch.Tensor, representation: torch.Tensor) -> torch.Tensor:
        x = torch.cat([feature_map.flatten(1), representation.flatten(1)], dim=1)
        return self.dense3(torch.relu(self.dense2(torch.relu(self.dense1(x)))))
