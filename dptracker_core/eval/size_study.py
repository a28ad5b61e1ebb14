"""How far a tracker's box size follows its search crop rather than its target.

Open loop: before each studied frame the tracker's state is set to the previous frame's ground
truth scaled about its centre by a factor ``s``, so the search crop is ``s`` times too large or
small. A network that measures its target returns the target's size whatever ``s`` is; one that
repeats the crop's prior (the target fills a fixed share of the crop) returns ``s`` times it. The
*size follow* is the slope of the median log size ratio (box over ground truth) against ``log s``:
0 measures, 1 repeats. Above 0, a size error corrects itself only by that share each frame, and
in closed loop (with ``SizeUpdateConfig.rate`` damping) it mostly stays.

Study the network with ``size_update_rate`` 1, or the slope includes the damping.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence

import numpy as np

from ..geometry import cle
from ..images import read_rgb


@dataclasses.dataclass(frozen=True)
class SizeStudyRow:
    factor: float             # the state's size over the ground truth's
    frames: int
    log_size_ratio: float     # median over frames of log(box size / ground-truth size), width and height averaged
    centre_error: float       # median centre distance, in units of sqrt(ground-truth area)


def _scaled(box: np.ndarray, factor: float) -> list[float]:
    centre, size = box[:2] + box[2:] / 2, box[2:] * factor
    return [*(centre - size / 2), *size]


def study_sizes(tracker, sequences: Iterable, factors: Sequence[float] = (0.7, 1.0, 1.4),
                step: int = 3) -> list[SizeStudyRow]:
    """``tracker`` (``initialize``, ``track``, a settable ``state``) on every ``step``-th frame of each
    sequence (``frame_paths``, ``ground_truth``; targets present), once per factor."""
    ratios: dict[float, list] = {factor: [] for factor in factors}
    errors: dict[float, list] = {factor: [] for factor in factors}
    for sequence in sequences:
        truth = np.asarray(sequence.ground_truth, dtype=np.float64)
        tracker.initialize(read_rgb(sequence.frame_paths[0]), truth[0])
        for index in range(1, len(sequence.frame_paths), step):
            if not (np.isfinite(truth[index - 1 : index + 1]).all() and (truth[index - 1 : index + 1, 2:] > 0).all()):
                continue
            image = read_rgb(sequence.frame_paths[index])
            for factor in factors:
                tracker.state = _scaled(truth[index - 1], factor)
                box = np.asarray(tracker.track(image).box, dtype=np.float64)
                ratios[factor].append(np.log(box[2:] / truth[index, 2:]).mean())
                errors[factor].append(cle(box, truth[index])[0] / np.sqrt(truth[index, 2:].prod()))
    return [SizeStudyRow(factor, len(ratios[factor]), float(np.median(ratios[factor])), float(np.median(errors[factor])))
            for factor in factors if ratios[factor]]


def size_follow(rows: Sequence[SizeStudyRow]) -> float:
    """Least-squares slope of the median log size ratio against the log factor."""
    if len(rows) < 2:
        raise ValueError("the size follow needs at least two factors")
    x = np.log([row.factor for row in rows])
    y = np.array([row.log_size_ratio for row in rows])
    return float(np.polyfit(x, y, 1)[0])


def size_study_table(name: str, rows: Sequence[SizeStudyRow]) -> str:
    lines = [f"| {name}: state size / truth | frames | median log(box / truth) | centre error / size |",
             "|---:|---:|---:|---:|"]
    lines += [f"| {row.factor:g} | {row.frames} | {row.log_size_ratio:+.3f} | {row.centre_error:.3f} |" for row in rows]
    lines.append(f"\nsize follow (0: the box measures the target, 1: it repeats the crop): {size_follow(rows):.2f}\n")
    return "\n".join(lines)
