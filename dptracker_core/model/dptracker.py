"""DPTracker: a one-stream ViT tracker with dual prompts (ICRA 2026).

One architecture, two variants (see ``config.py``):

* B: ViT-B/16 with OSTrack's candidate elimination (CE) in blocks 3, 6 and 9;
* T: ViT-Tiny/16 with AVTrack's activation gates on blocks 2..11.

Template (128 px, 8x8 tokens) and search region (256 px, 16x16 tokens) are embedded
separately, concatenated and processed jointly. Blocks 2, 5, 8 and 11 carry two PFI
modules that exchange information with the illumination prompt stream (after the
attention) and the viewpoint prompt stream (after the MLP). A centre head reads the
search tokens.

The template never changes during a track, so its embedding is split out
(``encode_template``) and reused for every frame (``track``); ``forward`` is both.
"""
from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn.functional as F
from torch import nn

from .candidate_elimination import eliminate_candidates, restore_search_grid, template_attention_scores
from .config import DPTrackerConfig
from .gates import GateExecution, gate_probability, keep_where_active, run_block_if
from .head import CenterHead, HeadPeak
from .mine import GlobalStatisticsNetwork
from .prompters import IlluminationPrompter, PromptFeatureInteraction, ViewPrompter


class ModelInputError(ValueError):
    """An input tensor of the wrong shape or type was given to the network."""


def _layer_norm(dim: int) -> nn.LayerNorm:
    return nn.LayerNorm(dim, eps=1e-6)


class PatchEmbed(nn.Module):
    def __init__(self, embed_dim: int, patch_size: int, in_chans: int = 3):
        super().__init__()
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.proj(image).flatten(2).transpose(1, 2)


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden_dim: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden_dim)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Attention(nn.Module):
    """Multi-head self-attention (fused SDPA).

    With ``template_weights`` it also returns the CE score of each search token:
    its attention from the weighted template queries, averaged over heads. Only
    those query rows are computed again, not the whole attention matrix.
    """

    def __init__(self, dim: int, num_heads: int):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, template_weights: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        batch, length, dim = x.shape
        q, k, v = self.qkv(x).reshape(batch, length, 3, self.num_heads, dim // self.num_heads
                                      ).permute(2, 0, 3, 1, 4).unbind(0)
        out = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(batch, length, dim)
        scores = template_attention_scores(q, k, template_weights) if template_weights is not None else None
        return self.proj(out), scores


class Block(nn.Module):
    """A pre-norm ViT block with the optional PFI modules, CE and activation gate."""

    def __init__(self, config: DPTrackerConfig, index: int):
        super().__init__()
        dim = config.embed_dim
        self.norm1 = _layer_norm(dim)
        self.attn = Attention(dim, config.num_heads)
        self.norm2 = _layer_norm(dim)
        self.mlp = Mlp(dim, int(dim * config.mlp_ratio))
        if config.gated_from_block is not None:
            # AVTrack gives every block a gate, though blocks before
            # ``gated_from_block`` always run: their gates are stored, never used.
            self.active_score_module = nn.Linear(config.num_template_tokens + config.num_search_tokens, 1)
        self.has_pfi = config.pfi and index in config.pfi_blocks
        if self.has_pfi:
            self.viewblock = PromptFeatureInteraction(dim)
            self.illublock = PromptFeatureInteraction(dim)
        self.keep_ratio = config.ce_keep_ratio if index in config.ce_blocks else 1.0

    def forward(self, x: torch.Tensor, illu: torch.Tensor | None, view: torch.Tensor | None,
                template_weights: torch.Tensor | None = None):
        eliminates = self.keep_ratio < 1.0
        attn_out, scores = self.attn(self.norm1(x), template_weights if eliminates else None)
        x = x + attn_out
        if self.has_pfi:
            x, illu = self.illublock(x, illu)
        elimination = None
        if eliminates:
            num_template = x.shape[1] - scores.shape[1]
            keep = math.ceil(self.keep_ratio * scores.shape[1])
            streams = [s for s in (x, illu, view) if s is not None]
            elimination, pruned = eliminate_candidates(scores, keep, num_template, *streams)
            x = pruned[0]
            illu, view = (pruned[1], pruned[2]) if len(pruned) == 3 else (illu, view)
        x = x + self.mlp(self.norm2(x))
        if self.has_pfi:
            x, view = self.viewblock(x, view)
        return x, illu, view, elimination


