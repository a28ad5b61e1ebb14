"""dptracker_interfaces over DDS: InitTrack service and Track topic between two processes.

A subprocess (the venv's interpreter running a small script) offers the
InitTrack service and publishes Track at 20 Hz; this process calls the service
and checks the Track messages it receives.
"""
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

SERVER_SCRIPT = textwrap.dedent('''
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node

    from dptracker_interfaces.msg import Track
    from dptracker_interfaces.srv import InitTrack


    class FakeTracker(Node):
        def __init__(self):
            super().__init__('fake_tracker')
            self.pub = self.create_publisher(Track, 'track', 10)
            self.srv = self.create_service(InitTrack, 'init_track', self.on_init)
            self.box = None
            self.frame_id = ''
            self.track_id = 0
            self.timer = self.create_timer(0.05, self.tick)

        def on_init(self, req, resp):
            if req.width <= 0.0 or req.height <= 0.0:
                resp.success = False
                resp.message = 'empty box'
                return resp
            self.track_id += 1
            self.box = (req.x, req.y, req.width, req.height)
            self.frame_id = req.header.frame_id
            resp.success = True
            resp.message = 'tracking'
            resp.track_id = self.track_id
            return resp

        def tick(self):
            msg = Track()
            msg.header.stamp = self.get_clock().now().to_msg()
            if self.box is None:
                msg.state = Track.STATE_IDLE
            else:
                msg.header.frame_id = self.frame_id
                msg.state = Track.STATE_TRACKING
                msg.track_id = self.track_id
                msg.x, msg.y, msg.width, msg.height = self.box
                msg.score = 0.75
            self.pub.publish(msg)


    rclpy.init()
    node = FakeTracker()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print('READY', flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
''')


def _spin_until(executor, predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {timeout} s waiting for {what}')
        executor.spin_once(timeout_sec=0.05)


@pytest.fixture
def server(tmp_path, venv_python):
    script = tmp_path / 'fake_tracker.py'
    script.write_text(SERVER_SCRIPT)
    with open(tmp_path / 'fake_tracker.log', 'w+') as log:
        proc = subprocess.Popen([str(venv_python), str(script)], stdout=log, stderr=subprocess.STDOUT,
                                env=dict(os.environ))
        try:
            yield proc
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
            log.seek(0)
            output = log.read()
        if output.strip():
            sys.stderr.write('--- fake_tracker output ---\n' + output)


@pytest.fixture
def ros_node():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('dptracker_test_client', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


def test_runs_in_private_network_namespace():
    import socket
    assert [name for _, name in socket.if_nameindex()] == ['lo'], 'not inside tools/netns_run.sh'
    assert os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', '').endswith('config/fastdds_profile.xml')
    assert Path(os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']).is_file()


def test_track_constants_and_fields():
    from rclpy.serialization import deserialize_message, serialize_message

    from dptracker_interfaces.msg import Track, TrackError
    from dptracker_interfaces.srv import InitTrack

    assert (Track.STATE_IDLE, Track.STATE_TRACKING, Track.STATE_LOST) == (0, 1, 2)
    t = Track(track_id=7, state=Track.STATE_LOST, x=1.5, y=2.5, width=30.0, height=40.0, score=0.25)
    t2 = deserialize_message(serialize_message(t), Track)
    assert t2 == t
    e = TrackError(track_id=7, cle=12.5, iou=0.5, success=True)
    assert deserialize_message(serialize_message(e), TrackError) == e
    assert set(InitTrack.Request.get_fields_and_field_types()) == {'header', 'x', 'y', 'width', 'height'}
    assert InitTrack.Response.get_fields_and_field_types() == {
        'success': 'boolean', 'message': 'string', 'track_id': 'uint32'}


def test_init_track_service_and_track_topic(server, ros_node):
    from dptracker_interfaces.msg import Track
    from dptracker_interfaces.srv import InitTrack

    node, executor = ros_node
    received = []
    node.create_subscription(Track, 'track', received.append, 10)
    client = node.create_client(InitTrack, 'init_track')

    _spin_until(executor, lambda: server.poll() is not None or client.service_is_ready(), 30,
                'the InitTrack service')
    assert server.poll() is None, 'fake tracker exited early'
    _spin_until(executor, lambda: node.count_publishers('track') > 0, 15, 'a Track publisher')
    _spin_until(executor, lambda: len(received) > 0, 15, 'the first Track message')
    assert received[-1].state == Track.STATE_IDLE
    assert received[-1].track_id == 0

    def call(req):
        future = client.call_async(req)
        _spin_until(executor, future.done, 15, 'the InitTrack response')
        return future.result()

    bad = call(InitTrack.Request(x=1.0, y=2.0, width=0.0, height=5.0))
    assert not bad.success
    assert bad.message == 'empty box'

    req = InitTrack.Request(x=10.5, y=20.25, width=64.0, height=48.0)
    req.header.frame_id = 'camera'          # zero stamp: the latest frame
    resp = call(req)
    assert resp.success, resp.message
    assert resp.track_id == 1

    received.clear()
    _spin_until(executor, lambda: any(m.state == Track.STATE_TRACKING for m in received), 15,
                'a TRACKING Track message')
    msg = next(m for m in received if m.state == Track.STATE_TRACKING)
    assert msg.track_id == 1
    assert msg.header.frame_id == 'camera'
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) != (0, 0)
    assert (msg.x, msg.y, msg.width, msg.height) == (10.5, 20.25, 64.0, 48.0)
    assert msg.score == pytest.approx(0.75)
