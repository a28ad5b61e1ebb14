"""dptracker-console against hostile or broken input, over real HTTP and WebSocket connections: every
WebSocket message is answered (or the socket closed with a reason), a fast burst too, in order;
malformed Host headers are a 400, every response carries the security headers and no version banner,
and with the tracker node killed Stop and initialize fail at once, saying which service is not
available. At its start the console prints its URL once the node answers (or says that it does not),
and a Stop sent right away reaches the node. The console's output never shows a traceback.

All requests go to 127.0.0.1 inside the private network namespace of `make test`.
"""
import asyncio
import json
import signal
import socket
import sys
import time

import aiohttp
import pytest
from console_helpers import ConsoleProcess

from node_harness import NodeProcess, RosPeer, moving_block_frame

pytestmark = pytest.mark.ros

TOKEN = "test-token-hardening-0123456789"
ANSWER_TIMEOUT_S = 5.0
DEAD_NODE_ANSWER_S = 2.0


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    """The console alone (no tracker node); its output is checked for tracebacks after all tests."""
    log = tmp_path_factory.mktemp("console") / "console.log"
    with ConsoleProcess(log, "--port", "0", "--image-topic", "/image", token=TOKEN) as process:
        url = process.wait_url()
        yield process, url.split("?")[0].rstrip("/")
        assert process.running()
        assert_no_traceback(process)


def assert_no_traceback(process: ConsoleProcess) -> None:
    output = process.output()
    assert "Traceback" not in output and "Task exception was never retrieved" not in output, output


def port_of(base: str) -> int:
    return int(base.rsplit(":", 1)[1])


