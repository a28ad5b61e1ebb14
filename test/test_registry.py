"""The export cache: exports run in a child process and land whole, or not at all."""
import json
import os

import pytest

from dptracker_core.export import ExportedModel
from dptracker_core.tracker.registry import _export_once


def write_fake_export(source, directory, suffix):
    (directory / "pid").write_text(str(os.getpid()))
    (directory / "dptracker_export.json").write_text(json.dumps({"suffix": suffix, "streams": ["template_tokens"]}))


def failing_export(source, directory):
    raise RuntimeError("the exporter broke")


def test_export_runs_in_a_child_and_is_then_reused(tmp_path):
    target = tmp_path / "cache" / "onnx"
    exported = _export_once(target, ExportedModel, write_fake_export, None, ".onnx")
    assert exported.suffix == ".onnx" and exported.directory == target
    child_pid = int((target / "pid").read_text())
    assert child_pid != os.getpid()
    # A second call reads the export; it does not export again.
    _export_once(target, ExportedModel, failing_export, None)
    assert int((target / "pid").read_text()) == child_pid


def test_a_failed_export_raises_and_leaves_nothing(tmp_path):
    target = tmp_path / "cache" / "onnx"
    with pytest.raises(RuntimeError, match="exporting onnx failed"):
        _export_once(target, ExportedModel, failing_export, None)
    assert list((tmp_path / "cache").iterdir()) == []
