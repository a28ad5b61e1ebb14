"""``dptracker-eval``: run a tracker over a benchmark, score results, merge tables.

    dptracker-eval run    --dataset UAVDark135 --root DIR --checkpoint PATH --variant t|b
                          --backend auto --out RESULTS_DIR [--workers N] [--sequences S ...]
    dptracker-eval report --dataset UAVDark135 --root DIR --results DIR [DIR ...] --out DIR
                          [--allow-missing] [--attributes FILE.json]
    dptracker-eval table  METRICS.json [METRICS.json ...] [--out table.md]
"""

import argparse
import json
import sys
from pathlib import Path

from ..box_files import BoxFileError
from ..model import CheckpointError
from .attributes import AttributeFileError
from .datasets import DatasetError, benchmark_layout, read_benchmark
from .report import markdown_table, write_report
from .results import MissingResultError, ResultFileError
from .runner import CheckpointTrackerFactory, run_benchmark


def _load_benchmark(args):
    layout = benchmark_layout(args.dataset)
    sequences = read_benchmark(args.dataset, args.root, args.sequences, args.attributes)
    if args.sequences is None and layout.expected_sequences not in (None, len(sequences)):
        print(f"warning: {len(sequences)} sequences under {args.root}; {layout.name} has"
              f" {layout.expected_sequences}", file=sys.stderr)
    return layout, sequences


def run_command(args, tracker_factory=None):
    """``tracker_factory`` replaces the checkpoint-built tracker (used by tests)."""
    layout, sequences = _load_benchmark(args)
    factory = tracker_factory or CheckpointTrackerFactory(args.checkpoint, args.variant, args.backend, args.device,
                                                                 args.precision)
    factory()  # fail here, with the checkpoint's own error, rather than in every worker
    ran = run_benchmark(sequences, factory, args.out, args.workers, description=layout.name)
    print(f"{len(ran)} sequences tracked, {len(sequences) - len(ran)} already complete; results in {args.out}")


def report_command(args):
    layout, sequences = _load_benchmark(args)
    metrics = write_report(layout.name, sequences, args.results, args.out, args.allow_missing)
    print(markdown_table([metrics]), end="")


def table_command(args):
    table = markdown_table(json.loads(Path(path).read_text()) for path in args.metrics)
    if args.out:
        Path(args.out).write_text(table)
    print(table, end="")


def _add_benchmark_arguments(parser):
    parser.add_argument("--dataset", required=True, help="UAVDark135, DarkTrack2021, NAT2021 or folder")
    parser.add_argument("--root", required=True, type=Path, help="benchmark root (holding data_seq/ and anno/)")
    parser.add_argument("--sequences", nargs="+", help="only these sequences")
    parser.add_argument("--attributes", type=Path, help="JSON {sequence: [attributes]} overriding the benchmark's")


def build_parser():
    parser = argparse.ArgumentParser(prog="dptracker-eval", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="track every sequence of a benchmark, writing raw results")
    _add_benchmark_arguments(run)
    run.add_argument("--checkpoint", required=True)
    run.add_argument("--variant", required=True, choices=("t", "b"))
    run.add_argument("--backend", default="auto", help="torch, onnxruntime, openvino or auto (tracker.paths)")
    run.add_argument("--precision", default="auto", help="fp32, bf16, fp16 or auto")
    run.add_argument("--device", default="cpu")
    run.add_argument("--out", required=True, type=Path, help="results folder; its name is the tracker's name")
    run.add_argument("--workers", type=int, default=1)
    run.set_defaults(handler=run_command)

    report = commands.add_parser("report", help="score result folders: metrics.json, table.md, plots")
    _add_benchmark_arguments(report)
    report.add_argument("--results", required=True, nargs="+", type=Path, help="one folder per tracker")
    report.add_argument("--out", required=True, type=Path)
    report.add_argument("--allow-missing", action="store_true", help="skip sequences without a result file")
    report.set_defaults(handler=report_command)

    table = commands.add_parser("table", help="merge metrics.json files into one Table I")
    table.add_argument("metrics", nargs="+", type=Path)
    table.add_argument("--out", type=Path)
    table.set_defaults(handler=table_command)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        args.handler(args)
    except (DatasetError, MissingResultError, ResultFileError, BoxFileError, AttributeFileError,
            CheckpointError) as error:
        print(f"dptracker-eval: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
