"""The host's protocol state machine against the firmware core, on a simulated clock (no
pty, no threads), and the virtual MCU's pty behaviour."""
import math
import threading
import time

import pytest

from twolink_core.device import protocol as proto
from twolink_core.device.link import Backoff
from twolink_core.device.link import DeviceLink
from twolink_core.device.link import DeviceTimeline
from twolink_core.device.link import HandshakeError
from twolink_core.device.link import LinkState
from twolink_core.device.link import Unwrap
from twolink_core.loop import kernel
from twolink_core.model.encoder import Encoder
from twolink_core.model.params import EncoderParams
from twolink_hardware.firmware import FirmwareDevice


class Bench:
    """A firmware core and a host link wired back to back, 1 ms per tick."""

    def __init__(self, **device) -> None:
        self.now_us = 0
        self.device = FirmwareDevice(0x1234, 0, **device)
        self.link = DeviceLink()
        self.samples = []
        self.to_device(self.link.connected(0.0))

    def to_device(self, data: bytes) -> None:
        self.device.receive(data, self.now_us)

    def run(self, ms: int, command=None, each_ms=None) -> None:
        for _ in range(ms):
            self.now_us += 1000
            self.device.tick(self.now_us)
            self.samples += self.link.receive(self.device.take_tx())
            self.to_device(self.link.take_outbox() + self.link.poll(self.now_us / 1e6))
            if command is not None and self.link.may_drive:
                self.to_device(self.link.command(*command, self.now_us))
            if each_ms is not None:
                each_ms(self)


def test_unwrap_and_backoff():
    unwrap = Unwrap(32)
    assert unwrap(2 ** 31 - 2) == 2 ** 31 - 2
    assert unwrap(-2 ** 31 + 1) == 2 ** 31 + 1          # int32 wrapped: keeps counting
    assert unwrap(2 ** 31 - 2) == 2 ** 31 - 2
    backoff = Backoff(0.05, 0.3)
    assert [backoff.next_delay() for _ in range(4)] == [0.05, 0.1, 0.2, 0.3]
    backoff.reset()
    assert backoff.next_delay() == 0.05


def test_handshake_activate_drive_and_watchdog_latch():
    bench = Bench()
    bench.run(5)
    assert bench.link.state is LinkState.INACTIVE and bench.link.boot_id == 0x1234
    assert bench.link.info.watchdog_ms == 50 and bench.link.info.stream_rate_hz == 1000
    bench.to_device(bench.link.activate())
    bench.run(20, command=(120, -80))
    assert bench.link.state is LinkState.ACTIVE
    assert bench.samples[-1].pwm == (120, -80)
    bench.run(51)                                          # the host stops sending
    assert bench.samples[-1].pwm == (0, 0)
    assert bench.samples[-1].status & proto.Status.WATCHDOG
    assert bench.link.state is LinkState.INACTIVE
    assert any('watchdog' in e for e in bench.link.take_events())
    bench.to_device(bench.link.activate())                 # latched: ENABLE alone fails
    bench.run(5, command=(50, 50))
    assert bench.samples[-1].pwm == (0, 0)
    bench.to_device(bench.link.clear_fault())
    bench.run(5, command=(50, 50))
    assert bench.samples[-1].pwm == (50, 50) and bench.link.may_drive


def test_watchdog_zeroes_the_pwm_within_50_ms():
    bench = Bench()
    bench.run(3)
    bench.to_device(bench.link.activate())
    bench.run(10, command=(200, 200))
    last_cmd = bench.now_us
    bench.run(60)
    zero_at = next(s.mcu_time_us for s in bench.samples if s.mcu_time_us > last_cmd
                   and s.pwm == (0, 0))
    assert zero_at - last_cmd <= 50_000


@pytest.mark.parametrize('device,needle', [
    ({'protocol_version': 1}, 'device protocol version 1, host speaks 3'),
    ({'protocol_version': 2}, 'device protocol version 2, host speaks 3'),
    ({'protocol_version': 4}, 'device protocol version 4, host speaks 3'),
])
def test_mismatch_is_refused_naming_both_sides(device, needle):
    bench = Bench(**device)
    with pytest.raises(HandshakeError, match=needle):
        bench.run(5)


