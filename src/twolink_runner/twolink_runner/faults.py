"""Faults of a set length for tests and benchmarks: a host stall (SIGSTOP, SIGCONT of a
process), a link down and up, timed from a thread that the processes under test cannot
keep off the CPU.

The test or benchmark process runs at normal priority beside realtime graphs (their
processes at SCHED_FIFO 50, the virtual MCU's tick loop at 60): its own
``time.sleep(0.6)`` between the two ends of a fault can end whenever the scheduler gives
it a core again, so the fault lasts longer than it says. In CI a 1 s device watchdog
tripped after a 0.6 s host stall, the device 1 s without a byte from the host (the
stall's own length was not measured then; here, the host resumes within 10 ms of
SIGCONT).
"""
from __future__ import annotations

from collections.abc import Callable
import os
import signal
import threading
import time

#: SCHED_FIFO priority of the thread that times a fault: above the graph's realtime
#: processes (timing.realtime_priority, 50) and the virtual MCU's tick loop (60)
FAULT_PRIORITY = 90


def timed_fault(begin: Callable[[], None], end: Callable[[], None], seconds: float) -> float:
    """Call ``begin()``, ``seconds`` later ``end()``, from a thread at
    :data:`FAULT_PRIORITY`; return how long the fault lasted [s], from ``begin`` done to
    ``end`` done. Without the right to SCHED_FIFO, normal scheduling (the length
    returned says what the fault was)."""
    lasted: list[float] = []

    def run() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FAULT_PRIORITY))
        except (PermissionError, OSError):
            pass
        begin()
        began = time.monotonic()
        time.sleep(seconds)
        end()
        lasted.append(time.monotonic() - began)
    thread = threading.Thread(target=run, name='timed-fault')
    thread.start()
    thread.join()
    if not lasted:
        raise RuntimeError('the fault thread failed (its traceback is above)')
    return lasted[0]


def stall_process(pid: int, seconds: float) -> float:
    """Stop process ``pid`` for ``seconds`` (a host stall: SIGSTOP, SIGCONT), timed by
    :func:`timed_fault`; returns the stall's length [s]."""
    return timed_fault(lambda: os.kill(pid, signal.SIGSTOP),
                       lambda: os.kill(pid, signal.SIGCONT), seconds)
