"""Where a silent node process is: its threads' Python stacks (faulthandler, asked for
with :data:`~twolink_ros.process.STACK_DUMP_SIGNAL`, written into its log) and, where gdb
is installed, their native stacks. A node stuck inside the middleware or the
EventsExecutor shows only its spin loop in Python; the native frames say which lock or
wait it is in."""
from __future__ import annotations

from collections import Counter
import os
import re
import shutil
import signal
import subprocess
import time

#: frames that say nothing about where a thread waits: the interpreter's own, the
#: thread's start and the C library's futex plumbing under a lock or a condition
_NOISE = re.compile(r'^(_?Py|_PyEval|_PyObject|method_vectorcall|cfunction_call|'
                    r'object_vacall|pymain|run_mod|run_eval|pyrun|_start|__libc_start|'
                    r'start_thread|clone3|thread_run|pythread_wrapper|__futex|'
                    r'__GI___futex|futex_wait|do_futex|__new_sem|_PyRun|Py_)')
_FRAME = re.compile(r'^#\d+\s+(?:0x[0-9a-f]+ in )?(?P<func>.+?) \(.*?\)(?: (?:at|from) '
                    r'(?P<where>\S+))?$')
_TEMPLATE = re.compile(r'<[^<>]*>')
#: frames kept of each thread, innermost first
FRAMES_PER_THREAD = 8


def python_stacks(pid: int, log_path: str, timeout_s: float = 3.0,
                  dump_signal: int = signal.SIGUSR1) -> str:
    """Every thread's Python stack of process ``pid`` (it registered faulthandler on
    ``dump_signal``), read from the end of its log; '' if none came within
    ``timeout_s``."""
    start = os.path.getsize(log_path)
    os.kill(pid, dump_signal)
    end, text, size = time.monotonic() + timeout_s, '', -1
    while time.monotonic() < end:
        with open(log_path, errors='replace') as log:
            log.seek(start)
            text = log.read()
        # a file, not the middleware: the dump is whole once it stops growing
        if 'most recent call first' in text and len(text) == size:
            break
        size = len(text)
        time.sleep(0.05)
    return text if 'most recent call first' in text else ''


def short_name(func: str) -> str:
    """A C++ frame's function without its namespaces, template arguments and
    parameters: ``DataReaderImpl::read_or_take``."""
    while True:
        shorter = _TEMPLATE.sub('', func)
        if shorter == func:
            break
        func = shorter
    func = func.split('(')[0].split(' ')[-1]
    return '::'.join(func.split('::')[-2:])


def condense_gdb(text: str) -> str:
    """gdb's ``thread apply all bt`` as one line per thread: its name and the innermost
    :data:`FRAMES_PER_THREAD` frames that are not interpreter or libc plumbing, threads
    with the same frames counted once."""
    threads: list[tuple[str, list[str]]] = []
    for line in text.splitlines():
        if line.startswith('Thread '):
            name = re.search(r'"([^"]*)"\)?:?\s*$', line)
            threads.append((name.group(1) if name else '?', []))
            continue
        frame = _FRAME.match(line.strip())
        if frame and threads:
            func = short_name(frame.group('func'))
            if _NOISE.match(func) or func == '??' or func.endswith('ThreadProxy'):
                continue
            where = os.path.basename(frame.group('where') or '')
            label = f'{func} [{where}]' if '.so' in where else func
            if len(threads[-1][1]) < FRAMES_PER_THREAD:
                threads[-1][1].append(label)
    counted = Counter((name, ' <- '.join(frames)) for name, frames in threads)
    return '\n'.join(f'  {n} x thread "{name}": {frames or "(no native frames)"}'
                     for (name, frames), n in counted.items())


def native_stacks(pid: int, timeout_s: float = 30.0) -> str:
    """Every thread's native stack of process ``pid``, condensed
    (:func:`condense_gdb`); '' without gdb, or when it cannot attach (no ptrace right)."""
    gdb = shutil.which('gdb')
    if gdb is None:
        return ''
    try:
        out = subprocess.run([gdb, '-p', str(pid), '-batch', '-nx',
                              '-ex', 'set pagination off', '-ex', 'thread apply all bt'],
                             capture_output=True, text=True, timeout=timeout_s).stdout
    except (subprocess.TimeoutExpired, OSError):
        return ''
    return condense_gdb(out)
