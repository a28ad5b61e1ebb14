"""Per-sequence challenge attributes.

The paper analyses eight attributes:

    ARC  aspect ratio change        LAI  low ambient intensity
    BC   background clutter         PO   partial occlusion
    CM   camera motion              SO   small object
    IV   illumination variation     VC   viewpoint change

A sequence that carries an attribute belongs to that attribute's subset; the
attribute scores are the usual scores averaged over that subset only.

Two on-disk formats are read:

1. Attribute vectors, the UAV123 toolkit convention that the vision4robotics
   night benchmarks (UAVDark135 ships its MATLAB toolkit derived from the UAV123
   one) follow: ``anno/att/<seq>.txt`` holds one line of 0/1 flags separated by
   commas (tabs/spaces accepted), one flag per attribute.  The column order is
   not stored in the vectors, so it is read from ``anno/att/attributes.txt``
   (the attribute names in column order, separated by commas, whitespace or
   newlines).  Without that file an 8-column vector is taken to be in the order
   of ``PAPER_ATTRIBUTES`` below; other widths are rejected rather than guessed.
   The public loaders of these benchmarks (UDAT's pysot toolkit, DPTracker's
   pytracking loaders) carry no attributes at all, so the names file is how a
   benchmark's own attribute list is supplied.
2. A JSON file mapping sequence names to attribute names, e.g.
   ``{"car1": ["IV", "LAI"], "bike2": []}``; looked for as ``attributes.json`` in
   the benchmark root, or given explicitly (``--attributes``).
"""

import json
import re
from pathlib import Path

PAPER_ATTRIBUTES = ("ARC", "BC", "CM", "IV", "LAI", "PO", "SO", "VC")

_SEPARATORS = re.compile(r"[,\s]+")


class AttributeFileError(ValueError):
    """An attribute annotation that does not match either documented format."""


def _split_names(text):
    return [name for name in _SEPARATORS.split(text.strip()) if name]


def read_attribute_json(path):
    """``{sequence: frozenset(attribute names)}`` from the JSON format."""
    mapping = json.loads(Path(path).read_text())
    if not isinstance(mapping, dict) or not all(isinstance(v, list) for v in mapping.values()):
        raise AttributeFileError(f"{path}: expected an object mapping sequence names to lists of attributes")
    return {sequence: frozenset(names) for sequence, names in mapping.items()}


def _attribute_columns(att_dir, width):
    names_file = att_dir / "attributes.txt"
    if names_file.exists():
        columns = _split_names(names_file.read_text())
    elif width == len(PAPER_ATTRIBUTES):
        columns = list(PAPER_ATTRIBUTES)
    else:
        raise AttributeFileError(
            f"{att_dir}: {width}-column attribute vectors need {names_file.name} listing the column names")
    if len(columns) != width:
        raise AttributeFileError(f"{names_file}: lists {len(columns)} names but the vectors have {width} columns")
    return columns


def read_attribute_vector(att_dir, sequence):
    """Attributes of one sequence from ``<att_dir>/<sequence>.txt`` (0/1 flags)."""
    att_dir = Path(att_dir)
    path = att_dir / f"{sequence}.txt"
    flags = _split_names(path.read_text())
    if not flags or any(flag not in ("0", "1") for flag in flags):
        raise AttributeFileError(f"{path}: expected a line of 0/1 flags")
    columns = _attribute_columns(att_dir, len(flags))
    return frozenset(name for name, flag in zip(columns, flags, strict=True) if flag == "1")


def read_benchmark_attributes(root, sequences, attribute_file=None):
    """Attributes for ``sequences`` of the benchmark at ``root``.

    An explicit ``attribute_file`` (JSON) wins, then ``<root>/attributes.json``,
    then per-sequence vectors in ``<root>/anno/att/``.  Sequences without any
    annotation get no attributes.
    """
    root = Path(root)
    json_path = Path(attribute_file) if attribute_file else root / "attributes.json"
    if attribute_file or json_path.exists():
        mapping = read_attribute_json(json_path)
        return {sequence: mapping.get(sequence, frozenset()) for sequence in sequences}
    att_dir = root / "anno" / "att"
    return {
        sequence: read_attribute_vector(att_dir, sequence) if (att_dir / f"{sequence}.txt").exists() else frozenset()
        for sequence in sequences
    }


def attribute_order(attribute_names):
    """The paper's eight first (in the paper's order), any others after, alphabetically."""
    names = set(attribute_names)
    return [name for name in PAPER_ATTRIBUTES if name in names] + sorted(names - set(PAPER_ATTRIBUTES))
