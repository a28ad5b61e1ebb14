"""BagRecorder (split MCAP rosbag2 via rosbags) and dptracker-bag-report, without DDS."""
import json
import time

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from dptracker_interfaces.msg import Track, TrackError
from dptracker_ros import bag_report
from dptracker_ros.recorder import BagRecorder, RecordingError, dptracker_typestore

TOPICS = {"/dptracker/track": "dptracker_interfaces/msg/Track",
          "/dptracker/error": "dptracker_interfaces/msg/TrackError"}


def stamped(msg, index):
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1000, index * 33_000_000
    return msg


def record_sequence(path, frames=24, split_seconds=0.1, pause=0.01):
    """Track and TrackError messages of one track; CLE grows 2 px per frame, so frames 0..10 succeed."""
    recorder = BagRecorder(path, TOPICS, split_seconds=split_seconds)
    for index in range(frames):
        track = stamped(Track(track_id=1, state=Track.STATE_TRACKING, x=10.0 + index, y=20.0, width=30.0,
                              height=40.0, score=0.5), index)
        error = stamped(TrackError(track_id=1, cle=2.0 * index, iou=0.5, success=2.0 * index <= 20), index)
        recorder.record("/dptracker/track", track, 1_000_000 + index)
        recorder.record("/dptracker/error", error, 1_000_000 + index)
        time.sleep(pause)
        if index == frames // 2:
            # Halfway, a gap longer than the split, once the first half is on disk (a busy machine may
            # start the recorder thread late): the bag has a closed file whatever the load.
            deadline = time.monotonic() + 10
            while recorder.messages_written < 2 * (index + 1) and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(2 * split_seconds)
    recorder.close()
    return recorder


def test_split_bag_reads_back_with_rosbags(tmp_path):
    recorder = record_sequence(tmp_path / "bag")
    assert recorder.error is None and recorder.messages_written == 48
    files = sorted(p.name for p in (tmp_path / "bag").iterdir())
    assert "metadata.yaml" in files and len([f for f in files if f.endswith(".mcap")]) >= 2
    assert all(not (tmp_path / "bag" / f).is_dir() for f in files)
    typestore = dptracker_typestore()
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 48
        counts = {c.topic: c.msgcount for c in reader.connections}
        xs = [typestore.deserialize_cdr(raw, c.msgtype).x for c, _, raw in reader.messages()
              if c.topic == "/dptracker/track"]
    assert counts == {"/dptracker/track": 24, "/dptracker/error": 24}
    assert xs == [10.0 + i for i in range(24)]


def test_recorder_refuses_existing_or_uncreatable_paths(tmp_path):
    (tmp_path / "exists").mkdir()
    with pytest.raises(RecordingError, match="exists already"):
        BagRecorder(tmp_path / "exists", TOPICS)
    (tmp_path / "file").write_text("")
    with pytest.raises(RecordingError, match="cannot create bag"):
        BagRecorder(tmp_path / "file" / "bag", TOPICS)


def test_empty_recording_is_still_a_readable_bag(tmp_path):
    BagRecorder(tmp_path / "bag", TOPICS).close()
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 0 and len(reader.connections) == 2


def test_bag_report_writes_plot_and_summary(tmp_path):
    record_sequence(tmp_path / "bag", frames=24, pause=0)
    assert bag_report.main([str(tmp_path / "bag"), "--out", str(tmp_path / "report")]) == 0
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary["frames"] == 24 and summary["frames_with_ground_truth"] == 24
    assert summary["cle_mean_px"] == pytest.approx(23.0)
    assert summary["success_rate"] == pytest.approx(11 / 24)
    assert summary["fps_from_stamps"] == pytest.approx(1 / 0.033)
    assert summary["tracks"] == [1]
    assert "success rate (CLE <= 20 px): 45.8%" in (tmp_path / "report" / "summary.txt").read_text()
    png = (tmp_path / "report" / "cle.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000


def test_bag_report_fails_clearly_on_a_missing_bag(tmp_path, capsys):
    assert bag_report.main([str(tmp_path / "nope"), "--out", str(tmp_path / "out")]) == 1
    assert "nope" in capsys.readouterr().err


def test_runs_of_successful_frames():
    assert list(bag_report._runs(np.array([1, 1, 0, 1, 0, 0, 1], bool))) == [(0, 2), (3, 4), (6, 7)]
