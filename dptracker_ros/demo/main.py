"""dptracker-demo: the whole mission in one command (``make demo``).

The night flight through ROS 2 (``flight``): node, player, bag, report and summary. With ``--follow``
the flight is filmed from a pan/tilt head that ``dptracker-follow-target`` turns towards the track,
against the same flight with the head still (``follow``).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from dptracker_core.assets import bundled_checkpoint

from ..console.main import DEFAULT_PORT as DEFAULT_CONSOLE_PORT
from . import flight, follow

DEMO_SEED = 20260
CLIP_FRAMES = 150
RATE_HZ = 10.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Track a night flight end to end through ROS 2.")
    parser.add_argument("--video", type=Path, help="your own clip (video file or image folder) instead of the "
                        "synthetic night flight")
    parser.add_argument("--box", help="X,Y,W,H of the target in the first frame of --video")
    parser.add_argument("--checkpoint", type=Path, default=bundled_checkpoint("t"))
    parser.add_argument("--frames", type=int, default=CLIP_FRAMES, help="length of the synthetic clip")
    parser.add_argument("--seed", type=int, default=DEMO_SEED)
    parser.add_argument("--rate", type=float, default=RATE_HZ)
    parser.add_argument("--backend", default="auto", help="the node's backend (default auto: its default path)")
    parser.add_argument("--out", type=Path, default=Path("demo_output"))
    parser.add_argument("--console", action="store_true", help="also start dptracker-console and print its URL")
    parser.add_argument("--console-port", type=int, default=DEFAULT_CONSOLE_PORT,
                        help="its port on 127.0.0.1 of the demo's own network namespace (without --console-fd)")
    parser.add_argument("--console-fd", type=int, help="serve the console on this inherited listening socket "
                        "(make demo CONSOLE=1: one bound outside the private network namespace, for your browser)")
    parser.add_argument("--follow", action="store_true", help="closed loop: a controller turns the synthetic "
                        "camera towards the track (dptracker-follow-target), compared with the camera still")
    parser.add_argument("--gain", type=float, default=1.5, help="with --follow: the controller's gain, 1/s")
    args = parser.parse_args(argv)
    if bool(args.video) != bool(args.box):
        parser.error("--video and --box go together")
    if args.follow and (args.video or args.console):
        parser.error("--follow renders its own flight and runs without the console: no --video, --console")
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        print("demo: error: run me through make demo (a private network namespace)", file=sys.stderr)
        return 2
    return (follow if args.follow else flight).run(args)


if __name__ == "__main__":
    sys.exit(main())
