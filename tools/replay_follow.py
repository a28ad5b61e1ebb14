#!/usr/bin/env python3
"""Replay the follow demo's loop frame by frame, without ROS: how much margin a flight leaves the model.

    .venv/bin/python tools/replay_follow.py SEED [SEED ...] [--frames 60] [--rate 5] [--checkpoint PTH]

For each seed, the flight of ``dptracker-demo --follow --seed SEED`` is rendered through the head's pan
and tilt. The tracker (torch fp32, the checkpoint's stored settings) tracks each view, the node's
target direction (``camera_geometry``, from the flight's CameraInfo) goes through
``dptracker_ros.demo.follow_controller``'s rate law, and the head turns by the newest command times
the frame interval, as in ``dptracker_ros.demo.follow`` (a command older than its COMMAND_TIMEOUT_S
counts as zero). Three timings: the command answers the previous frame; one frame later; two frames
later with every third frame dropped (a loaded machine). One JSON line per seed and timing: the share
of frames centred (within its WITHIN_WIDTHS) closed and open loop, the largest distance (image
widths), LOST frames, the lowest confidence (what the state follows), the largest |pan| and |tilt| (rad).

test/test_follow_demo.py flies a seed that is never LOST in any timing, so that the test measures
the loop rather than the model's margin on a hard flight; rerun this when the bundled weights change.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from std_msgs.msg import Header

from dptracker_core.assets import bundled_checkpoint
from dptracker_core.synthetic import NightSequence
from dptracker_core.tracker.tracker import Tracker, TrackState
from dptracker_ros.camera_geometry import bearing, box_centre, calibration_from_camera_info, direction
from dptracker_ros.demo import follow, follow_controller

TIMINGS = ((0, 0), (1, 0), (2, 3))   # (frames the command comes late, drop every n-th frame; 0: none)


def replay(sequence: NightSequence, tracker: Tracker, rate: float, late: int, drop_every: int) -> dict:
    width, height = sequence.config.width, sequence.config.height
    calibration = calibration_from_camera_info(follow.camera_info(sequence, Header()))
    period, stale_after = 1.0 / rate, follow.COMMAND_TIMEOUT_S * rate
    pan = tilt = 0.0
    commands = {}          # frame index a command answers -> (pan rate, tilt rate)
    newest = None          # (frame before which it arrived, rates): the command the head acts on
    boxes, angles, confidences, lost = [], [], [], 0
    for index in range(len(sequence)):
        if index:
            arrived = index - 1 - late
            if arrived in commands:
                newest = (index, commands[arrived])
            if newest is not None and index - newest[0] <= stale_after:   # its age, in frame intervals
                pan, tilt = pan + newest[1][0] * period, tilt + newest[1][1] * period
        view = sequence.gimbal_view(pan, tilt)
        image = sequence.frame(index, view)
        boxes.append(sequence.box(index, view))
        angles.append((abs(pan), abs(tilt)))
        if index == 0:
            tracker.initialize(image, boxes[0], color="rgb")
            continue
        if drop_every and index % drop_every == 0:
            continue
        result = tracker.track(image, color="rgb")
        confidences.append(result.confidence)
        if result.state != TrackState.TRACKING:
            lost += 1
            continue
        azimuth, elevation = bearing(*direction(calibration, *box_centre(result.box)))
        commands[index] = follow_controller.rate_command(azimuth, elevation, follow_controller.GAIN,
                                                         follow_controller.MAX_RATE)
    closed = follow.centre_distance(np.array(boxes), width, height)
    still = follow.centre_distance(sequence.boxes, width, height)
    return {"late_frames": late, "drop_every": drop_every,
            "closed_loop_within": float((closed <= follow.WITHIN_WIDTHS).mean()),
            "open_loop_within": float((still <= follow.WITHIN_WIDTHS).mean()),
            "largest_distance": float(closed.max()), "lost_frames": lost, "lowest_confidence": float(min(confidences)),
            "largest_pan": max(a for a, _ in angles), "largest_tilt": max(t for _, t in angles)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("seeds", type=int, nargs="+")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--rate", type=float, default=5.0, help="camera rate, Hz")
    parser.add_argument("--checkpoint", type=Path, default=bundled_checkpoint("t"))
    args = parser.parse_args(argv)
    tracker = Tracker.from_checkpoint(args.checkpoint, backend="torch", precision="fp32")   # initialize() starts afresh
    for seed in args.seeds:
        sequence = follow.follow_sequence(args.frames, seed)
        for late, drop_every in TIMINGS:
            print(json.dumps({"seed": seed, **replay(sequence, tracker, args.rate, late, drop_every)}),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
