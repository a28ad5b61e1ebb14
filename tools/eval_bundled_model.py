#!/usr/bin/env python
"""Evaluate the bundled model on 20 held-out synthetic night sequences against OpenCV CSRT, KCF
and a static box, with the evaluation toolkit (dptracker_core.eval: one-pass runner + report).

    .venv/bin/python tools/eval_bundled_model.py [--checkpoint PATH] [--work /tmp/dptracker_eval]

Held-out sequences: seeds 90000..90019 with their own cities (world_seed = seed); the bundled
model trained on seeds 1000..1099 in cities 1000..1024. 640x480, 120 frames each, written in the
UAVDark135 layout. Results and the report (metrics.json, table.md, plots) go under --work.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

HELD_OUT_SEEDS = range(90000, 90020)


@dataclass(frozen=True)
class BaselineFactory:
    kind: str

    def __call__(self):
        from dptracker_core.baselines import OpenCVTracker, StaticBox

        return StaticBox() if self.kind == "static" else OpenCVTracker(self.kind)


def write_sequences(root: Path, num_frames: int) -> Path:
    from dptracker_core.synthetic import NightSequence, NightSequenceConfig, write_uavdark_layout
    anno = root / "anno"
    if anno.is_dir() and len(list(anno.glob("*.txt"))) == len(HELD_OUT_SEEDS):
        return root
    sequences = (NightSequence(NightSequenceConfig(width=640, height=480, num_frames=num_frames, seed=seed))
                 for seed in HELD_OUT_SEEDS)
    return write_uavdark_layout(root, sequences)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default=str(REPO / "dptracker_core" / "assets" / "dptracker_t_synthetic.pth"))
    parser.add_argument("--name", default="DPTracker-T-synthetic", help="result folder / table name of the model")
    parser.add_argument("--work", type=Path, default=Path("/tmp/dptracker_eval"))
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--only", nargs="+", choices=("model", "csrt", "kcf", "static"),
                        default=("model", "csrt", "kcf", "static"))
    args = parser.parse_args(argv)

    from dptracker_core.eval.datasets import read_benchmark
    from dptracker_core.eval.report import markdown_table, write_report
    from dptracker_core.eval.runner import CheckpointTrackerFactory, run_benchmark

    root = write_sequences(args.work / "night20", args.frames)
    sequences = read_benchmark("UAVDark135", root)
    results = args.work / "results"
    folders = {"model": results / args.name, "csrt": results / "CSRT", "kcf": results / "KCF",
               "static": results / "StaticBox"}
    for kind in args.only:
        factory = (CheckpointTrackerFactory(args.checkpoint, "t") if kind == "model" else BaselineFactory(kind))
        run_benchmark(sequences, factory, folders[kind], args.workers, description=kind)
    present = [folders[k] for k in ("model", "csrt", "kcf", "static") if folders[k].is_dir()]
    metrics = write_report("SyntheticNight20", sequences, present, args.work / "report")
    print(markdown_table([metrics]), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
