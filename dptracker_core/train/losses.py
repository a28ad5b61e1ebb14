"""Training losses of DPTracker (OSTrack's objective; for T also AVTrack's two extra terms).

total = focal * weighted focal loss on the centre heatmap
      + giou * (1 - GIoU) + l1 * L1 of the boxes (x1, y1, x2, y2, normalized, as OSTrack)
      + activeness * |mean activeness probability - target|       (T only)
      + mine * Jensen-Shannon MINE loss of template vs. aligned search features   (T only)

AVTrack's released code weighs the last two 48 and 1e-5; the defaults here (50, 1e-4) are
the values this project's spec gives for DPTracker-T.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class LossWeights:
    focal: float = 1.0
    giou: float = 2.0
    l1: float = 5.0
    activeness: float = 50.0
    activeness_target: float = 0.7
    mine: float = 1e-4


def box_cxcywh_to_xyxy(boxes: torch.Tensor) -> torch.Tensor:
    cx, cy, w, h = boxes.unbind(-1)
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], -1)


def box_xywh_to_xyxy(boxes: torch.Tensor) -> torch.Tensor:
    x, y, w, h = boxes.unbind(-1)
    return torch.stack([x, y, x + w, y + h], -1)


def focal_loss(prediction: torch.Tensor, target: torch.Tensor, alpha: float = 2.0, beta: float = 4.0) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss on probabilities (OSTrack's FocalLoss): positives are the
    cells where the target is exactly 1, negatives are weighted by (1 - target)^beta."""
    positive = target.eq(1).float()
    negative = target.lt(1).float()
    prediction = prediction.clamp(min=1e-12)   # as OSTrack: log(0) guard on the positive side
    positive_loss = (torch.log(prediction) * (1 - prediction) ** alpha * positive).sum()
    negative_loss = (torch.log(1 - prediction) * prediction ** alpha * (1 - target) ** beta * negative).sum()
    num_positive = positive.sum()
    if num_positive == 0:
        return -negative_loss
    return -(positive_loss + negative_loss) / num_positive


