"""tools/check_prereqs.sh names the Debian package of each missing tool."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
CHECK = REPO_ROOT / 'tools' / 'check_prereqs.sh'
BASE_PYTHON = getattr(sys, '_base_executable', sys.executable)


def _fake_path(tmp_path, tools):
    """A PATH holding only links to the named tools (sha256sum etc. are not needed)."""
    bindir = tmp_path / 'bin'
    bindir.mkdir()
    for tool in tools:
        real = shutil.which(tool)
        if real is None:
            pytest.skip(f'{tool} is not installed here')
        (bindir / tool).symlink_to(real)
    return str(bindir)


def _run(path, python=BASE_PYTHON):
    env = {'PATH': path, 'HOME': os.environ.get('HOME', '/root')}
    return subprocess.run(['/bin/bash', str(CHECK), python], env=env,
                          check=False, capture_output=True, text=True, timeout=60)


def test_all_present(tmp_path):
    r = _run(_fake_path(tmp_path, ['cmake', 'cc', 'c++', 'make']))
    assert r.returncode == 0, r.stderr
    assert r.stderr == ''


def test_missing_cmake_names_debian_package(tmp_path):
    r = _run(_fake_path(tmp_path, ['cc', 'c++', 'make']))
    assert r.returncode == 1
    assert r.stderr.strip() == 'error: cmake not found: apt-get install cmake'


def test_missing_compiler_and_build_tool(tmp_path):
    r = _run(_fake_path(tmp_path, ['cmake']))
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert any('apt-get install build-essential' in line for line in lines)
    assert any('apt-get install ninja-build' in line for line in lines)


def test_missing_python(tmp_path):
    r = _run(_fake_path(tmp_path, ['cmake', 'cc', 'c++', 'make']), python='python3.11-absent')
    assert r.returncode == 1
    assert 'apt-get install python3.11 python3.11-venv' in r.stderr
