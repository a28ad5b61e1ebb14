"""tools/unpack_qt_resources.py against bundles written by Qt's rcc (test/data/qt_resources/PROVENANCE.md)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUNDLES = ROOT / "test" / "data" / "qt_resources"
sys.path.insert(0, str(ROOT / "tools"))
from unpack_qt_resources import unpack

NOTES = b"GCompris keeps its photographs in Qt resource bundles.\n" * 40
NOISE = bytes((i * 131 + 7) % 256 for i in range(300))


@pytest.mark.parametrize("bundle", ["format1_zlib.rcc", "format3_zlib.rcc"])
def test_unpacks_every_file_with_its_path_and_bytes(bundle, tmp_path):
    assert unpack(BUNDLES / bundle, tmp_path) == 2
    files = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file())
    assert files == ["gcompris/photos/notes.txt", "gcompris/photos/sub/noise.bin"]
    assert (tmp_path / "gcompris/photos/notes.txt").read_bytes() == NOTES
    assert (tmp_path / "gcompris/photos/sub/noise.bin").read_bytes() == NOISE


def test_zstd_files_are_skipped_and_named(tmp_path, capsys):
    assert unpack(BUNDLES / "format3_zstd.rcc", tmp_path) == 1
    assert "skipped gcompris/photos/notes.txt (zstd)" in capsys.readouterr().err
    assert (tmp_path / "gcompris/photos/sub/noise.bin").read_bytes() == NOISE


def test_rejects_a_file_that_is_not_a_bundle(tmp_path):
    fake = tmp_path / "photo.rcc"
    fake.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(32))
    with pytest.raises(ValueError, match="not a Qt resource bundle"):
        unpack(fake, tmp_path / "out")


def test_command_line_puts_each_bundle_in_a_folder_of_its_name(tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / "tools/unpack_qt_resources.py"), str(tmp_path),
                             str(BUNDLES / "format3_zlib.rcc")], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "format3_zlib.rcc: 2 files"
    assert (tmp_path / "format3_zlib/gcompris/photos/notes.txt").read_bytes() == NOTES