def giou_loss(predicted: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean (1 - GIoU) of matching (N, 4) x1, y1, x2, y2 boxes, and the IoU of each pair."""
    area_p = (predicted[:, 2] - predicted[:, 0]) * (predicted[:, 3] - predicted[:, 1])
    area_t = (target[:, 2] - target[:, 0]) * (target[:, 3] - target[:, 1])
    lower = torch.max(predicted[:, :2], target[:, :2])
    upper = torch.min(predicted[:, 2:], target[:, 2:])
    intersection = (upper - lower).clamp(min=0).prod(-1)
    union = area_p + area_t - intersection
    iou = intersection / union
    hull = (torch.max(predicted[:, 2:], target[:, 2:]) - torch.min(predicted[:, :2], target[:, :2])).clamp(min=0).prod(-1)
    giou = iou - (hull - union) / hull
    return (1 - giou).mean(), iou


def activeness_loss(probs_active: Sequence[torch.Tensor], target: float = 0.7) -> torch.Tensor:
    """AVTrack: L1 between each sample's mean block-activeness probability and `target`."""
    mean_per_sample = torch.cat(list(probs_active), dim=1).mean(dim=1)
    return F.l1_loss(mean_per_sample, torch.full_like(mean_per_sample, target))


def djs_loss(joint: torch.Tensor, marginal: torch.Tensor) -> torch.Tensor:
    """Negative Jensen-Shannon mutual-information estimate from statistics-network scores of
    matching pairs (`joint`) and mismatched pairs (`marginal`)."""
    return -((-F.softplus(-joint)).mean() - F.softplus(marginal).mean())


def aligned_target_features(features: torch.Tensor, template_grid: int, search_grid: int,
                            template_boxes: torch.Tensor, search_boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """AVTrack's MINE inputs from backbone tokens (B, Nz + Nx, C): the template feature map masked to the
    target box, and the search features under the target box pasted at the same place, both (B, C, g, g)
    with g the template grid. Boxes are x, y, w, h normalized to their crop; w, h are capped at g cells."""
    batch, _, channels = features.shape
    template = features[:, :template_grid ** 2].transpose(1, 2).reshape(batch, channels, template_grid, template_grid)
    search = features[:, -search_grid ** 2:].transpose(1, 2).reshape(batch, channels, search_grid, search_grid)
    t_cells = torch.round(template_boxes * template_grid).int().clamp(min=0).tolist()
    s_cells = torch.round(search_boxes * search_grid).int().clamp(min=0).tolist()
    mask = torch.zeros_like(template)
    aligned = torch.zeros_like(template)
    def span(start: int, length: int, limit: int) -> int:   # cells of a capped box inside a grid
        return max(0, min(length, template_grid, limit - start))

    for i, ((tx, ty, tw, th), (sx, sy, sw, sh)) in enumerate(zip(t_cells, s_cells, strict=True)):
        h = min(span(ty, th, template_grid), span(sy, sh, search_grid))
        w = min(span(tx, tw, template_grid), span(sx, sw, search_grid))
        aligned[i, :, ty:ty + h, tx:tx + w] = search[i, :, sy:sy + h, sx:sx + w]
        mask[i, :, ty:ty + h, tx:tx + w] = 1
    return template * mask, aligned


def mine_loss(statistics_network: nn.Module, template_map: torch.Tensor, search_map: torch.Tensor) -> torch.Tensor:
    """AVTrack's MINE term: matching pairs are (template_i, search_i); mismatched ones pair each search
    map with the next sample's template (the batch rolled by one)."""
    joint = statistics_network(template_map, search_map)
    marginal = statistics_network(torch.roll(template_map, -1, dims=0), search_map)
    return djs_loss(joint, marginal)


class TrackingLoss:
    """The weighted sum over a batch; `statistics_network` (and a T model's outputs) enable the T terms."""

    def __init__(self, weights: LossWeights = LossWeights(), statistics_network: nn.Module | None = None,
                 template_grid: int = 8, search_grid: int = 16):
        self.weights = weights
        self.statistics_network = statistics_network
        self.template_grid = template_grid
        self.search_grid = search_grid

    def __call__(self, outputs: dict, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """outputs: pred_boxes (B, [Q,] 4) cx, cy, w, h; score_map (B, 1, g, g); for T probs_active and
        backbone_feat. batch: search_anno / template_anno (B, 4) x, y, w, h; heatmap (B, g, g)."""
        predicted = box_cxcywh_to_xyxy(outputs["pred_boxes"]).reshape(-1, 4)
        queries = predicted.shape[0] // batch["search_anno"].shape[0]
        target = box_xywh_to_xyxy(batch["search_anno"]).repeat_interleave(queries, 0).clamp(0.0, 1.0)
        giou, iou = giou_loss(predicted, target)
        terms = {"giou": giou, "l1": F.l1_loss(predicted, target),
                 "focal": focal_loss(outputs["score_map"], batch["heatmap"].unsqueeze(1))}
        if outputs.get("probs_active") and self.weights.activeness > 0:
            terms["activeness"] = activeness_loss(outputs["probs_active"], self.weights.activeness_target)
        if self.statistics_network is not None and self.weights.mine > 0:
            template_map, search_map = aligned_target_features(
                outputs["backbone_feat"], self.template_grid, self.search_grid,
                batch["template_anno"], batch["search_anno"])
            terms["mine"] = mine_loss(self.statistics_network, template_map, search_map)
        total = sum(getattr(self.weights, name) * value for name, value in terms.items())
        status = {f"loss/{name}": float(value.detach()) for name, value in terms.items()}
        status.update({"loss/total": float(total.detach()), "iou": float(iou.detach().mean())})
        return total, status
