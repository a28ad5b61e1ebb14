"""``python -m dptracker_core.tracker.default_path`` (the set-up's last step) exports the default path's
graphs into ``$DPTRACKER_CACHE`` once, and only checks the cache when they are there."""
import pytest

from dptracker_core.assets import bundled_checkpoint
from dptracker_core.tracker import default_path
from dptracker_core.tracker.paths import choose_path
from dptracker_core.tracker.registry import graph_kind


def test_exports_into_the_named_cache_once(monkeypatch, tmp_path, tiny_checkpoint):
    monkeypatch.setenv("DPTRACKER_CACHE", str(tmp_path / "cache"))
    exports, lines = [], []
    monkeypatch.setattr(default_path, "exported_graphs", lambda model, kind, cache: exports.append((model, kind, cache)))
    checkpoint = tiny_checkpoint
    assert default_path.export_default_path(checkpoint, log=lines.append)
    [(model, kind, cache)] = exports
    chosen = choose_path(checkpoint)
    assert kind == graph_kind(chosen.backend, chosen.precision, model) is not None
    assert cache.parent == tmp_path / "cache"
    assert len(lines) == 1 and str(chosen) in lines[0] and str(cache) in lines[0]

    monkeypatch.setattr(default_path, "graphs_cached", lambda model, kind, cache: True)
    assert not default_path.export_default_path(checkpoint, model=model, log=lines.append)
    assert len(exports) == len(lines) == 1


def test_the_torch_path_exports_nothing(monkeypatch):
    monkeypatch.setattr(default_path, "exported_graphs", lambda *args: pytest.fail("exported"))
    assert not default_path.export_default_path(bundled_checkpoint("t"), "torch")


def test_an_unusable_checkpoint_is_one_line(tmp_path, capsys):
    assert default_path.main(["--checkpoint", str(tmp_path / "absent.pth")]) == 1
    assert capsys.readouterr().err == f"error: {tmp_path / 'absent.pth'}: no such checkpoint file\n"


def test_the_bundled_models_default_path_is_installed_from_the_package(monkeypatch, tmp_path):
    """It ships exported: an empty cache gets it without an export step."""
    from dptracker_core.tracker import registry

    monkeypatch.setenv("DPTRACKER_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(registry, "_run_export_process", lambda *args: pytest.fail("exported"))
    default_path.export_default_path(bundled_checkpoint("t"))
    assert list((tmp_path / "cache").glob("*/openvino/dptracker_checksums.json"))
