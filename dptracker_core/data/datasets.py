"""Readers for the training sets of DPTracker, each in its published on-disk layout.

Every reader is a ``TrackingDataset``: a list of sequences, each a run of frames with one
box (x, y, w, h, 0-based pixels) and a visibility flag per frame. Detection sets (COCO,
ExDark, BDD100K) become one-frame "sequences", one per object (``is_video`` False), so
template and search come from the same image as in OSTrack; ``SyntheticNightDataset``
renders night sequences on the fly. Roots always come from the
caller (config file or command line); a missing or malformed root raises ``DatasetError``
naming the offending path.
"""
from __future__ import annotations

import configparser
import json
from abc import ABC, abstractmethod
from collections import OrderedDict, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..box_files import BoxFileError, read_boxes
from ..geometry import xyxy_to_xywh
from ..images import read_rgb as read_image
from ..synthetic import NightSequence, NightSequenceConfig


class DatasetError(Exception):
    """A dataset root, list or annotation file is missing or malformed."""


@dataclass(frozen=True)
class SequenceInfo:
    boxes: np.ndarray     # (N, 4) float32 x, y, w, h
    visible: np.ndarray   # (N,) bool: target present, unoccluded enough, box valid


def read_rgb(path: Path) -> np.ndarray:
    try:
        return read_image(path)
    except OSError as error:
        raise DatasetError(str(error)) from None


