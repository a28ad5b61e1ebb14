"""The console's token stays on its standard output: it reaches neither /rosout (transient local, so
also subscribers that come later) nor the ROS log files, whatever the console logs while it serves.

Runs inside the private network namespace of `make test`.
"""
import asyncio
import time

import aiohttp
import pytest
from console_helpers import ConsoleProcess

from node_harness import RosPeer

pytestmark = pytest.mark.ros

TOKEN = "secret-token-4f7c0a9e1b2d3c5e"
CONSOLE_NODE = "dptracker_console"


def rosout_listener(peer: RosPeer) -> list:
    """What /rosout holds and gets: a subscription as durable as its publishers (rclpy's defaults)."""
    from rcl_interfaces.msg import Log
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    received = []
    qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    peer.node.create_subscription(Log, "/rosout", received.append, qos)
    return received


async def use_the_console(url: str) -> None:
    """Requests that make the console log: the page, refusals, a failing command, a dropped socket."""
    base = url.split("?")[0].rstrip("/")
    async with aiohttp.ClientSession() as session:
        for target in (url, f"{base}/?token=wrong", f"{base}/nothing?token={TOKEN}"):
            async with session.get(target) as response:
                await response.read()
        async with session.ws_connect(f"{base.replace('http://', 'ws://')}/ws?token={TOKEN}") as socket_:
            await socket_.send_str('{"type": "stop"}')
            await socket_.send_str("{not json")
            while "result" not in (await socket_.receive(timeout=10)).data:
                pass


def test_token_reaches_neither_rosout_nor_log_files(tmp_path):
    log_dir = tmp_path / "ros_log"
    with ConsoleProcess(tmp_path / "console.log", "--port", "0", "--image-topic", "/image", token=TOKEN,
                        ROS_LOG_DIR=str(log_dir)) as console:
        url = console.wait_url()
        assert TOKEN in url     # printed on its standard output, which the test captures
        peer = RosPeer("dptracker_console_secrets_peer")
        try:
            received = rosout_listener(peer)
            asyncio.run(use_the_console(url))

            def heard_the_console():
                return any(log.name == CONSOLE_NODE and "console for /dptracker" in log.msg for log in received)
            peer.spin_until(heard_the_console, 20, "the console's log messages on /rosout")
            settled = time.monotonic() + 1.0     # whatever else the console has logged by now
            peer.spin_until(lambda: time.monotonic() > settled, 5, "more /rosout messages")
        finally:
            peer.close()
        assert console.stop() == 0
    for log in received:
        assert TOKEN not in f"{log.name} {log.msg} {log.file} {log.function}", log
    files = [path for path in log_dir.rglob("*") if path.is_file()]
    assert any(b"console for /dptracker" in path.read_bytes() for path in files), files
    for path in files:
        assert TOKEN.encode() not in path.read_bytes(), path
