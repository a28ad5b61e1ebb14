#!/usr/bin/env python3
"""Unpack the files of compiled Qt resource bundles (``.rcc``) into a folder, keeping their paths.

    tools/unpack_qt_resources.py OUT_DIR BUNDLE.rcc [BUNDLE.rcc ...]

GCompris ships its photographs inside such bundles (gcompris-qt-data). Qt has no tool that reads one
back, so this follows the format ``rcc`` writes (qtbase src/corelib/io/qresource.cpp): a ``qres``
header with the offsets of the tree, the data and the names; tree nodes of 14 bytes (format 1) or 22
(format 2 and 3, with a modification time); names as UTF-16BE; each file's data prefixed by its
length, zlib-compressed with a 4-byte size in front where the node says so. Each bundle goes to
OUT_DIR/<bundle name>/. Files compressed with zstd (a Qt 6 option) are skipped with a message.
"""
from __future__ import annotations

import struct
import sys
import zlib
from pathlib import Path

_DIRECTORY, _ZLIB, _ZSTD = 0x02, 0x01, 0x04


def unpack(bundle: Path, out: Path) -> int:
    """Write every file of `bundle` below `out`; returns how many were written."""
    blob = bundle.read_bytes()
    if blob[:4] != b"qres":
        raise ValueError(f"{bundle}: not a Qt resource bundle (no 'qres' header)")
    version, tree, data, names = struct.unpack(">IIII", blob[4:20])
    node_size = 22 if version >= 2 else 14

    def name_at(offset: int) -> str:
        length, = struct.unpack(">H", blob[names + offset:names + offset + 2])
        start = names + offset + 6          # after the length and the name's hash
        return blob[start:start + 2 * length].decode("utf-16-be")

    written = 0
    pending = [(0, out)]                    # (node index, folder it goes to); node 0 is the root
    while pending:
        index, folder = pending.pop()
        node = tree + index * node_size
        name_offset, flags = struct.unpack(">IH", blob[node:node + 6])
        target = folder / name_at(name_offset) if index else folder
        if flags & _DIRECTORY:
            count, first = struct.unpack(">II", blob[node + 6:node + 14])
            pending.extend((child, target) for child in range(first, first + count))
            continue
        data_offset, = struct.unpack(">I", blob[node + 10:node + 14])
        size, = struct.unpack(">I", blob[data + data_offset:data + data_offset + 4])
        payload = blob[data + data_offset + 4:data + data_offset + 4 + size]
        if flags & _ZSTD:
            print(f"{bundle.name}: skipped {target.relative_to(out)} (zstd)", file=sys.stderr)
            continue
        if flags & _ZLIB:
            payload = zlib.decompress(payload[4:])   # qCompress puts the uncompressed size first
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(payload)
        written += 1
    return written


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    out = Path(argv[0])
    for bundle in map(Path, argv[1:]):
        count = unpack(bundle, out / bundle.stem)
        print(f"{bundle.name}: {count} files")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