def raw_request(port: int, head: str) -> tuple[int, dict[str, str], str]:
    """Status, headers (lower-case names) and body of the answer to the request ``head``, sent as is."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as connection:
        connection.sendall(head.encode("latin-1"))
        data = b""
        while chunk := connection.recv(65536):
            data += chunk
    header_block, _, body = data.partition(b"\r\n\r\n")
    status_line, *lines = header_block.decode("latin-1").split("\r\n")
    headers = {name.strip().lower(): value.strip() for name, _, value in (line.partition(":") for line in lines)}
    return int(status_line.split()[1]), headers, body.decode(errors="replace")


def get(port: int, path: str, host: str = "127.0.0.1") -> tuple[int, dict[str, str], str]:
    return raw_request(port, f"GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n")


def assert_security_headers(headers: dict[str, str], what) -> None:
    assert headers.get("x-content-type-options") == "nosniff", (what, headers)
    assert headers.get("x-frame-options") == "DENY", (what, headers)
    assert headers.get("referrer-policy") == "no-referrer", (what, headers)
    policy = [directive.strip() for directive in headers.get("content-security-policy", "").split(";")]
    for directive in ("default-src 'none'", "script-src 'self'", "style-src 'self'", "connect-src 'self'",
                      "frame-ancestors 'none'"):
        assert directive in policy, (what, headers)
    assert_neutral_server(headers, what)


def assert_neutral_server(headers: dict[str, str], what) -> None:
    server = headers.get("server", "")
    assert "aiohttp" not in server.lower() and "python" not in server.lower(), (what, headers)
    assert not any(char.isdigit() for char in server), (what, headers)


async def next_of(socket_, kind: str, timeout: float = ANSWER_TIMEOUT_S):
    """The next JSON message of type ``kind`` (or the next frame, for "frame"); fails on a close."""
    deadline = time.monotonic() + timeout
    while True:
        message = await socket_.receive(timeout=max(0.01, deadline - time.monotonic()))
        if message.type == aiohttp.WSMsgType.BINARY:
            if kind == "frame":
                return message.data
        elif message.type == aiohttp.WSMsgType.TEXT:
            if json.loads(message.data)["type"] == kind:
                return json.loads(message.data)
        else:
            pytest.fail(f"the socket closed ({message.type}, code {socket_.close_code}) waiting for {kind}")


def huge_number_commands() -> list[str]:
    digits = "9" * 400
    return [
        f'{{"type": "init", "stamp": {{"sec": 1, "nanosec": 0}}, "box": [{digits}, 1, 20, 20]}}',
        f'{{"type": "init", "stamp": {{"sec": {digits}, "nanosec": 0}}, "box": [1, 1, 20, 20]}}',
        f'{{"type": "init", "stamp": {{"sec": 1, "nanosec": 0}}, "box": [1.{digits}, 1, 20, 20]}}',
        f'{{"type": "init", "stamp": {{"sec": 1, "nanosec": 0}}, "box": [1e{digits}, 1, 20, 20]}}',
        f'{{"type": "stop", "x": -{"9" * 5000}}}',
    ]


def deep_commands() -> list[str]:
    return ["[" * 30000 + "]" * 30000, "[" * 30000, '{"type": "stop", "x": ' + '{"a": ' * 9000 + "1" + "}" * 9001]


def test_every_websocket_message_is_answered(console):
    """Numbers too long to convert and nesting too deep to parse are refused with a reason; the socket
    stays usable."""
    process, base = console
    ws = base.replace("http://", "ws://") + f"/ws?token={TOKEN}"

    async def check():
        async with aiohttp.ClientSession() as session, session.ws_connect(ws) as socket_:
            await next_of(socket_, "hello")
            for text in huge_number_commands():
                await socket_.send_str(text)
                assert "is longer than" in (await next_of(socket_, "refused"))["reason"], text[:80]
            for text in deep_commands():
                assert len(text) < 64 * 1024
                await socket_.send_str(text)
                assert "nested deeper than" in (await next_of(socket_, "refused"))["reason"], text[:80]
            # Still answering: a Stop with no tracker node is a clear failure.
            await socket_.send_str('{"type": "stop"}')
            result = await next_of(socket_, "result")
            assert not result["ok"] and "/dptracker/stop is not available" in result["message"]
    asyncio.run(check())
    assert process.running()
    assert_no_traceback(process)


def test_a_fast_burst_of_bad_messages_is_answered_in_order(console):
    """3000 bad messages as fast as the socket takes them, read meanwhile: 3000 refusals, in order."""
    _process, base = console
    ws = base.replace("http://", "ws://") + f"/ws?token={TOKEN}"
    count = 3000

    async def send_all(socket_):
        for index in range(count):
            await socket_.send_str(json.dumps({"type": f"bogus-{index}"}))

    async def refusals(socket_) -> list[str]:
        reasons = []
        while len(reasons) < count:
            reasons.append((await next_of(socket_, "refused"))["reason"])
        return reasons

    async def check():
        async with aiohttp.ClientSession() as session, session.ws_connect(ws) as socket_:
            await next_of(socket_, "hello")
            _, reasons = await asyncio.wait_for(asyncio.gather(send_all(socket_), refusals(socket_)), 60)
            assert reasons == [f"unknown command type 'bogus-{index}' (known: init, stop)" for index in range(count)]
            await socket_.send_str('{"type": "stop"}')
            assert not (await next_of(socket_, "result"))["ok"]
    asyncio.run(check())


def test_oversized_message_closes_the_socket_with_a_reason(console):
    process, base = console
    ws = base.replace("http://", "ws://") + f"/ws?token={TOKEN}"

    async def check():
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(ws) as socket_:
                await next_of(socket_, "hello")
                await socket_.send_str('{"type": "stop", "pad": "' + "x" * 100_000 + '"}')
                while (message := await socket_.receive(timeout=ANSWER_TIMEOUT_S)).type not in (
                        aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.CLOSING):
                    assert message.type in (aiohttp.WSMsgType.TEXT, aiohttp.WSMsgType.BINARY), message
                assert socket_.close_code == aiohttp.WSCloseCode.MESSAGE_TOO_BIG
            async with session.ws_connect(ws) as socket_:   # the console goes on serving
                await next_of(socket_, "hello")
    asyncio.run(check())
    assert process.running()


@pytest.mark.parametrize("host", ["evil.example:127.0.0.1", "127.0.0.1:99999", "127.0.0.1:80:80", "[::1]:x", "[::1]]",
                                  "127.0.0.1:port", "[::1", "::1]", "::1", "[::1]x", "[::1]:80:80", "[]", ":80",
                                  "[127.0.0.1]", "[v1.x]", "user@127.0.0.1", "127.0.0.1:+80", "127.0.0.1:-1", ""])
def test_malformed_host_header_is_a_400(console, host):
    process, base = console
    status, headers, body = get(port_of(base), f"/?token={TOKEN}", host)
    assert status == 400 and "malformed Host header" in body, (status, body)
    assert_security_headers(headers, host)
    assert process.running()


def test_well_formed_loopback_hosts_are_served(console):
    _process, base = console
    port = port_of(base)
    for host in ("127.0.0.1", f"127.0.0.1:{port}", f"localhost:{port}", "[::1]", f"[::1]:{port}", "[0:0::1]"):
        status, _headers, body = get(port, f"/?token={TOKEN}", host)
        assert status == 200, (host, status, body)


def test_security_headers_on_every_response(console):
    _process, base = console
    port = port_of(base)
    answers = {
        "page": get(port, f"/?token={TOKEN}"),
        "script": get(port, f"/console.js?token={TOKEN}"),
        "style": get(port, f"/console.css?token={TOKEN}"),
        "no token": get(port, "/"),
        "foreign host": get(port, f"/?token={TOKEN}", "attacker.example"),
        "not found": get(port, f"/nothing?token={TOKEN}"),
        "method": raw_request(port, f"POST /?token={TOKEN} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 0\r\n"
                                    "Connection: close\r\n\r\n"),
        "websocket origin": raw_request(port, f"GET /ws?token={TOKEN} HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                                              "Origin: http://attacker.example\r\nConnection: close\r\n\r\n"),
    }
    expected = {"page": 200, "script": 200, "style": 200, "no token": 403, "foreign host": 403, "not found": 404,
                "method": 405, "websocket origin": 403}
    for what, (status, headers, _body) in answers.items():
        assert status == expected[what], (what, status)
        assert_security_headers(headers, what)
    assert answers["page"][1]["content-type"].startswith("text/html")
    assert answers["script"][1]["content-type"].startswith("text/javascript")


def test_no_version_banner_on_malformed_requests(console):
    """Requests that never reach the application (aiohttp's own parser refuses them) name no versions either."""
    _process, base = console
    for head in ("GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nNo colon here\r\n\r\n", "GARBAGE\r\n\r\n"):
        status, headers, _body = raw_request(port_of(base), head)
        assert status == 400, head
        assert_neutral_server(headers, head)


@pytest.fixture
def node_and_console(tiny_checkpoint, tmp_path):
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint, image_qos="reliable") as node, \
            ConsoleProcess(tmp_path / "console.log", "--port", "0", token=TOKEN) as console_:
        peer = RosPeer("dptracker_console_hardening_peer")
        try:
            peer.wait_ready(node)
            yield node, console_, peer, console_.wait_url().split("?")[0].rstrip("/")
        finally:
            peer.close()


