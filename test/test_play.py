"""dptracker-play feeding dptracker-node a synthetic night sequence with ground truth, then the bag report."""
import json
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dptracker_ros.play import PlayError, read_frames

from node_harness import NodeProcess

PLAY = Path(sys.prefix) / "bin" / "dptracker-play"
REPORT = Path(sys.prefix) / "bin" / "dptracker-bag-report"
FRAMES = 8


@pytest.fixture(scope="module")
def night_sequence(tmp_path_factory):
    """A UAVDark135-style folder (data_seq/<name>/*.jpg, anno/<name>.txt) of a synthetic night sequence."""
    synthetic = pytest.importorskip("dptracker_core.synthetic")
    root = tmp_path_factory.mktemp("uavdark")
    sequence = synthetic.NightSequence(synthetic.NightSequenceConfig(num_frames=FRAMES, seed=3))
    synthetic.write_uavdark_layout(root, [sequence])
    return root / "data_seq" / sequence.name, root / "anno" / f"{sequence.name}.txt"


@pytest.mark.ros
@pytest.mark.slow
def test_play_with_init_then_bag_report(night_sequence, tiny_checkpoint, tmp_path):
    frames, annotation = night_sequence
    bag = tmp_path / "run_bag"
    # 2 Hz: a node slowed by a loaded machine still tracks every frame (it drops the ones it cannot keep up with).
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, bag_path=bag, image_qos="reliable",
                     cle_threshold=20.0) as node:
        play = subprocess.run([str(PLAY), str(frames), "--ground-truth", str(annotation), "--init", "--rate", "2",
                               "--wait", "90"], check=False, capture_output=True, text=True, timeout=180)
        assert play.returncode == 0, play.stdout + play.stderr + node.output()
        assert f"published {FRAMES} frames" in play.stderr
        assert node.stop(signal.SIGINT) == 0, node.output()
    report = subprocess.run([str(REPORT), str(bag), "--out", str(tmp_path / "report")], check=False, capture_output=True,
                            text=True, timeout=120)
    assert report.returncode == 0, report.stderr
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary["frames"] == FRAMES and summary["tracks"] == [1]
    # Frame 0 is the init frame (its Track is the given box: CLE 0); the others were tracked.
    assert summary["frames_with_ground_truth"] >= FRAMES - 1
    assert summary["cle_mean_px"] is not None and 0 < summary["fps_from_stamps"] <= 5
    assert (tmp_path / "report" / "cle.png").stat().st_size > 10_000


def test_read_frames_from_a_video_file(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for value in (0, 120, 240):
        writer.write(np.full((48, 64, 3), value, np.uint8))
    writer.release()
    frames = list(read_frames(path))
    assert [f.shape for f in frames] == [(48, 64, 3)] * 3
    assert [round(f.mean() / 10) * 10 for f in frames] == [0, 120, 240]


def test_read_frames_refuses_what_it_cannot_play(tmp_path):
    with pytest.raises(PlayError, match="no image files"):
        list(read_frames(tmp_path))
    (tmp_path / "notes.txt").write_text("not a video")
    with pytest.raises(PlayError, match="not an image folder or a readable video"):
        list(read_frames(tmp_path / "notes.txt"))
