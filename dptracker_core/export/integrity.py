"""Checksums of an export's files, written with it, so that a cut-short or changed file is found before
a runtime loads it."""
from __future__ import annotations

import hashlib
import json
import pathlib

CHECKSUMS = "dptracker_checksums.json"


def _file_digests(directory: pathlib.Path) -> dict[str, list]:
    digests = {}
    for path in sorted(p for p in directory.rglob("*") if p.is_file() and p.name != CHECKSUMS):
        with path.open("rb") as file:
            digests[str(path.relative_to(directory))] = [path.stat().st_size,
                                                         hashlib.file_digest(file, "sha256").hexdigest()]
    return digests


def write_checksums(directory: pathlib.Path) -> None:
    """Record the size and sha256 of every file of the finished export in ``directory``."""
    (directory / CHECKSUMS).write_text(json.dumps(_file_digests(directory), indent=1))


def export_damage(directory: pathlib.Path) -> str | None:
    """Why the export in ``directory`` cannot be trusted (a file missing, cut short or changed since
    the export wrote it, or no checksums), or None when every file is as written."""
    try:
        written = json.loads((directory / CHECKSUMS).read_text())
    except (OSError, ValueError):
        return f"{directory} has no readable {CHECKSUMS}"
    found = _file_digests(directory)
    for name, (size, digest) in written.items():
        if name not in found:
            return f"{directory / name} is missing"
        if found[name][0] != size:
            return f"{directory / name} has {found[name][0]} bytes, the export wrote {size}"
        if found[name][1] != digest:
            return f"{directory / name} differs from what the export wrote (sha256)"
    return None
