"""The graphs of a checkpoint's default inference path, exported into the cache ahead of a first start.

``python -m dptracker_core.tracker.default_path [--checkpoint PATH]`` (the bundled model by default;
``make setup`` runs it): a node that starts on a cold cache tracks on torch while it exports.
"""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from ..assets import bundled_checkpoint
from ..model import CheckpointError, DPTracker, build_model, load_checkpoint
from .paths import choose_path
from .registry import cache_folder, exported_graphs, graph_kind, graphs_cached


def export_default_path(checkpoint: str | os.PathLike, backend: str = "auto", model: DPTracker | None = None,
                        log: Callable[[str], None] = print) -> bool:
    """Export the graphs of the path that ``backend`` (``auto``: the node's default) resolves to for
    ``checkpoint`` into the cache (``$DPTRACKER_CACHE``) unless they are there; True if it exported.
    ``model``: the checkpoint's model, loaded already (else T is loaded from ``checkpoint``)."""
    if model is None:
        model = build_model("t", mine=False)
        load_checkpoint(model, checkpoint)
    chosen = choose_path(checkpoint, backend)
    kind = graph_kind(chosen.backend, chosen.precision, model)
    if kind is None:
        return False
    cache = cache_folder(model)
    if graphs_cached(model, kind, cache):
        return False
    log(f"exporting this model's {chosen} graphs for the node into {cache} (once per model and version)")
    exported_graphs(model, kind, cache)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Export a checkpoint's default inference path into the cache.")
    parser.add_argument("--checkpoint", default=bundled_checkpoint("t"), help="a T checkpoint (default: the bundled)")
    parser.add_argument("--backend", default="auto", help="the node's backend (default auto: its default path)")
    args = parser.parse_args(argv)
    try:
        export_default_path(args.checkpoint, args.backend, log=lambda line: print(line, flush=True))
    except (CheckpointError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
