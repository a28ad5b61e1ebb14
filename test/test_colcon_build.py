"""The repository builds as two packages in a colcon workspace (docs/node.md's recipe).

colcon does not look for packages inside a package folder, so the nested
dptracker_interfaces is given as a base path of its own.
"""
import ast
import os
import signal
import subprocess
from pathlib import Path

import pytest

from node_harness import Lifecycle, RosPeer

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
@pytest.mark.ros
def test_colcon_build_both_packages(tmp_path, venv_prefix):
    colcon = venv_prefix / 'bin' / 'colcon'
    if not colcon.exists():
        pytest.fail(f'{colcon} missing: run make setup (colcon-common-extensions is in requirements-dev.txt)')
    ws = tmp_path / 'ws'
    (ws / 'src').mkdir(parents=True)
    (ws / 'src' / 'dptracker_ros').symlink_to(REPO_ROOT, target_is_directory=True)

    env = dict(os.environ)
    env.update({
        'AMENT_PREFIX_PATH': str(venv_prefix),
        'CMAKE_PREFIX_PATH': str(venv_prefix),
        'PATH': f"{venv_prefix / 'bin'}:{env.get('PATH', '/usr/bin:/bin')}",
        'COLCON_HOME': str(tmp_path / 'colcon_home'),
    })
    cmd = [str(colcon), '--log-base', 'log', 'build',
           '--base-paths', 'src/dptracker_ros', 'src/dptracker_ros/dptracker_interfaces',
           '--event-handlers', 'console_cohesion+', 'desktop_notification-', 'status-', 'terminal_title-',
           '--cmake-args', f"-DPython3_EXECUTABLE={venv_prefix / 'bin' / 'python'}", '-DBUILD_TESTING=OFF']
    r = subprocess.run(cmd, cwd=ws, env=env, check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-3000:]
    assert 'Summary: 2 packages finished' in r.stdout, r.stdout[-3000:]

    install = ws / 'install'
    iface = install / 'dptracker_interfaces'
    assert (iface / 'share' / 'dptracker_interfaces' / 'msg' / 'Track.msg').is_file()
    assert (iface / 'share' / 'dptracker_interfaces' / 'srv' / 'InitTrack.srv').is_file()
    assert list(iface.glob('lib/python3*/site-packages/dptracker_interfaces/msg/_track.py'))
    assert list(iface.glob('lib/python3*/site-packages/dptracker_interfaces/srv/_init_track.py'))
    assert list(iface.glob('lib/libdptracker_interfaces__rosidl_typesupport_c.so'))

    ros = install / 'dptracker_ros'
    assert (ros / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'dptracker_ros').is_file()
    assert (ros / 'share' / 'dptracker_ros' / 'package.xml').is_file()
    assert (ros / 'share' / 'dptracker_ros' / 'config' / 'fastdds_profile.xml').is_file()
    assert list(ros.glob('lib/python3*/site-packages/dptracker_ros/__init__.py'))
    assert list(ros.glob('lib/python3*/site-packages/dptracker_core/__init__.py'))
    # Every executable of setup.py (the demos' too) where `ros2 run dptracker_ros NAME` looks for it.
    scripts = console_scripts()
    assert {'dptracker-demo', 'dptracker-follow-target', 'dptracker-eval-bundled'} <= set(scripts)
    missing = [name for name in scripts if not os.access(ros / 'lib' / 'dptracker_ros' / name, os.X_OK)]
    assert not missing, f'not in lib/dptracker_ros: {missing}'

    # The built workspace is usable: source it and import from install/, not the venv.
    probe = ('import dptracker_interfaces.msg as m, dptracker_ros, dptracker_core; '
             'from rclpy.serialization import serialize_message; '
             'serialize_message(m.Track(state=m.Track.STATE_LOST)); '
             'print(m.__file__); print(dptracker_ros.__file__)')
    r = subprocess.run(['bash', '-c', f'source install/setup.bash && python -c "{probe}"'],
                       cwd=ws, env=env, check=False, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    iface_file, ros_file = r.stdout.split()[-2:]
    assert iface_file.startswith(str(install / 'dptracker_interfaces')), r.stdout
    assert ros_file.startswith(str(install / 'dptracker_ros')), r.stdout

    # The installed node, with the bundled model of the install, walks to active over its lifecycle services.
    log = tmp_path / 'node.log'
    node_script = ros / 'lib' / 'dptracker_ros' / 'dptracker-node'
    with open(log, 'wb') as output:
        process = subprocess.Popen(
            ['bash', '-c', f'source install/setup.bash && exec {node_script} --ros-args -p autostart:=false'],
            cwd=ws, env=dict(env, PYTHONUNBUFFERED='1'), stdout=output, stderr=subprocess.STDOUT)
    node = _InstalledNode(process, log)
    peer = RosPeer('colcon_peer')
    try:
        lifecycle = Lifecycle(peer)
        lifecycle.wait_ready(node)
        assert lifecycle.state(node) == 'unconfigured'
        assert lifecycle.change('CONFIGURE', node), node.output()
        assert lifecycle.change('ACTIVATE', node) and lifecycle.state(node) == 'active'
        peer.wait_ready(node)
    finally:
        peer.close()
        process.send_signal(signal.SIGINT)
        try:
            returncode = process.wait(30)
        except subprocess.TimeoutExpired:   # not left running to answer later tests under the same name
            process.kill()
            process.wait()
            pytest.fail(f'the installed node ignored SIGINT for 30 s:\n{node.output()}')
    assert returncode == 0, node.output()
    loaded = next(line for line in node.output().splitlines() if 'loaded ' in line)
    assert str(ros) in loaded, loaded   # the model of the install, loaded by the installed code


def console_scripts() -> list[str]:
    """The executable names of setup.py's CONSOLE_SCRIPTS."""
    tree = ast.parse((REPO_ROOT / 'setup.py').read_text())
    entries = next(ast.literal_eval(node.value) for node in tree.body if isinstance(node, ast.Assign)
                   and getattr(node.targets[0], 'id', None) == 'CONSOLE_SCRIPTS')
    return [entry.split('=')[0].strip() for entry in entries]


class _InstalledNode:
    """What RosPeer.spin_until needs of a node process."""

    def __init__(self, process, log):
        self.process, self.log = process, log

    def running(self):
        return self.process.poll() is None

    def output(self):
        return self.log.read_text(errors='replace')
