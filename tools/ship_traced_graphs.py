#!/usr/bin/env python
"""Rebuild the traced graphs shipped with the package (``dptracker_core/assets/traced/``).

    .venv/bin/python tools/ship_traced_graphs.py

Traces T's and B's default graphs (template and search) afresh and ships their skeletons, so that a
first export of any weights of these architectures needs no tracing (see
``dptracker_core/export/traced.py``); then ships the bundled model's default path (its OpenVINO
graphs, ``dptracker_core/assets/exports/``), so that its first start needs no export at all. Run it after a change to the model or export code, or to the
pinned torch/ONNX versions: ``test/test_export.py`` fails until the shipped graphs fit the code.
About three minutes on one core.
"""
import os
import pathlib
import shutil
import sys
import tarfile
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
        ship_bundled_default_path()
    return 0


def ship_bundled_default_path() -> None:
    """The bundled model's default path (OpenVINO fp32 wherever OpenVINO is installed: its gate passes no
    reduced path) exported into the package, so that its first start needs no export."""
    from dptracker_core.assets import bundled_checkpoint
    from dptracker_core.model import build_model, load_checkpoint
    from dptracker_core.tracker.registry import SHIPPED_EXPORTS, exported_graphs, shipped_archive

    model = build_model("t", mine=False)
    load_checkpoint(model, bundled_checkpoint("t"))
    exported = exported_graphs(model, "openvino")
    shutil.rmtree(SHIPPED_EXPORTS, ignore_errors=True)
    target = shipped_archive(exported.directory)
    target.parent.mkdir(parents=True)
    with tarfile.open(target, "w:xz", preset=9) as tar:   # under 20 MB, where the default is not
        for path in sorted(exported.directory.iterdir()):
            tar.add(path, arcname=path.name)
    print(f"{target}: {target.stat().st_size / 1e6:.1f} MB")


if __name__ == "__main__":
    sys.exit(main())
