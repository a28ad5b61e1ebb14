"""AVTrack's activation gates, as DPTracker-T uses them on blocks 2..11.

Each gated block has a linear gate over the first channel of every token; the block runs
when its sigmoid exceeds 0.5. How the decision is executed is chosen explicitly by the
caller (``GateExecution``), never by state set on the model:

* training: every block runs and ``torch.where`` keeps its output per sample (the decision
  is differentiable through the activeness loss on the probabilities);
* ``EAGER`` inference: Python skips a block unless some sample of the batch wants it;
* ``GRAPH`` inference, for export: the same decision as ``torch.cond``, an ONNX ``If``, so
  that an exported graph skips exactly the blocks the eager model skips, frame by frame.
"""
from __future__ import annotations

import enum

import torch
from torch import nn


class GateExecution(enum.Enum):
    EAGER = "eager"
    GRAPH = "graph"


def gate_probability(gate: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """(N, 1): the gate's sigmoid over channel 0 of all tokens."""
    return torch.sigmoid(gate(x[:, :, 0]))


def keep_where_active(active: torch.Tensor, new: torch.Tensor | None, old: torch.Tensor | None):
    """Training: per sample, the block's output where its gate fired, else its input."""
    return torch.where(active.unsqueeze(-1), new, old) if old is not None else None


def run_block_if(condition: torch.Tensor, block: nn.Module, x: torch.Tensor, illu, view):
    """Run or skip ``block`` inside the graph (an ONNX ``If``).

    Only the streams the block reads enter the ``If``: a block without PFI modules leaves the
    prompt streams alone, so they go around it. (A runtime copies every stream into and out of
    the branch it takes: three streams cost OpenVINO 0.3 ms a block on T, even skipped.)
    """
    prompts = (illu, view) if block.has_pfi else ()
    streams = tuple(s for s in (x, *prompts) if s is not None)

    def run(*inputs):
        x_in, illu_in, view_in = (*inputs, None, None)[:3]
        outputs = (s for s in block(x_in, illu_in, view_in)[:3] if s is not None)
        # A branch may not return its inputs: streams a block leaves alone are copied.
        return tuple(o.clone() if any(o is i for i in inputs) else o for o in outputs)

    def skip(*inputs):
        return tuple(s.clone() for s in inputs)

    out = torch.cond(condition, run, skip, streams)
    if not prompts:
        return out[0], illu, view
    return (*out, None, None)[:3]
