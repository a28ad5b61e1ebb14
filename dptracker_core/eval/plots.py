"""Precision / success plots in the pysot style, and the per-attribute chart.

As in pysot's ``draw_success_precision``, each legend entry reads
``[score] tracker`` and the legend is sorted by score, best first.
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .metrics import NORM_PRECISION_THRESHOLDS, PRECISION_THRESHOLDS, SUCCESS_THRESHOLDS

CURVE_PLOTS = {
    "precision": ("Precision plots of OPE", "Location error threshold (px)", "Precision",
                  PRECISION_THRESHOLDS, "lower right"),
    "norm_precision": ("Normalized precision plots of OPE", "Normalized location error threshold",
                       "Normalized precision", NORM_PRECISION_THRESHOLDS, "lower right"),
    "success": ("Success plots of OPE", "Overlap threshold", "Success rate", SUCCESS_THRESHOLDS, "lower left"),
}


def plot_curves(metric, mean_curves_by_tracker, dataset_name, path):
    """One line per tracker; ``mean_curves_by_tracker`` maps names to ``metrics.Curves``."""
    title, x_label, y_label, thresholds, legend_location = CURVE_PLOTS[metric]
    scores = {name: curves.scores()[metric] / 100 for name, curves in mean_curves_by_tracker.items()}
    figure, axes = plt.subplots(figsize=(6, 5))
    for name in sorted(scores, key=scores.get, reverse=True):
        axes.plot(thresholds, getattr(mean_curves_by_tracker[name], metric), linewidth=2,
                  label=f"[{scores[name]:.3f}] {name}")
    axes.set(title=f"{title} on {dataset_name}", xlabel=x_label, ylabel=y_label,
             xlim=(thresholds[0], thresholds[-1]), ylim=(0, 1.03))
    axes.grid(True, linestyle=":")
    axes.legend(loc=legend_location, labelspacing=0.2)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_attribute_success(success_by_attribute, dataset_name, path):
    """Grouped bars: per attribute, one bar per tracker with its success (AUC, percent)."""
    attributes = list(success_by_attribute)
    trackers = list(dict.fromkeys(name for scores in success_by_attribute.values() for name in scores))
    positions = np.arange(len(attributes))
    width = 0.8 / max(len(trackers), 1)
    figure, axes = plt.subplots(figsize=(max(6, 1.1 * len(attributes) + 2), 4.5))
    for index, tracker in enumerate(trackers):
        values = [success_by_attribute[attribute].get(tracker, np.nan) for attribute in attributes]
        axes.bar(positions + (index - (len(trackers) - 1) / 2) * width, values, width, label=tracker)
    axes.set_xticks(positions, attributes)
    axes.set(title=f"Success (AUC) per attribute on {dataset_name}", ylabel="Success (%)", ylim=(0, 100))
    axes.grid(True, axis="y", linestyle=":")
    axes.legend(loc="upper right", fontsize="small")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
