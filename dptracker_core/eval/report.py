"""Scores of trackers on a benchmark: ``metrics.json``, the Table I layout, plots.

``metrics.json`` maps each tracker to::

    {"dataset": "UAVDark135", "precision": %, "norm_precision": %, "success": %,
     "sequences": N,
     "attributes": {"IV": {"precision": %, "norm_precision": %, "success": %}, ...},
     "per_sequence": {"<seq>": {"precision": %, "norm_precision": %, "success": %}}}

Overall and attribute scores come from per-sequence curves averaged over the
sequences concerned (see metrics.py); attributes without any evaluated
sequence are left out.
"""

import json
from pathlib import Path

from .attributes import attribute_order
from .metrics import mean_curves, sequence_curves
from .plots import CURVE_PLOTS, plot_attribute_success, plot_curves
from .results import ResultFileError, read_tracker_results, result_path

SCORE_COLUMNS = (("precision", "Prec."), ("norm_precision", "Norm.Prec."), ("success", "Succ."))


def evaluate_sequences(sequences, boxes_by_sequence, results_dir):
    """``{sequence name: Curves}`` for the sequences that have results."""
    curves = {}
    for sequence in sequences:
        if sequence.name in boxes_by_sequence:
            try:
                curves[sequence.name] = sequence_curves(sequence.ground_truth, boxes_by_sequence[sequence.name])
            except ValueError as error:
                raise ResultFileError(f"{result_path(results_dir, sequence.name)}: {error}") from None
    return curves


def attribute_subsets(sequences):
    """``{attribute: [sequence names]}``, attributes in the paper's order."""
    names = {attribute for sequence in sequences for attribute in sequence.attributes}
    return {attribute: [s.name for s in sequences if attribute in s.attributes] for attribute in attribute_order(names)}


def tracker_metrics(dataset_name, sequences, curves_by_sequence):
    """The ``metrics.json`` entry of one tracker."""
    attributes = {}
    for attribute, members in attribute_subsets(sequences).items():
        evaluated = [curves_by_sequence[name] for name in members if name in curves_by_sequence]
        if evaluated:
            attributes[attribute] = mean_curves(evaluated).scores()
    return {
        "dataset": dataset_name,
        **mean_curves(curves_by_sequence.values()).scores(),
        "sequences": len(curves_by_sequence),
        "attributes": attributes,
        "per_sequence": {name: curves.scores() for name, curves in curves_by_sequence.items()},
    }


def _format_score(entry, key, best):
    if entry is None:
        return "–"
    text = f"{entry[key]:.1f}"
    return f"**{text}**" if entry[key] == best else text


def markdown_table(metrics_documents):
    """Table I layout: one row per tracker, Prec./Norm.Prec./Succ. columns per benchmark, best in bold."""
    entries = {}
    for document in metrics_documents:
        for tracker, entry in document.items():
            entries[(tracker, entry["dataset"])] = entry
    trackers = list(dict.fromkeys(tracker for tracker, _ in entries))
    datasets = list(dict.fromkeys(dataset for _, dataset in entries))
    columns = [(dataset, key, label) for dataset in datasets for key, label in SCORE_COLUMNS]
    best = {(dataset, key): max(entry[key] for (_, d), entry in entries.items() if d == dataset)
            for dataset, key, _ in columns}
    lines = [
        "| Tracker | " + " | ".join(f"{dataset} {label}" for dataset, _, label in columns) + " |",
        "|---|" + "---:|" * len(columns),
    ]
    for tracker in trackers:
        cells = [_format_score(entries.get((tracker, dataset)), key, best[(dataset, key)])
                 for dataset, key, _ in columns]
        lines.append(f"| {tracker} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_plots(dataset_name, curves_by_tracker, metrics, out_dir):
    overall = {tracker: mean_curves(curves_by_tracker[tracker].values()) for tracker in metrics}
    for metric in CURVE_PLOTS:
        plot_curves(metric, overall, dataset_name, out_dir / f"{metric}_plot.png")
    attributes = attribute_order({name for entry in metrics.values() for name in entry["attributes"]})
    success_by_attribute = {
        attribute: {tracker: entry["attributes"][attribute]["success"]
                    for tracker, entry in metrics.items() if attribute in entry["attributes"]}
        for attribute in attributes
    }
    if success_by_attribute:
        plot_attribute_success(success_by_attribute, dataset_name, out_dir / "attributes_success.png")


def _tracker_names(results_dirs):
    names = [Path(results_dir).name for results_dir in results_dirs]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ResultFileError(f"several results folders are named {duplicates[0]!r}; tracker names must differ")
    return names


def write_report(dataset_name, sequences, results_dirs, out_dir, allow_missing=False):
    """Evaluate each tracker folder and write metrics.json, table.md and the plots; returns the metrics."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    curves_by_tracker = {}
    for tracker, results_dir in zip(_tracker_names(results_dirs), results_dirs, strict=True):
        boxes = read_tracker_results(results_dir, sequences, allow_missing)
        curves_by_tracker[tracker] = evaluate_sequences(sequences, boxes, results_dir)
    metrics = {tracker: tracker_metrics(dataset_name, sequences, curves)
               for tracker, curves in curves_by_tracker.items() if curves}
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out_dir / "table.md").write_text(markdown_table([metrics]))
    if metrics:
        write_plots(dataset_name, curves_by_tracker, metrics, out_dir)
    return metrics
