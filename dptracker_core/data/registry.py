"""Training sets by their config name (``data.datasets[i].name``)."""
from __future__ import annotations

from .datasets import (
    Bdd100k,
    Coco,
    DatasetError,
    ExDark,
    Got10k,
    LaSOT,
    Shift,
    SyntheticNightDataset,
    TrackingDataset,
    TrackingNet,
)
from .real_scenes import RealSceneDataset

READERS: dict[str, type[TrackingDataset]] = {
    reader.name: reader for reader in (Got10k, LaSOT, TrackingNet, Coco, ExDark, Bdd100k, Shift,
                                       SyntheticNightDataset, RealSceneDataset)}


def build_dataset(name: str, **options) -> TrackingDataset:
    """A reader by its config name with its options (`root` for every one but synthetic)."""
    if name not in READERS:
        raise DatasetError(f"unknown dataset {name!r}; known: {', '.join(sorted(READERS))}")
    return READERS[name](**options)
