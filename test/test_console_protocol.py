"""dptracker-console's pure parts: the page's commands, the frame messages, the access policy, and the
answer to a command that fails unexpectedly (with a stand-in for the ROS side)."""
import argparse
import asyncio
import json

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import Image

from dptracker_ros.console.main import access_token, console_url
from dptracker_ros.console.protocol import (
    CommandError,
    FrameInfo,
    InitCommand,
    StopCommand,
    decode_frame,
    encode_frame,
    finite_or_none,
    host_of,
    is_loopback,
    parse_command,
)
from dptracker_ros.console.server import QUEUED_EVENTS, UNSENT_ANSWERS, ConsoleServer, Viewer
from dptracker_ros.conversions import ImageConversionError
from dptracker_ros.errors import StartupError

SHOWN = {1_700_000_000_000_000_123: FrameInfo(640, 480, "cam")}
STAMP = {"sec": 1_700_000_000, "nanosec": 123}


def init(box, stamp=STAMP):
    return json.dumps({"type": "init", "stamp": stamp, "box": box})


def test_init_and_stop_commands():
    command = parse_command(init([10, 20.5, 100, 50]), SHOWN)
    assert command == InitCommand(1_700_000_000_000_000_123, SHOWN[1_700_000_000_000_000_123], (10.0, 20.5, 100.0, 50.0))
    assert parse_command(init([0, 0, 640, 480]), SHOWN).box == (0.0, 0.0, 640.0, 480.0)   # the whole image
    assert parse_command('{"type": "stop"}', SHOWN) == StopCommand()


@pytest.mark.parametrize("text, reason", [
    ("{not json", "malformed message (not JSON"),
    ("[1, 2]", 'expected an object with a "type"'),
    ('{"type": "fly"}', "unknown command type 'fly'"),
    ('{"type": "init", "box": [1, 2, 3, 4]}', 'init needs "stamp"'),
    (init([1, 2, 3, 4], {"sec": -1, "nanosec": 0}), "stamp.sec must be an integer"),
    (init([1, 2, 3, 4], {"sec": 1, "nanosec": 1e9}), "stamp.nanosec must be an integer"),
    (init([1, 2, 3, 4], {"sec": True, "nanosec": 0}), "stamp.sec must be an integer"),
    (init([1, 2, 3]), "four finite numbers"),
    (init([1, 2, "3", 4]), "four finite numbers"),
    ('{"type": "init", "stamp": {"sec": 1700000000, "nanosec": 123}, "box": [1, 2, NaN, 4]}', "four finite numbers"),
    (init([1, 2, 3, 4], {"sec": 5, "nanosec": 0}), "frame 5.000000000 was not shown by this console"),
    (init([10, 10, 0.5, 40]), "too small"),
    (init([600, 400, 100, 50]), "outside the 640x480 image"),
    (init([-1, 10, 50, 50]), "outside the 640x480 image"),
], ids=["not-json", "not-object", "unknown-type", "no-stamp", "negative-sec", "float-nanosec", "bool-sec",
        "three-numbers", "string", "nan", "unknown-frame", "tiny", "outside", "negative-x"])
def test_bad_commands_are_refused_with_the_reason(text, reason):
    with pytest.raises(CommandError) as refused:
        parse_command(text, SHOWN)
    assert reason in str(refused.value)


@pytest.mark.parametrize("text", [
    init([int("9" * 400), 1, 20, 20]),
    init([1, 2, 3, 4], {"sec": int("9" * 400), "nanosec": 0}),
    '{"type": "init", "stamp": {"sec": 1, "nanosec": 0}, "box": [1.%s, 1, 2, 3]}' % ("0" * 400),
    '{"type": "stop", "x": %s}' % ("9" * 5000),   # past Python's own limit for int()
], ids=["box", "stamp", "float", "past-int-limit"])
def test_long_numbers_are_refused_before_they_are_converted(text):
    with pytest.raises(CommandError, match="is longer than 32 characters"):
        parse_command(text, SHOWN)


@pytest.mark.parametrize("text", ["[" * 30000 + "]" * 30000, "[" * 30000, '{"a": ' * 9000 + "1" + "}" * 9000,
                                  '{"type": "stop", "x": [[[[[[[[1]]]]]]]]}'])
def test_deep_nesting_is_refused_before_it_is_parsed(text):
    with pytest.raises(CommandError, match="nested deeper than 8"):
        parse_command(text, SHOWN)


def test_refusals_quote_long_values_shortened():
    with pytest.raises(CommandError) as refused:
        parse_command(json.dumps({"type": "x" * 50_000}), SHOWN)
    assert "unknown command type" in str(refused.value) and len(str(refused.value)) < 200
    nested = init([[[[1]]], 2, 3, 4])
    with pytest.raises(CommandError, match="four finite numbers"):
        parse_command(nested, SHOWN)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8"])
def test_frame_message_carries_stamp_size_and_the_image(encoding):
    rng = np.random.default_rng(0)
    bgr = cv2.GaussianBlur(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), (9, 9), 3)
    image = np.ascontiguousarray({"bgr8": bgr, "rgb8": bgr[..., ::-1], "mono8": bgr[..., 0]}[encoding])
    msg = Image(height=48, width=64, encoding=encoding, step=image.strides[0], data=image.tobytes())
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 345, "cam"
    packet, info = encode_frame(msg, jpeg_quality=95)
    header, jpeg = decode_frame(packet)
    assert header == {"stamp": {"sec": 12, "nanosec": 345}, "width": 64, "height": 48, "frame_id": "cam"}
    assert info == FrameInfo(64, 48, "cam")
    decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    expected = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if encoding == "mono8" else bgr
    assert np.abs(decoded.astype(int) - expected).mean() < 4