def _existing_dir(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise DatasetError(f"{what}: no directory {path}")
    return path


def _existing_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise DatasetError(f"{what}: no file {path}")
    return path


def _read_boxes(path: Path, what: str) -> np.ndarray:
    try:
        return read_boxes(_existing_file(path, what)).astype(np.float32)
    except BoxFileError as error:
        raise DatasetError(f"{what}: malformed boxes: {error}") from error


def _read_flags(path: Path, what: str, count: int) -> np.ndarray:
    """Integer flags, one per line or comma-separated on one line."""
    text = _existing_file(path, what).read_text().replace(",", " ").split()
    try:
        flags = np.array([int(float(v)) for v in text], np.int64)
    except ValueError as error:
        raise DatasetError(f"{what}: malformed flags in {path}: {error}") from error
    if len(flags) != count:
        raise DatasetError(f"{what}: {path} has {len(flags)} flags for {count} boxes")
    return flags


def _valid(boxes: np.ndarray) -> np.ndarray:
    return (boxes[:, 2] > 0) & (boxes[:, 3] > 0)


def _names_from_file(path: Path, what: str) -> list[str]:
    return [line.strip() for line in _existing_file(path, what).read_text().splitlines() if line.strip()]


class _Cache:
    """A bounded least-recently-used cache owned by one dataset object: unlike ``lru_cache`` on a
    method it is per instance (no instance is kept alive by its class) and pickles with it."""

    def __init__(self, maxsize: int):
        self.maxsize = maxsize
        self._items: OrderedDict = OrderedDict()

    def get(self, key, make):
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        value = self._items[key] = make(key)
        if len(self._items) > self.maxsize:
            self._items.popitem(last=False)
        return value


class TrackingDataset(ABC):
    """Common interface of the training sets."""

    name: str
    is_video: bool = True

    @abstractmethod
    def sequence_names(self) -> list[str]:
        ...

    @abstractmethod
    def sequence_info(self, seq_id: int) -> SequenceInfo:
        ...

    @abstractmethod
    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        """Frame `frame_id` (0-based) of sequence `seq_id`, (H, W, 3) uint8 RGB."""

    def __len__(self) -> int:
        return len(self.sequence_names())

    def get_frames(self, seq_id: int, frame_ids: Sequence[int]) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        """Frames, their boxes (K, 4) and visibility (K,)."""
        info = self.sequence_info(seq_id)
        ids = np.asarray(frame_ids, np.int64)
        return [self.load_frame(seq_id, int(i)) for i in ids], info.boxes[ids], info.visible[ids]


# --------------------------------------------------------------------------- videos

class _AnnotatedVideos(TrackingDataset):
    """Video readers with one annotation file set per sequence, parsed once per reader object."""

    def __init__(self, names: list[str]):
        self._names = names
        self._infos = _Cache(maxsize=4096)

    def sequence_names(self) -> list[str]:
        return self._names

    def sequence_info(self, seq_id: int) -> SequenceInfo:
        return self._infos.get(seq_id, self._read_info)

    @abstractmethod
    def _read_info(self, seq_id: int) -> SequenceInfo:
        """Parse sequence ``seq_id``'s annotation files."""


class Got10k(_AnnotatedVideos):
    """GOT-10k train split: root/list.txt, root/GOT-10k_Train_000001/{00000001.jpg, groundtruth.txt,
    absence.label, cover.label, meta_info.ini}. Visible: present and cover > 0 (as OSTrack)."""

    name = "got10k"

    def __init__(self, root: str | Path, split_file: str | Path | None = None):
        self.root = _existing_dir(Path(root), "GOT-10k")
        names = _names_from_file(Path(split_file) if split_file else self.root / "list.txt", "GOT-10k")
        for sequence in names:
            _existing_dir(self.root / sequence, "GOT-10k sequence")
        super().__init__(names)

    def _read_info(self, seq_id: int) -> SequenceInfo:
        path = self.root / self._names[seq_id]
        boxes = _read_boxes(path / "groundtruth.txt", "GOT-10k")
        absent = _read_flags(path / "absence.label", "GOT-10k", len(boxes))
        cover = _read_flags(path / "cover.label", "GOT-10k", len(boxes))
        return SequenceInfo(boxes, (absent == 0) & (cover > 0) & _valid(boxes))

    def visible_ratio(self, seq_id: int) -> np.ndarray:
        """cover.label in [0, 8] as a fraction of the target that is visible."""
        path = self.root / self._names[seq_id]
        return _read_flags(path / "cover.label", "GOT-10k", len(self.sequence_info(seq_id).boxes)) / 8.0

    def object_class(self, seq_id: int) -> str | None:
        meta = configparser.ConfigParser(interpolation=None)
        meta.read(self.root / self._names[seq_id] / "meta_info.ini")
        return next((s.get("object_class") for s in meta.values() if "object_class" in s), None)

    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        return read_rgb(self.root / self._names[seq_id] / f"{frame_id + 1:08d}.jpg")


class LaSOT(_AnnotatedVideos):
    """LaSOT: root/<class>/<class>-<n>/{img/00000001.jpg, groundtruth.txt, full_occlusion.txt,
    out_of_view.txt}. Visible: neither fully occluded nor out of view."""

    name = "lasot"

    def __init__(self, root: str | Path, split_file: str | Path | None = None):
        self.root = _existing_dir(Path(root), "LaSOT")
        if split_file:
            names = _names_from_file(Path(split_file), "LaSOT split")
        else:
            names = sorted(p.name for c in self.root.iterdir() if c.is_dir()
                           for p in c.iterdir() if p.is_dir() and p.name.startswith(c.name + "-"))
        if not names:
            raise DatasetError(f"LaSOT: no <class>/<class>-<n> sequences under {self.root}")
        for sequence in names:
            _existing_dir(self._path(sequence), "LaSOT sequence")
        super().__init__(names)

    def _path(self, sequence: str) -> Path:
        return self.root / sequence.rsplit("-", 1)[0] / sequence

    def _read_info(self, seq_id: int) -> SequenceInfo:
        path = self._path(self._names[seq_id])
        boxes = _read_boxes(path / "groundtruth.txt", "LaSOT")
        occluded = _read_flags(path / "full_occlusion.txt", "LaSOT", len(boxes))
        out_of_view = _read_flags(path / "out_of_view.txt", "LaSOT", len(boxes))
        return SequenceInfo(boxes, (occluded == 0) & (out_of_view == 0) & _valid(boxes))

    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        return read_rgb(self._path(self._names[seq_id]) / "img" / f"{frame_id + 1:08d}.jpg")


class TrackingNet(_AnnotatedVideos):
    """TrackingNet: root/TRAIN_<k>/anno/<video>.txt and root/TRAIN_<k>/frames/<video>/<i>.jpg (i from 0)."""

    name = "trackingnet"

    def __init__(self, root: str | Path, chunks: Iterable[int] | None = None):
        self.root = _existing_dir(Path(root), "TrackingNet")
        chunk_dirs = ([_existing_dir(self.root / f"TRAIN_{k}", "TrackingNet chunk") for k in chunks]
                      if chunks is not None else sorted(self.root.glob("TRAIN_*")))
        if not chunk_dirs:
            raise DatasetError(f"TrackingNet: no TRAIN_<k> chunk under {self.root}")
        super().__init__([f"{chunk.name}/{anno.stem}" for chunk in chunk_dirs
                          for anno in sorted(_existing_dir(chunk / "anno", "TrackingNet").glob("*.txt"))])

    def _read_info(self, seq_id: int) -> SequenceInfo:
        chunk, video = self._names[seq_id].split("/")
        boxes = _read_boxes(self.root / chunk / "anno" / f"{video}.txt", "TrackingNet")
        return SequenceInfo(boxes, _valid(boxes))

    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        chunk, video = self._names[seq_id].split("/")
        return read_rgb(self.root / chunk / "frames" / video / f"{frame_id}.jpg")


class Shift(TrackingDataset):
    """SHIFT (discrete shifts), night frames: tracks of root/discrete/<framerate>/<split>/<view>/det_2d.json
    (Scalabel: frames with name, videoName, frameIndex, attributes.timeofday_coarse, labels with id and
    box2d x1, y1, x2, y2), images in .../<view>/img/<videoName>/<name>. One sequence per (video, track)."""

    name = "shift"

    def __init__(self, root: str | Path, split: str = "train", view: str = "front", framerate: str = "images",
                 timeofday: str = "night", min_box_size: float = 8.0):
        self.root = _existing_dir(Path(root), "SHIFT")
        base = _existing_dir(self.root / "discrete" / framerate / split / view, "SHIFT")
        self._images = base / "img"
        frames = _load_json(_existing_file(base / "det_2d.json", "SHIFT"), "SHIFT")
        frames = frames["frames"] if isinstance(frames, dict) else frames
        tracks: dict[tuple[str, str], list[tuple[int, str, list[float]]]] = defaultdict(list)
        try:
            for frame in frames:
                if frame.get("attributes", {}).get("timeofday_coarse") != timeofday:
                    continue
                for label in frame.get("labels") or []:
                    box = _xyxy_to_xywh(label.get("box2d"))
                    if box is not None and min(box[2:]) >= min_box_size:
                        tracks[(frame["videoName"], str(label["id"]))].append(
                            (int(frame["frameIndex"]), frame["name"], box))
        except (KeyError, TypeError, ValueError) as error:
            raise DatasetError(f"SHIFT: malformed frame in {base / 'det_2d.json'}: {error!r}") from error
        self._tracks = [(video, sorted(entries)) for (video, _), entries in sorted(tracks.items())]
        self._names = [f"{video}/{track}" for video, track in sorted(tracks)]

    def sequence_names(self) -> list[str]:
        return self._names

    def sequence_info(self, seq_id: int) -> SequenceInfo:
        boxes = np.array([box for _, _, box in self._tracks[seq_id][1]], np.float32)
        return SequenceInfo(boxes, _valid(boxes))

    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        video, entries = self._tracks[seq_id]
        return read_rgb(self._images / video / entries[frame_id][1])


# --------------------------------------------------------------------------- still images

def _load_json(path: Path, what: str):
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DatasetError(f"{what}: {path} is not valid JSON: {error}") from error


def _xyxy_to_xywh(box2d: dict | None) -> list[float] | None:
    if not box2d:
        return None
    return xyxy_to_xywh([float(box2d[k]) for k in ("x1", "y1", "x2", "y2")])[0].tolist()


class ImageObjects(TrackingDataset):
    """Still images with object boxes: every object is a one-frame sequence."""

    is_video = False

    def __init__(self, objects: list[tuple[Path, list[float]]], min_box_size: float):
        self._objects = [(path, box) for path, box in objects if min(box[2:]) >= min_box_size]

    def sequence_names(self) -> list[str]:
        return [f"{path.name}#{k}" for k, (path, _) in enumerate(self._objects)]

    def __len__(self) -> int:
        return len(self._objects)

    def sequence_info(self, seq_id: int) -> SequenceInfo:
        boxes = np.array([self._objects[seq_id][1]], np.float32)
        return SequenceInfo(boxes, _valid(boxes))

    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        if frame_id != 0:
            raise IndexError(f"{self.name} object {seq_id} is a single image; frame {frame_id} requested")
        return read_rgb(self._objects[seq_id][0])


class Coco(ImageObjects):
    """COCO 2017: root/annotations/instances_<split>.json and root/<split>/<file_name>; crowd boxes skipped."""

    name = "coco"

    def __init__(self, root: str | Path, split: str = "train2017", min_box_size: float = 8.0):
        root = _existing_dir(Path(root), "COCO")
        annotation_file = _existing_file(root / "annotations" / f"instances_{split}.json", "COCO")
        images = _existing_dir(root / split, "COCO")
        data = _load_json(annotation_file, "COCO")
        try:
            files = {image["id"]: images / image["file_name"] for image in data["images"]}
            objects = [(files[a["image_id"]], [float(v) for v in a["bbox"]])
                       for a in data["annotations"] if not a.get("iscrowd", 0)]
        except (KeyError, TypeError, ValueError) as error:
            raise DatasetError(f"COCO: malformed {annotation_file}: {error!r}") from error
        super().__init__(objects, min_box_size)


class ExDark(ImageObjects):
    """ExDark: root/ExDark/<class>/<image> and root/ExDark_Annno/<class>/<image>.txt in Piotr's bbGt
    format ('% bbGt version=3' then 'label left top width height ...' per object)."""

    name = "exdark"
    IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp"})

    def __init__(self, root: str | Path, images_dir: str = "ExDark", annotations_dir: str = "ExDark_Annno",
                 min_box_size: float = 8.0):
        root = _existing_dir(Path(root), "ExDark")
        images = _existing_dir(root / images_dir, "ExDark")
        annotations = _existing_dir(root / annotations_dir, "ExDark")
        objects = []
        for image in sorted(p for p in images.glob("*/*") if p.suffix.lower() in self.IMAGE_SUFFIXES):
            annotation = annotations / image.parent.name / f"{image.name}.txt"
            if annotation.is_file():
                objects += [(image, box) for box in self._parse_bbgt(annotation)]
        if not objects:
            raise DatasetError(f"ExDark: no annotated images in {images} with bbGt files in {annotations}")
        super().__init__(objects, min_box_size)

    @staticmethod
    def _parse_bbgt(path: Path) -> list[list[float]]:
        boxes = []
        for line in path.read_text(errors="replace").splitlines():
            fields = line.split()
            if not fields or fields[0].startswith("%"):
                continue
            try:
                boxes.append([float(v) for v in fields[1:5]])
            except ValueError as error:
                raise DatasetError(f"ExDark: malformed bbGt line {line!r} in {path}") from error
            if len(boxes[-1]) != 4:
                raise DatasetError(f"ExDark: malformed bbGt line {line!r} in {path}")
        return boxes


class Bdd100k(ImageObjects):
    """BDD100K detection, night frames: root/<labels> (a list of frames with name,
    attributes.timeofday and labels with box2d x1, y1, x2, y2), images in root/<images>/<name>."""

    name = "bdd100k"

    def __init__(self, root: str | Path, labels: str = "labels/det_20/det_train.json",
                 images: str = "images/100k/train", timeofday: str = "night", min_box_size: float = 8.0):
        root = _existing_dir(Path(root), "BDD100K")
        label_file = _existing_file(root / labels, "BDD100K")
        image_dir = _existing_dir(root / images, "BDD100K")
        frames = _load_json(label_file, "BDD100K")
        try:
            objects = [(image_dir / frame["name"], box) for frame in frames
                       if frame.get("attributes", {}).get("timeofday") == timeofday
                       for label in frame.get("labels") or []
                       if (box := _xyxy_to_xywh(label.get("box2d"))) is not None]
        except (KeyError, TypeError, ValueError) as error:
            raise DatasetError(f"BDD100K: malformed {label_file}: {error!r}") from error
        super().__init__(objects, min_box_size)


# --------------------------------------------------------------------------- synthetic

class SyntheticNightDataset(TrackingDataset):
    """Synthetic night sequences made on the fly: sequence k has seed `seed + k` and one of
    `num_worlds` cities (each built once per process and cached)."""

    name = "synthetic"

    def __init__(self, num_sequences: int = 1000, seed: int = 0, num_worlds: int = 4,
                 sequence: NightSequenceConfig | None = None, min_visible_fraction: float = 0.5):
        if num_sequences < 1 or num_worlds < 1:
            raise DatasetError(f"synthetic: num_sequences ({num_sequences}) and num_worlds ({num_worlds}) must be >= 1")
        self.num_sequences = num_sequences
        self.seed = seed
        self.num_worlds = num_worlds
        self.template = sequence or NightSequenceConfig()
        self.min_visible_fraction = min_visible_fraction
        self._sequences = _Cache(maxsize=16)

    def sequence_names(self) -> list[str]:
        return [replace(self.template, seed=self.seed + k, name=None).sequence_name for k in range(self.num_sequences)]

    def __len__(self) -> int:
        return self.num_sequences

    def sequence(self, seq_id: int) -> NightSequence:
        return self._sequences.get(seq_id, self._make_sequence)

    def _make_sequence(self, seq_id: int) -> NightSequence:
        if not 0 <= seq_id < self.num_sequences:
            raise IndexError(f"synthetic sequence {seq_id} outside 0..{self.num_sequences - 1}")
        return NightSequence(replace(self.template, seed=self.seed + seq_id,
                                     world_seed=self.seed + seq_id % self.num_worlds, name=None))

    def sequence_info(self, seq_id: int) -> SequenceInfo:
        sequence = self.sequence(seq_id)
        return SequenceInfo(sequence.boxes.astype(np.float32), sequence.visible >= self.min_visible_fraction)

    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        return self.sequence(seq_id).frame(frame_id)
