"""The export cache: exports run in a child process, land whole with their checksums, or not at all."""
import json
import os
import pathlib

import pytest

from dptracker_core.export import ExportedModel
from dptracker_core.export.integrity import write_checksums
from dptracker_core.tracker.registry import _export_once, cache_problem, exported_graphs, graphs_cached


def fake_export(directory: pathlib.Path) -> pathlib.Path:
    directory.mkdir(parents=True)
    (directory / "dptracker_export.json").write_text(json.dumps({"suffix": ".xml", "streams": ["template_tokens"]}))
    (directory / "search.bin").write_bytes(os.urandom(40_000))
    write_checksums(directory)
    return directory


def test_a_failed_export_step_raises_its_last_line_and_leaves_nothing(tmp_path):
    """The child's own error comes back in one line (it is not left in an output nobody sees)."""
    target = tmp_path / "cache" / "openvino"
    missing = ExportedModel(tmp_path / "no-such-export", ".onnx", ("template_tokens",))
    with pytest.raises(RuntimeError, match=r"exporting .*openvino failed \(exit code 1: .*no-such-export"):
        _export_once(target, ExportedModel, "openvino", missing)
    assert list((tmp_path / "cache").iterdir()) == []


@pytest.mark.parametrize("damage", ["truncated", "overwritten", "missing", "no-checksums"])
def test_a_damaged_export_is_found_named_and_removed(tmp_path, damage):
    folder = fake_export(tmp_path / "cache" / "openvino")
    assert cache_problem(None, "openvino", tmp_path / "cache") is None and graphs_cached(None, "openvino", tmp_path / "cache")
    search = folder / "search.bin"
    data = search.read_bytes()
    if damage == "truncated":
        search.write_bytes(data[:-4096])
    elif damage == "overwritten":   # same size, 40 % of it changed
        search.write_bytes(bytes(len(data) * 4 // 10) + data[len(data) * 4 // 10:])
    elif damage == "missing":
        search.unlink()
    else:
        (folder / "dptracker_checksums.json").unlink()
    problem = cache_problem(None, "openvino", tmp_path / "cache")
    assert problem.startswith("the cached export was damaged and is removed") and str(folder) in problem
    assert not folder.exists() and list((tmp_path / "cache").iterdir()) == []


def test_the_bundled_model_ships_its_default_path_and_a_first_use_installs_it(tmp_path):
    """A first start of the bundled model needs no export: its OpenVINO graphs ship, for this code and
    these versions (after a change to the model or export code: tools/ship_traced_graphs.py)."""
    import tarfile

    from dptracker_core.assets import bundled_checkpoint
    from dptracker_core.model import build_model, load_checkpoint
    from dptracker_core.tracker.registry import cache_folder, shipped_archive, weights_fingerprint

    model = build_model("t", mine=False)
    load_checkpoint(model, bundled_checkpoint("t"))
    fingerprint = weights_fingerprint(model)
    archive = shipped_archive(tmp_path / fingerprint / "openvino")
    assert archive.is_file(), f"no shipped export for the bundled model's fingerprint {fingerprint}: " \
                              "run tools/ship_traced_graphs.py"
    assert archive.stat().st_size < 20e6
    assert "no DPTracker export" in cache_problem(model, "openvino", tmp_path / fingerprint)   # still packed
    exported_graphs(model, "openvino", tmp_path / fingerprint)
    assert cache_problem(model, "openvino", tmp_path / fingerprint) is None
    installed = tmp_path / fingerprint / "openvino"
    with tarfile.open(archive, "r:xz") as tar:
        assert sorted(tar.getnames()) == sorted(p.name for p in installed.iterdir())
        assert (installed / "search.bin").read_bytes() == tar.extractfile("search.bin").read()
    assert cache_folder(model, tmp_path / fingerprint).name == fingerprint
