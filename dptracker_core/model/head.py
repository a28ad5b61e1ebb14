"""OSTrack's centre head: score, size and offset maps over the search token grid.

The tracker reads the size and offset maps at one cell only, the peak of the windowed score
map. ``CenterHead.peak`` therefore runs the score branch over the whole grid and the size and
offset branches only over the peak's receptive field (four 3x3 convolutions: a 9x9 window),
with the zero padding of the full maps reproduced at the grid border: the same box as the
full maps at about a third of the size and offset branches' cost.
"""
from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

RECEPTIVE_RADIUS = 4   # four 3x3 layers before each branch's 1x1 output layer


def _conv_bn_relu(in_channels: int, out_channels: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, kernel_size=3, padding=1),
                         nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True))


def _branch(prefix: str, in_channels: int, channels: int, out_channels: int) -> dict[str, nn.Module]:
    widths = [in_channels, channels, channels // 2, channels // 4, channels // 8]
    layers = {f"conv{i + 1}_{prefix}": _conv_bn_relu(a, b) for i, (a, b) in enumerate(itertools.pairwise(widths))}
    layers[f"conv5_{prefix}"] = nn.Conv2d(widths[-1], out_channels, kernel_size=1)
    return layers


def box_at_peak(score_map: torch.Tensor, size_map: torch.Tensor, offset_map: torch.Tensor) -> torch.Tensor:
    """(cx, cy, w, h), normalised to the search crop, at the argmax of ``score_map`` (OSTrack's cal_bbox)."""
    feat_size = score_map.shape[-1]
    index = score_map.flatten(1).argmax(dim=1, keepdim=True)
    index_y = torch.div(index, feat_size, rounding_mode="floor")
    index_x = index % feat_size
    gather_index = index.unsqueeze(1).expand(-1, 2, 1)
    size = size_map.flatten(2).gather(2, gather_index).squeeze(-1)
    offset = offset_map.flatten(2).gather(2, gather_index).squeeze(-1)
    return torch.cat([(index_x.to(offset.dtype) + offset[:, :1]) / feat_size,
                      (index_y.to(offset.dtype) + offset[:, 1:]) / feat_size, size], dim=1)


def hann_window(size: int) -> torch.Tensor:
    """The official tracker's centred 2-D cosine window on the score map, (1, 1, size, size):
    w[k] = 0.5*(1 - cos(2*pi*k/(size+1))), k = 1..size."""
    taps = 0.5 * (1 - torch.cos((2 * math.pi / (size + 1)) * torch.arange(1, size + 1).float()))
    return taps.reshape(1, 1, -1, 1) * taps.reshape(1, 1, 1, -1)


class HeadPeak(NamedTuple):
    score_map: torch.Tensor   # (N, 1, H, W) centre scores, before any window
    box: torch.Tensor         # (N, 4) cx, cy, w, h normalised to the search crop, at the windowed peak


def _clamped_sigmoid(x: torch.Tensor) -> torch.Tensor:
    return torch.clamp(torch.sigmoid(x), min=1e-4, max=1 - 1e-4)


class CenterHead(nn.Module):
    """Three 5-layer conv branches: centre score (1), box size (w, h) and sub-cell offset (x, y)."""

    def __init__(self, in_channels: int, channels: int, feat_size: int):
        super().__init__()
        self.feat_size = feat_size
        self.branches = {"ctr": 1, "offset": 2, "size": 2}
        for prefix, out_channels in self.branches.items():
            for name, layer in _branch(prefix, in_channels, channels, out_channels).items():
                self.add_module(name, layer)
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def _run(self, prefix: str, x: torch.Tensor) -> torch.Tensor:
        for i in range(1, 6):
            x = getattr(self, f"conv{i}_{prefix}")(x)
        return x

    def _grid(self, search_tokens: torch.Tensor) -> torch.Tensor:
        batch, _, channels = search_tokens.shape
        return search_tokens.transpose(1, 2).reshape(batch, channels, self.feat_size, self.feat_size)

    def _run_at(self, prefix: str, window: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
        """A branch's output at the window's centre cell, from the (2r+1)^2 input window whose
        cells have grid coordinates ``rows`` x ``cols`` (N, 2r+1); cells off the grid are zero."""
        x = window
        for i in range(1, RECEPTIVE_RADIUS + 1):
            conv, norm, act = getattr(self, f"conv{i}_{prefix}")
            x = act(norm(F.conv2d(x, conv.weight, conv.bias)))
            if i < RECEPTIVE_RADIUS:   # what the full map's next layer would see as zero padding
                r, c = rows[:, i:rows.shape[1] - i], cols[:, i:cols.shape[1] - i]
                on_grid = ((r >= 0) & (r < self.feat_size))[:, None, :, None] \
                    & ((c >= 0) & (c < self.feat_size))[:, None, None, :]
                x = x * on_grid.to(x.dtype)
        return getattr(self, f"conv5_{prefix}")(x).flatten(1)

    def peak(self, search_tokens: torch.Tensor, window: torch.Tensor) -> HeadPeak:
        """The score map and the box at the peak of ``window * score_map`` (the tracker's cal_bbox)."""
        x = self._grid(search_tokens)
        score_map = _clamped_sigmoid(self._run("ctr", x))
        batch, channels, size, _ = x.shape
        index = (score_map * window).flatten(1).argmax(dim=1)
        index_y = torch.div(index, size, rounding_mode="floor")
        index_x = index % size
        r = RECEPTIVE_RADIUS
        taps = torch.arange(-r, r + 1, device=x.device)
        rows, cols = index_y[:, None] + taps, index_x[:, None] + taps          # grid coordinates
        padded = F.pad(x, (r, r, r, r))
        row_index = (rows + r)[:, None, :, None].expand(batch, channels, 2 * r + 1, size + 2 * r)
        window_x = padded.gather(2, row_index)
        col_index = (cols + r)[:, None, None, :].expand(batch, channels, 2 * r + 1, 2 * r + 1)
        window_x = window_x.gather(3, col_index)
        size_at_peak = _clamped_sigmoid(self._run_at("size", window_x, rows, cols))
        offset_at_peak = self._run_at("offset", window_x, rows, cols)
        box = torch.cat([(index_x.to(offset_at_peak.dtype)[:, None] + offset_at_peak[:, :1]) / size,
                         (index_y.to(offset_at_peak.dtype)[:, None] + offset_at_peak[:, 1:]) / size,
                         size_at_peak], dim=1)
        return HeadPeak(score_map, box)

    def forward(self, search_tokens: torch.Tensor) -> dict[str, torch.Tensor]:
        batch = search_tokens.shape[0]
        x = self._grid(search_tokens)
        score_map = _clamped_sigmoid(self._run("ctr", x))
        size_map = _clamped_sigmoid(self._run("size", x))
        offset_map = self._run("offset", x)
        boxes = box_at_peak(score_map, size_map, offset_map)
        return {"score_map": score_map, "size_map": size_map, "offset_map": offset_map,
                "pred_boxes": boxes.view(batch, 1, 4)}
