"""``dptracker-eval report`` against an independent, frame-by-frame implementation of the pysot rules."""

import json
import math

import numpy as np
import pytest

from dptracker_core.eval.cli import main

from fixtures.eval.synthetic_benchmark import write_box_file, write_uav_benchmark

SEQUENCE_LENGTHS = {"bike1": 7, "car2": 5, "girl3": 9}
ATTRIBUTES = {"bike1": ["IV", "LAI"], "car2": ["LAI", "SO"], "girl3": []}


def reference_sequence_scores(ground_truth, predicted):
    """Plain-Python pysot OPE for one sequence: per-frame loops, no shared code with the toolkit."""
    frame_count = len(ground_truth)
    ious, errors, norm_errors = [], [], []
    for (gx, gy, gw, gh), (px, py, pw, ph) in zip(ground_truth, predicted, strict=True):
        if gw > 0 and gh > 0:
            if pw > 0 and ph > 0:
                iw = max(0.0, min(gx + gw, px + pw) - max(gx, px))
                ih = max(0.0, min(gy + gh, py + ph) - max(gy, py))
                ious.append(min(1.0, iw * ih / (gw * gh + pw * ph - iw * ih)))
            else:
                ious.append(0.0)
        else:
            ious.append(-1.0)
        gcx, gcy = gx + (gw - 1) / 2, gy + (gh - 1) / 2
        pcx, pcy = px + (pw - 1) / 2, py + (ph - 1) / 2
        errors.append(math.hypot(gcx - pcx, gcy - pcy) if gcx > 0 and gcy > 0 else -1.0)
        sw, sh = gw + 1e-16, gh + 1e-16
        norm_ok = gcx / sw > 0 and gcy / sh > 0
        norm_errors.append(math.hypot(gcx / sw - pcx / sw, gcy / sh - pcy / sh) if norm_ok else -1.0)
    success = [sum(iou > t for iou in ious) / frame_count for t in np.arange(0, 1.05, 0.05)]
    precision = [sum(e <= t for e in errors) / frame_count for t in range(51)]
    norm_precision = [sum(e <= t / 100 for e in norm_errors) / frame_count for t in range(51)]
    return precision, norm_precision, success


def reference_scores(curve_triples):
    precision = np.mean([c[0] for c in curve_triples], axis=0)[20]
    norm_precision = np.mean([c[1] for c in curve_triples], axis=0)[20]
    success = np.mean([c[2] for c in curve_triples])
    return {"precision": 100 * precision, "norm_precision": 100 * norm_precision, "success": 100 * success}


def make_ground_truth(generator, frame_count):
    xy = generator.uniform(20, 200, size=(frame_count, 2))
    wh = generator.uniform(8, 60, size=(frame_count, 2))
    return np.hstack([xy, wh])


def make_prediction(generator, ground_truth, spread):
    predicted = ground_truth + generator.normal(0, spread, size=ground_truth.shape)
    predicted[0] = ground_truth[0]
    return predicted


@pytest.fixture()
def benchmark(tmp_path):
    generator = np.random.default_rng(7)
    ground_truth = {name: make_ground_truth(generator, n) for name, n in SEQUENCE_LENGTHS.items()}
    ground_truth["bike1"][3] = np.nan          # absent target
    ground_truth["car2"][2] = (60, 40, 0, 0)   # zero-size box at a positive position
    ground_truth["girl3"][4] = (-5, -3, 0, 0)  # zero-size box with a non-positive center
    root = write_uav_benchmark(tmp_path / "UAVDark135", ground_truth, digits=5)
    (root / "attributes.json").write_text(json.dumps(ATTRIBUTES))

    predictions = {
        "close": {name: make_prediction(generator, gt, 2.0) for name, gt in ground_truth.items()},
        "loose": {name: make_prediction(generator, gt, 12.0) for name, gt in ground_truth.items()},
    }
    predictions["loose"]["bike1"][5] = (0, 0, 0, 0)     # empty prediction
    predictions["loose"]["car2"][3] = (50, 50, -4, 10)  # negative width
    for name, boxes in predictions["close"].items():    # pysot style: comma-separated
        write_box_file(tmp_path / "results" / "close" / f"{name}.txt", boxes, ",")
    for name, boxes in predictions["loose"].items():    # pytracking style: tab-separated
        write_box_file(tmp_path / "results" / "loose" / f"{name}.txt", boxes, "\t")
    # The box files store %g (6 significant digits); the reference must see exactly what the toolkit reads.
    written = {tracker: {name: np.loadtxt(tmp_path / "results" / tracker / f"{name}.txt",
                                          delimiter="," if tracker == "close" else "\t")
                         for name in SEQUENCE_LENGTHS} for tracker in predictions}
    ground_truth = {name: np.genfromtxt(root / "anno" / f"{name}.txt", delimiter=",") for name in SEQUENCE_LENGTHS}
    return tmp_path, ground_truth, written


