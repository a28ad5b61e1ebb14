"""The console's web side: an aiohttp server for the page, one WebSocket per browser.

Every HTTP request, the WebSocket handshake included, must carry the token (``?token=`` or an
``Authorization: token ...`` header), compared in constant time. On a loopback bind the Host header
must name a loopback address too, and a browser's WebSocket must come from the page's own origin:
with the token turned off, that is what keeps other web sites (DNS rebinding, cross-site
WebSockets) away from the tracker. Every response forbids framing, sniffing and referrers and lets
the page load nothing but its own files; the Server header names the console, not its versions.
Every WebSocket message is answered: commands are bounded before they are parsed, a bad one is
refused at once (refusals in the order of the messages), and a command that fails in any way is
answered with the reason. A browser that sends faster than it reads its answers is slowed down (its
socket is read no further meanwhile), never left without them.

Steering: the last command wins. Every browser may initialise or stop; each command and its answer
go to every browser, so all watchers see who did what. Frames: the newest image, JPEG-encoded at up
to ``max_fps``, offered to each browser, which keeps only the newest one it has not sent yet, so a
slow browser skips frames and slows nobody else.
"""
from __future__ import annotations

import asyncio
import collections
import contextlib
import hmac
import importlib.resources
import itertools
import json
import time
from urllib.parse import quote

from aiohttp import WSMsgType, hdrs, web, web_response

from ..conversions import ImageConversionError, stamp_to_ns
from .bridge import ConsoleBridge, ServiceUnavailable
from .protocol import (
    CommandError,
    FrameInfo,
    InitCommand,
    StopCommand,
    encode_frame,
    host_of,
    is_loopback,
    parse_command,
)

MAX_MESSAGE_BYTES = 64 * 1024        # a command is a few hundred bytes
SHOWN_FRAMES = 300                   # frames a drag may refer to (20 s at 15 fps)
REPLAYED_EVENTS = 300                # recent tracks and errors a new browser gets, to fill its plot
QUEUED_EVENTS = 1000                 # per browser; a browser that falls this far behind loses the oldest
# Per browser, its socket is read no further while this many answers to it wait to be sent, or this
# many of its commands wait for the node: a client that sends faster than that is slowed, never unanswered.
UNSENT_ANSWERS = 100
COMMANDS_IN_FLIGHT = 8
IMAGE_ERROR_REPEAT_S = 5.0
STATIC_FILES = {"console.js": "text/javascript", "console.css": "text/css"}
TOKEN_PLACEHOLDER = "__TOKEN__"
POLICY = "last command wins: every browser may steer; all see each command"
NO_CACHE = {"Cache-Control": "no-store"}
SERVER_NAME = "dptracker-console"
# The page is one HTML file, its script and style sheet, and one WebSocket back to where it came
# from ('self' covers ws: and wss: to the same host); frames are drawn on canvases, not loaded.
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; "
                               "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
}


def _reason(error: Exception) -> str:
    return f"{type(error).__name__}: {' '.join(str(error).split())}"


class Viewer:
    """One browser: its socket and what is waiting to be sent to it, in the order it came: answers to
    its own messages (never dropped) and events (the oldest dropped beyond QUEUED_EVENTS)."""

    def __init__(self, number: int, socket: web.WebSocketResponse):
        self.number, self.socket = number, socket
        self.commands = asyncio.Semaphore(COMMANDS_IN_FLIGHT)
        self._order = itertools.count()
        self._answers: collections.deque[tuple[int, str]] = collections.deque()
        self._events: collections.deque[tuple[int, str]] = collections.deque(maxlen=QUEUED_EVENTS)
        self._frame: bytes | None = None
        self._wake = asyncio.Event()
        self._room = asyncio.Event()
        self._room.set()

    def send(self, text: str, answer: bool = False) -> None:
        (self._answers if answer else self._events).append((next(self._order), text))
        if len(self._answers) >= UNSENT_ANSWERS:
            self._room.clear()
        self._wake.set()

    async def room(self) -> None:
        """Returns once fewer than UNSENT_ANSWERS answers wait (at once when the socket is gone)."""
        await self._room.wait()

    def _next_text(self) -> str:
        answer_first = self._answers and (not self._events or self._answers[0][0] < self._events[0][0])
        return (self._answers if answer_first else self._events).popleft()[1]

    def offer_frame(self, packet: bytes) -> None:
        self._frame = packet
        self._wake.set()

    async def pump(self) -> None:
        try:
            while not self.socket.closed:
                await self._wake.wait()
                self._wake.clear()
                while self._answers or self._events:
                    await self.socket.send_str(self._next_text())
                    if len(self._answers) < UNSENT_ANSWERS:
                        self._room.set()
                if self._frame is not None:
                    packet, self._frame = self._frame, None
                    await self.socket.send_bytes(packet)
        except ConnectionError:   # the browser went away; its handler removes it
            pass
        finally:
            self._room.set()