@pytest.mark.slow   # a node and a console: about 15 s
def test_commands_fail_at_once_when_the_node_was_killed(node_and_console):
    node, console_, peer, base = node_and_console
    ws = base.replace("http://", "ws://") + f"/ws?token={TOKEN}"

    async def status_ready(socket_):
        while not (await next_of(socket_, "status", timeout=30))["initialize_ready"]:
            pass

    async def shown_stamp(socket_):
        for index in range(200):   # until the console has found the node's image topic and shows a frame
            peer.image_publisher.publish(peer.image_message(moving_block_frame(index % 4)))
            try:
                frame = await next_of(socket_, "frame", timeout=0.3)
            except TimeoutError:
                continue
            length = int.from_bytes(frame[:4], "big")
            return json.loads(frame[4:4 + length])["stamp"]
        pytest.fail("no frame reached the WebSocket")

    async def timed(socket_, command: dict) -> tuple[dict, float]:
        started = time.monotonic()
        await socket_.send_str(json.dumps(command))
        result = await next_of(socket_, "result", timeout=40)
        return result, time.monotonic() - started

    async def check():
        async with aiohttp.ClientSession() as session, session.ws_connect(ws) as socket_:
            await status_ready(socket_)
            stamp = await shown_stamp(socket_)
            alive, _ = await timed(socket_, {"type": "stop"})     # answered by the node itself
            assert "not available" not in alive["message"], alive
            node.process.send_signal(signal.SIGKILL)
            node.process.wait(10)
            for command, service in (({"type": "stop"}, "stop"),
                                     ({"type": "init", "stamp": stamp, "box": [280, 200, 60, 60]}, "initialize")):
                result, took = await timed(socket_, command)
                assert not result["ok"] and f"/dptracker/{service} is not available" in result["message"], result
                assert took < DEAD_NODE_ANSWER_S, (service, took, result)
    asyncio.run(check())
    assert console_.running()
    assert_no_traceback(console_)


def test_without_the_node_the_console_says_so_before_its_url(console):
    process, _base = console
    output = process.output()
    missing = output.find("/dptracker not found")
    assert 0 <= missing < output.find("open http://"), output


@pytest.fixture
def running_node(tiny_checkpoint, tmp_path):
    """A tracker node whose services answer before any console starts."""
    with NodeProcess(tmp_path / "node.log", checkpoint=tiny_checkpoint) as node:
        peer = RosPeer("dptracker_console_startup_peer")
        try:
            peer.wait_ready(node)
        finally:
            peer.close()
        yield node


async def first_stop(ws: str) -> dict:
    """The answer to a Stop sent as soon as the WebSocket is open."""
    async with aiohttp.ClientSession() as session, session.ws_connect(ws) as socket_:
        await socket_.send_str('{"type": "stop"}')
        return await next_of(socket_, "result", timeout=40)


@pytest.mark.slow   # a node and two consoles: about 15 s
def test_a_stop_right_after_start_reaches_the_node(running_node, repo_root, tmp_path):
    """The URL comes once the node's services are found; on a socket bound before the console started
    (make demo CONSOLE=1), a Stop sent before that waits for them rather than failing."""
    with ConsoleProcess(tmp_path / "console.log", "--port", "0", token=TOKEN) as console_:
        result = asyncio.run(first_stop(console_.wait_url().split("?")[0] + f"ws?token={TOKEN}"))
        assert "not available" not in result["message"], result
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    hold_port = [sys.executable, str(repo_root / "tools" / "hold_port.py"), f"127.0.0.1:{port}", "3", "--"]
    with ConsoleProcess(tmp_path / "held.log", "--listen-fd", "3", token=TOKEN, prefix=hold_port) as console_:
        ws = f"ws://127.0.0.1:{port}/ws?token={TOKEN}"
        deadline = time.monotonic() + 30
        while True:   # hold_port binds the port a moment after its start
            try:
                result = asyncio.run(first_stop(ws))
                break
            except aiohttp.ClientConnectorError:
                assert time.monotonic() < deadline, console_.output()
                time.sleep(0.05)
        assert "not available" not in result["message"], (result, console_.output())
