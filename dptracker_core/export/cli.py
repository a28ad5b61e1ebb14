"""``dptracker-export``: write the ONNX and/or OpenVINO graphs of a checkpoint."""
from __future__ import annotations

import argparse
import pathlib
import sys

from ..model import CheckpointError, build_model, load_checkpoint
from .graphs import export_onnx, export_openvino
from .integrity import write_checksums


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Export a DPTracker checkpoint to ONNX / OpenVINO.")
    parser.add_argument("--checkpoint", required=True, help="official .pth.tar or a state-dict file")
    parser.add_argument("--variant", choices=("b", "t"), default="t")
    parser.add_argument("--format", choices=("onnx", "openvino", "both"), default="both")
    parser.add_argument("--out", required=True, type=pathlib.Path, help="output folder")
    args = parser.parse_args(argv)
    model = build_model(args.variant, mine=False)
    try:
        load_checkpoint(model, args.checkpoint)
    except CheckpointError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    onnx_export = export_onnx(model, args.out / "onnx")
    write_checksums(onnx_export.directory)
    written = [onnx_export.template_path, onnx_export.search_path]
    if args.format in ("openvino", "both"):
        openvino_export = export_openvino(onnx_export, args.out / "openvino")
        write_checksums(openvino_export.directory)
        written += [openvino_export.template_path, openvino_export.search_path]
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
