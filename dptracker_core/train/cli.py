"""``dptracker-train``: train DPTracker from a YAML config, in one process or under torchrun.

    dptracker-train --config config/train_t.yaml --root got10k=/data/GOT-10k train.batch_size=64
    torchrun --nproc-per-node 4 -m dptracker_core.train.cli --config config/train_b.yaml
"""
from __future__ import annotations

import argparse
import json
import sys

from .config import ConfigError, load_config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dptracker-train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", help="YAML config (config/train_b.yaml, train_t.yaml, train_synthetic.yaml)")
    parser.add_argument("--root", action="append", default=[], metavar="NAME=PATH",
                        help="dataset root for every data.datasets entry called NAME (repeatable)")
    parser.add_argument("--output", help="output directory (checkpoints/, log.csv); = output_dir=...")
    parser.add_argument("--resume", help="checkpoint to resume from, or 'auto' (<output>/checkpoints/last.pth.tar)")
    parser.add_argument("--max-minutes", type=float, help="time box: checkpoint and stop after this long")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                        help="config overrides, e.g. train.lr=1e-3 mode=full data.samples_per_epoch=2000")
    args = parser.parse_args(argv)
    overrides = list(args.overrides)
    if args.output:
        overrides.append(f"output_dir={args.output}")
    if args.resume:
        overrides.append(f"resume={args.resume}")
    if args.max_minutes is not None:
        overrides.append(f"train.max_minutes={args.max_minutes}")
    try:
        config = load_config(args.config, overrides, args.root)
    except ConfigError as error:
        print(f"dptracker-train: {error}", file=sys.stderr)
        return 2
    if args.print_config:
        print(json.dumps(config.to_dict(), indent=2))
        return 0
    from ..data.datasets import DatasetError
    from ..model.checkpoint import CheckpointError
    from .trainer import Trainer
    try:
        trainer = Trainer(config)
    except (DatasetError, CheckpointError, FileNotFoundError) as error:
        print(f"dptracker-train: {error}", file=sys.stderr)
        return 2
    try:
        result = trainer.run()
    except BaseException:
        trainer.close()
        raise
    if trainer.env.main:
        print(json.dumps(result))
    if trainer.env.distributed:
        trainer.leave_distributed_run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