def test_schema_mismatch_names_both_hashes():
    link = DeviceLink()
    link.connected(0.0)
    ack = proto.encode(proto.MsgType.HELLO_ACK, 1, schema_hash=0xABCDEF01, boot_id=1,
                       stream_rate_hz=1000, watchdog_ms=50, firmware_id=b'x' * 16)
    with pytest.raises(HandshakeError, match=f'0xabcdef01, host 0x{proto.SCHEMA_HASH:08x}'):
        link.receive(ack)


def test_reset_device_latches_reference_lost_until_rehomed():
    bench = Bench()
    bench.run(3)
    bench.to_device(bench.link.activate())
    bench.run(5, command=(10, 10))
    bench.device = FirmwareDevice(0x9999, bench.now_us)      # power cycle: new boot id
    bench.to_device(bench.link.connected(0.1))
    bench.run(5)
    assert bench.link.reference_lost and not bench.link.may_drive
    assert bench.link.activate() == b''                    # refuses to arm
    assert any('encoder reference lost' in e for e in bench.link.take_events())
    bench.link.rehome()
    bench.to_device(bench.link.activate())
    bench.run(5, command=(10, 10))
    assert bench.link.may_drive and bench.samples[-1].pwm == (10, 10)


def test_corrupted_bytes_rejected_and_counted_never_acted_on():
    import random
    rng = random.Random(7)
    bench = Bench()
    bench.run(3)
    bench.to_device(bench.link.activate())
    flips = 0
    for _ in range(2000):
        bench.now_us += 1000
        bench.device.tick(bench.now_us)
        data = bytearray(bench.device.take_tx())
        for i in range(len(data)):
            if rng.random() < 0.01:
                data[i] ^= 1 << rng.randrange(8)
                flips += 1
        bench.samples += bench.link.receive(bytes(data))
        if bench.link.may_drive:
            bench.to_device(bench.link.command(77, -77, bench.now_us))
    assert flips > 100 and bench.link.reader.rejected > 100
    # every accepted sample is one the device sent: the PWM it reports is 0 or 77
    assert {s.pwm for s in bench.samples} <= {(0, 0), (77, -77)}
    assert len(bench.samples) > 1000


def test_timeline_matches_sim_mode_encoder_and_never_goes_back():
    params = EncoderParams()
    timeline = DeviceTimeline(Encoder(params, 1e-3), (-math.pi / 2, 0.0), 1_000_000)
    sim = Encoder(params, 1e-3)
    rpc = params.rad_per_count
    q0 = (-math.pi / 2, 0.0)
    c0 = [kernel.encoder_counts(q, rpc) for q in q0]
    from twolink_core.device.link import DeviceSample
    for k in range(30):
        q = (q0[0] + 0.002 * k, q0[1] - 0.001 * k)
        counts = tuple(kernel.encoder_counts(v, rpc) - c for v, c in zip(q, c0))
        sample = DeviceSample(5_000_000 + 1000 * k, counts, (0, 0), proto.Status(0), 0, 0)
        stamp, pos, vel = timeline.place(sample, 1, 0.0)
        assert stamp == k * 1_000_000
        assert (pos, vel) == sim.measure(*q, step=k)
    # reboot: the MCU clock restarts; the graph's time keeps going forward
    sample = DeviceSample(0, (0, 0), (0, 0), proto.Status(0), 0, 0)
    stamp, _, _ = timeline.place(sample, 2, 0.5)
    assert stamp > 29 * 1_000_000


