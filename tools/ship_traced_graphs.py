#!/usr/bin/env python
"""Rebuild the traced graphs shipped with the package (``dptracker_core/assets/traced/``).

    .venv/bin/python tools/ship_traced_graphs.py

Traces T's and B's default graphs (template and search) afresh and ships their skeletons, so that a
first export of any weights of these architectures needs no tracing (see
``dptracker_core/export/traced.py``). Run it after a change to the model or export code, or to the
pinned torch/ONNX versions: ``test/test_export.py`` fails until the shipped graphs fit the code.
About three minutes on one core.
"""
import os
import pathlib
import shutil
import sys
import tempfile


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="dptracker_ship_") as tmp:
        os.environ["DPTRACKER_CACHE"] = tmp
        import torch

        from dptracker_core.export import export_onnx
        from dptracker_core.export.traced import SHIPPED
        from dptracker_core.model import build_model

        for old in SHIPPED.glob("*.onnx"):
            old.unlink()
        for variant in ("t", "b"):
            torch.manual_seed(0)
            export_onnx(build_model(variant, mine=False), pathlib.Path(tmp) / f"export_{variant}")
        SHIPPED.mkdir(parents=True, exist_ok=True)
        for skeleton in sorted((pathlib.Path(tmp) / "traced").glob("*.onnx")):
            shutil.copyfile(skeleton, SHIPPED / skeleton.name)
            print(f"{SHIPPED / skeleton.name}: {skeleton.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
