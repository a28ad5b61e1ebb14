"""The demo path (node + player + bag + report) on a short clip, against the tracker run directly."""
import json
import re

import numpy as np
import pytest

from dptracker_core.box_files import read_boxes
from dptracker_core.geometry import cle
from dptracker_core.tracker import Tracker, TrackerSettings
from dptracker_ros.bag_report import read_bag
from dptracker_ros.demo.common import Monitor
from dptracker_ros.demo.flight import read_clip

from node_harness import noise_lines, run_process_group

pytestmark = pytest.mark.ros

# A demo that succeeded says nothing alarming: no ROS warning, no Python warning, no traceback.
ALARM = re.compile(r"WARN|Warning|Traceback")


def run_demo(venv_python, *args, timeout=240):
    return run_process_group([venv_python.with_name("dptracker-demo"), *args], timeout)


@pytest.mark.slow
def test_demo_matches_the_tracker_run_directly(venv_python, tuned_checkpoint, tmp_path):
    checkpoint = tuned_checkpoint   # with stored tracker settings: the node must apply them too
    out = tmp_path / "demo"
    # The torch path, as the direct run below (the default path exports graphs first: slower here), at a
    # rate that a busy two-core machine keeps up with: the node drops frames it cannot track in time.
    result = run_demo(venv_python, "--checkpoint", checkpoint, "--frames", 25, "--out", out, "--backend", "torch",
                      "--rate", 3)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "=== DPTracker demo summary ===" in result.stdout
    assert noise_lines(result.stdout + result.stderr) == []
    assert [line for line in (result.stdout + result.stderr).splitlines() if ALARM.search(line)] == []
    summary = json.loads((out / "summary.json").read_text())
    for key in ("bag", "cle_plot", "contact_sheet"):
        assert (out / summary[key].split(str(out) + "/")[-1]).exists(), key
    bag = read_bag(out / "bag")
    index_of = {stamp: index for index, stamp in enumerate(summary["image_stamps_ns"])}
    tracked = [(index_of[int(s)], box) for s, box, track_id in zip(bag.stamps_ns, bag.boxes, bag.track_ids, strict=True)
               if track_id != 0]
    assert len(tracked) == summary["frames_tracked"] >= 15
    frames = read_clip(out / "clip")
    truth = read_boxes(out / "clip" / "groundtruth.txt")
    tracker = Tracker.from_checkpoint(checkpoint, backend="torch")
    assert tracker.settings != TrackerSettings()
    tracker.initialize(frames[0], truth[0])
    direct = np.array([tracker.track(frames[index]).box for index, _ in tracked])
    np.testing.assert_allclose(np.array([box for _, box in tracked]), direct, rtol=0, atol=1e-3)
    indices = [index for index, _ in tracked]
    centre_error = cle(direct, truth[indices])
    assert summary["cle_mean_px"] == pytest.approx(centre_error.mean(), abs=1e-3)
    assert summary["success_rate"] == pytest.approx((centre_error <= 20).mean(), abs=1e-9)


def test_the_demo_stops_waiting_once_the_newest_frame_has_its_track():
    monitor = Monitor(image_stamps=[1, 2, 3])
    assert not monitor.all_frames_handled()
    monitor.tracks = {1: (1, 1, (0, 0, 1, 1)), 2: (1, 1, (0, 0, 1, 1))}
    assert not monitor.all_frames_handled()   # frame 3 is still in the tracker
    monitor.tracks = {1: (1, 1, (0, 0, 1, 1)), 3: (1, 1, (0, 0, 1, 1))}
    assert monitor.all_frames_handled()       # frame 2 was dropped: it has no track to wait for
    assert not Monitor().all_frames_handled()


@pytest.mark.parametrize("content", [None, b"not a checkpoint"], ids=["missing", "corrupt"])
def test_demo_says_in_one_line_when_the_model_is_unusable(venv_python, tmp_path, content):
    path = tmp_path / "model.pth"
    if content is not None:
        path.write_bytes(content)
    result = run_demo(venv_python, "--checkpoint", path, "--out", tmp_path / "demo", timeout=120)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("demo: error:") and str(path) in lines[0]
