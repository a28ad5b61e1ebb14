"""Store flat tracker settings with a checkpoint's weights (the settings ``Tracker.from_checkpoint`` uses).

    .venv/bin/python tools/store_tracker_settings.py CHECKPOINT NAME=VALUE ... [--drop NAME ...]

Values are YAML (``redetection=true``, ``on_target_weights=[1.2, -0.5, ...]``). The result is checked
with ``tracker_settings_from_flat`` before the file is replaced (atomically); the weights and every other
entry stay as they are, so the export cache's fingerprint of the weights does not change.
"""
from __future__ import annotations

import argparse
import io
import os
import sys

import torch
import yaml

from dptracker_core.model import read_checkpoint
from dptracker_core.tracker.tracker import TRACKER_SETTINGS_KEY, tracker_settings_from_flat


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint")
    parser.add_argument("settings", nargs="*", metavar="NAME=VALUE")
    parser.add_argument("--drop", nargs="*", default=(), metavar="NAME", help="settings to remove")
    args = parser.parse_args()
    checkpoint = read_checkpoint(args.checkpoint)
    flat = dict(checkpoint.get(TRACKER_SETTINGS_KEY, {}))
    for name in args.drop:
        flat.pop(name, None)
    flat.update({name: yaml.safe_load(value) for name, value in (item.split("=", 1) for item in args.settings)})
    print(tracker_settings_from_flat(flat))
    checkpoint[TRACKER_SETTINGS_KEY] = flat
    buffer = io.BytesIO()
    torch.save(checkpoint, buffer)
    partial = f"{args.checkpoint}.partial"
    with open(partial, "wb") as file:
        file.write(buffer.getbuffer())
    os.replace(partial, args.checkpoint)
    print(f"{args.checkpoint}: {TRACKER_SETTINGS_KEY} = {flat}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
