"""Benchmark readers.

Layouts, as found in the public loaders of these benchmarks (DPTracker's own
pytracking loaders ``lib/test/evaluation/{uavdark135,darktrack2021,nat2021}dataset.py``
and UDAT's pysot toolkit ``toolkit/datasets/nat.py``)::

    <root>/data_seq/<seq>/00001.jpg ...   frames, numbered from 1
    <root>/anno/<seq>.txt                 one x,y,w,h box per frame (comma-separated)
    <root>/anno/att/<seq>.txt             optional attribute vector (see attributes.py)

=============  =========  ============  =========================================
benchmark      sequences  frame digits  notes
=============  =========  ============  =========================================
UAVDark135     135        5             ``basketballplayer1``, ``car_l1``, ...
DarkTrack2021  110        6             ``building_1``, ``person_10``, ...
NAT2021-test   180        6             ``N01001`` ...; some sequences start at a
                                        later frame number, so the first frame is
                                        whatever the lowest number on disk is
=============  =========  ============  =========================================

Frames are listed from disk (as UDAT's loader does) and must be consecutively
numbered with the benchmark's digit count; a gap is reported as a missing frame.
Ground-truth frames with NaN or non-positive width/height are kept as they are:
how they count is the metrics' business (see metrics.py).

``folder`` is the generic layout: ``<root>/<seq>/`` holds the frames (any
numbered .jpg/.jpeg/.png, any digit count) and ``groundtruth.txt`` or
``groundtruth_rect.txt``.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..box_files import read_boxes
from .attributes import read_benchmark_attributes

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
GROUNDTRUTH_NAMES = ("groundtruth.txt", "groundtruth_rect.txt")


class DatasetError(ValueError):
    """A benchmark on disk that does not match its layout; the message names the sequence."""


@dataclass(frozen=True)
class Sequence:
    name: str
    frame_paths: tuple
    ground_truth: np.ndarray = field(repr=False)
    attributes: frozenset = frozenset()

    def __len__(self):
        return len(self.frame_paths)


@dataclass(frozen=True)
class BenchmarkLayout:
    name: str
    expected_sequences: int | None
    frame_digits: int | None


BENCHMARKS = {
    "uavdark135": BenchmarkLayout("UAVDark135", 135, 5),
    "darktrack2021": BenchmarkLayout("DarkTrack2021", 110, 6),
    "nat2021": BenchmarkLayout("NAT2021-test", 180, 6),
    "folder": BenchmarkLayout("folder", None, None),
}
_ALIASES = {"nat2021-test": "nat2021", "nat2021test": "nat2021"}


def benchmark_layout(name):
    key = name.lower()
    key = _ALIASES.get(key, key)
    if key not in BENCHMARKS:
        raise DatasetError(f"unknown dataset {name!r}; known: {', '.join(b.name for b in BENCHMARKS.values())}")
    return BENCHMARKS[key]


def list_frames(sequence_name, frames_dir, frame_digits=None):
    """Consecutively numbered frame files of one sequence, in order."""
    frames_dir = Path(frames_dir)
    if not frames_dir.is_dir():
        raise DatasetError(f"sequence {sequence_name}: frame folder {frames_dir} does not exist")
    numbered = {}
    for path in sorted(frames_dir.iterdir()):
        if path.suffix.lower() in IMAGE_SUFFIXES and path.stem.isdigit():
            if frame_digits is not None and len(path.stem) != frame_digits:
                raise DatasetError(
                    f"sequence {sequence_name}: frame {path.name} is not named with {frame_digits} digits")
            numbered[int(path.stem)] = path
    if not numbered:
        raise DatasetError(f"sequence {sequence_name}: no numbered frames in {frames_dir}")
    first, last = min(numbered), max(numbered)
    missing = sorted(set(range(first, last + 1)) - set(numbered))
    if missing:
        width = frame_digits or len(numbered[first].stem)
        raise DatasetError(
            f"sequence {sequence_name}: missing frame {missing[0]:0{width}d}"
            f" ({len(missing)} missing between {first} and {last}) in {frames_dir}")
    return tuple(numbered[number] for number in range(first, last + 1))


def load_sequence(name, frames_dir, groundtruth_path, frame_digits=None, attributes=frozenset()):
    """One sequence; frames and annotation lines must be equally many."""
    groundtruth_path = Path(groundtruth_path)
    if not groundtruth_path.exists():
        raise DatasetError(f"sequence {name}: annotation file {groundtruth_path} does not exist")
    frames = list_frames(name, frames_dir, frame_digits)
    ground_truth = read_boxes(groundtruth_path)
    if len(ground_truth) != len(frames):
        raise DatasetError(
            f"sequence {name}: {len(frames)} frames in {frames_dir} but {len(ground_truth)}"
            f" boxes in {groundtruth_path}")
    return Sequence(name, frames, ground_truth, frozenset(attributes))


def _folder_groundtruth(sequence_dir):
    for file_name in GROUNDTRUTH_NAMES:
        if (sequence_dir / file_name).exists():
            return sequence_dir / file_name
    raise DatasetError(f"sequence {sequence_dir.name}: none of {', '.join(GROUNDTRUTH_NAMES)} in {sequence_dir}")


def _sequence_sources(layout, root):
    """``{name: (frames_dir, groundtruth_path)}`` for every sequence of the layout under ``root``."""
    if layout.name == "folder":
        return {d.name: (d, _folder_groundtruth(d)) for d in sorted(root.iterdir()) if d.is_dir()}
    anno_dir = root / "anno"
    if not anno_dir.is_dir():
        raise DatasetError(f"{layout.name}: no annotation folder {anno_dir}")
    return {p.stem: (root / "data_seq" / p.stem, p) for p in sorted(anno_dir.glob("*.txt"))}


def read_benchmark(dataset, root, sequence_names=None, attribute_file=None):
    """All (or the named) sequences of a benchmark, sorted by name."""
    layout = benchmark_layout(dataset)
    root = Path(root)
    sources = _sequence_sources(layout, root)
    names = sorted(sources) if sequence_names is None else list(sequence_names)
    unknown = [name for name in names if name not in sources]
    if unknown:
        raise DatasetError(f"{layout.name}: no sequence {unknown[0]} under {root}")
    attributes = read_benchmark_attributes(root, names, attribute_file)
    return [
        load_sequence(name, *sources[name], frame_digits=layout.frame_digits, attributes=attributes[name])
        for name in names
    ]
