"""Building the network, loading weights into it, and counting its parameters."""
from __future__ import annotations

import os
from collections.abc import Mapping

import torch
from torch import nn

from .checkpoint import CheckpointMismatchError, read_checkpoint, state_dict_of
from .config import VARIANTS, DPTrackerConfig, variant_config
from .dptracker import DPTracker

# Training-only weights that an inference model may leave out.
_TRAINING_ONLY_PREFIXES = ("global_stat_x.",)


def build_model(variant: str = "t", **flags) -> DPTracker:
    """A DPTracker in eval mode: ``variant`` "b" or "t"; flags ``pfi``, ``pip``, ``dvp``, ``mine``."""
    return DPTracker(variant_config(variant, **flags)).eval()


def _expected_shapes(config: DPTrackerConfig) -> dict[str, tuple[int, ...]]:
    with torch.device("meta"):
        return {k: tuple(v.shape) for k, v in DPTracker(config).state_dict().items()}


def filter_state_dict(state_dict: Mapping[str, torch.Tensor], model: DPTracker) -> dict[str, torch.Tensor]:
    """Drop training-only entries (the MINE network) that ``model`` was built without."""
    keys = set(model.state_dict())
    return {k: v for k, v in state_dict.items()
            if k in keys or not k.startswith(_TRAINING_ONLY_PREFIXES)}


def _fitting_variant(state_dict: Mapping[str, torch.Tensor]) -> str | None:
    found = {k: tuple(v.shape) for k, v in state_dict.items() if not k.startswith(_TRAINING_ONLY_PREFIXES)}
    for name in VARIANTS:
        for flags in ({}, {"pfi": False, "pip": False, "dvp": False}, {"pip": False, "dvp": False}):
            expected = _expected_shapes(variant_config(name, mine=False, **flags))
            if expected == found:
                switches = "".join(f", {k}={v}" for k, v in flags.items())
                return f"build_model({name!r}{switches})"
    return None


def _mismatch_report(state_dict: Mapping[str, torch.Tensor], model: DPTracker) -> list[str]:
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    found = {k: tuple(v.shape) for k, v in state_dict.items()}
    lines = []
    # Training-only weights (MINE) may be absent: inference checkpoints leave them out.
    missing = [k for k in expected if k not in found and not k.startswith(_TRAINING_ONLY_PREFIXES)]
    unexpected = [k for k in found if k not in expected]
    wrong = [k for k in expected if k in found and expected[k] != found[k]]
    for title, keys in (("missing keys", missing), ("unexpected keys", unexpected)):
        if keys:
            shown = ", ".join(keys[:10]) + (f", ... ({len(keys) - 10} more)" if len(keys) > 10 else "")
            lines.append(f"{len(keys)} {title}: {shown}")
    for k in wrong[:10]:
        lines.append(f"shape mismatch {k}: model expects {list(expected[k])}, file has {list(found[k])}")
    if len(wrong) > 10:
        lines.append(f"... {len(wrong) - 10} more shape mismatches")
    return lines


def load_checkpoint(model: DPTracker, path: str | os.PathLike, strict: bool = True) -> dict:
    """Load an official ``.pth.tar`` (``{'net': ...}``) or a bare state-dict file into ``model``.

    Returns the whole checkpoint (with foreign objects as inert records). Raises
    :class:`CheckpointError` subclasses with one readable message.
    """
    path = os.fspath(path)
    checkpoint = read_checkpoint(path)
    state_dict = filter_state_dict(state_dict_of(checkpoint, path), model)
    problems = _mismatch_report(state_dict, model)
    if problems and strict:
        hint = _fitting_variant(state_dict)
        config = model.config
        # The hint first: it is the fix, and the key lists below can be long.
        message = [(f"{path} does not fit DPTracker-{config.name.upper()} "
                    f"(pfi={config.pfi}, pip={config.pip}, dvp={config.dvp})"
                    + (f"; the keys fit {hint}" if hint else "") + ":"), *problems]
        raise CheckpointMismatchError("\n  ".join(message))
    own = model.state_dict()   # once: building it walks every module
    compatible = {k: v for k, v in state_dict.items() if k in own and own[k].shape == v.shape}
    # Strictness was checked above (with MINE optional); PyTorch's own check would demand MINE.
    model.load_state_dict(compatible, strict=False)
    return checkpoint


# Module types whose own weights a hook-based counter (thop, as the paper's
# numbers suggest) sees; direct nn.Parameters and the custom deformable conv are not.
_HOOK_COUNTED = (nn.Conv2d, nn.ConvTranspose2d, nn.Linear, nn.BatchNorm2d, nn.LayerNorm)


def parameter_counts(model: nn.Module) -> dict[str, dict[str, int]]:
    """Per top-level submodule and in total: ``sum(numel)`` and the hook-based count."""
    rows: dict[str, dict[str, int]] = {}
    for name, module in model.named_modules():
        depth = name.count(".")
        if not name or depth > 1:
            continue
        numel = sum(p.numel() for p in module.parameters())
        hooked = sum(p.numel() for m in module.modules() if isinstance(m, _HOOK_COUNTED)
                     for p in m.parameters(recurse=False))
        rows[name] = {"numel": numel, "hook_counted": hooked}
    rows["total"] = {"numel": sum(p.numel() for p in model.parameters()),
                     "hook_counted": sum(p.numel() for m in model.modules() if isinstance(m, _HOOK_COUNTED)
                                         for p in m.parameters(recurse=False))}
    return rows


def format_parameter_table(model: nn.Module) -> str:
    lines = [f"{'module':<40} {'sum(numel)':>14} {'hook-counted':>14}"]
    for name, row in parameter_counts(model).items():
        lines.append(f"{name:<40} {row['numel']:>14,} {row['hook_counted']:>14,}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """``dptracker-params``: print the parameter table of a variant."""
    import argparse

    parser = argparse.ArgumentParser(description="Parameter counts of DPTracker variants.")
    parser.add_argument("variant", choices=sorted(VARIANTS))
    parser.add_argument("--no-mine", action="store_true", help="leave out T's training-only MINE network")
    args = parser.parse_args(argv)
    flags = {"mine": False} if args.no_mine else {}
    print(format_parameter_table(build_model(args.variant, **flags)))
