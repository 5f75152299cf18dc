"""Shared fixtures of the cross-package tests.

Tests that start nodes get their own ROS_DOMAIN_ID (so tests never see each other) and
localhost-only discovery (so they never see the network), and every process a test starts
is stopped by its own pid when the test ends, pass or fail.
"""
import itertools
import os
import subprocess
import sys

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# An ordinary test is one busy core (test/wallclock.py lets one run beside a timing test):
# the compiled batch (numba, parallel) would otherwise take every core, here and in the
# commands a test starts, and so would BLAS in those commands (numpy is loaded in this
# process before this file). Dask tests (marked multicore) use processes, not these.
for _threads in ('NUMBA_NUM_THREADS', 'OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS'):
    os.environ.setdefault(_threads, '1')
# the graph's Fast DDS profile for anything this process starts, as every twolink process
# has it (a test's own participant may be this process's first)
from twolink_ros.fastdds import use_graph_profile  # noqa: E402

use_graph_profile()
# Domains 1-100, dealt out between pytest-xdist workers (worker k of n takes the ids
# k+1, k+1+n, ...), so two tests running at once never share one; each worker starts at a
# pid-dependent point in its own share, so two suites on one machine rarely meet.
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:])
_WORKERS = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
_DOMAINS = itertools.count(os.getpid() % 50)


def next_domain_id() -> int:
    """A fresh ROS_DOMAIN_ID in 1..100 for one test, never one another worker uses."""
    share = 100 // _WORKERS
    return (next(_DOMAINS) % share) * _WORKERS + _WORKER + 1


def run_cli(*args, timeout=300, env=None):
    """Run the installed ``twolink`` command; return the CompletedProcess."""
    return subprocess.run(['twolink', *args], capture_output=True, text=True, timeout=timeout,
                          env=env or os.environ.copy())


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture(scope='session')
def python():
    return sys.executable


@pytest.fixture
def domain_id():
    return next_domain_id()


@pytest.fixture
def make_session(domain_id, tmp_path):
    """Factory of GraphSessions on this test's domain; all are closed at the end."""
    from twolink_runner.session import GraphSession
    sessions = []

    def factory(**kwargs):
        kwargs.setdefault('domain_id', domain_id)
        kwargs.setdefault('log_dir', str(tmp_path / f'logs{len(sessions)}'))
        session = GraphSession(**kwargs)
        sessions.append(session)
        return session
    yield factory
    for session in sessions:
        session.close()


def pytest_terminal_summary(terminalreporter):
    """Before pytest's closing line (the pass count and pytest's own duration): the
    set-up's time, when the test command measured it."""
    setup_s = os.environ.get('TWOLINK_SETUP_S')
    if setup_s:
        terminalreporter.write_line(f'test command: set-up took {setup_s} s before pytest')


DEFAULT_RUN_S = 5.0


@pytest.fixture(scope='session')
def default_lockstep_run(tmp_path_factory):
    """(stamps, position, velocity) of one ``DEFAULT_RUN_S`` lockstep run of the default
    graph (controller pid_friction), joint_states as the probe received them: one run for
    the checks that only read it. Tests using it are in the xdist group
    'default_lockstep_run', so one worker makes it once."""
    from sensor_msgs.msg import JointState

    from graph_helpers import joint_state_arrays
    from twolink_core import interfaces
    from twolink_runner.session import GraphSession
    session = GraphSession(domain_id=next_domain_id(),
                           log_dir=str(tmp_path_factory.mktemp('default_lockstep_run')))
    try:
        states = session.record(interfaces.JOINT_STATES, JointState)
        session.start()
        session.run_until_sim_time(DEFAULT_RUN_S, timeout_s=120)
    finally:
        session.close()                 # the plant stops first, so nothing is in flight
    return joint_state_arrays(states.messages)
