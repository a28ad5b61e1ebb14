"""OSTrack's candidate elimination (CE), as DPTracker-B uses it in blocks 3, 6 and 9.

A CE block scores every search token by the attention the template's centre token pays it
(the CTR_POINT template mask: one weighted template query, averaged over heads), keeps the
``ceil(keep_ratio * L)`` best by descending score in every token stream, and drops the rest.
After the last block the kept tokens go back to their spatial positions and the dropped
ones become zero vectors, so the head sees a full search grid.
"""
from __future__ import annotations

from typing import NamedTuple

import torch


class CandidateElimination(NamedTuple):
    """Which search tokens a CE block kept, as positions in its input order."""

    kept: torch.Tensor
    removed: torch.Tensor


def template_attention_scores(q: torch.Tensor, k: torch.Tensor, template_weights: torch.Tensor) -> torch.Tensor:
    """Score of each search token: the weighted template queries' attention on it, head-averaged.

    q, k: (N, heads, L, head_dim) with the template tokens first; template_weights: (N, T).
    Only the T template query rows of the attention matrix are computed again.
    """
    num_template = template_weights.shape[1]
    scale = q.shape[-1] ** -0.5
    rows = ((q[:, :, :num_template] @ k.transpose(-2, -1)) * scale).softmax(dim=-1)
    weights = template_weights[:, None, :, None]
    return ((rows[..., num_template:] * weights).sum(2) / weights.sum(2)).mean(dim=1)


def eliminate_candidates(scores: torch.Tensor, keep: int, num_template: int,
                         *streams: torch.Tensor) -> tuple[CandidateElimination, list[torch.Tensor]]:
    """Keep the ``keep`` highest-scoring search tokens of every stream, by descending score."""
    order = torch.sort(scores, dim=1, descending=True).indices
    kept, removed = order[:, :keep], order[:, keep:]
    pruned = []
    for stream in streams:
        index = kept.unsqueeze(-1).expand(-1, -1, stream.shape[-1])
        pruned.append(torch.cat([stream[:, :num_template], stream[:, num_template:].gather(1, index)], dim=1))
    return CandidateElimination(kept, removed), pruned


def restore_search_grid(search_tokens: torch.Tensor, search_index: torch.Tensor,
                        removed_indexes: list[torch.Tensor], num_search: int) -> torch.Tensor:
    """Kept tokens back to their spatial positions (``search_index``), removed ones as zeros."""
    batch, kept, dim = search_tokens.shape
    padded = torch.cat([search_tokens, search_tokens.new_zeros(batch, num_search - kept, dim)], dim=1)
    order = torch.cat([search_index, *removed_indexes], dim=1)
    return torch.zeros_like(padded).scatter(1, order.unsqueeze(-1).expand(-1, -1, dim), padded)
