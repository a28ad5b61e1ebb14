"""Recording of the node's messages to a rosbag2 bag (version 9, MCAP storage) with rosbags.

Crash safety: rosbags' MCAP writer keeps the open chunk in memory and writes
the index only on close, so a killed process would leave an unreadable file.
The recorder therefore splits the bag, as ``ros2 bag record --max-bag-duration``
does: each storage file ``<bag>/<bag>_<n>.mcap`` is a complete MCAP closed at
most ``split_seconds`` after its first message, and ``metadata.yaml`` is
rewritten atomically after every split, listing the closed files only. A crash
(kill -9, power loss after the OS flushed) loses at most the open file: the last
``split_seconds`` of messages. The open file is written in its own folder
``<bag>/<bag>_<n>/`` by a rosbags Writer and moved beside the others when
closed; a crash leaves that folder behind, which readers ignore.

Messages are serialised with ``rclpy.serialization.serialize_message`` and
passed once through rosbags' CDR codec: the same fields, with the alignment
padding zeroed, where rclpy leaves whatever its buffer held before (so the same
messages always give the same bag). Serialisation and file I/O run on the
recorder's own thread.
"""
from __future__ import annotations

import contextlib
import os
import queue
import shutil
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

INTERFACE_PACKAGE = "dptracker_interfaces"
INTERFACE_MESSAGES = ("Track", "TrackError")
_STOP = object()


class RecordingError(RuntimeError):
    """The bag cannot be written, with the reason."""


def interface_definition(package: str, relative_path: str) -> str:
    """Text of an installed interface file, e.g. ("dptracker_interfaces", "msg/Track.msg").

    Looks in the ament prefixes (a sourced colcon install) and then in this
    interpreter's prefix (the venv that ``make setup`` installs the interfaces into).
    """
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    for prefix in prefixes:
        path = Path(prefix, "share", package, relative_path)
        if path.is_file():
            return path.read_text()
    raise FileNotFoundError(f"{package}/{relative_path} not found under {prefixes}")


