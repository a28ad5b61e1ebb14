"""How a tracker finds its target again, on sequences where the target is gone for a while (eval.gone_scenes).

From the frame records the runner saves (``results.read_frames``: state per frame) and the boxes:

- **returns**: frames whose target is present after an absent frame (ground truth of no size);
- **re-acquired within 1 s**: returns after which, within ``FRAMES_PER_SECOND`` frames, the track is
  TRACKING with its box on the target (IoU >= 0.3) -- for trackers without a state (the baselines),
  the box on the target alone;
- **look-alike re-acquisitions**: frames where a LOST track turns TRACKING with its box off the target;
- **time per frame** while LOST and while TRACKING (the runner's per-frame seconds).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..box_files import read_boxes
from ..tracker.tracker import TrackState
from .confidence import on_target
from .results import read_frames, result_path, time_path

FRAMES_PER_SECOND = 10   # the scene generator's sequence time


@dataclasses.dataclass
class Reacquisition:
    returns: int = 0
    reacquired: int = 0
    look_alike: int = 0
    lost_seconds: list = dataclasses.field(default_factory=list)
    tracking_seconds: list = dataclasses.field(default_factory=list)

    @property
    def reacquired_share(self) -> float:
        return self.reacquired / self.returns if self.returns else float("nan")


def median_ms(seconds: list) -> float:
    return 1000 * float(np.median(seconds)) if seconds else float("nan")


def reacquisition(sequences, results_dir) -> Reacquisition:
    """The counts and times above, pooled over ``sequences`` (those with a result)."""
    total = Reacquisition()
    for sequence in sequences:
        path = result_path(results_dir, sequence.name)
        if not path.exists():
            continue
        boxes = read_boxes(path)
        hits = on_target(sequence.ground_truth, boxes)
        present = (sequence.ground_truth[:, 2] > 0) & (sequence.ground_truth[:, 3] > 0)
        frames = read_frames(results_dir, sequence.name)
        state = frames["state"] if frames is not None else None
        tracked = hits if state is None else hits & (state == TrackState.TRACKING)
        for start in np.flatnonzero(present[1:] & ~present[:-1]) + 1:
            total.returns += 1
            total.reacquired += bool(tracked[start:start + FRAMES_PER_SECOND].any())
        if state is None:
            continue
        turned = np.flatnonzero((state[1:] == TrackState.TRACKING) & (state[:-1] == TrackState.LOST)) + 1
        total.look_alike += int((~hits[turned]).sum())
        if time_path(results_dir, sequence.name).exists():
            seconds = np.loadtxt(time_path(results_dir, sequence.name), ndmin=1)
            total.lost_seconds.extend(seconds[1:][state[1:] == TrackState.LOST])
            total.tracking_seconds.extend(seconds[1:][state[1:] == TrackState.TRACKING])
    return total


def reacquisition_table(set_name: str, sequences, folders) -> str:
    """A markdown table, one row per tracker result folder."""
    header = (f"| {set_name} | returns | re-acquired within 1 s | look-alike re-acquisitions | "
              "ms per frame LOST | ms per frame TRACKING |")
    rows = [header, "|---|---|---|---|---|---|"]
    for folder in folders:
        r = reacquisition(sequences, folder)
        rows.append(f"| {folder.name} | {r.returns} | {r.reacquired} ({r.reacquired_share:.0%}) | {r.look_alike} | "
                    f"{median_ms(r.lost_seconds):.1f} | {median_ms(r.tracking_seconds):.1f} |")
    return "\n".join(rows) + "\n"
