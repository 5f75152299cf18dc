"""A pytest plugin (``-p wallclock``, in pyproject.toml): tests marked ``wallclock`` run
alone when pytest-xdist runs the suite on several workers.

A wallclock test depends on the machine keeping time for it: a realtime loop, a device
watchdog, a fault schedule of seconds. The suite must pass beside one busy core (the
test command's ``--beside-load``), not beside a second graph of its own, so while a
wallclock test runs no other test runs; every other test may run beside any but a
wallclock one. Deterministic tests (lockstep graphs, the core) only get slower beside
each other.

The rule is a readers-writer lock on two files shared by the workers of one run, in
the run's temporary folder (``flock``; the kernel frees them if a worker dies): every
test holds ``room`` shared, a wallclock test holds it alone. A test first passes through
``turnstile``, which a waiting wallclock test keeps closed, so tests that keep arriving
cannot starve it.
Without xdist (one process) nothing is locked.
"""
import fcntl
import os

import pytest

MARK = 'wallclock'


def pytest_configure(config):
    config.addinivalue_line('markers', f'{MARK}: depends on wall-clock timing (realtime '
                            'loop, watchdog, fault schedule); runs alone under xdist')


class Rooms:
    """The two lock files of one xdist run."""

    def __init__(self, folder: str) -> None:
        self.turnstile, self.room = (
            os.open(os.path.join(folder, f'wallclock.{name}'), os.O_RDWR | os.O_CREAT, 0o600)
            for name in ('turnstile', 'room'))

    def enter(self, alone: bool) -> None:
        fcntl.flock(self.turnstile, fcntl.LOCK_EX)
        if alone:
            fcntl.flock(self.room, fcntl.LOCK_EX)   # the turnstile stays closed meanwhile
        else:
            fcntl.flock(self.room, fcntl.LOCK_SH)
            fcntl.flock(self.turnstile, fcntl.LOCK_UN)

    def leave(self, alone: bool) -> None:
        fcntl.flock(self.room, fcntl.LOCK_UN)
        if alone:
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


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Hold the room for the test's set-up, call and tear-down."""
    rooms = _shared_rooms(item.config)
    alone = item.get_closest_marker(MARK) is not None
    if rooms is not None:
        rooms.enter(alone)
    try:
        yield
    finally:
        if rooms is not None:
            rooms.leave(alone)