def test_virtual_mcu_unplug_replug_under_the_same_path():
    from twolink_core.parameter_file import build_scenario
    from twolink_hardware.mcu_sim import PtyLink
    from twolink_hardware.mcu_sim import VirtualMcu
    from twolink_hardware.serial_port import SerialPort
    from twolink_hardware.serial_port import Unplugged
    link = PtyLink()
    mcu = VirtualMcu(build_scenario(None), link, seed=3, log=lambda text: None)
    stop = threading.Event()
    thread = threading.Thread(target=mcu.serve, args=(stop,))
    thread.start()
    try:
        port = SerialPort(link.link_path)
        host = DeviceLink()
        port.write(host.connected(time.monotonic()))
        deadline = time.monotonic() + 5
        while host.state is not LinkState.INACTIVE and time.monotonic() < deadline:
            host.receive(port.read(0.01))
        assert host.state is LinkState.INACTIVE
        mcu.command('unplug')
        with pytest.raises(Unplugged):
            for _ in range(500):
                port.read(0.01)
        port.close()
        mcu.command('replug')
        port = SerialPort(link.link_path)              # the same name again
        host = DeviceLink()
        port.write(host.connected(time.monotonic()))
        deadline = time.monotonic() + 5
        while host.state is not LinkState.INACTIVE and time.monotonic() < deadline:
            host.receive(port.read(0.01))
        assert host.state is LinkState.INACTIVE and host.boot_id == mcu.device.boot_id
        port.close()
    finally:
        stop.set()
        thread.join()
        link.close()


def test_a_link_removes_the_directory_it_made(tmp_path):
    """The virtual MCU's pty link lives in a temporary directory of its own unless given a
    path; closing it leaves nothing behind (a run used to leave one per device)."""
    import os

    from twolink_hardware.mcu_sim import PtyLink
    made = PtyLink()
    folder = os.path.dirname(made.link_path)
    assert os.path.islink(made.link_path)
    made.close()
    assert not os.path.exists(folder)
    given = PtyLink(str(tmp_path / 'tty'))
    given.close()
    assert tmp_path.exists() and not os.path.lexists(tmp_path / 'tty')


# -- the loop on the device (protocol version 2, 3) ------------------------------------------

def device_loop_bench(controller=None, watchdog_ms=300):
    from twolink_core.control.controller import ControllerConfig
    from twolink_core.device.loop_setup import encoder_section
    from twolink_core.device.loop_setup import law_sections
    from twolink_core.model.params import RobotParams
    robot = RobotParams()
    controller = controller or ControllerConfig(mode='pid_friction_feedforward')
    bench = Bench()
    home = (-1000, 2000)
    sections = law_sections(controller, robot) + [
        encoder_section(robot.encoder.rad_per_count, home, 10, 0.001)]
    assert bench.link.set_loop(sections, watchdog_ms, 0.0) == b''    # after the handshake
    return bench, robot, controller, home


def test_device_loop_configures_then_computes_what_the_host_would_bit_for_bit():
    from twolink_core.control.controller import ArmController
    bench, robot, controller, home = device_loop_bench()
    bench.run(10)
    assert bench.link.device_loop and bench.link.loop.state == 'ready'
    assert any('closes the loop' in e for e in bench.link.take_events())
    assert bench.samples[-1].status & proto.Status.DEVICE
    bench.to_device(bench.link.activate())
    q_meas = tuple(c * robot.encoder.rad_per_count for c in home)   # the counts stay 0

    def point(t_us):
        t = t_us / 1e6
        return ((-1.2 + 0.3 * math.sin(t), 0.4 * math.cos(t)),
                (0.3 * math.cos(t), -0.4 * math.sin(t)),
                (-0.3 * math.sin(t), -0.4 * math.cos(t)))

    def stream(b):                              # 20 ms ahead, one point a tick
        b.to_device(b.link.reference(b.now_us + 20_000, *point(b.now_us + 20_000)))
    for t_us in range(bench.now_us + 1000, bench.now_us + 21_000, 1000):
        bench.to_device(bench.link.reference(t_us, *point(t_us)))
    bench.run(100, each_ms=stream)
    assert bench.link.state is LinkState.ACTIVE
    terms = [t for t in bench.link.take_terms() if t.ref_time_us]
    assert len(terms) >= 90
    host = ArmController(controller, robot, 0.001)
    for t in terms:
        out = host.update(*point(t.ref_time_us), q_meas, (0.0, 0.0))
        assert t.flags == 0 and t.mcu_time_us == t.ref_time_us
        for name in ('voltage', 'p', 'i', 'd', 'friction', 'feedforward', 'error'):
            assert t.values[name] == getattr(out, name), (t.mcu_time_us, name)
    # the host stops streaming: 20 ms on the points queued, then the device holds the
    # last point at rest, then the watchdog
    bench.run(50)
    held = [bool(t.flags & proto.TermsFlags.UNDERRUN) for t in bench.link.take_terms()]
    assert held == [False] * 20 + [True] * 30
    assert bench.link.state is LinkState.ACTIVE
    assert bench.samples[-1].status & proto.Status.UNDERRUN and bench.link.may_drive
    bench.run(300)
    assert bench.samples[-1].status & proto.Status.WATCHDOG and not bench.link.may_drive


