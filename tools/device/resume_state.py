"""The files a training call leaves for the next one, within what comes back from a CUDA machine.

What comes back is at most 8 files of at most 16 MiB each, 64 MiB together, and what travels to the
machine (the tree, the image folder and this state) at most 64 MiB. Full fp32 AdamW state of
DPTracker-T (21.6 M parameters, 12.8 M of them the training-only MINE network) is 260 MB, so:

* weights: the fp16 inference file itself (what the training is for), split into parts;
* AdamW's second moments of every non-MINE parameter, as one byte each on a log scale per tensor
  (a few per cent error: the step sizes stay right); first moments are not kept, they rebuild
  within a few dozen steps (beta1 0.9) and start from zero, a gentle ramp instead of a restart;
* the MINE statistics network starts afresh in every call (its loss weight is 1e-4);
* counters, schedule, optimizer settings and RNG states;

the last three in one zlib-compressed torch file (about 6 MB), the weights in two parts (17.7 MB).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

PART_BYTES = 15 * 2 ** 20          # under the 16 MiB a returned file may have
MAX_FILES, MAX_FILE_BYTES, MAX_TOTAL_BYTES = 8, 16 * 2 ** 20, 64 * 2 ** 20
MANIFEST = "manifest.json"
LOG_SPAN = 48.0                    # second moments more than 2**48 below a tensor's largest count as its floor


def write_parts(data: bytes, folder: Path, name: str) -> list[str]:
    """``data`` as ``name.00``, ``name.01``, ... (joined again by ``cat name.* > name``)."""
    parts = []
    for index, start in enumerate(range(0, max(len(data), 1), PART_BYTES)):
        part = f"{name}.{index:02d}"
        (folder / part).write_bytes(data[start:start + PART_BYTES])
        parts.append(part)
    return parts


def read_parts(folder: Path, parts: list[str], digests: dict[str, str]) -> bytes:
    """The joined parts, each checked against its SHA-256 from the manifest."""
    chunks = []
    for part in parts:
        data = (folder / part).read_bytes()
        if sha256(data) != digests[part]:
            raise ValueError(f"{folder / part}: contents do not match the manifest (copied incompletely?)")
        chunks.append(data)
    return b"".join(chunks)


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def encode_second_moment(v: torch.Tensor) -> dict:
    """One byte per element: 0 for zero, else 1..255 over [max log2 - LOG_SPAN, max log2]."""
    v = v.detach().float().cpu()
    positive = v > 0
    if not positive.any():
        return {"codes": torch.zeros(v.shape, dtype=torch.uint8), "lo": 0.0, "hi": 0.0}
    logs = torch.log2(v[positive])
    hi = float(logs.max())
    lo = max(float(logs.min()), hi - LOG_SPAN)
    scale = 254 / (hi - lo) if hi > lo else 0.0
    codes = torch.zeros(v.shape, dtype=torch.uint8)
    codes[positive] = (1 + torch.round((logs.clamp(min=lo) - lo) * scale)).to(torch.uint8)
    return {"codes": codes, "lo": lo, "hi": hi}


def decode_second_moment(encoded: dict) -> torch.Tensor:
    codes = encoded["codes"]
    lo, hi = encoded["lo"], encoded["hi"]
    values = torch.pow(2.0, lo + (codes.float() - 1) * ((hi - lo) / 254 if hi > lo else 0.0))
    return torch.where(codes > 0, values, torch.zeros(()))


def write_manifest(folder: Path, manifest: dict) -> dict:
    """The manifest, with the size and digest of every other file in ``folder``; returns it."""
    files = {p.name: {"bytes": p.stat().st_size, "sha256": sha256(p.read_bytes())}
             for p in sorted(folder.iterdir()) if p.is_file() and p.name != MANIFEST}
    manifest = {**manifest, "files": files}
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def read_manifest(folder: Path) -> dict:
    path = folder / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no resume state here (the files of an earlier call's output)")
    return json.loads(path.read_text())


def digests(manifest: dict) -> dict[str, str]:
    return {name: entry["sha256"] for name, entry in manifest["files"].items()}


def limit_problems(folder: Path) -> list[str]:
    """Why the files in ``folder`` would not all come back; empty when they would."""
    files = [p for p in folder.rglob("*") if p.is_file()]
    sizes = {p.relative_to(folder).as_posix(): p.stat().st_size for p in files}
    problems = [f"{name}: {size} bytes > {MAX_FILE_BYTES}" for name, size in sizes.items() if size > MAX_FILE_BYTES]
    if len(sizes) > MAX_FILES:
        problems.append(f"{len(sizes)} files > {MAX_FILES}")
    if sum(sizes.values()) > MAX_TOTAL_BYTES:
        problems.append(f"{sum(sizes.values())} bytes in all > {MAX_TOTAL_BYTES}")
    return problems
