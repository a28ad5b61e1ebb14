"""Fit the on-target confidence (``tracker.confidence.OnTargetModel``) on validation sets.

    python -m dptracker_core.eval.fit_confidence --sets ValDay=DIR ValGone=DIR ... --work DIR

Each set (the UAVDark135 layout ``dptracker-eval-bundled --validation`` writes) is tracked by the
checkpoint with its stored settings; every frame but the first gives the confidence's evidence
(``FEATURE_NAMES``) and whether the box is on the target (``eval.confidence.on_target``; a target that
is gone counts as off). A logistic model is fitted to all sets' frames, each set weighing the same.
The table gives each set's ROC AUC of the peak score and of the model fitted on the *other* sets
(leave one set out), so that no set scores a model that saw it; the flat settings printed at the end
(``on_target_weights``, ``on_target_bias``) are the model fitted on all of them.

Fitting is a few Newton steps of L2-regularised logistic regression in numpy: seven features, a few
thousand frames, and no new dependency (scikit-learn's LogisticRegression would give the same model).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..assets import bundled_checkpoint
from ..tracker.confidence import FEATURE_NAMES
from .confidence import frame_values, roc_auc

L2 = 1e-3   # on the standardised weights: keeps a feature that never varies in a set from diverging


def fit_logistic(features: np.ndarray, labels: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, float]:
    """``(w, b)`` of P(label) = sigmoid(b + w . x), fitted by Newton's method on the weighted frames."""
    mean, scale = features.mean(axis=0), features.std(axis=0) + 1e-9
    x = np.hstack([(features - mean) / scale, np.ones((len(features), 1))])
    theta = np.zeros(x.shape[1])
    penalty = L2 * weights.sum() * np.eye(x.shape[1])
    penalty[-1, -1] = 0.0
    for _ in range(50):
        p = 1.0 / (1.0 + np.exp(-np.clip(x @ theta, -50, 50)))
        gradient = x.T @ (weights * (p - labels)) + penalty @ theta
        hessian = (x * (weights * p * (1 - p))[:, None]).T @ x + penalty
        step = np.linalg.solve(hessian, gradient)
        theta -= step
        if np.abs(step).max() < 1e-8:
            break
    w = theta[:-1] / scale
    return w, float(theta[-1] - w @ mean)


def fit_sets(frames: dict[str, tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, float]:
    features = np.concatenate([f for f, _ in frames.values()])
    labels = np.concatenate([y for _, y in frames.values()]).astype(np.float64)
    weights = np.concatenate([np.full(len(y), 1.0 / len(y)) for _, y in frames.values()])
    return fit_logistic(features, labels, weights * len(labels) / weights.sum())


def auc_table(frames: dict[str, tuple[np.ndarray, np.ndarray]]) -> str:
    rows = ["| set | frames | on target | peak score AUC | confidence AUC (fitted without the set) |",
            "|---|---|---|---|---|"]
    for name, (features, hits) in frames.items():
        w, b = fit_sets({other: value for other, value in frames.items() if other != name})
        rows.append(f"| {name} | {len(hits)} | {hits.mean():.1%} | {roc_auc(features[:, 0], hits):.3f} | "
                    f"{roc_auc(features @ w + b, hits):.3f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", nargs="+", required=True, metavar="NAME=DIR", help="validation sets (UAVDark135 layout)")
    parser.add_argument("--work", type=Path, required=True, help="where the tracking results go")
    parser.add_argument("--checkpoint", default=str(bundled_checkpoint("t")))
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    from .datasets import read_benchmark
    from .runner import CheckpointTrackerFactory, run_benchmark

    frames = {}
    for item in args.sets:
        name, root = item.split("=", 1)
        sequences = read_benchmark("UAVDark135", Path(root))
        results = args.work / "results" / name
        run_benchmark(sequences, CheckpointTrackerFactory(args.checkpoint, "t"), results, args.workers,
                      description=f"{name} evidence")
        frames[name] = frame_values(sequences, results, FEATURE_NAMES)
    print(auc_table(frames))
    w, b = fit_sets(frames)
    print(f"on_target_weights: [{', '.join(f'{v:.6g}' for v in w)}]  # {', '.join(FEATURE_NAMES)}")
    print(f"on_target_bias: {b:.6g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
