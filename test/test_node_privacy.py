"""A first start (empty cache, new weights) and a cached one: the node tracks at once, moves to the
exported path between frames, writes nothing under $HOME but the project's cache and talks to no
address but loopback."""
import ast
import contextlib
import os
import time
from pathlib import Path

import pytest

from node_harness import TARGET_BOX, NodeProcess, RosPeer, moving_block_frame, noise_lines

pytestmark = [pytest.mark.ros, pytest.mark.slow]   # the first start exports the OpenVINO graphs

AUDIT = Path(__file__).resolve().parent / "audit"
LOOPBACK = ("127.", "::1", "localhost", "/")   # the last: AF_UNIX paths


@contextlib.contextmanager
def private_node(log_path: Path, env: dict, checkpoint: Path):
    """The node on the ``auto`` path in ``env``, and a peer once its services are up; on leaving, the
    peer is closed and the node must stop cleanly."""
    with NodeProcess(log_path, env=env, checkpoint=checkpoint, backend="auto", image_qos="reliable") as node:
        peer = RosPeer()
        try:
            peer.wait_ready(node, timeout=60)
            yield node, peer
        finally:
            peer.close()
        assert node.stop() == 0


def private_env(home: Path, audit_log: Path) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("DPTRACKER_CACHE", "XDG_CACHE_HOME", "MPLCONFIGDIR", "PYTHONPATH")}
    return dict(env, HOME=str(home), PYTHONPATH=str(AUDIT), DPTRACKER_AUDIT_LOG=str(audit_log))


def non_loopback_calls(audit_log: Path) -> list[str]:
    calls = []
    for line in audit_log.read_text().splitlines() if audit_log.exists() else []:
        _pid, event, address = line.split(" ", 2)
        if event == "start":
            continue
        address = ast.literal_eval(address)
        host = address[0] if isinstance(address, tuple) else address
        if host is None or not str(host).startswith(LOOPBACK):
            calls.append(line)
    return calls


def files_outside_cache(home: Path) -> list[str]:
    cache = home / ".cache" / "dptracker"
    return [str(p.relative_to(home)) for p in home.rglob("*") if p.is_file() and cache not in p.parents]


def track_for(peer, node, frames: int, first_index: int = 0):
    """Initialize on a fresh frame, then stream ``frames`` more at 10 Hz; the Tracks of the track."""
    first = peer.image_message(moving_block_frame(first_index))
    peer.publish_and_wait_track(first, node)
    response = peer.initialize(first.header, TARGET_BOX, node)
    assert response.success, response.message
    tracks = [peer.publish_and_wait_track(peer.image_message(moving_block_frame(first_index + k)), node)
              for k in range(1, frames + 1)]
    assert all(t.track_id == response.track_id and t.state != t.STATE_IDLE for t in tracks)
    return response.track_id


def inference_paths(peer, node) -> tuple[str, str]:
    """The path in use and the one being exported, from /diagnostics."""
    values = {v.key: v.value for v in peer.wait_diagnostic("", node).values}
    return values["inference_path"], values["inference_path_next"]


def test_first_and_cached_start_track_at_once_stay_private(tiny_checkpoint, tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    audit_log = tmp_path / "audit.log"
    env = private_env(home, audit_log)

    with private_node(tmp_path / "first.log", env, tiny_checkpoint) as (node, peer):
        assert "while openvino fp32 is exported" in node.output()
        track_id = track_for(peer, node, 3)      # tracked on torch, before the export is done
        assert inference_paths(peer, node) == ("torch fp32", "openvino fp32")
        deadline, index = time.monotonic() + 600, 4   # the switch comes with the first frame after the export
        while "switched from torch fp32 to openvino fp32" not in node.output():
            assert time.monotonic() < deadline, node.output()
            later = peer.publish_and_wait_track(peer.image_message(moving_block_frame(index % 40)), node)
            assert later.track_id == track_id and later.state != later.STATE_IDLE   # the same track goes on
            index += 1
            time.sleep(0.5)
        later = peer.publish_and_wait_track(peer.image_message(moving_block_frame(index % 40)), node)
        assert later.track_id == track_id and later.state != later.STATE_IDLE
        assert inference_paths(peer, node) == ("openvino fp32", "none")
    assert noise_lines(node.output()) == []   # the export in the background is quiet too
    assert any((home / ".cache" / "dptracker").rglob("search.xml"))
    assert files_outside_cache(home) == []

    started = time.monotonic()
    with private_node(tmp_path / "cached.log", env, tiny_checkpoint) as (node, peer):
        assert "inference path openvino fp32" in node.output()
        track_for(peer, node, 2)
    assert time.monotonic() - started < 120
    assert noise_lines(node.output()) == [] and "exported" not in node.output()
    assert files_outside_cache(home) == []
    starts = [line for line in audit_log.read_text().splitlines() if " start " in line]
    assert len(starts) >= 3   # the hook ran in both nodes and in the export child
    assert non_loopback_calls(audit_log) == []
