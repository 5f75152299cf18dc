"""A pytest plugin (``-p wallclock``, in pyproject.toml): what may run beside a test that
depends on wall-clock timing when pytest-xdist runs the suite on several workers.

A ``wallclock`` test depends on the machine keeping time for it: a realtime loop, a
device or lockstep watchdog of a few hundred milliseconds, a fault schedule of seconds.
The suite promises to pass beside one busy core, so that is what a wallclock test may
have beside it, and no more:

* a plain run: one other ordinary test at a time (two workers on this 2-core machine;
  every ordinary test is one busy core or less: a single process, or a lockstep graph
  whose processes take turns), never another wallclock test and never a ``multicore``
  one (a Dask cluster, several busy processes at once);
* beside a busy core (the test command's ``--beside-load`` sets TWOLINK_BESIDE_LOAD):
  the load is that core, so a wallclock test runs alone.

Deterministic tests (lockstep graphs, the core) only get slower beside each other.

Every wallclock and multicore test goes to one worker (xdist's ``--dist loadgroup``, which
the test command uses: one ``xdist_group``), which runs them one after another while the
other workers share the ordinary tests; the lock below is what holds the rule, whatever
the distribution.

The rule is a readers-writer lock on two files shared by the workers of one run, in
the run's temporary folder (``flock``; the kernel frees them if a worker dies): a
wallclock test holds ``room`` alone; a multicore test, and beside a busy core every
test, holds it shared. A test first passes through ``turnstile``, which a waiting
wallclock test keeps closed, so tests that keep arriving cannot starve it. Without xdist
(one process) nothing is locked.
"""
import fcntl
import os

import pytest

MARK = 'wallclock'
MULTICORE = 'multicore'
BESIDE_LOAD = 'TWOLINK_BESIDE_LOAD'
ALONE, SHARED, FREE = 'alone', 'shared', 'free'
GROUP = 'timing'
UNGROUPED = pytest.StashKey[str]()


def pytest_configure(config):
    config.addinivalue_line('markers', f'{MARK}: depends on wall-clock timing (realtime '
                            'loop, watchdog, fault schedule): at most one ordinary test '
                            'beside it under xdist, none beside a busy core')
    config.addinivalue_line('markers', f'{MULTICORE}: keeps more than one core busy; '
                            'never beside a wallclock test')


@pytest.hookimpl(wrapper=True)           # around xdist's, which reads the groups
def pytest_collection_modifyitems(config, items):
    """The timing-sensitive tests in one xdist group, one worker's queue; then refuse to
    run if ``--dist loadgroup`` did not group them. pytest-xdist 3.8.0 names a test's group
    by rewriting ``item._nodeid``, which pytest 9.2 no longer reads
    (pytest-dev/pytest-xdist#1386): the groups are then silently ignored, the timing tests
    spread over every worker and wait for each other's room, and a group's session fixture
    is made once per worker (requirements/constraints.txt pins pytest 9.1.1)."""
    for item in items:
        if item.get_closest_marker(MARK) or item.get_closest_marker(MULTICORE):
            item.add_marker(pytest.mark.xdist_group(GROUP))
    yield
    if not hasattr(config, 'workerinput') or not config.getvalue('loadgroup'):
        return
    for item in items:
        if item.get_closest_marker('xdist_group') is not None and '@' not in item.nodeid:
            item.stash[UNGROUPED] = (
                f'--dist loadgroup did not group this test: pytest {pytest.__version__} with '
                'this pytest-xdist ignores xdist_group (pytest-dev/pytest-xdist#1386); '
                'install requirements/constraints.txt')


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """A test that should have run in its group fails at once, saying why (an error raised
    at a worker's collection would only show as xdist's INTERNALERROR)."""
    if UNGROUPED in item.stash:
        pytest.fail(item.stash[UNGROUPED], pytrace=False)


def room_use(item, beside_load: bool) -> str:
    """How a test uses the room: alone, shared, or free (it does not enter)."""
    if item.get_closest_marker(MARK) is not None:
        return ALONE
    if beside_load or item.get_closest_marker(MULTICORE) is not None:
        return SHARED
    return FREE


class Rooms:
    """The two lock files of one xdist run."""

    def __init__(self, folder: str) -> None:
        self.turnstile, self.room = (
            os.open(os.path.join(folder, f'wallclock.{name}'), os.O_RDWR | os.O_CREAT, 0o600)
            for name in ('turnstile', 'room'))

    def enter(self, use: str) -> None:
        if use == FREE:
            return
        fcntl.flock(self.turnstile, fcntl.LOCK_EX)
        if use == ALONE:
            fcntl.flock(self.room, fcntl.LOCK_EX)   # the turnstile stays closed meanwhile
        else:
            fcntl.flock(self.room, fcntl.LOCK_SH)
            fcntl.flock(self.turnstile, fcntl.LOCK_UN)

    def leave(self, use: str) -> None:
        if use == FREE:
            return
        fcntl.flock(self.room, fcntl.LOCK_UN)
        if use == ALONE:
            fcntl.flock(self.turnstile, fcntl.LOCK_UN)


_rooms: list = []


def _shared_rooms(config):
    """The run's rooms on an xdist worker (whose temporary folder xdist puts in the
    run's: ``.../pytest-N/popen-gw0``), else None."""
    if not hasattr(config, 'workerinput') or config.workerinput.get('workercount', 1) < 2:
        return None
    if not _rooms:
        _rooms.append(Rooms(os.path.dirname(os.path.abspath(config.option.basetemp))))
    return _rooms[0]


@pytest.hookimpl(hookwrapper=True, tryfirst=True)   # outside pytest-timeout's timer
def pytest_runtest_protocol(item, nextitem):
    """Hold the room as the test needs it for its set-up, call and tear-down. The wait for
    the room is not the test's time: beside a busy core every wallclock test holds it
    alone, one after another on their worker, and an ordinary test on the other worker
    once waited through them for more than its 120 s (pytest-timeout's timer had started
    before this wrapper, and its failure outside any test crashed the worker)."""
    rooms = _shared_rooms(item.config)
    use = room_use(item, bool(os.environ.get(BESIDE_LOAD)))
    if rooms is not None:
        rooms.enter(use)
    try:
        yield
    finally:
        if rooms is not None:
            rooms.leave(use)
