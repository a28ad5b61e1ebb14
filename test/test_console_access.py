"""dptracker-console's access rules, against the real server: the token on HTTP and WebSocket, the
loopback-only checks, bad WebSocket messages, and the refusal to serve a non-loopback address without
a token (which must come before anything is bound: no non-loopback address is ever bound here).

All requests go to 127.0.0.1 inside the private network namespace of `make test`.
"""
import asyncio
import json
import socket
import subprocess
import sys

import aiohttp
import pytest
from console_helpers import CONSOLE_EXECUTABLE, ConsoleProcess

from node_harness import RosPeer, moving_block_frame

pytestmark = pytest.mark.ros

TOKEN = "test-token-0123456789abcdef"


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    """The console alone (no tracker node), showing the test's /image topic."""
    log = tmp_path_factory.mktemp("console") / "console.log"
    with ConsoleProcess(log, "--port", "0", "--image-topic", "/image", token=TOKEN) as process:
        yield process, process.wait_url()


def base_of(url: str) -> str:
    return url.split("?")[0].rstrip("/")


async def http_status(url: str, headers=None) -> tuple[int, str]:
    async with aiohttp.ClientSession() as session, session.get(url, headers=headers) as response:
        return response.status, await response.text()


async def websocket_refusal(url: str, headers=None) -> int:
    async with aiohttp.ClientSession() as session:
        with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
            await session.ws_connect(url, headers=headers)
        return refused.value.status


def test_http_needs_the_token(console):
    process, url = console
    assert url == f"{base_of(url)}/?token={TOKEN}"
    base = base_of(url)

    async def check():
        for path in ("/", "/console.js", "/console.css"):
            for query in ("", "?token=", "?token=wrong-token", f"?token={TOKEN[:-1]}"):
                status, text = await http_status(f"{base}{path}{query}")
                assert status == 403 and "missing or wrong token" in text, (path, query)
            status, _ = await http_status(f"{base}{path}?token={TOKEN}")
            assert status == 200, path
        status, page = await http_status(url)
        assert f"console.js?token={TOKEN}" in page and "<canvas id=\"overlay\"" in page
        assert (await http_status(base + "/", {"Authorization": f"token {TOKEN}"}))[0] == 200
        assert (await http_status(base + "/", {"Authorization": "token wrong"}))[0] == 403
        # A loopback console answers only to loopback host names (DNS rebinding), even with the token.
        status, text = await http_status(url, {"Host": "attacker.example:80"})
        assert status == 403 and "loopback addresses only" in text
    asyncio.run(check())
    assert process.running()


def test_websocket_needs_the_token_and_the_page_origin(console):
    _process, url = console
    ws = base_of(url).replace("http://", "ws://") + "/ws"

    async def check():
        for query in ("", "?token=wrong-token"):
            assert await websocket_refusal(ws + query) == 403
        assert await websocket_refusal(f"{ws}?token={TOKEN}", {"Origin": "http://attacker.example"}) == 403
        async with aiohttp.ClientSession() as session, \
                session.ws_connect(f"{ws}?token={TOKEN}", headers={"Origin": base_of(url)}) as socket_:
            hello = await socket_.receive_json(timeout=10)
            assert hello["type"] == "hello" and "last command wins" in hello["policy"]
    asyncio.run(check())


def test_bad_websocket_messages_are_refused_with_reasons(console):
    process, url = console
    ws = base_of(url).replace("http://", "ws://") + f"/ws?token={TOKEN}"
    peer = RosPeer("dptracker_console_access_peer")

    async def next_of(socket_, kind):
        while True:
            message = await socket_.receive(timeout=10)
            if message.type == aiohttp.WSMsgType.BINARY:
                if kind == "frame":
                    return message.data
            elif json.loads(message.data)["type"] == kind:
                return json.loads(message.data)

    async def check():
        async with aiohttp.ClientSession() as session, session.ws_connect(ws) as socket_:
            await next_of(socket_, "hello")
            frame = None
            for _ in range(100):   # until the console has discovered the publisher and shows a frame
                msg = peer.image_message(moving_block_frame(0))
                peer.image_publisher.publish(msg)
                try:
                    frame = await asyncio.wait_for(next_of(socket_, "frame"), 0.3)
                    break
                except TimeoutError:
                    continue
            assert frame is not None, "no frame reached the WebSocket"
            header_length = int.from_bytes(frame[:4], "big")
            stamp = json.loads(frame[4:4 + header_length])["stamp"]
            cases = [
                ("{not json", "malformed message"),
                (f'{{"type": "init", "stamp": {json.dumps(stamp)}, "box": [600, 400, 100, 100]}}',
                 "outside the 640x480 image"),
                ('{"type": "init", "stamp": {"sec": 1, "nanosec": 0}, "box": [1, 1, 20, 20]}', "was not shown"),
                ('{"type": "jump"}', "unknown command type"),
            ]
            for text, reason in cases:
                await socket_.send_str(text)
                refused = await next_of(socket_, "refused")
                assert reason in refused["reason"], (text, refused)
            await socket_.send_bytes(b"\x00\x01")
            assert "binary messages are not accepted" in (await next_of(socket_, "refused"))["reason"]
            # A valid command with no tracker node: a clear failure, not a hang.
            await socket_.send_str(json.dumps({"type": "init", "stamp": stamp, "box": [280, 200, 60, 60]}))
            result = await next_of(socket_, "result")
            assert not result["ok"] and "/dptracker/initialize is not available" in result["message"]
    try:
        asyncio.run(check())
    finally:
        peer.close()
    assert process.running()


@pytest.mark.slow   # three console starts: about 6 s
def test_non_loopback_bind_without_token_refuses_to_start(tmp_path):
    for host in ("0.0.0.0", "::", "192.0.2.1"):
        result = subprocess.run([str(CONSOLE_EXECUTABLE), "--host", host, "--no-token"], capture_output=True, check=False,
                                text=True, timeout=60)
        assert result.returncode == 2, result
        assert f"refusing to serve {host} without a token" in result.stderr
        assert "open http" not in result.stdout + result.stderr


def test_loopback_may_turn_the_token_off(tmp_path):
    with ConsoleProcess(tmp_path / "console.log", "--port", "0", "--no-token") as process:
        url = process.wait_url()
        assert "token" not in url
        assert asyncio.run(http_status(url))[0] == 200
        assert process.stop() == 0     # SIGINT: a clean exit


def test_console_serves_on_a_socket_bound_by_hold_port(repo_root, tmp_path):
    """make demo CONSOLE=1: tools/hold_port.py binds, the console serves on the inherited socket."""
    with socket.socket() as probe:       # a free loopback port
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    hold_port = [sys.executable, str(repo_root / "tools" / "hold_port.py"), f"127.0.0.1:{port}", "3", "--"]
    with ConsoleProcess(tmp_path / "console.log", "--listen-fd", "3", token=TOKEN, prefix=hold_port) as process:
        url = process.wait_url()
        assert url == f"http://127.0.0.1:{port}/?token={TOKEN}"
        assert asyncio.run(http_status(url))[0] == 200
        process.stop()
