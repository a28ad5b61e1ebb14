"""Shared pytest fixtures of DPTracker-ROS.

Tests marked `ros` talk over DDS. They must run inside the private network
namespace that `make test` (tools/netns_run.sh) sets up; outside it they fail
at once instead of sending discovery traffic onto the machine's network.
"""
import os
import sys
from pathlib import Path

import pytest

from test_node_helpers import tiny_checkpoint  # noqa: F401  (fixture: random T weights as a real checkpoint)

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _ros_tests_need_make_test(request):
    if request.node.get_closest_marker('ros') is None:
        return
    if os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        pytest.fail(
            'ROS_AUTOMATIC_DISCOVERY_RANGE is not LOCALHOST: this test talks over DDS; '
            'run via make test (it runs pytest in a private network namespace)',
            pytrace=False)


@pytest.fixture(scope='session')
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope='session')
def venv_prefix() -> Path:
    """Prefix of the venv running the tests (holds the ROS wheels and our interfaces)."""
    return Path(sys.prefix)


@pytest.fixture(scope='session')
def venv_python(venv_prefix) -> Path:
    """The venv's interpreter; run ROS subprocesses with it (the wheels' bootstrapper needs it)."""
    return venv_prefix / 'bin' / 'python'
