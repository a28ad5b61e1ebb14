"""What the console and the page say to each other, as pure functions (testable without DDS or a browser).

Server to page: JSON text messages (events such as ``track`` or ``diagnostics``) and binary frame
messages: a 4-byte big-endian header length, a JSON header (stamp, size, frame_id), then a JPEG.
Page to server: JSON commands, ``{"type": "init", "stamp": {"sec", "nanosec"}, "box": [x, y, w, h]}``
(image pixels of the frame with that stamp) and ``{"type": "stop"}``.
"""
from __future__ import annotations

import ipaddress
import itertools
import json
import math
import re
import reprlib
import struct
from collections.abc import Mapping
from typing import NamedTuple

import cv2
from builtin_interfaces.msg import Time

from ..conversions import ImageConversionError, image_to_frame, stamp_to_ns

INT32_MAX = 2**31 - 1          # builtin_interfaces/Time.sec is int32, nanosec uint32 below 1e9
MIN_BOX_PX = 1.0
# A command nests two deep and its numbers are stamps and pixels; bounds far above that keep the
# parser's recursion and big-number arithmetic out of reach of a message.
MAX_NESTING = 8
MAX_NUMBER_CHARS = 32
# RFC 3986 host (IP-literal or reg-name; an IPv4 address is a reg-name) and port, ASCII only.
_HOST_HEADER = re.compile(r"(?:\[(?P<literal>[0-9A-Fa-f:.]+)\]|(?P<name>(?:[\w.~!$&'()*+,;=-]|%[0-9A-Fa-f]{2})+))"
                          r"(?::(?P<port>[0-9]*))?", re.ASCII)


class CommandError(ValueError):
    """A page command that is refused, with the reason the page shows."""


class FrameInfo(NamedTuple):
    """What the console remembers of a frame it showed: a drag on it is checked against this."""
    width: int
    height: int
    frame_id: str


class InitCommand(NamedTuple):
    stamp_ns: int
    frame: FrameInfo
    box: tuple[float, float, float, float]


class StopCommand(NamedTuple):
    pass


def stamp_dict(stamp) -> dict:
    return {"sec": stamp.sec, "nanosec": stamp.nanosec}


def finite_or_none(value: float) -> float | None:
    """JSON has no NaN or infinity (the page's JSON.parse would refuse the whole message): null instead."""
    return value if math.isfinite(value) else None


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and the name localhost; other names are not resolved (no DNS traffic)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def host_of(header: str) -> str:
    """The host of a Host header (``host[:port]``, RFC 9110 7.2), an IPv6 address without its brackets.

    ValueError unless it is exactly that: a bracketed host is an IPv6 address, a name has only RFC 3986's
    characters, a port is digits below 65536 (urllib's urlsplit would let ``[::1]]`` or ``a@b`` through)."""
    match = _HOST_HEADER.fullmatch(header)
    if match is None:
        raise ValueError(f"not host[:port]: {header!r}")
    if match["port"] and int(match["port"]) > 65535:
        raise ValueError(f"port {match['port']} is out of range")
    if match["literal"] is not None:
        return str(ipaddress.IPv6Address(match["literal"]))
    return match["name"].lower()


def encode_frame(msg, jpeg_quality: int) -> tuple[bytes, FrameInfo]:
    """A sensor_msgs/Image as the page's binary frame message; raises ImageConversionError."""
    frame = image_to_frame(msg)
    bgr = cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR) if frame.color == "rgb" else frame.image
    ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    if not ok:
        raise ImageConversionError(f"JPEG encoding of a {frame.image.shape} frame failed")
    info = FrameInfo(int(bgr.shape[1]), int(bgr.shape[0]), msg.header.frame_id)
    header = json.dumps({"stamp": stamp_dict(msg.header.stamp), "width": info.width, "height": info.height,
                         "frame_id": info.frame_id}).encode()
    return struct.pack(">I", len(header)) + header + jpeg.tobytes(), info


def decode_frame(packet: bytes) -> tuple[dict, bytes]:
    """The header and JPEG bytes of a binary frame message (what the page does, for tests and tools)."""
    (length,) = struct.unpack_from(">I", packet)
    return json.loads(packet[4:4 + length]), packet[4 + length:]


def _integer(value, name: str, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise CommandError(f"{name} must be an integer in [{low}, {high}], got {reprlib.repr(value)}")
    return value


def _nesting(text: str) -> int:
    """How deep the brackets of ``text`` nest; those inside strings count too (a command has none there)."""
    steps = (1 if char in "[{" else -1 for char in text if char in "[]{}")
    return max(itertools.accumulate(steps), default=0)


def _short(number: str) -> str:
    if len(number) > MAX_NUMBER_CHARS:
        raise CommandError(f"malformed message: number {number[:12]}... is longer than {MAX_NUMBER_CHARS} characters")
    return number


def _load(text: str):
    if _nesting(text) > MAX_NESTING:
        raise CommandError(f"malformed message: nested deeper than {MAX_NESTING}")
    try:
        return json.loads(text, parse_int=lambda number: int(_short(number)),
                          parse_float=lambda number: float(_short(number)))
    except CommandError:
        raise
    except ValueError as error:
        raise CommandError(f"malformed message (not JSON: {error})") from None


def parse_command(text: str, shown: Mapping[int, FrameInfo]) -> InitCommand | StopCommand:
    """The page's command ``text``, checked against the frames the console showed (stamp ns -> info)."""
    command = _load(text)
    if not isinstance(command, dict) or not isinstance(command.get("type"), str):
        raise CommandError('malformed message: expected an object with a "type"')
    if command["type"] == "stop":
        return StopCommand()
    if command["type"] != "init":
        raise CommandError(f"unknown command type {reprlib.repr(command['type'])} (known: init, stop)")
    stamp = command.get("stamp")
    if not isinstance(stamp, dict):
        raise CommandError('init needs "stamp": {"sec", "nanosec"} of the frame the box was drawn on')
    stamp_ns = stamp_to_ns(Time(sec=_integer(stamp.get("sec"), "stamp.sec", 0, INT32_MAX),
                                nanosec=_integer(stamp.get("nanosec"), "stamp.nanosec", 0, 999_999_999)))
    box = command.get("box")
    if (not isinstance(box, list) or len(box) != 4
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in box)):
        raise CommandError(f'init needs "box": [x, y, width, height], four finite numbers, got {reprlib.repr(box)}')
    frame = shown.get(stamp_ns)
    if frame is None:
        raise CommandError(f"frame {stamp['sec']}.{stamp['nanosec']:09d} was not shown by this console "
                           "(or is too old): draw the box on the live image")
    x, y, width, height = (float(v) for v in box)
    if width < MIN_BOX_PX or height < MIN_BOX_PX:
        raise CommandError(f"box {width:g}x{height:g} px is too small (at least {MIN_BOX_PX:g}x{MIN_BOX_PX:g} px)")
    if x < 0 or y < 0 or x + width > frame.width or y + height > frame.height:
        raise CommandError(f"box ({x:g}, {y:g}, {width:g}, {height:g}) is outside the "
                           f"{frame.width}x{frame.height} image")
    return InitCommand(stamp_ns, frame, (x, y, width, height))
