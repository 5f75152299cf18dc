"""A silent process's stacks, as a timed-out service call reports them: Python's from
faulthandler and, where gdb is installed, the native frames that name the wait."""
import shutil
import subprocess
import sys
import time

import pytest

from twolink_runner import stacks

#: a process that registers the dump signal, says so, then waits in a C call (a long
#: sleep) inside a function of its own
STUCK = '''
import faulthandler, signal, time
faulthandler.register(signal.SIGUSR1, all_threads=True)
print('stuck', flush=True)
def wait_forever():
    time.sleep(600)
wait_forever()
'''


@pytest.fixture
def stuck_process(tmp_path):
    log_path = tmp_path / 'stuck.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen([sys.executable, '-c', STUCK], stdout=subprocess.PIPE,
                                stderr=log, text=True)
    assert proc.stdout.readline() == 'stuck\n'          # its handler is registered
    yield proc, str(log_path)
    proc.kill()
    proc.wait()


def test_python_stacks_name_the_waiting_line(stuck_process):
    proc, log_path = stuck_process
    deadline = time.monotonic() + 30
    text = ''
    # asked again until the process has got from its print into the sleep
    while 'in wait_forever' not in text and time.monotonic() < deadline:
        text = stacks.python_stacks(proc.pid, log_path, timeout_s=10)
    assert 'most recent call first' in text and 'in wait_forever' in text, text


@pytest.mark.skipif(shutil.which('gdb') is None, reason='gdb is not installed')
def test_native_stacks_name_the_call_the_main_thread_waits_in(stuck_process):
    proc, _ = stuck_process
    deadline = time.monotonic() + 60
    text = ''
    # asked again until the process has got from its print into the sleep
    while 'nanosleep' not in text and time.monotonic() < deadline:
        text = stacks.native_stacks(proc.pid)
    assert 'nanosleep' in text, text


def test_condense_gdb_keeps_the_frames_that_say_where():
    sample = '\n'.join([
        'Thread 2 (Thread 0x7f (LWP 11) "dds.udp.7001"):',
        '#0  0x00007f in __libc_recvfrom (fd=18, buf=0x5) at ../linux/recvfrom.c:27',
        '#1  0x00007f in eprosima::fastdds::rtps::UDPChannelResource::Receive('
        'unsigned char*, unsigned int) () from /x/libfastrtps.so.2.14',
        'Thread 1 (Thread 0x7e (LWP 10) "python"):',
        '#0  futex_wait (private=0, expected=2, futex_word=0x5) at ../nptl/futex-internal.h:146',
        '#1  __GI___lll_lock_wait (futex=0x5, private=0) at ./nptl/lowlevellock.c:49',
        '#2  0x00007f in eprosima::fastdds::dds::DataReaderImpl::read_or_take('
        'eprosima::fastdds::dds::LoanableCollection&, std::vector<int, std::allocator<int> >&)'
        ' () from /x/libfastrtps.so.2.14',
        '#3  0x00007f in rcl_take () from /x/librcl.so',
        '#4  0x00007f in _PyEval_EvalFrameDefault (tstate=0x1) at Python/ceval.c:4769'])
    lines = stacks.condense_gdb(sample).splitlines()
    assert lines[0] == ('  1 x thread "dds.udp.7001": __libc_recvfrom <- '
                        'UDPChannelResource::Receive [libfastrtps.so.2.14]')
    assert lines[1] == ('  1 x thread "python": __GI___lll_lock_wait <- '
                        'DataReaderImpl::read_or_take [libfastrtps.so.2.14] <- '
                        'rcl_take [librcl.so]')


def test_native_stacks_of_a_process_that_is_gone_is_empty():
    proc = subprocess.Popen([sys.executable, '-c', 'pass'])
    proc.wait()
    assert stacks.native_stacks(proc.pid, timeout_s=20) == ''