def test_device_loop_interpolates_sparse_points_and_rides_out_their_lead():
    """Points 10 ms apart (timing.trajectory_rate_hz 100): every tick between tracks the
    quintic through its two points (point_trajectory's segment, as the host interpolates
    a joint_trajectory), so 2 s of points queued at once carry the arm for 2 s with the
    host silent; then the device holds."""
    from twolink_core.control.controller import ArmController
    from twolink_core.control.point_trajectory import segment_at
    bench, robot, controller, home = device_loop_bench(watchdog_ms=2500)
    bench.run(10)
    bench.to_device(bench.link.activate())
    q_meas = tuple(c * robot.encoder.rad_per_count for c in home)
    step_us = 10_000

    def point(t_us):
        t = t_us / 1e6
        return ((-1.2 + 0.3 * math.sin(3 * t), 0.4 * math.cos(3 * t)),
                (0.9 * math.cos(3 * t), -1.2 * math.sin(3 * t)),
                (-2.7 * math.sin(3 * t), -3.6 * math.cos(3 * t)))
    first = bench.now_us + 1000
    knots = list(range(first, first + 2_000_000 + 1, step_us))
    for t_us in knots:
        bench.to_device(bench.link.reference(t_us, *point(t_us)))
    bench.run(2100)
    terms = [t for t in bench.link.take_terms() if t.ref_time_us]
    moving = [t for t in terms if t.mcu_time_us < knots[-1]]
    assert len(moving) >= 1900 and all(t.flags == 0 for t in moving)
    host = ArmController(controller, robot, 0.001)
    between = 0
    for t in moving:
        k = (t.mcu_time_us - first) // step_us
        a, b = point(knots[k]), point(knots[k + 1])
        tau = (t.mcu_time_us - knots[k]) * 1e-6
        ref = [segment_at(tau, step_us * 1e-6, (a[0][j], a[1][j], a[2][j]),
                        (b[0][j], b[1][j], b[2][j]), 'quintic') for j in (0, 1)]
        out = host.update(*(tuple(r[n] for r in ref) for n in range(3)), q_meas, (0.0, 0.0))
        between += tau > 0.0
        assert t.ref_time_us == knots[k]
        for name in ('voltage', 'feedforward', 'error'):
            assert t.values[name] == pytest.approx(getattr(out, name), rel=1e-9, abs=1e-9)
    assert between >= 0.85 * len(moving)
    held = [t for t in terms if t.mcu_time_us > knots[-1]]
    assert held and all(t.flags & proto.TermsFlags.UNDERRUN for t in held)


def test_device_loop_refusal_names_the_section_and_joint():
    bench, *_ = device_loop_bench()
    bench.run(10)
    sections = [(sec, j, tuple(math.nan if (sec == proto.Section.GAINS and j == 1 and k == 0)
                               else v for k, v in enumerate(values)))
                for (sec, j), values in bench.link.loop.sections.items()]
    bench.to_device(bench.link.set_loop(sections, 300, bench.now_us / 1e6))
    bench.run(5)
    assert bench.link.loop.state == 'refused'
    assert bench.link.loop.refusal == 'the device refused CONFIG gains joint 2: invalid'


