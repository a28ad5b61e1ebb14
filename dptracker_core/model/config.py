"""Architecture configuration of the two DPTracker variants.

The numbers are those of the official experiment files (commit e791fab):
``experiments/dptrack_b/vitb_256_ce_ep30.yaml`` and
``experiments/dptrack_t/vit_tiny_patch16_224.yaml``.
"""
from __future__ import annotations

import dataclasses

# The crops of the official experiment files (DATA.TEMPLATE / DATA.SEARCH): a square of side
# ceil(sqrt(w*h) * FACTOR) around the target, resized to SIZE. The tracker, the training pairs and
# the benchmark read them from here.
TEMPLATE_FACTOR, TEMPLATE_SIZE = 2.0, 128
SEARCH_FACTOR, SEARCH_SIZE = 4.0, 256
PATCH_SIZE = 16


@dataclasses.dataclass(frozen=True)
class DPTrackerConfig:
    """Everything that shapes the network; one instance per variant."""

    name: str
    embed_dim: int
    depth: int
    num_heads: int
    mlp_ratio: float = 4.0
    patch_size: int = PATCH_SIZE
    template_size: int = TEMPLATE_SIZE
    search_size: int = SEARCH_SIZE
    # Pretraining grid of the ViT (224/16 = 14, plus the class token): only the
    # unused ``pos_embed`` keeps this shape, for checkpoint compatibility.
    pretrain_grid: int = 14
    head_channels: int = 256
    # Blocks that carry prompt-feature interaction: (i + 1) % 3 == 0.
    pfi_blocks: tuple[int, ...] = (2, 5, 8, 11)
    view_reduced_dim: int = 64
    pyramid_levels: int = 3
    # B: candidate elimination (OSTrack); T: AVTrack block gating.
    ce_blocks: tuple[int, ...] = ()
    ce_keep_ratio: float = 1.0
    gated_from_block: int | None = None
    # Prompt switches of the paper's Table II ablation.
    pfi: bool = True
    pip: bool = True
    dvp: bool = True
    # T only: the MINE statistics network (training loss only).
    mine: bool = False

    @property
    def template_grid(self) -> int:
        return self.template_size // self.patch_size

    @property
    def search_grid(self) -> int:
        return self.search_size // self.patch_size

    @property
    def num_template_tokens(self) -> int:
        return self.template_grid ** 2

    @property
    def num_search_tokens(self) -> int:
        return self.search_grid ** 2

    @property
    def ce_template_token(self) -> int:
        """The one template token of OSTrack's CTR_POINT mask: row 3, col 3 of 8x8."""
        centre = (self.template_grid - 1) // 2
        return centre * self.template_grid + centre


DPTRACKER_B = DPTrackerConfig(
    name="b",
    embed_dim=768,
    depth=12,
    num_heads=12,
    view_reduced_dim=96,
    ce_blocks=(3, 6, 9),
    ce_keep_ratio=0.7,
)

DPTRACKER_T = DPTrackerConfig(
    name="t",
    embed_dim=192,
    depth=12,
    num_heads=3,
    view_reduced_dim=64,
    gated_from_block=2,
    mine=True,
)

VARIANTS = {"b": DPTRACKER_B, "t": DPTRACKER_T}


def variant_config(variant: str, **overrides) -> DPTrackerConfig:
    """The config of ``variant`` ("b" or "t") with keyword overrides applied."""
    key = variant.lower()
    if key not in VARIANTS:
        raise ValueError(f"unknown DPTracker variant {variant!r}; expected one of {sorted(VARIANTS)}")
    config = dataclasses.replace(VARIANTS[key], **overrides)
    if not config.pfi and (config.pip or config.dvp):
        raise ValueError("pip and dvp prompters feed the PFI modules: pip=True or dvp=True needs pfi=True")
    return config