def test_unsupported_image_is_a_conversion_error():
    msg = Image(height=2, width=2, encoding="32FC1", step=8, data=bytes(16))
    with pytest.raises(ImageConversionError, match="unsupported encoding"):
        encode_frame(msg, 80)


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("127.4.5.6", True), ("::1", True),
                                            ("localhost", True), ("0.0.0.0", False), ("[::1", False),
                                            ("::", False), ("192.168.1.5", False), ("example.com", False)])
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


@pytest.mark.parametrize("header, host", [("127.0.0.1", "127.0.0.1"), ("127.0.0.1:8642", "127.0.0.1"),
                                          ("[::1]", "::1"), ("[0:0::1]:80", "::1"), ("LocalHost:1", "localhost"),
                                          ("example.com", "example.com"), ("127.0.0.1:", "127.0.0.1")])
def test_host_of_a_host_header(header, host):
    assert host_of(header) == host


@pytest.mark.parametrize("header", ["[::1", "::1]", "::1", "[::1]]", "[[::1]", "[::1]x", "[::1]:x", "[]",
                                    "[127.0.0.1]", "[v1.x]", ":80", "", "127.0.0.1:80:80", "127.0.0.1:65536",
                                    "127.0.0.1:+80", "user@127.0.0.1", "127.0.0.1/x", "a b", "127.0.0.1:\u0668\u0660"])
def test_host_of_refuses_a_malformed_host_header(header):
    with pytest.raises(ValueError):
        host_of(header)


def test_token_policy():
    no_token = argparse.Namespace(no_token=True)
    with_token = argparse.Namespace(no_token=False)
    with pytest.raises(StartupError, match="refusing to serve 0.0.0.0 without a token"):
        access_token(no_token, "0.0.0.0", {})
    assert access_token(no_token, "127.0.0.1", {}) is None
    assert access_token(with_token, "0.0.0.0", {"DPTRACKER_CONSOLE_TOKEN": "set-by-me"}) == "set-by-me"
    first, second = access_token(with_token, "127.0.0.1", {}), access_token(with_token, "127.0.0.1", {})
    assert first != second and len(first) >= 32


def test_non_finite_numbers_become_null():
    assert [finite_or_none(v) for v in (1.5, float("nan"), float("inf"))] == [1.5, None, None]


def test_console_url():
    assert console_url("127.0.0.1", 8642, "a b/c") == "http://127.0.0.1:8642/?token=a%20b%2Fc"
    assert console_url("::1", 80, None) == "http://[::1]:80/"


class BrokenBridge:
    """The ROS side failing in a way no command should meet."""
    target = "/dptracker"

    def __init__(self):
        self.errors = []

    def get_logger(self):
        return self

    def error(self, message: str) -> None:
        self.errors.append(message)

    async def stop(self):
        raise RuntimeError("the executor\nis gone")


def test_a_command_failing_unexpectedly_is_answered_with_the_reason():
    server, bridge = ConsoleServer(None, True, 15.0, 80), BrokenBridge()
    server.attach(bridge)
    viewer = Viewer(7, socket=None)

    async def command():
        await server._command(viewer, '{"type": "stop"}')
        await asyncio.gather(*server._commands)
    asyncio.run(command())
    answer = json.loads(viewer._answers[-1][1])
    assert answer == {"type": "refused", "reason": "the console failed on this command: RuntimeError: the executor is gone"}
    assert bridge.errors == ["command of viewer 7 failed: RuntimeError: the executor is gone"]



class RecordingSocket:
    """A WebSocket stand-in that yields to the loop on each message and records them, with the most
    answers its viewer held unsent meanwhile."""

    def __init__(self, broken: bool = False):
        self.closed, self.broken = False, broken
        self.sent, self.most_unsent, self.viewer = [], 0, None

    async def send_str(self, text: str) -> None:
        await asyncio.sleep(0)
        if self.broken:
            raise ConnectionResetError("gone")
        self.most_unsent = max(self.most_unsent, len(self.viewer._answers))
        self.sent.append(text)


def test_a_viewer_gets_every_answer_in_order_and_loses_only_old_events():
    async def check():
        socket_ = RecordingSocket()
        socket_.viewer = viewer = Viewer(1, socket_)
        pump = asyncio.create_task(viewer.pump())
        for index in range(2 * QUEUED_EVENTS):     # more than it keeps: the oldest go
            viewer.send(f"event {index}")
        answers = [f"answer {index}" for index in range(5 * UNSENT_ANSWERS)]
        for text in answers:                       # as the reader sends them: it waits for room
            viewer.send(text, answer=True)
            await viewer.room()
        expected = [f"event {index}" for index in range(QUEUED_EVENTS, 2 * QUEUED_EVENTS)] + answers
        while len(socket_.sent) < len(expected):
            await asyncio.sleep(0)
        pump.cancel()
        assert socket_.sent == expected
        assert socket_.most_unsent <= UNSENT_ANSWERS

        broken = RecordingSocket(broken=True)
        broken.viewer = viewer = Viewer(2, broken)
        pump = asyncio.create_task(viewer.pump())
        for index in range(UNSENT_ANSWERS):
            viewer.send(f"answer {index}", answer=True)
        await asyncio.wait_for(viewer.room(), 1.0)   # the browser is gone: its reader goes on to find that
        await pump
    asyncio.run(asyncio.wait_for(check(), 30))