def test_a_gain_change_reaches_the_running_device_with_the_integral_kept():
    """DeviceLoopSetup.update: only the changed section goes out; the device takes it at
    its next tick (tl_controller_set_config: integrals kept, limited to the new span)."""
    from dataclasses import replace

    from twolink_core.device.loop_setup import law_sections
    bench, robot, controller, home = device_loop_bench()
    bench.run(10)
    bench.to_device(bench.link.activate())
    for t_us in range(bench.now_us + 1000, bench.now_us + 300_000, 1000):
        bench.to_device(bench.link.reference(t_us, (0.5, 0.5), (0.0, 0.0), (0.0, 0.0)))
    bench.run(100)                                   # a steady error: the integral grows
    last = bench.link.take_terms()[-1].values
    stiffer = replace(controller, joint1=replace(controller.joint1, p=controller.joint1.p * 2))
    frames = bench.link.set_loop(law_sections(stiffer, robot) + [
        next((s, j, v) for (s, j), v in bench.link.loop.sections.items()
             if s == proto.Section.ENCODER)], 300, bench.now_us / 1e6)
    assert proto.FrameReader().feed(frames)[0].fields['section'] == proto.Section.GAINS
    assert len(proto.FrameReader().feed(frames)) == 1
    bench.to_device(frames)
    bench.run(2)
    after = bench.link.take_terms()[0].values
    assert after['p'][0] == pytest.approx(2 * last['p'][0], rel=0.01)    # joint 1 only
    assert after['p'][1] == pytest.approx(last['p'][1], rel=0.01)
    assert abs(after['i'][0] - last['i'][0]) < 0.01               # no jump of the integral


def test_fault_watch_reports_each_new_fault_once_by_its_kind():
    """The identification re-arms after a watchdog trip and stops at anything else; a
    /diagnostics message repeated, or one from before a fault it has seen, is nothing
    new."""
    from twolink_core.device.link import FaultWatch
    from twolink_core.device.protocol import Status
    watch = FaultWatch()
    latched = int(Status.WATCHDOG | Status.DISARMED)
    assert watch.update(0, 0) is None
    assert watch.update(1, latched) == 'watchdog'
    assert watch.update(1, latched) is None and watch.update(0, 0) is None
    assert watch.update(2, int(Status.ESTOP | Status.DISARMED)) == 'estop'
    assert watch.update(4, int(Status.DISARMED)) == 'disarmed'


def test_the_lead_is_refused_when_its_points_overfill_the_devices_queue():
    import re

    from twolink_core.device.loop_setup import DEVICE_REF_CAPACITY
    from twolink_core.device.loop_setup import check_device_lead
    from twolink_core.errors import ParameterError
    from twolink_hardware import firmware
    header = (firmware.firmware_dir() / 'core' / 'tl_device.h').read_text()
    assert int(re.search(r'#define TL_REF_CAPACITY (\d+)u', header).group(1)) == \
        DEVICE_REF_CAPACITY
    check_device_lead(0.25, 1000.0)                 # the default: 250 points
    check_device_lead(2.5, 100.0)
    with pytest.raises(ParameterError, match='trajectory.lead_s.*500 points.*1000 Hz'):
        check_device_lead(0.5, 1000.0)
    # the trajectory node's sections refuse it as a parameter (start-up and run time)
    from twolink_core import interfaces
    from twolink_core.parameter_file import NODE_SECTIONS
    from twolink_core.parameter_file import build_sections
    sections = NODE_SECTIONS[interfaces.TRAJECTORY_NODE]
    with pytest.raises(ParameterError, match='trajectory.lead_s'):
        build_sections(sections, {'trajectory.lead_s': 2.0})
    built = build_sections(sections, {'trajectory.lead_s': 2.0,
                                      'timing.trajectory_rate_hz': 100.0})
    assert built['trajectory'].lead_s == 2.0
