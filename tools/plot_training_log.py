#!/usr/bin/env python
"""Loss and training-IoU curves of a dptracker-train run (its log.csv) as one PNG.

    .venv/bin/python tools/plot_training_log.py OUTPUT_DIR/log.csv docs/bundled_training.png [--window 50]
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np


def running_mean(values: np.ndarray, window: int) -> np.ndarray:
    kernel = np.ones(min(window, len(values))) / min(window, len(values))
    return np.convolve(values, kernel, mode="valid")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--window", type=int, default=50, help="running mean over this many iterations")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with args.log.open() as handle:
        rows = list(csv.DictReader(handle))
    step = np.array([int(r["global_step"]) for r in rows])
    figure, (losses, iou) = plt.subplots(1, 2, figsize=(11, 4))
    for key in ("loss/total", "loss/focal", "loss/giou", "loss/l1"):
        values = running_mean(np.array([float(r[key]) for r in rows]), args.window)
        losses.plot(step[len(step) - len(values):], values, label=key.split("/")[1])
    losses.set(xlabel="iteration (batch 16)", ylabel="loss", title=f"losses ({args.window}-iteration mean)")
    losses.legend()
    values = running_mean(np.array([float(r["iou"]) for r in rows]), args.window)
    iou.plot(step[len(step) - len(values):], values, color="tab:green")
    iou.set(xlabel="iteration (batch 16)", ylabel="IoU", title="training IoU of the predicted box", ylim=(0, 1))
    for axis in (losses, iou):
        axis.grid(alpha=0.3)
    figure.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=100)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
