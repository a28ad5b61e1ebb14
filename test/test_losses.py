"""Training losses on hand-made cases with hand-computed values."""
import math

import pytest
import torch
from torch import nn

from dptracker_core.train.losses import (
    LossWeights,
    TrackingLoss,
    activeness_loss,
    aligned_target_features,
    djs_loss,
    focal_loss,
    giou_loss,
    mine_loss,
)


def test_focal_loss_matches_hand_computation():
    target = torch.tensor([[1.0, 0.5], [0.0, 0.0]])
    prediction = torch.tensor([[0.8, 0.5], [0.1, 0.2]])
    positive = math.log(0.8) * 0.2 ** 2
    negative = (math.log(0.5) * 0.5 ** 2 * 0.5 ** 4) + math.log(0.9) * 0.1 ** 2 + math.log(0.8) * 0.2 ** 2
    assert focal_loss(prediction, target).item() == pytest.approx(-(positive + negative), rel=1e-6)
    assert focal_loss(prediction, target).item() == pytest.approx(0.0297354, abs=1e-6)


def test_focal_loss_without_positives_is_the_negative_sum():
    prediction = torch.tensor([[0.1, 0.2]])
    expected = -(math.log(0.9) * 0.01 + math.log(0.8) * 0.04)
    assert focal_loss(prediction, torch.zeros(1, 2)).item() == pytest.approx(expected, rel=1e-6)


def test_giou_loss_matches_hand_computation():
    predicted = torch.tensor([[0.0, 0.0, 2.0, 2.0], [1.0, 1.0, 2.0, 3.0]])
    target = torch.tensor([[1.0, 1.0, 3.0, 3.0], [1.0, 1.0, 2.0, 3.0]])
    loss, iou = giou_loss(predicted, target)
    # Pair 1: intersection 1, union 7, hull 9: GIoU = 1/7 - 2/9. Pair 2 is identical: GIoU = 1.
    assert iou.tolist() == pytest.approx([1 / 7, 1.0])
    assert loss.item() == pytest.approx(((1 - (1 / 7 - 2 / 9)) + 0.0) / 2)


def test_activeness_loss_is_l1_of_the_mean_block_probability():
    probs = [torch.tensor([[0.5], [0.9]]), torch.tensor([[0.7], [0.3]]), torch.tensor([[0.6], [0.9]])]
    # per sample means: 0.6 and 0.7 -> |0.6 - 0.7| and 0 -> mean 0.05
    assert activeness_loss(probs, 0.7).item() == pytest.approx(0.05)


def test_djs_loss_matches_hand_computation():
    assert djs_loss(torch.zeros(4, 1), torch.zeros(4, 1)).item() == pytest.approx(2 * math.log(2))
    joint, marginal = torch.tensor([[2.0]]), torch.tensor([[-1.0]])
    expected = math.log1p(math.exp(-2.0)) + math.log1p(math.exp(-1.0))
    assert djs_loss(joint, marginal).item() == pytest.approx(expected)


class _PairSum(nn.Module):
    """Statistics network stand-in: score = sum(template * search)."""

    def forward(self, template_map, search_map):
        return (template_map * search_map).flatten(1).sum(1, keepdim=True)


def test_mine_loss_pairs_each_search_map_with_the_next_template():
    template = torch.tensor([1.0, 2.0]).view(2, 1, 1, 1)
    search = torch.tensor([3.0, 4.0]).view(2, 1, 1, 1)
    # joint scores 3 and 8; rolled templates (2, 1) give marginal scores 6 and 4
    softplus = lambda v: math.log1p(math.exp(v))
    expected = (softplus(-3) + softplus(-8)) / 2 + (softplus(6) + softplus(4)) / 2
    assert mine_loss(_PairSum(), template, search).item() == pytest.approx(expected, rel=1e-6)


def test_aligned_target_features_crop_and_paste_the_target_cells():
    template_grid, search_grid, channels = 2, 4, 1
    template_tokens = torch.arange(1.0, 5.0).view(1, 4, 1)          # 2x2 map [[1, 2], [3, 4]]
    search_tokens = torch.arange(10.0, 26.0).view(1, 16, 1)          # 4x4 map, row-major from 10
    features = torch.cat([template_tokens, search_tokens], dim=1)
    template_box = torch.tensor([[0.5, 0.0, 0.5, 1.0]])              # column 1, both rows
    search_box = torch.tensor([[0.5, 0.25, 0.25, 0.5]])              # column 2, rows 1-2
    template_map, aligned = aligned_target_features(features, template_grid, search_grid, template_box, search_box)
    assert template_map.shape == (1, channels, 2, 2)
    assert template_map[0, 0].tolist() == [[0.0, 2.0], [0.0, 4.0]]
    assert aligned[0, 0].tolist() == [[0.0, 16.0], [0.0, 20.0]]


def test_tracking_loss_weights_the_terms():
    outputs = {"pred_boxes": torch.tensor([[[0.5, 0.5, 0.2, 0.2]]]),
               "score_map": torch.full((1, 1, 2, 2), 0.5),
               "probs_active": [torch.tensor([[0.9]])]}
    batch = {"search_anno": torch.tensor([[0.4, 0.4, 0.2, 0.2]]), "heatmap": torch.tensor([[[1.0, 0.0], [0.0, 0.0]]]),
             "template_anno": torch.tensor([[0.25, 0.25, 0.5, 0.5]])}
    total, status = TrackingLoss()(outputs, batch)
    focal = -(math.log(0.5) * 0.25 + 3 * math.log(0.5) * 0.25)
    expected = 2 * 0.0 + 5 * 0.0 + 1 * focal + 50 * 0.2
    assert total.item() == pytest.approx(expected, rel=1e-5)
    assert status["loss/activeness"] == pytest.approx(0.2) and status["iou"] == pytest.approx(1.0)
    plain, plain_status = TrackingLoss(LossWeights(activeness=0.0))(outputs, batch)
    assert "loss/activeness" not in plain_status and plain.item() == pytest.approx(focal, rel=1e-5)