def dptracker_typestore():
    """The ROS 2 Jazzy type store plus dptracker_interfaces' messages, from their .msg text."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for name in INTERFACE_MESSAGES:
        text = interface_definition(INTERFACE_PACKAGE, f"msg/{name}.msg")
        typestore.register(get_types_from_msg(text, f"{INTERFACE_PACKAGE}/msg/{name}"))
    return typestore


@dataclass
class _Segment:
    name: str
    writer: Writer
    connections: dict
    first_message_at: float | None = None
    message_count: int = 0


@dataclass
class _Merged:
    """Bag-level metadata accumulated over the closed storage files."""

    infos: list[dict] = field(default_factory=list)

    def metadata(self) -> dict:
        first = self.infos[0]
        with_messages = [i for i in self.infos if i["message_count"]] or self.infos[:1]
        start = min(i["starting_time"]["nanoseconds_since_epoch"] for i in with_messages)
        end = max(i["starting_time"]["nanoseconds_since_epoch"] + i["duration"]["nanoseconds"]
                  for i in with_messages)
        counts: dict[str, int] = {}
        for info in self.infos:
            for topic in info["topics_with_message_count"]:
                name = topic["topic_metadata"]["name"]
                counts[name] = counts.get(name, 0) + topic["message_count"]
        topics = [{"topic_metadata": t["topic_metadata"], "message_count": counts[t["topic_metadata"]["name"]]}
                  for t in first["topics_with_message_count"]]
        merged = dict(first)
        merged.update(
            relative_file_paths=[f["path"] for i in self.infos for f in i["files"]],
            files=[f for i in self.infos for f in i["files"]],
            starting_time={"nanoseconds_since_epoch": start},
            duration={"nanoseconds": end - start if start <= end else 0},
            message_count=sum(i["message_count"] for i in self.infos),
            topics_with_message_count=topics,
        )
        return {"rosbag2_bagfile_information": merged}


class BagRecorder:
    """Writes serialised messages of fixed topics to a split MCAP rosbag2 bag on a background thread.

    ``topics`` maps topic names to ROS type names ("dptracker_interfaces/msg/Track").
    Construction raises RecordingError when the bag cannot be created; later write
    errors stop the recording and are kept in ``error``.
    """

    def __init__(self, path: str | os.PathLike, topics: dict[str, str], split_seconds: float = 1.0,
                 queue_size: int = 256, typestore=None):
        self.path = Path(path).expanduser().absolute()
        self.topics = dict(topics)
        self.split_seconds = split_seconds
        self.error: str | None = None
        self.messages_written = 0
        self.messages_dropped = 0
        self._dropped_lock = threading.Lock()   # record() runs on the executor and the worker thread
        self._typestore = typestore or dptracker_typestore()
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._merged = _Merged()
        try:
            self.path.mkdir(parents=True)
            self._segment = self._open_segment()
        except FileExistsError:
            raise RecordingError(f"bag {self.path} exists already; rosbag2 bags are never overwritten") from None
        except (OSError, RuntimeError) as error:
            raise RecordingError(f"cannot create bag {self.path}: {error}") from None
        self._thread = threading.Thread(target=self._run, name="bag-recorder", daemon=True)
        self._thread.start()

    def record(self, topic: str, msg, timestamp_ns: int) -> None:
        """Queue ``msg`` (not modified afterwards) for ``topic``; never blocks the caller."""
        if self.error is not None:
            return
        try:
            self._queue.put_nowait((topic, msg, timestamp_ns))
        except queue.Full:
            with self._dropped_lock:
                self.messages_dropped += 1

    def close(self) -> None:
        """Write what is queued, close the open storage file and the metadata. Idempotent."""
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join()

    # recorder thread ----------------------------------------------------------

    def _open_segment(self) -> _Segment:
        name = f"{self.path.name}_{len(self._merged.infos)}"
        writer = Writer(self.path / name, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        connections = {topic: writer.add_connection(topic, msgtype, typestore=self._typestore)
                       for topic, msgtype in self.topics.items()}
        return _Segment(name, writer, connections)

    def _close_segment(self, segment: _Segment) -> None:
        segment.writer.close()
        folder = self.path / segment.name
        (folder / f"{segment.name}.mcap").replace(self.path / f"{segment.name}.mcap")
        info = yaml.load((folder / "metadata.yaml").read_text(), Loader=yaml.CSafeLoader)
        shutil.rmtree(folder)
        self._merged.infos.append(info["rosbag2_bagfile_information"])
        temporary = self.path / "metadata.yaml.tmp"
        temporary.write_text(yaml.dump(self._merged.metadata(), Dumper=yaml.CSafeDumper, sort_keys=False))
        temporary.replace(self.path / "metadata.yaml")

    def _discard_segment(self, segment: _Segment) -> None:
        segment.writer.abort()
        shutil.rmtree(self.path / segment.name, ignore_errors=True)

    def _timeout(self) -> float | None:
        started = self._segment.first_message_at
        return None if started is None else max(0.0, started + self.split_seconds - time.monotonic())

    def _run(self) -> None:
        try:
            while True:
                try:
                    item = self._queue.get(timeout=self._timeout())
                except queue.Empty:
                    self._split()
                    continue
                if item is _STOP:
                    break
                self._write(*item)
                if self._timeout() == 0.0:
                    self._split()
            self._finish()
        except Exception as error:  # noqa: BLE001  disk full, folder removed...: stop recording, keep tracking
            self.error = f"recording to {self.path} failed: {type(error).__name__}: {error}"
            with contextlib.suppress(Exception):
                self._discard_segment(self._segment)

    def _write(self, topic: str, msg, timestamp_ns: int) -> None:
        segment = self._segment
        msgtype = self.topics[topic]
        raw = self._typestore.serialize_cdr(self._typestore.deserialize_cdr(serialize_message(msg), msgtype), msgtype)
        segment.writer.write(segment.connections[topic], timestamp_ns, raw)
        if segment.first_message_at is None:
            segment.first_message_at = time.monotonic()
        segment.message_count += 1
        self.messages_written += 1

    def _split(self) -> None:
        self._close_segment(self._segment)
        self._segment = self._open_segment()

    def _finish(self) -> None:
        # An empty open file is dropped, unless the bag would otherwise have none.
        if self._segment.message_count or not self._merged.infos:
            self._close_segment(self._segment)
        else:
            self._discard_segment(self._segment)