def run_report(tmp_path, *extra):
    out = tmp_path / "report"
    results = [str(tmp_path / "results" / tracker) for tracker in ("close", "loose")]
    code = main(["report", "--dataset", "UAVDark135", "--root", str(tmp_path / "UAVDark135"),
                 "--results", *results, "--out", str(out), *extra])
    return code, out


def assert_scores_equal(actual, expected):
    for key in ("precision", "norm_precision", "success"):
        assert actual[key] == pytest.approx(expected[key], abs=1e-9), key


def test_report_reproduces_independent_implementation(benchmark):
    tmp_path, ground_truth, predictions = benchmark
    code, out = run_report(tmp_path)
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics) == ["close", "loose"]
    for tracker, boxes in predictions.items():
        curves = {name: reference_sequence_scores(ground_truth[name], boxes[name]) for name in SEQUENCE_LENGTHS}
        entry = metrics[tracker]
        assert entry["dataset"] == "UAVDark135" and entry["sequences"] == 3
        assert_scores_equal(entry, reference_scores(list(curves.values())))
        for name, triple in curves.items():
            assert_scores_equal(entry["per_sequence"][name], reference_scores([triple]))
        assert list(entry["attributes"]) == ["IV", "LAI", "SO"]
        for attribute, members in {"IV": ["bike1"], "LAI": ["bike1", "car2"], "SO": ["car2"]}.items():
            assert_scores_equal(entry["attributes"][attribute], reference_scores([curves[m] for m in members]))
    for name in ("precision_plot.png", "norm_precision_plot.png", "success_plot.png", "attributes_success.png"):
        assert (out / name).stat().st_size > 0
    table = (out / "table.md").read_text().splitlines()
    assert table[0] == "| Tracker | UAVDark135 Prec. | UAVDark135 Norm.Prec. | UAVDark135 Succ. |"
    assert table[2].startswith("| close | **") and table[3].startswith("| loose | ")


def test_missing_result_is_an_error_naming_the_file(benchmark, capsys):
    tmp_path = benchmark[0]
    (tmp_path / "results" / "loose" / "car2.txt").unlink()
    code, _ = run_report(tmp_path)
    assert code == 2
    error = capsys.readouterr().err
    assert "missing result file" in error and "loose/car2.txt" in error
    code, out = run_report(tmp_path, "--allow-missing")
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["loose"]["sequences"] == 2 and "car2" not in metrics["loose"]["per_sequence"]
    assert metrics["close"]["sequences"] == 3


def test_result_with_wrong_length_is_an_error(benchmark, capsys):
    tmp_path = benchmark[0]
    write_box_file(tmp_path / "results" / "close" / "girl3.txt", np.ones((4, 4)))
    code, _ = run_report(tmp_path)
    assert code == 2 and "close/girl3.txt: 4 predicted boxes for 9" in capsys.readouterr().err


def test_table_merges_benchmarks(tmp_path, capsys):
    scores = {"precision": 70.0, "norm_precision": 60.0, "success": 55.0}
    first = {"ours": {"dataset": "UAVDark135", **scores}, "base": {"dataset": "UAVDark135", **scores, "success": 50.0}}
    second = {"ours": {"dataset": "NAT2021-test", **scores}}
    paths = []
    for index, document in enumerate((first, second)):
        paths.append(tmp_path / f"m{index}.json")
        paths[-1].write_text(json.dumps(document))
    assert main(["table", *map(str, paths), "--out", str(tmp_path / "table.md")]) == 0
    lines = (tmp_path / "table.md").read_text().splitlines()
    assert lines[0].count("Prec.") == 4 and "NAT2021-test Succ." in lines[0]
    assert lines[2] == "| ours | **70.0** | **60.0** | **55.0** | **70.0** | **60.0** | **55.0** |"
    assert lines[3] == "| base | **70.0** | **60.0** | 50.0 | – | – | – |"
