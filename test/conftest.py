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


#: verbs that start no node, no process pool and no cluster: ``cli`` runs them in the
#: test's own process, where a subprocess would only add an interpreter's start and its
#: imports (0.4-0.9 s of CPU a call, about 40 calls). Every other verb, and a study (a
#: pool of processes), runs the installed command; so do the refusals of those verbs
#: (test_cli_model), which check the console script's exit status.
IN_PROCESS_VERBS = {'fk', 'ik', 'dynamics', 'inverse-dynamics', 'analyze', 'simulate',
                    'bag info', 'bag recover'}
STUDY_OPTIONS = {'--sweep', '--monte-carlo', '--cluster', '--workers'}


def runs_in_process(args) -> bool:
    verb = ' '.join(args[:2]) if args and args[0] == 'bag' else (args[0] if args else '')
    return verb in IN_PROCESS_VERBS and not STUDY_OPTIONS & set(args)


def run_cli_here(*args, timeout=None, env=None):
    """``twolink *args`` through its ``main`` in this process, returned as ``run_cli``
    returns it: exit status, standard output and error (a warning or an uncaught
    exception's traceback lands in the error text, as the command would print it).
    ``env`` replaces the environment for the call."""
    import contextlib
    import io
    import traceback
    import warnings

    from twolink_cli.main import main
    out, err = io.StringIO(), io.StringIO()
    saved = os.environ.copy()
    if env is not None:
        os.environ.clear()
        os.environ.update(env)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                warnings.catch_warnings():
            warnings.simplefilter('default')
            warnings.showwarning = (lambda message, category, filename, lineno, file=None,
                                    line=None: err.write(warnings.formatwarning(
                                        message, category, filename, lineno, line)))
            try:
                code = main(list(args))
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
                if isinstance(exc.code, str):
                    err.write(exc.code + '\n')
            except Exception:                  # what the command's interpreter would do
                traceback.print_exc(file=err)
                code = 1
    finally:
        os.environ.clear()
        os.environ.update(saved)
    return subprocess.CompletedProcess(['twolink', *args], int(code or 0), out.getvalue(),
                                       err.getvalue())


def cli_call(*args, timeout=300, env=None):
    """``twolink *args``: in this process when :func:`runs_in_process`, else the command."""
    run = run_cli_here if runs_in_process(args) else run_cli
    return run(*args, timeout=timeout, env=env)


@pytest.fixture
def cli():
    return cli_call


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
