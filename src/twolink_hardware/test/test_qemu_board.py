"""The firmware's graph port on QEMU's mps2-an385 (``--hardware qemu``): the mailbox the
plant's process shares with the emulated board, and the board itself booting and
answering its ticks."""
import ctypes
import os
import select
import threading

from hypothesis import given
from hypothesis import strategies as st
import pytest

from twolink_core.parameter_file import build_scenario
from twolink_hardware.qemu_mcu import D2H_SIZE
from twolink_hardware.qemu_mcu import H2D_SIZE
from twolink_hardware.qemu_mcu import Mailbox
from twolink_hardware.qemu_mcu import MailboxLink
from twolink_hardware.qemu_mcu import QemuBoard
from twolink_hardware.qemu_mcu import bridge_pwm


def test_the_l298n_pins_give_the_signed_duty():
    assert bridge_pwm(120, 1, 0) == 120
    assert bridge_pwm(120, 0, 1) == -120
    assert bridge_pwm(120, 0, 0) == 0 and bridge_pwm(120, 1, 1) == 0


def test_the_mailbox_layout_is_the_firmwares():
    """main.c's ``mailbox``: the offsets the firmware's fields have (it reports its size;
    a test here checks the fields' places, which a size alone would not)."""
    offsets = {name: getattr(Mailbox, name).offset for name, _ in Mailbox._fields_}
    assert offsets['tick_seq'] == 4 and offsets['counts'] == 12
    assert offsets['done_seq'] == 24 and offsets['bridge'] == 28
    assert offsets['h2d_head'] == 36 and offsets['d2h_tail'] == 48
    assert offsets['h2d'] == 68 and offsets['d2h'] == 68 + H2D_SIZE
    assert ctypes.sizeof(Mailbox) == 68 + H2D_SIZE + D2H_SIZE


@given(st.lists(st.binary(min_size=0, max_size=1500), max_size=30))
def test_host_bytes_cross_the_rings_whole_and_in_order_across_the_wrap(chunks):
    """The plant's side writes the host's bytes and reads the device's; here a second
    view of the same buffer plays the firmware: the rings wrap, indices run free, and a
    full ring takes only what fits."""
    buffer = bytearray(ctypes.sizeof(Mailbox))
    link, core = MailboxLink(buffer), Mailbox.from_buffer(buffer)
    core.h2d_tail = core.h2d_head = core.d2h_head = core.d2h_tail = 0xFFFFFF00  # wrap soon
    sent, got_by_core, got_by_plant = b'', b'', b''
    for chunk in chunks:
        n = link.to_device(chunk)
        assert n == min(len(chunk), H2D_SIZE - (core.h2d_head - core.h2d_tail) % 2**32)
        sent += chunk[:n]
        while core.h2d_tail != core.h2d_head:           # the core takes them
            got_by_core += bytes((core.h2d[core.h2d_tail % H2D_SIZE],))
            core.h2d_tail = (core.h2d_tail + 1) % 2**32
        for byte in chunk[:n]:                          # and echoes them back
            core.d2h[core.d2h_head % D2H_SIZE] = byte
            core.d2h_head = (core.d2h_head + 1) % 2**32
        got_by_plant += link.from_device()
    assert got_by_core == sent and got_by_plant == sent


def test_a_tick_is_posted_whole_and_answered_by_its_number():
    buffer = bytearray(ctypes.sizeof(Mailbox))
    link, core = MailboxLink(buffer), Mailbox.from_buffer(buffer)
    link.post_tick(123000, (-3, 70000), True)
    assert (core.tick_time_us, list(core.counts), core.estop) == (123000, [-3, 70000], 1)
    assert not link.answered()
    core.bridge[:6] = (200, 0, 1, 17, 1, 0)
    core.done_seq = core.tick_seq
    assert link.answered() and link.bridge_pwm() == (-200, 17)


@pytest.fixture
def board():
    from twolink_hardware.firmware import FirmwareBuildError
    try:
        b = QemuBoard(build_scenario(None, []), log=lambda text: None)
        b.start()
    except FirmwareBuildError as err:
        pytest.skip(str(err))
    yield b
    b.close()


@pytest.mark.wallclock
def test_the_board_boots_answers_its_ticks_and_is_silent_until_a_hello(board):
    """The firmware boots (its magic and the mailbox's size), answers every tick the
    plant posts with the bridge's pins (0 duty: it boots disarmed), and the host pty
    stays silent (the device never speaks first)."""
    assert board.mailbox.booted() and board.mailbox.layout_matches()
    stop = threading.Event()
    served = threading.Thread(target=board.serve, args=(stop,))
    served.start()
    try:
        fd = os.open(board.link_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        spoke = b''
        while board.mailbox.box.done_seq < 300:         # the firmware's answers
            if select.select([fd], [], [], 0.05)[0]:
                spoke += os.read(fd, 4096)
            assert served.is_alive()
        os.close(fd)
    finally:
        stop.set()
        served.join()
    assert spoke == b''
    assert board.pwm == (0, 0)
    print(f'FIGURE qemu_ticks_unanswered={board.stats["unanswered_ticks"]}'
          f'/{board.stats["ticks"]}')
