"""The node and its background export, over DDS: cleanup ends a running export, and a damaged export
cache is found, said and made again while the node tracks on torch."""
import os
import time

import psutil
import pytest

from node_harness import Lifecycle, NodeProcess, RosPeer

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def export_children(node: NodeProcess) -> list[psutil.Process]:
    return [p for p in psutil.Process(node.process.pid).children(recursive=True)
            if "dptracker_core.tracker.export_process" in " ".join(p.cmdline())]


def wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while not (value := predicate()):
        assert time.monotonic() < deadline, what
        time.sleep(0.05)
    return value


def test_cleanup_ends_the_background_export(tiny_checkpoint, tmp_path):
    env = dict(os.environ, DPTRACKER_CACHE=str(tmp_path / "empty-cache"))
    with NodeProcess(tmp_path / "node.log", env=env, autostart=False, checkpoint=tiny_checkpoint,
                     backend="openvino", precision="fp32") as node:
        peer = RosPeer()
        try:
            lifecycle = Lifecycle(peer)
            lifecycle.wait_ready(node)
            for _round in range(3):
                assert lifecycle.change("CONFIGURE", node)
                wait_for(lambda: export_children(node), 30, "no export child started")
                assert lifecycle.change("CLEANUP", node)
                assert export_children(node) == [], "cleanup left the export running"
            assert lifecycle.change("CONFIGURE", node)
            wait_for(lambda: export_children(node), 30, "no export child started")
        finally:
            peer.close()
        children = export_children(node)
        assert node.stop() == 0
        assert not any(child.is_running() and child.status() != psutil.STATUS_ZOMBIE for child in children), \
            "shutdown left the export running"
    assert "Traceback" not in node.output()


def test_a_damaged_export_cache_is_named_and_exported_again(tiny_checkpoint, tmp_path):
    from dptracker_core.model import build_model, load_checkpoint
    from dptracker_core.tracker.registry import cache_folder, exported_graphs

    os.environ["DPTRACKER_CACHE"] = str(tmp_path / "cache")
    try:
        model = build_model("t", mine=False)
        load_checkpoint(model, tiny_checkpoint)
        search = exported_graphs(model, "openvino").search_path.with_suffix(".bin")
        folder = cache_folder(model)
    finally:
        del os.environ["DPTRACKER_CACHE"]
    search.write_bytes(search.read_bytes()[:-4096])
    env = dict(os.environ, DPTRACKER_CACHE=str(tmp_path / "cache"))
    with NodeProcess(tmp_path / "node.log", env=env, checkpoint=tiny_checkpoint, backend="openvino",
                     precision="fp32") as node:
        peer = RosPeer()
        try:
            status = peer.wait_diagnostic("", node, timeout=60)
            values = {v.key: v.value for v in status.values}
            assert values["inference_path"] == "torch fp32"
            assert "the cached export was damaged" in values["inference_path_reason"]
            assert str(folder / "openvino" / "search.bin") in values["inference_path_reason"]
            deadline = time.monotonic() + 120
            while values.get("inference_path") != "openvino fp32":
                assert time.monotonic() < deadline, "the export was not made again"
                values = {v.key: v.value for v in peer.wait_diagnostic("", node, timeout=30).values}
        finally:
            peer.close()
        assert node.stop() == 0
    assert (folder / "openvino" / "dptracker_checksums.json").is_file()
