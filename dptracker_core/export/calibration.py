"""Calibration crops for static int8 quantization: network inputs as the tracker makes them."""
from __future__ import annotations

import numpy as np

from ..crop import normalize, sample_target
from ..model.config import SEARCH_FACTOR, SEARCH_SIZE, TEMPLATE_FACTOR, TEMPLATE_SIZE
from ..synthetic import NightSequenceConfig, generate_sequence

CALIBRATION_SEED = 880000    # far from every training and evaluation seed


def calibration_pairs(num_sequences: int = 6, frames_per_sequence: int = 8) -> list[tuple[np.ndarray, np.ndarray]]:
    """(template, search) pairs from night sequences of the scene generator: the template cut
    around the first frame's box, each search crop around the previous frame's box, as a
    tracker that holds the target cuts them (the crop geometry of the model config)."""
    pairs = []
    for index in range(num_sequences):
        sequence = generate_sequence(NightSequenceConfig(num_frames=frames_per_sequence * 4 + 1,
                                                         seed=CALIBRATION_SEED + index))
        boxes = sequence.boxes
        template = normalize(sample_target(sequence.frame(0), boxes[0], TEMPLATE_FACTOR, TEMPLATE_SIZE).patch).numpy()
        for frame in range(4, len(boxes), 4):
            search = sample_target(sequence.frame(frame), boxes[frame - 1], SEARCH_FACTOR, SEARCH_SIZE)
            pairs.append((template, normalize(search.patch).numpy()))
    return pairs