class ConsoleServer:
    def __init__(self, token: str | None, loopback: bool, max_fps: float, jpeg_quality: int):
        self.token, self.loopback = token, loopback
        self.period_s, self.jpeg_quality = 1.0 / max_fps, jpeg_quality
        self.bridge: ConsoleBridge | None = None
        self.viewers: set[Viewer] = set()
        self._numbers = itertools.count(1)
        self._shown: collections.OrderedDict[int, FrameInfo] = collections.OrderedDict()
        self._latest: dict[str, str] = {}          # newest status / config / diagnostics, for new browsers
        self._recent: collections.deque[str] = collections.deque(maxlen=REPLAYED_EVENTS)
        self._image_ready = asyncio.Event()
        self._image_error: tuple[str, float] = ("", 0.0)     # the last one reported, and when
        self._commands: set[asyncio.Task] = set()
        files = importlib.resources.files(__package__) / "static"
        self._index = (files / "index.html").read_text()
        self._static = {name: (files / name).read_bytes() for name in STATIC_FILES}

    def attach(self, bridge: ConsoleBridge) -> None:
        self.bridge = bridge

    def application(self) -> web.Application:
        # aiohttp names itself and Python, versions included, in every response it makes, also in its
        # answers to malformed requests, which never reach the application's hooks.
        web_response.SERVER_SOFTWARE = SERVER_NAME
        app = web.Application(middlewares=[self._check_access], client_max_size=MAX_MESSAGE_BYTES)
        app.on_response_prepare.append(self._secure)
        app.router.add_get("/", self._page)
        app.router.add_get("/ws", self._websocket)
        for name in STATIC_FILES:
            app.router.add_get(f"/{name}", self._static_file)
        app.cleanup_ctx.append(self._frame_streaming)
        return app

    # thread-safe entry points for the bridge (they run on the loop) -------------------

    def publish(self, event: dict, answering: Viewer | None = None) -> None:
        """Sends ``event`` to every browser; to ``answering`` as the answer to its command."""
        text = json.dumps(event)
        if event["type"] in ("track", "error"):
            self._recent.append(text)
        elif event["type"] in ("status", "config", "diagnostics"):
            self._latest[event["type"]] = text
        for viewer in self.viewers:
            viewer.send(text, answer=viewer is answering)

    def image_arrived(self) -> None:
        self._image_ready.set()

    # access -----------------------------------------------------------------------

    def _given_token(self, request: web.Request) -> str:
        header = request.headers.get("Authorization", "")
        if header.lower().startswith("token "):
            return header[len("token "):].strip()
        return request.query.get("token", "")

    @web.middleware
    async def _check_access(self, request: web.Request, handler):
        hosts = request.headers.getall(hdrs.HOST, [])
        try:
            (host,) = (host_of(header) for header in hosts)
        except ValueError:   # none, several, or not a host[:port]
            return web.Response(status=400, text=f"malformed Host header {', '.join(hosts)!r}", headers=NO_CACHE)
        if self.loopback and not is_loopback(host):
            return web.Response(status=403, text=f"host {request.host!r} refused: this console serves "
                                                 "loopback addresses only", headers=NO_CACHE)
        if self.token is not None and not hmac.compare_digest(self._given_token(request).encode(),
                                                              self.token.encode()):
            return web.Response(status=403, text="missing or wrong token: open the URL with ?token=... that "
                                                 "dptracker-console printed on its standard output", headers=NO_CACHE)
        return await handler(request)

    async def _secure(self, request: web.Request, response: web.StreamResponse) -> None:
        response.headers.update(SECURITY_HEADERS)

    async def _page(self, request: web.Request) -> web.Response:
        page = self._index.replace(TOKEN_PLACEHOLDER, quote(self.token or "", safe=""))
        return web.Response(text=page, content_type="text/html", headers=NO_CACHE)

    async def _static_file(self, request: web.Request) -> web.Response:
        name = request.path.lstrip("/")
        return web.Response(body=self._static[name], content_type=STATIC_FILES[name], headers=NO_CACHE)

    # browsers -----------------------------------------------------------------------

    async def _websocket(self, request: web.Request) -> web.WebSocketResponse:
        origin = request.headers.get("Origin")
        if origin is not None and origin != f"{request.scheme}://{request.host}":
            raise web.HTTPForbidden(text=f"WebSocket from origin {origin!r} refused: open the console's own page")
        socket = web.WebSocketResponse(heartbeat=10.0, max_msg_size=MAX_MESSAGE_BYTES)
        await socket.prepare(request)
        viewer = Viewer(next(self._numbers), socket)
        viewer.send(json.dumps({"type": "hello", "viewer": viewer.number, "node": self.bridge.target,
                                "policy": POLICY}))
        for text in itertools.chain(self._latest.values(), self._recent):
            viewer.send(text)
        self.viewers.add(viewer)
        pump = asyncio.create_task(viewer.pump())
        try:
            async for message in socket:
                if message.type == WSMsgType.TEXT:
                    await self._command(viewer, message.data)
                elif message.type == WSMsgType.BINARY:
                    self._refuse(viewer, "binary messages are not accepted: commands are JSON text")
                await viewer.room()
        finally:
            self.viewers.discard(viewer)
            pump.cancel()
        return socket

    def _refuse(self, viewer: Viewer, reason: str) -> None:
        viewer.send(json.dumps({"type": "refused", "reason": reason}), answer=True)

    async def _command(self, viewer: Viewer, text: str) -> None:
        """Refuses a bad message at once, so refusals keep the messages' order; starts a good command,
        which runs while the next messages are read."""
        try:
            command = parse_command(text, self._shown)
        except CommandError as error:
            self._refuse(viewer, str(error))
        except Exception as error:  # noqa: BLE001  answered like any failure
            self._failed(viewer, error)
        else:
            await viewer.commands.acquire()
            task = asyncio.create_task(self._run_command(viewer, command))
            self._commands.add(task)
            task.add_done_callback(self._commands.discard)

    async def _run_command(self, viewer: Viewer, command: InitCommand | StopCommand) -> None:
        """Runs one command; the answer goes to every browser (last command wins), a failure to its sender."""
        try:
            await self._call_node(viewer, command)
        except Exception as error:  # noqa: BLE001  answered, not left in the task to be logged as never retrieved
            self._failed(viewer, error)
        finally:
            viewer.commands.release()

    def _failed(self, viewer: Viewer, error: Exception) -> None:
        self.bridge.get_logger().error(f"command of viewer {viewer.number} failed: {_reason(error)}")
        self._refuse(viewer, f"the console failed on this command: {_reason(error)}")

    async def _call_node(self, viewer: Viewer, command: InitCommand | StopCommand) -> None:
        name = "init" if isinstance(command, InitCommand) else "stop"
        try:
            if isinstance(command, InitCommand):
                response = await self.bridge.initialize(command.stamp_ns, command.frame.frame_id, command.box)
                result = {"ok": response.success, "message": response.message, "track_id": response.track_id,
                          "box": command.box}
            else:
                response = await self.bridge.stop()
                result = {"ok": response.success, "message": response.message}
        except ServiceUnavailable as error:
            result = {"ok": False, "message": str(error)}
        self.publish({"type": "result", "command": name, "viewer": viewer.number, **result}, answering=viewer)

    # frames -------------------------------------------------------------------------

    async def _frame_streaming(self, app: web.Application):
        task = asyncio.create_task(self._stream_frames())
        yield
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    async def _stream_frames(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await self._image_ready.wait()
            self._image_ready.clear()
            msg = self.bridge.take_image()
            if msg is None or not self.viewers:
                continue
            started = loop.time()
            try:
                packet, info = await loop.run_in_executor(None, encode_frame, msg, self.jpeg_quality)
            except ImageConversionError as error:
                self._report_image_error(str(error))
                continue
            stamp_ns = stamp_to_ns(msg.header.stamp)
            self._shown[stamp_ns] = info
            self._shown.move_to_end(stamp_ns)
            while len(self._shown) > SHOWN_FRAMES:
                self._shown.popitem(last=False)
            for viewer in self.viewers:
                viewer.offer_frame(packet)
            await asyncio.sleep(max(0.0, self.period_s - (loop.time() - started)))

    def _report_image_error(self, message: str) -> None:
        now = time.monotonic()
        if message != self._image_error[0] or now - self._image_error[1] >= IMAGE_ERROR_REPEAT_S:
            self._image_error = (message, now)
            self.publish({"type": "image_error", "message": message})
