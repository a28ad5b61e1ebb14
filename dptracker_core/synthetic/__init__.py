"""Synthetic night flights: a procedural city seen from a drone at night, with ground truth.

Used by training (``data.datasets.SyntheticNightDataset``), the demo, the benchmark and the
evaluation of the bundled model; it depends only on ``box_files`` of ``dptracker_core``.
"""
from .night import (
                    NightSequence,
                    NightSequenceConfig,
                    apply_homography,
                    generate_sequence,
                    motion_blur_kernel,
                    translation,
                    write_clip,
                    write_uavdark_layout,
)

__all__ = ["NightSequence", "NightSequenceConfig", "apply_homography", "generate_sequence", "motion_blur_kernel",
           "translation", "write_clip", "write_uavdark_layout"]
