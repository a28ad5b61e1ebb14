"""A compact copy of the bundled model's training images, small enough to travel with the tree.

    python3 tools/device/prepare_images.py [--source DIR] [--output .device_data/images]

Reads the unpacked Debian packages of tools/fetch_image_sources.sh and writes only the files that
the real_scenes entry of config/train_bundled.yaml trains on, under the same relative paths, so the
same patterns find them: backgrounds as JPEGs no larger than the side the image library loads
them at, cut-outs through the library's own cut-out reader (cropped to their alpha) as PNGs.
Held-out media never go in, whatever the patterns say.

Sizes: the defaults (backgrounds at most 640 px, JPEG quality 75; cut-outs at most 128 px) keep the
folder near 12 MB, so that the tree, this folder and a resume state fit in the 64 MiB that travel.
The library itself loads backgrounds at up to 1024 px and cut-outs at up to 256 px; scenes enlarge
the photographs 1.3 to 3 times either way, and the network sees a target at about 64 px in its
crops, so the smaller copies change little of what it trains on.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

from dptracker_core.data.real_scenes import IMAGE_SUFFIXES, evaluation_only, read_cutout
from dptracker_core.environment import cache_root
from dptracker_core.images import read_rgb

REPO = Path(__file__).resolve().parents[2]

DEFAULT_SOURCE = cache_root() / "image_sources"
DEFAULT_OUTPUT = REPO / ".device_data" / "images"
DEFAULT_CONFIG = REPO / "config" / "train_bundled.yaml"
MARKER = "prepared.json"


class PrepareError(RuntimeError):
    """A source tree or output folder that cannot be used."""


def training_patterns(config: Path) -> tuple[list[str], list[str]]:
    """Background and object glob patterns of the config's real_scenes dataset."""
    tree = yaml.safe_load(config.read_text())
    entries = [d for d in tree["data"]["datasets"] if d["name"] == "real_scenes"]
    if not entries:
        raise PrepareError(f"{config}: no real_scenes dataset")
    options = entries[0]["options"]
    return list(options["backgrounds"]), list(options["objects"])


def check_training_source(relative: Path) -> None:
    if evaluation_only(relative):
        raise PrepareError(f"{relative} is held-out evaluation media; it must not be trained on")


def matching(root: Path, patterns: list[str]) -> list[Path]:
    return sorted({p for pattern in patterns for p in root.glob(pattern)
                   if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES})


def write_background(source: Path, target: Path, side: int, quality: int) -> None:
    image = read_rgb(source)
    scale = side / max(image.shape[:2])
    if scale < 1:   # the library downscales the same way at load; larger sides never reach training
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise PrepareError(f"JPEG encoding failed for {source}")
    target.write_bytes(data.tobytes())


def write_cutout(source: Path, target: Path, side: int) -> bool:
    """The cut-out as training loads it; False for files the library would skip (no real alpha)."""
    rgba = read_cutout(source, side)
    if rgba is None:
        return False
    # The reader refuses near-opaque rectangles (coverage >= 0.97); cropped to its alpha, a cut-out
    # may be one, so such a one gets a transparent border, which the reader crops off again.
    if (rgba[..., 3] > 127).mean() >= 0.97:
        rgba = np.pad(rgba, ((4, 4), (4, 4), (0, 0)))
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise PrepareError(f"PNG encoding failed for {source}")
    target.write_bytes(data.tobytes())
    return True


def fresh_output(output: Path) -> None:
    """An empty output folder; an earlier copy (it has the marker) is replaced, anything else refused."""
    if output.exists():
        if not (output / MARKER).is_file():
            raise PrepareError(f"{output} exists and was not written by this tool; refusing to replace it")
        shutil.rmtree(output)
    output.mkdir(parents=True)


def prepare(source: Path, output: Path, config: Path = DEFAULT_CONFIG, side: int = 640,
            quality: int = 75, object_side: int = 128) -> dict:
    source = source.expanduser()
    if not source.is_dir():
        raise PrepareError(f"no image sources at {source} (tools/fetch_image_sources.sh {source})")
    backgrounds, objects = training_patterns(config)
    jobs = [(p, "background") for p in matching(source, backgrounds)] + [(p, "object") for p in matching(source, objects)]
    if not any(kind == "background" for _, kind in jobs) or not any(kind == "object" for _, kind in jobs):
        raise PrepareError(f"{source}: the patterns of {config.name} match no backgrounds or no cut-outs")
    for path, _ in jobs:
        check_training_source(path.relative_to(source))
    fresh_output(output)
    counts = {"background": 0, "object": 0, "skipped": 0}
    written: set[Path] = set()
    for path, kind in jobs:
        # The output suffix must match the content; the config's patterns match either suffix.
        target = output / path.relative_to(source).with_suffix(".jpg" if kind == "background" else ".png")
        if target in written:
            raise PrepareError(f"two sources map to {target}")
        target.parent.mkdir(parents=True, exist_ok=True)
        if kind == "background":
            write_background(path, target, side, quality)
        elif not write_cutout(path, target, object_side):
            counts["skipped"] += 1
            continue
        written.add(target)
        counts[kind] += 1
    summary = {"backgrounds": counts["background"], "objects": counts["object"],
               "skipped_without_alpha": counts["skipped"], "background_side": side, "jpeg_quality": quality,
               "object_side": object_side,
               "bytes": sum(p.stat().st_size for p in written), "config": config.name}
    (output / MARKER).write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=DEFAULT_SOURCE, help="tools/fetch_image_sources.sh's folder")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    parser.add_argument("--side", type=int, default=640, help="longest side of a background")
    parser.add_argument("--quality", type=int, default=75, help="JPEG quality of the backgrounds")
    parser.add_argument("--object-side", type=int, default=128, help="longest side of a cut-out")
    args = parser.parse_args(argv)
    try:
        summary = prepare(args.source, args.output, args.config, args.side, args.quality, args.object_side)
    except PrepareError as error:
        print(f"prepare_images: {error}", file=sys.stderr)
        return 2
    print(json.dumps({"output": str(args.output), **summary}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
