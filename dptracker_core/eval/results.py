"""Raw tracking results on disk.

One folder per tracker, named after the tracker, holding ``<seq>.txt`` (one
``x,y,w,h`` box per frame, the first line being the initialisation box),
optionally ``<seq>_time.txt`` (seconds per frame) and, for trackers with a
confidence, ``<seq>_frames.txt`` (per frame, named in its header line: peak
score, confidence, state and the confidence's evidence, ``runner.FRAME_COLUMNS``;
``nan`` for the initialisation frame).  The boxes are in the layout of both
toolkits the night benchmarks are evaluated with: pysot's
``results/<dataset>/<tracker>/<seq>.txt`` (comma-separated floats, e.g. UDAT's
released ``raw_results/NAT2021/<tracker>/``) and pytracking's
``tracking_results/<tracker>/<parameter>/<seq>.txt`` (tab-separated, as written
by the DPTracker authors' pytracking-based code); pass the innermost folder.
"""

from pathlib import Path

import numpy as np

from ..box_files import count_lines, read_boxes


class MissingResultError(FileNotFoundError):
    """A tracker folder lacks the result file of a sequence."""


class ResultFileError(ValueError):
    """A result file that does not fit its sequence (e.g. a different number of boxes)."""


def result_path(results_dir, sequence_name):
    return Path(results_dir) / f"{sequence_name}.txt"


def time_path(results_dir, sequence_name):
    return Path(results_dir) / f"{sequence_name}_time.txt"


def frames_path(results_dir, sequence_name):
    return Path(results_dir) / f"{sequence_name}_frames.txt"


def read_frames(results_dir, sequence_name) -> dict[str, np.ndarray] | None:
    """``{column: (N,) values}`` of a sequence's ``<seq>_frames.txt``, its columns named by its header
    line; None without one."""
    path = frames_path(results_dir, sequence_name)
    if not path.exists():
        return None
    with open(path) as file:
        names = file.readline().lstrip("#").split()
    table = np.loadtxt(path, ndmin=2)
    if table.shape[1] != len(names):
        raise ResultFileError(f"{path}: {table.shape[1]} columns under a header of {len(names)} ({' '.join(names)})")
    return dict(zip(names, table.T, strict=True))


def is_complete(results_dir, sequence):
    """A result is complete when it has one box per frame (resuming skips those)."""
    path = result_path(results_dir, sequence.name)
    return path.exists() and count_lines(path) == len(sequence)


def read_tracker_results(results_dir, sequences, allow_missing=False):
    """``{sequence name: (N, 4) boxes}``; a missing file is an error unless ``allow_missing``."""
    results = {}
    for sequence in sequences:
        path = result_path(results_dir, sequence.name)
        if path.exists():
            results[sequence.name] = read_boxes(path)
        elif not allow_missing:
            raise MissingResultError(f"missing result file {path} (sequence {sequence.name})")
    return results
