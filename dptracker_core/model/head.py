"""OSTrack's centre head: score, size and offset maps over the search token grid."""
from __future__ import annotations

import itertools

import torch
from torch import nn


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

    def forward(self, search_tokens: torch.Tensor) -> dict[str, torch.Tensor]:
        batch, _, channels = search_tokens.shape
        x = search_tokens.transpose(1, 2).reshape(batch, channels, self.feat_size, self.feat_size)
        score_map = _clamped_sigmoid(self._run("ctr", x))
        size_map = _clamped_sigmoid(self._run("size", x))
        offset_map = self._run("offset", x)
        boxes = box_at_peak(score_map, size_map, offset_map)
        return {"score_map": score_map, "size_map": size_map, "offset_map": offset_map,
                "pred_boxes": boxes.view(batch, 1, 4)}