@dataclasses.dataclass
class TokenStreams:
    """The three token streams of one image: patches (+ position), illumination, viewpoint."""

    tokens: torch.Tensor
    illu: torch.Tensor | None
    view: torch.Tensor | None


class DPTrackerBackbone(nn.Module):
    def __init__(self, config: DPTrackerConfig):
        super().__init__()
        self.config = config
        dim = config.embed_dim
        # Stored by the official checkpoints though unused at inference: the
        # class token and the 14x14 pretraining position table.
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, config.pretrain_grid ** 2 + 1, dim))
        self.pos_embed_z = nn.Parameter(torch.zeros(1, config.num_template_tokens, dim))
        self.pos_embed_x = nn.Parameter(torch.zeros(1, config.num_search_tokens, dim))
        self.patch_embed = PatchEmbed(dim, config.patch_size)
        if config.pip:
            self.illumination_prompter = IlluminationPrompter(dim, config.patch_size, config.pyramid_levels)
        if config.dvp:
            self.view_prompter = ViewPrompter(dim, config.view_reduced_dim)
        self.blocks = nn.Sequential(*(Block(config, i) for i in range(config.depth)))
        self.norm = _layer_norm(dim)
        nn.init.trunc_normal_(self.pos_embed_z, std=0.02)
        nn.init.trunc_normal_(self.pos_embed_x, std=0.02)

    def embed(self, image: torch.Tensor, pos_embed: torch.Tensor) -> TokenStreams:
        patches = self.patch_embed(image)
        # "PFI without prompters" (Table II) feeds the PFI modules patch embeddings.
        illu = self.illumination_prompter(image) if self.config.pip else patches if self.config.pfi else None
        view = self.view_prompter(image) if self.config.dvp else patches if self.config.pfi else None
        return TokenStreams(patches + pos_embed, illu, view)

    @staticmethod
    def join(template: TokenStreams, search: TokenStreams) -> tuple:
        """The one-stream sequence: template tokens then search tokens, in each stream."""
        x = torch.cat([template.tokens, search.tokens], dim=1)
        illu = torch.cat([template.illu, search.illu], dim=1) if template.illu is not None else None
        view = torch.cat([template.view, search.view], dim=1) if template.view is not None else None
        return x, illu, view

    def forward(self, template: TokenStreams, search: TokenStreams,
                ce_template_weights: torch.Tensor | None = None,
                gates: GateExecution = GateExecution.EAGER) -> tuple[torch.Tensor, dict]:
        x, illu, view = self.join(template, search)
        num_template, num_search = template.tokens.shape[1], search.tokens.shape[1]
        if ce_template_weights is None:
            ce_template_weights = x.new_ones(x.shape[0], num_template)
        # Spatial index of each search token in the current (pruned, reordered) sequence.
        search_index = torch.arange(num_search, device=x.device).expand(x.shape[0], -1)
        removed_indexes, probs_active, active_blocks = [], [], []
        gated_from = self.config.gated_from_block
        for i, block in enumerate(self.blocks):
            if gated_from is not None and i >= gated_from:
                probability = gate_probability(block.active_score_module, x)
                probs_active.append(probability)
                active = probability > 0.5
                if self.training:
                    new_x, new_illu, new_view, _ = block(x, illu, view)
                    x, illu, view = (keep_where_active(active, new, old)
                                     for new, old in ((new_x, x), (new_illu, illu), (new_view, view)))
                    continue
                # At inference a block runs for the whole batch if any sample wants it.
                if gates is GateExecution.GRAPH:
                    x, illu, view = run_block_if(active.any(), block, x, illu, view)
                    continue
                if not bool(active.any()):
                    continue
                active_blocks.append(i)
            x, illu, view, elimination = block(x, illu, view, ce_template_weights)
            if elimination is not None:
                removed_indexes.append(search_index.gather(1, elimination.removed))
                search_index = search_index.gather(1, elimination.kept)
        x = self.norm(x)
        search_tokens = x[:, num_template:]
        if removed_indexes:
            # Pruned positions get zero vectors (not normalised).
            search_tokens = restore_search_grid(search_tokens, search_index, removed_indexes, num_search)
        aux = {"removed_indexes_s": removed_indexes, "probs_active": probs_active,
               "active_blocks": active_blocks}
        return torch.cat([x[:, :num_template], search_tokens], dim=1), aux


