"""Test environment: DDS confined to this machine, a domain and a log folder of this run's own;
the tier markers kept honest (a test that joins DDS or starts a node without ``live`` fails; tests
over SLOW_S without ``slow`` are listed at the end of the run)."""
import os
import random
import subprocess
import tempfile

import pytest

from limu_damping.params.dds_profile import use_package_dds_profile

# Set at import time so that every rclpy context and every child process of the run inherits them.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.Random(os.getpid()).randint(1, 100)))
# pytest-xdist workers (``gw0``, ``gw1``, ...) inherit the run's domain; each takes its own so that
# one worker's nodes never match another's.
_worker = os.environ.get('PYTEST_XDIST_WORKER', '')
if _worker.startswith('gw'):
    os.environ['ROS_DOMAIN_ID'] = str(
        (int(os.environ['ROS_DOMAIN_ID']) - 1 + 37 * int(_worker[2:])) % 100 + 1)
os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='limu_test_roslog_')
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
# 50 ms heartbeats (importing limu_damping sets it too; here it is explicit for every child)
use_package_dds_profile(os.environ)
os.environ['MPLBACKEND'] = 'Agg'
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


@pytest.fixture
def ros_env():
    """Environment for a child process that joins this run's DDS domain."""
    env = dict(os.environ)
    return env


@pytest.fixture
def rng():
    import numpy as np
    return np.random.default_rng(12345)


SLOW_S = 5.0
_durations: dict = {}


def _starts_a_node(args) -> bool:
    """A command line that starts a node: ``limu_damping.nodes.*`` or ``limu-damping replay|run``."""
    argv = [str(a) for a in (args if isinstance(args, (list, tuple)) else str(args).split())]
    if any('limu_damping.nodes.' in a for a in argv):
        return True
    if 'limu_damping.cli.main' in argv or any(a.endswith('limu-damping') for a in argv):
        return any(a in ('replay', 'run') for a in argv)
    return False


@pytest.fixture(autouse=True)
def _live_only_when_marked(request, monkeypatch):
    """Outside ``@pytest.mark.live``: rclpy.init and starting a node process raise."""
    if request.node.get_closest_marker('live') is not None:
        yield
        return
    name = request.node.nodeid

    def refuse(*_a, **_k):
        raise RuntimeError(f'{name} joins DDS (rclpy.init) but is not marked @pytest.mark.live')
    try:
        import rclpy
        monkeypatch.setattr(rclpy, 'init', refuse)
    except ImportError:
        pass

    class GuardedPopen(subprocess.Popen):
        def __init__(self, args, *a, **k):
            if _starts_a_node(args):
                raise RuntimeError(f'{name} starts a node ({args}) but is not marked '
                                   '@pytest.mark.live')
            super().__init__(args, *a, **k)
    monkeypatch.setattr(subprocess, 'Popen', GuardedPopen)
    yield


def pytest_runtest_logreport(report):
    if report.when in ('setup', 'call'):
        _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration
        if report.when == 'setup':
            _durations.setdefault('marks', {})[report.nodeid] = 'slow' in report.keywords


def pytest_terminal_summary(terminalreporter):
    marks = _durations.get('marks', {})
    unmarked = sorted(((d, n) for n, d in _durations.items()
                       if n != 'marks' and not marks.get(n, True) and d > SLOW_S), reverse=True)
    if unmarked:
        terminalreporter.write_sep('-', f'over {SLOW_S:g} s without @pytest.mark.slow '
                                        '(slow here, or only loaded?)')
        for d, n in unmarked:
            terminalreporter.write_line(f'{d:6.1f} s  {n}')
