"""Reading and writing ``x,y,w,h`` box files.

Both the benchmarks' ground truth (``anno/<seq>.txt``) and raw tracking results
(``<tracker>/<seq>.txt``) hold one box per line.  The separators differ between
sources: the UAVDark135 / NAT2021 / DarkTrack2021 annotations and pysot-style
results use commas, pytracking (which the DPTracker authors' code is built on)
writes results with tabs, and OTB-style files sometimes use spaces.  Any mix of
comma, tab and space is accepted.  ``NaN`` entries (absent target) are kept.
"""

import re
from pathlib import Path

import numpy as np

_SEPARATORS = re.compile(r"[,\t ]+")


class BoxFileError(ValueError):
    """A box file that cannot be parsed as one ``x,y,w,h`` box per line."""


def read_boxes(path):
    """Return an ``(N, 4)`` float64 array with the boxes of ``path``."""
    path = Path(path)
    rows = []
    for line_number, line in enumerate(path.read_text().splitlines(), start=1):
        fields = [field for field in _SEPARATORS.split(line.strip()) if field]
        if not fields:
            continue
        if len(fields) != 4:
            raise BoxFileError(f"{path}:{line_number}: expected 4 values (x,y,w,h), got {len(fields)}")
        try:
            rows.append([float(field) for field in fields])
        except ValueError as error:
            raise BoxFileError(f"{path}:{line_number}: {error}") from None
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def write_boxes(path, boxes):
    """Write boxes in the official comma-separated format."""
    np.savetxt(path, np.asarray(boxes, dtype=np.float64).reshape(-1, 4), fmt="%.6f", delimiter=",")


def count_lines(path):
    """Number of non-empty lines; used to tell a complete result file from a partial one."""
    return sum(1 for line in Path(path).read_text().splitlines() if line.strip())
