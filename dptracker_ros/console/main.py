"""dptracker-console: serve the ground-station page for the tracker node ``dptracker`` of this namespace.

  dptracker-console                      # 127.0.0.1:8642, a random token, printed as the URL to open
  dptracker-console --port 0 --ros-args -r __ns:=/uav1
  DPTRACKER_CONSOLE_TOKEN=... dptracker-console --host 0.0.0.0   # other machines: always with a token

The access checks happen before anything is bound: ``--no-token`` is refused unless the address is
a loopback one. The URL to open, token included, goes to standard output only: ROS logging would
hand it to every /rosout subscriber (transient local: later ones too) and to the ROS log files. It is
printed once the tracker node has answered, or after a warning when it has not within
bridge.DISCOVERY_S, so that a Stop right away reaches the node.
The rclpy executor spins in its own thread; the web server runs on asyncio.
"""
from __future__ import annotations

import argparse
import asyncio
import ipaddress
import logging
import os
import secrets
import signal
import socket
import sys
import threading
import traceback
from urllib.parse import quote

import rclpy
from aiohttp import web
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from ..errors import StartupError
from .bridge import ConsoleBridge
from .protocol import is_loopback
from .server import ConsoleServer

PROG = "dptracker-console"
DEFAULT_PORT = 8642
TOKEN_ENV = "DPTRACKER_CONSOLE_TOKEN"


class OneLineFormatter(logging.Formatter):
    """A record with its exception on one line: aiohttp reports malformed requests, a client's
    mistake that needs no traceback."""

    def formatException(self, exc_info) -> str:
        return "".join(traceback.format_exception_only(exc_info[1]))

    def format(self, record: logging.LogRecord) -> str:
        return " ".join(super().format(record).split())


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=PROG, description="Web console for the DPTracker node: live image, "
                                     "drag a box to track, Stop, score/CLE plot, diagnostics.")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on: an IP address or localhost "
                        "(default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; "
                        "0: any free one, printed)")
    parser.add_argument("--listen-fd", type=int, help="serve on this inherited, listening socket instead of "
                        "binding one (make demo CONSOLE=1 binds it outside the private network namespace)")
    parser.add_argument("--node", default="dptracker", help="tracker node, relative to this namespace or "
                        "absolute (default dptracker)")
    parser.add_argument("--image-topic", help="image topic to show (default: the one the tracker node subscribes to)")
    parser.add_argument("--no-token", action="store_true", help="no access token (loopback addresses only)")
    parser.add_argument("--max-fps", type=float, default=15.0, help="frames sent to browsers per second, at most")
    parser.add_argument("--jpeg-quality", type=int, default=80, help="0-100")
    args = parser.parse_args(argv)
    if not 0 <= args.port <= 65535:
        parser.error(f"--port {args.port} is not a TCP port")
    if not 0 < args.max_fps <= 60:
        parser.error("--max-fps must be in (0, 60]")
    if not 0 <= args.jpeg_quality <= 100:
        parser.error("--jpeg-quality must be in [0, 100]")
    return args


def listening_socket(args: argparse.Namespace) -> socket.socket | None:
    """The inherited socket of --listen-fd, or None when the console binds --host itself."""
    if args.listen_fd is None:
        if args.host != "localhost":
            try:
                ipaddress.ip_address(args.host)
            except ValueError:   # a name would need a DNS lookup; this console never makes one
                raise StartupError(f"--host {args.host!r} is neither an IP address nor localhost") from None
        return None
    try:
        sock = socket.socket(fileno=args.listen_fd)
    except OSError as error:
        raise StartupError(f"--listen-fd {args.listen_fd}: {error.strerror}") from None
    if sock.type != socket.SOCK_STREAM or sock.getsockopt(socket.SOL_SOCKET, socket.SO_ACCEPTCONN) == 0:
        raise StartupError(f"--listen-fd {args.listen_fd} is not a listening TCP socket")
    return sock


def access_token(args: argparse.Namespace, host: str, environ) -> str | None:
    """The token to require (from the environment, else a random one), or None where --no-token is allowed."""
    if args.no_token:
        if not is_loopback(host):
            raise StartupError(f"refusing to serve {host} without a token: only a loopback address "
                               f"(127.0.0.1, ::1, localhost) may turn the token off")
        return None
    return environ.get(TOKEN_ENV) or secrets.token_urlsafe(24)


def console_url(host: str, port: int, token: str | None) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/" + (f"?token={quote(token, safe='')}" if token else "")


async def serve(server: ConsoleServer, bridge: ConsoleBridge, args, sock: socket.socket | None,
                token: str | None) -> None:
    runner = web.AppRunner(server.application(), handle_signals=False, access_log=None)
    await runner.setup()
    site = web.SockSite(runner, sock) if sock is not None else web.TCPSite(runner, args.host, args.port)
    try:
        await site.start()
    except OSError as error:
        await runner.cleanup()
        raise StartupError(f"cannot listen on {args.host}:{args.port}: {error.strerror}") from None
    host, port = runner.addresses[0][:2]
    where = "" if is_loopback(host) else " (from other machines: this machine's address in place of the host)"
    bridge.get_logger().info(f"console for {bridge.target} ({'token required' if token else 'no token'}) "
                             f"listening on {console_url(host, port, None)}; the URL to open is on its "
                             "standard output")

    async def announce() -> None:
        if (missing := await bridge.wait_for_node()) is not None:
            bridge.get_logger().warning(f"{missing}; Stop and initialize fail until it is up")
        print(f"{PROG}: console for {bridge.target}: open {console_url(host, port, token)}{where}", flush=True)

    stopped = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stopped.set)
    announcing = asyncio.create_task(announce())   # a signal meanwhile: no URL
    try:
        await stopped.wait()
    finally:
        announcing.cancel()
        await runner.cleanup()


async def run(args, sock: socket.socket | None, token: str | None, host: str) -> None:
    loop = asyncio.get_running_loop()
    server = ConsoleServer(token, is_loopback(host), args.max_fps, args.jpeg_quality)
    bridge = ConsoleBridge(args.node, args.image_topic,
                           on_event=lambda event: loop.call_soon_threadsafe(server.publish, event),
                           on_image=lambda: loop.call_soon_threadsafe(server.image_arrived))
    server.attach(bridge)
    executor = SingleThreadedExecutor()
    executor.add_node(bridge)
    spinner = threading.Thread(target=executor.spin, name="dptracker-console-ros", daemon=True)
    spinner.start()
    try:
        await serve(server, bridge, args, sock, token)
    finally:
        executor.shutdown()
        spinner.join()
        bridge.destroy_node()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        sock = listening_socket(args)
        host = sock.getsockname()[0] if sock is not None else args.host
        token = access_token(args, host, os.environ)
    except StartupError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    errors = logging.StreamHandler()
    errors.setFormatter(OneLineFormatter("%(name)s: %(message)s"))
    logging.getLogger("aiohttp").addHandler(errors)
    # The signals end the asyncio loop, which then shuts ROS down in order.
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        asyncio.run(run(args, sock, token, host))
    except StartupError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
