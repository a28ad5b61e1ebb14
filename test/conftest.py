"""Shared pytest fixtures of DPTracker-ROS.

Tests marked `ros` talk over DDS. They must run inside the private network
namespace that `make test` (tools/netns_run.sh) sets up; outside it they fail
at once instead of sending discovery traffic onto the machine's network.
"""
import collections
import os
import signal
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent

# One torch/OpenMP thread in the test process (set before anything imports torch): on a shared two-core
# machine a second thread spins against the other load, and results must not depend on which test first
# loaded a tracker. The library itself leaves the thread count alone (see set_torch_threads).
os.environ.setdefault('OMP_NUM_THREADS', '1')

# A suite started in the background of a shell without job control (`cmd &` in a script, nohup) inherits
# SIGINT ignored, and would hand that on to every node it starts, which then ignores the SIGINT the
# shutdown tests send. A handler, unlike SIG_IGN, is reset to the default in an exec'd child.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Parallel workers (pytest-xdist, `make test`) talk over DDS domains of their own: the nodes, consoles
# and peers of one worker never meet another's.
_WORKER = os.environ.get('PYTEST_XDIST_WORKER', '')
if _WORKER.startswith('gw'):
    os.environ['ROS_DOMAIN_ID'] = str(40 + int(_WORKER[2:]))


def pytest_collection_modifyitems(config, items):
    """Files with the most slow tests first, the rest as collected. `make test` hands whole files to
    its workers in collection order (--dist loadfile --no-loadscope-reorder), so the long files start
    at once and the short ones fill the end, instead of one worker finishing a long file alone."""
    slow = collections.Counter(item.path for item in items if item.get_closest_marker('slow'))
    first_index = {}
    for index, item in enumerate(items):
        first_index.setdefault(item.path, index)
    items.sort(key=lambda item: (-slow[item.path], first_index[item.path]))


@pytest.fixture(scope='session', autouse=True)
def _one_export_cache(tmp_path_factory):
    """One export cache for the run, shared by every worker and the nodes they start (exports are
    renamed into place, so concurrent ones are safe): a weights' graphs are exported once, and the
    user's own cache is left alone."""
    base = tmp_path_factory.getbasetemp()
    cache = (base.parent if _WORKER else base) / 'export-cache'
    os.environ['DPTRACKER_CACHE'] = str(cache)
    yield cache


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


@pytest.fixture(scope='session')
def tiny_checkpoint(tmp_path_factory):
    """Random weights of the T network, saved as a real checkpoint."""
    import torch

    from dptracker_core.model import build_model, save_checkpoint

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp('checkpoint') / 'dptracker_t_random.pth'
    save_checkpoint(path, build_model('t', mine=False))
    return path


@pytest.fixture(scope='session')
def tuned_checkpoint(tmp_path_factory):
    """The random T weights with tracker settings stored beside them, as the bundled model has."""
    import torch

    from dptracker_core.model import build_model, save_checkpoint

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp('checkpoint') / 'dptracker_t_tuned.pth'
    save_checkpoint(path, build_model('t', mine=False), tracker={'size_update_rate': 0.3})
    return path


@pytest.fixture(scope='session')
def reference_frames():
    """The frames of the official code's reference sequence, RGB."""
    from dptracker_core.images import read_rgb
    from dptracker_core.model.reference import reference_path

    return [read_rgb(path) for path in sorted(reference_path('seq').glob('*.png'))]


@pytest.fixture(scope='session')
def reference_init_box():
    import numpy as np

    from dptracker_core.model.reference import reference_path

    return list(np.loadtxt(reference_path('seq', 'init.txt'), delimiter=',', dtype=np.float64))