class DPTracker(nn.Module):
    """The whole network: backbone, centre head and (T, training only) the MINE network."""

    def __init__(self, config: DPTrackerConfig):
        super().__init__()
        self.config = config
        self.backbone = DPTrackerBackbone(config)
        self.box_head = CenterHead(config.embed_dim, config.head_channels, config.search_grid)
        if config.mine:
            self.global_stat_x = GlobalStatisticsNetwork(config.template_grid, config.embed_dim)

    def ce_template_mask(self, batch: int = 1, device=None) -> torch.Tensor | None:
        """OSTrack's CTR_POINT mask, the same for every box; None where the variant has no CE."""
        if not self.config.ce_blocks:
            return None
        mask = torch.zeros(batch, self.config.num_template_tokens, dtype=torch.bool, device=device)
        mask[:, self.config.ce_template_token] = True
        return mask

    def _check_image(self, name: str, image: torch.Tensor, size: int) -> None:
        if not isinstance(image, torch.Tensor) or not image.is_floating_point():
            raise ModelInputError(f"{name} must be a floating-point torch tensor, got "
                                  f"{getattr(image, 'dtype', type(image).__name__)}")
        if image.dim() != 4 or tuple(image.shape[1:]) != (3, size, size):
            raise ModelInputError(f"{name} must have shape (N, 3, {size}, {size}), got {tuple(image.shape)}")

    def encode_template(self, template: torch.Tensor) -> TokenStreams:
        self._check_image("template", template, self.config.template_size)
        return self.backbone.embed(template, self.backbone.pos_embed_z)

    def track(self, template: TokenStreams, search: torch.Tensor,
              ce_template_mask: torch.Tensor | None = None,
              gates: GateExecution = GateExecution.EAGER) -> dict:
        features, aux = self._features(template, search, ce_template_mask, gates)
        out = self.box_head(features[:, -self.config.num_search_tokens:])
        out.update(aux)
        out["backbone_feat"] = features
        return out

    def track_peak(self, template: TokenStreams, search: torch.Tensor, window: torch.Tensor,
                   ce_template_mask: torch.Tensor | None = None,
                   gates: GateExecution = GateExecution.EAGER) -> HeadPeak:
        """What the tracker reads: the score map and the box at the peak of ``window * score_map``
        (size and offset computed only around that peak; see ``CenterHead.peak``)."""
        features, _ = self._features(template, search, ce_template_mask, gates)
        return self.box_head.peak(features[:, -self.config.num_search_tokens:], window)

    def _features(self, template: TokenStreams, search: torch.Tensor, ce_template_mask: torch.Tensor | None,
                  gates: GateExecution) -> tuple[torch.Tensor, dict]:
        self._check_image("search", search, self.config.search_size)
        if search.shape[0] != template.tokens.shape[0]:
            raise ModelInputError(f"template batch {template.tokens.shape[0]} != search batch {search.shape[0]}")
        weights = None
        if self.config.ce_blocks and ce_template_mask is not None:
            if tuple(ce_template_mask.shape) != (search.shape[0], self.config.num_template_tokens):
                raise ModelInputError(f"ce_template_mask must have shape (N, {self.config.num_template_tokens}),"
                                      f" got {tuple(ce_template_mask.shape)}")
            weights = ce_template_mask.to(search.dtype)
        search_streams = self.backbone.embed(search, self.backbone.pos_embed_x)
        return self.backbone(template, search_streams, weights, gates)

    def forward(self, template: torch.Tensor, search: torch.Tensor,
                ce_template_mask: torch.Tensor | None = None) -> dict:
        return self.track(self.encode_template(template), search, ce_template_mask)
