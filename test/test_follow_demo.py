"""The follow demo: the generator's camera on a pan/tilt head, and dptracker-demo --follow over DDS (the bundled
model tracks, dptracker-follow-target turns the camera, and the target stays near the image centre where
the still camera lets it drift away)."""
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from dptracker_core.synthetic import NightSequenceConfig, generate_sequence

from node_harness import noise_lines, run_process_group

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))   # a tool, not a package
import replay_follow

# The closed-loop test's flight (see test_the_closed_loop_flight_is_one_the_model_never_loses).
FLIGHT_SEED = 33


def bearing_deg(sequence, box):
    """Azimuth and elevation-like angle (atan2(-y, z)) of the box centre's ray in the nominal camera."""
    centre = np.array([box[0] + box[2] / 2, box[1] + box[3] / 2, 1.0])
    x, y, z = np.linalg.inv(sequence.intrinsic) @ centre
    return math.degrees(math.atan2(x, z)), math.degrees(math.atan2(-y, z))


def test_gimbal_view_turns_the_camera_and_leaves_the_flight_as_it_was():
    sequence = generate_sequence(NightSequenceConfig(width=320, height=240, num_frames=8, seed=5))
    np.testing.assert_allclose(sequence.gimbal_view(0.0, 0.0), np.eye(3), atol=1e-12)
    assert sequence.frame(3, None).tobytes() == sequence.frame(3).tobytes()
    np.testing.assert_array_equal(sequence.box(3), sequence.boxes[3])
    azimuth, elevation = bearing_deg(sequence, sequence.box(3))
    # Panning left by 4 degrees puts the target 4 degrees further right; tilting down 3 degrees, 3 higher.
    panned = bearing_deg(sequence, sequence.box(3, sequence.gimbal_view(math.radians(4), 0.0)))
    assert panned[0] == pytest.approx(azimuth + 4, abs=0.2)
    tilted = bearing_deg(sequence, sequence.box(3, sequence.gimbal_view(0.0, math.radians(3))))
    assert tilted[1] == pytest.approx(elevation + 3, abs=0.2) and tilted[0] == pytest.approx(azimuth, abs=0.2)
    turned = sequence.frame(3, sequence.gimbal_view(math.radians(4), 0.0))
    assert turned.shape == (240, 320, 3) and not np.array_equal(turned, sequence.frame(3))


@pytest.mark.ros
@pytest.mark.slow
def test_closed_loop_keeps_the_target_centred_where_open_loop_does_not(venv_python, tmp_path):
    out = tmp_path / "follow"
    # A short flight on the torch path, at a rate a busy two-core machine keeps up with, of a seed whose
    # target drifts far off a still camera's centre and that the bundled model never loses (the test below).
    result = run_process_group([venv_python.with_name("dptracker-demo"), "--follow", "--frames", "60", "--rate", "5",
                                "--seed", str(FLIGHT_SEED), "--backend", "torch", "--out", out], timeout=300)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "=== DPTracker follow demo summary ===" in result.stdout
    assert noise_lines(result.stdout + result.stderr) == []
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(summary["open_loop_distance"]) == len(summary["closed_loop_distance"]) == 60
    assert summary["closed_loop_within"] >= 0.9
    assert summary["open_loop_within"] < 0.9   # this flight drifts off the centre of a still camera
    assert summary["frames_with_direction"] >= 30
    pan, tilt = zip(*summary["head_angles_rad"], strict=True)
    assert max(map(abs, pan)) > 0.05 and max(map(abs, tilt)) > 0.05   # the head did turn
    with Reader(out / "bag") as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/dptracker/target_direction"] == summary["frames_with_direction"]
    for key in ("distance_plot", "bearing_plot", "cle_plot"):
        with open(summary[key], "rb") as plot:
            assert plot.read(8) == b"\x89PNG\r\n\x1a\n", key


@pytest.mark.slow
def test_the_closed_loop_flight_is_one_the_model_never_loses(capsys):
    # Not the demo's seed: at 5 Hz on torch its first 60 frames are LOST on 9-13 frames, in which the head
    # gets no command and the target drifts, so the share of centred frames would depend on the machine's
    # load and numerics, not on the loop. Replayed frame by frame (tools/replay_follow.py) with the command
    # on time, a frame late, and two late with every third frame dropped, FLIGHT_SEED is never LOST (its
    # confidence is below the LOST threshold on single frames at most); with new weights, pick a seed
    # that passes.
    assert replay_follow.main([str(FLIGHT_SEED), "--frames", "60", "--rate", "5"]) == 0
    runs = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["late_frames"], r["drop_every"]) for r in runs] == list(replay_follow.TIMINGS)
    for run in runs:
        assert run["lost_frames"] == 0, run
        assert run["closed_loop_within"] == 1.0 and run["open_loop_within"] < 0.5, run
        assert run["largest_pan"] > 0.05 and run["largest_tilt"] > 0.05, run
