"""The firmware's graph port on QEMU's mps2-an385 (``--hardware qemu``): the plant channel's
frames, and the board itself ticking the plant from its own 1 kHz timer."""
import threading

from hypothesis import given
from hypothesis import strategies as st
import pytest

from twolink_core.parameter_file import build_scenario
from twolink_hardware import qemu_mcu
from twolink_hardware.qemu_mcu import BridgeFrames
from twolink_hardware.qemu_mcu import QemuBoard
from twolink_hardware.qemu_mcu import bridge_pwm
from twolink_hardware.qemu_mcu import pins_frame


def bridge_frame(d1, a1, b1, d2, a2, b2, corrupt=False):
    payload = bytes((d1, a1, b1, d2, a2, b2))
    check = qemu_mcu.BRIDGE
    for byte in payload:
        check ^= byte
    return bytes((qemu_mcu.SYNC, qemu_mcu.BRIDGE)) + payload + bytes((check ^ corrupt,))


def test_the_l298n_pins_give_the_signed_duty():
    assert bridge_pwm(120, 1, 0) == 120
    assert bridge_pwm(120, 0, 1) == -120
    assert bridge_pwm(120, 0, 0) == 0 and bridge_pwm(120, 1, 1) == 0


@given(st.lists(st.tuples(st.integers(0, 255), st.integers(0, 1), st.integers(0, 1),
                          st.integers(0, 255), st.integers(0, 1), st.integers(0, 1)),
                max_size=20),
       st.integers(1, 12))
def test_bridge_frames_cut_anywhere_come_out_whole_and_in_order(frames, cut):
    data = b''.join(bridge_frame(*f) for f in frames)
    rx, out = BridgeFrames(), []
    for k in range(0, len(data), cut):
        out += rx.feed(data[k:k + cut])
    assert out == [(bridge_pwm(*f[:3]), bridge_pwm(*f[3:])) for f in frames]
    assert rx.bad_frames == 0


def test_a_corrupted_bridge_frame_is_dropped_and_counted_and_the_next_one_read():
    rx = BridgeFrames()
    out = rx.feed(b'\x00\x17' + bridge_frame(10, 1, 0, 0, 0, 0, corrupt=True)
                  + bridge_frame(30, 0, 1, 40, 1, 0))
    assert out == [(-30, 40)] and rx.bad_frames == 1


def test_a_pins_frame_carries_negative_counts_and_the_estop():
    frame = pins_frame(-3, 70000, True)
    assert frame[:2] == bytes((qemu_mcu.SYNC, qemu_mcu.PINS)) and len(frame) == 12
    assert int.from_bytes(frame[2:6], 'little', signed=True) == -3
    assert int.from_bytes(frame[6:10], 'little', signed=True) == 70000
    assert frame[10] == 1
    check = 0
    for byte in frame[1:-1]:
        check ^= byte
    assert check == frame[-1]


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
def test_the_board_ticks_the_plant_and_its_pty_is_silent_until_a_hello(board):
    """The firmware sends a BRIDGE frame at every tick of its own timer (0 duty: it boots
    disarmed) and the plant answers each; the host pty stays silent (the device never
    speaks first)."""
    import os
    import select
    stop = threading.Event()
    served = threading.Thread(target=board.serve, args=(stop,))
    served.start()
    try:
        fd = os.open(board.link_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        deadline_ticks = 300
        spoke = b''
        while board.stats['ticks'] < deadline_ticks:
            if select.select([fd], [], [], 0.05)[0]:
                spoke += os.read(fd, 4096)
            assert served.is_alive()
        os.close(fd)
    finally:
        stop.set()
        served.join()
    assert spoke == b''
    assert board.frames.bad_frames == 0
