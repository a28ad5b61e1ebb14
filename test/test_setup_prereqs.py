"""tools/install_system_packages.sh installs the missing Debian packages as root with apt-get, and
otherwise names the one command that would."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
SCRIPT = REPO_ROOT / 'tools' / 'install_system_packages.sh'
BASE_PYTHON = getattr(sys, '_base_executable', sys.executable)
TOOLS = ['cmake', 'ninja', 'make', 'cc', 'c++', 'ip', 'unshare']
SUDO = '' if os.geteuid() == 0 else 'sudo '


def _fake_path(tmp_path, tools):
    """A PATH holding only links to the named tools (no apt-get unless a test adds one)."""
    bindir = tmp_path / 'bin'
    bindir.mkdir()
    for tool in tools:
        real = shutil.which(tool)
        if real is None:
            pytest.skip(f'{tool} is not installed here')
        (bindir / tool).symlink_to(real)
    return bindir


def _run(bindir, *args, python=BASE_PYTHON):
    env = {'PATH': str(bindir), 'HOME': os.environ.get('HOME', '/root')}
    return subprocess.run(['/bin/bash', str(SCRIPT), *args, python], env=env,
                          check=False, capture_output=True, text=True, timeout=60)


def test_all_present(tmp_path):
    r = _run(_fake_path(tmp_path, TOOLS))
    assert (r.returncode, r.stdout, r.stderr) == (0, '', '')


def test_missing_cmake_names_the_one_command(tmp_path):
    r = _run(_fake_path(tmp_path, [t for t in TOOLS if t != 'cmake']))
    assert r.returncode == 1
    assert r.stderr == f'error: missing system packages: cmake; run: {SUDO}apt-get install cmake\n'


def test_missing_tools_in_one_line(tmp_path):
    r = _run(_fake_path(tmp_path, ['cmake']))
    assert r.returncode == 1
    assert r.stderr == ('error: missing system packages: ninja-build make build-essential iproute2 util-linux; '
                        f'run: {SUDO}apt-get install ninja-build make build-essential iproute2 util-linux\n')


def test_missing_python(tmp_path):
    r = _run(_fake_path(tmp_path, TOOLS), python='python3.11-absent')
    assert r.returncode == 1
    assert f'run: {SUDO}apt-get install python3.11 python3.11-venv python3.11-dev\n' in r.stderr


def test_other_python_version_is_refused(tmp_path):
    bindir = _fake_path(tmp_path, TOOLS)
    other = bindir / 'python3.12'
    other.write_text('#!/bin/sh\nexit 1\n')
    other.chmod(0o755)
    r = _run(bindir, python=str(other))
    assert r.returncode == 1
    assert r.stderr.strip().endswith('is not Python 3.11 (the ROS 2 Jazzy wheels are cp311): set PYTHON=python3.11')


def test_browser_packages_only_with_browser(tmp_path):
    bindir = _fake_path(tmp_path, TOOLS)
    assert _run(bindir, '--check').returncode == 0
    want = [p for p, f in (('chromium', 'chromium'), ('chromium-driver', 'chromedriver'))
            if not os.access(f'/usr/bin/{f}', os.X_OK)]
    r = _run(bindir, '--browser', '--check')
    assert r.returncode == (1 if want else 0)
    assert r.stderr == (f'error: missing system packages: {" ".join(want)}; run: {SUDO}apt-get install {" ".join(want)}\n'
                        if want else '')


def _fake_apt_get(bindir, log):
    """An apt-get that logs its arguments and "installs" cmake by linking it into ``bindir``."""
    fake = bindir / 'apt-get'
    fake.write_text(f'#!/bin/bash\necho "$*" >> {log}\n'
                    f'[ "$1" != install ] || /bin/ln -s {shutil.which("cmake")} {bindir}/cmake\n')
    fake.chmod(0o755)


@pytest.mark.skipif(os.geteuid() != 0, reason='installs as root only')
def test_installs_the_missing_packages_as_root(tmp_path):
    bindir = _fake_path(tmp_path, [t for t in TOOLS if t != 'cmake'])
    log = tmp_path / 'apt.log'
    _fake_apt_get(bindir, log)
    assert _run(bindir, '--check').returncode == 1
    assert not log.exists()
    r = _run(bindir)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith('[setup] installing system packages: cmake\n')
    assert log.read_text().splitlines() == ['update -q', 'install -y -q --no-install-recommends cmake']
    assert _run(bindir).stdout == ''   # installed: nothing to do
