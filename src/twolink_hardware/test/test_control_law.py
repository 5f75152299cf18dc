"""The device's control law (firmware/core/tl_control.c) against the Python kernel.

On the host (gcc, glibc's libm as CPython's math, -ffp-contract=off) every output must be
the kernel's double bit for bit, on random rows and inputs (hypothesis) and along a
recorded closed-loop run; cross-compiled for the Cortex-M3 and run in QEMU (soft-float,
newlib's libm) within 1e-12 relative; and one update must fit the 1 ms tick's budget.
"""
import math
import re
import statistics
import struct

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest

from twolink_core.loop import kernel
from twolink_core.loop.codes import ANTI_WINDUP
from twolink_core.loop.codes import MODES
from twolink_core.loop.codes import VELOCITY_SOURCES
from twolink_core.sim.simulation import LoopStep
from twolink_core.sim.simulation import Scenario
from twolink_hardware import firmware

#: one control tick at 1 kHz on a 96 MHz LPC1768 (the paper's board)
TICK_BUDGET_CYCLES = 96_000
#: Cortex-M3 (newlib's exp, sin, cos) against the kernel (glibc's)
M3_RELATIVE_TOLERANCE = 1e-12


def bits(x: float) -> str:
    return struct.pack('>d', x).hex()


def same_bits(a, b) -> bool:
    return [bits(x) for x in a] == [bits(x) for x in b]


# -- one source of truth for the rows ----------------------------------------------------

def enum_names(header: str, last: str) -> list[str]:
    body = re.search(r'enum\s*\{([^}]*\b' + last + r'\b[^}]*)\}', header).group(1)
    return [name.strip() for name in body.split(',') if name.strip()]


def test_the_c_rows_and_codes_are_the_kernels():
    header = (firmware.firmware_dir() / 'core' / 'tl_control.h').read_text()
    for fields, prefix, last in ((kernel.PLANT_FIELDS, 'TL_P_', 'TL_PLANT_FIELDS'),
                                 (kernel.STRIBECK_FIELDS, 'TL_', 'TL_STRIBECK_FIELDS'),
                                 (kernel.GAIN_FIELDS, 'TL_G_', 'TL_GAIN_FIELDS'),
                                 (kernel.CONTROL_FIELDS, 'TL_C_', 'TL_CONTROL_FIELDS')):
        names = enum_names(header, last)
        assert names[-1] == last
        assert [n.removeprefix(prefix).lower() for n in names[:-1]] == list(fields)
    for choices, prefix, first in ((ANTI_WINDUP, 'TL_ANTIWINDUP_', 'TL_ANTIWINDUP_NONE'),
                                   (MODES, 'TL_MODE_', 'TL_MODE_PID'),
                                   (VELOCITY_SOURCES, 'TL_SOURCE_', 'TL_SOURCE_MEASURED')):
        names = enum_names(header, first)
        assert [n.removeprefix(prefix).lower() for n in names] == list(choices)


# -- host build: bit for bit ------------------------------------------------------------

finite = st.floats(-1e3, 1e3, allow_nan=False)
speeds = st.one_of(st.just(0.0), st.floats(-30.0, 30.0), st.sampled_from([1e-9, -1e-9]))


@st.composite
def curves(draw):
    row = []
    for _ in ('pos', 'neg'):
        fc = draw(st.floats(0.0, 5.0))
        row += [fc + draw(st.floats(0.0, 5.0)), fc, draw(st.floats(0.0, 1.0)),
                draw(st.floats(1e-3, 2.0))]
    return tuple(row)


@st.composite
def gain_rows(draw):
    u_max = draw(st.floats(0.1, 24.0))
    u_min = draw(st.one_of(st.just(-u_max), st.floats(-24.0, u_max - 1e-3)))
    return (draw(st.floats(0.0, 500.0)), draw(st.floats(0.0, 5e3)), draw(st.floats(0.0, 5.0)),
            u_max, u_min, float(draw(st.integers(0, 2))),
            draw(st.one_of(st.just(math.inf), st.floats(1e-4, 1.0))))


@st.composite
def control_rows(draw):
    return (float(draw(st.integers(0, 2))), float(draw(st.integers(0, 2))),
            draw(st.floats(0.0, 1.0)), draw(st.floats(1e-4, 0.1)),
            draw(st.sampled_from([12.0 / 255.0, 0.05, 1.0])),
            draw(st.one_of(st.just(0.0), st.floats(1e-3, 10.0))))


model_rows = st.tuples(*[st.floats(1e-4, 10.0) for _ in kernel.PLANT_FIELDS])


@settings(max_examples=600, deadline=None)
@given(ctrl=control_rows(), gains=gain_rows(), comp=curves(), i_term=st.floats(-30.0, 30.0),
       dt=st.floats(1e-4, 0.1), q_d=finite, q_meas=finite, qd_d=speeds, qd_meas=speeds,
       ff=st.floats(-15.0, 15.0))
def test_one_joint_on_the_host_is_the_kernel_bit_for_bit(ctrl, gains, comp, i_term, dt, q_d,
                                                          q_meas, qd_d, qd_meas, ff):
    args = (ctrl, gains, comp, i_term, dt, q_d, qd_d, q_meas, qd_meas, ff)
    assert same_bits(firmware.c_control_joint(*args), kernel.control_joint(*args))


def test_one_joint_on_the_host_is_the_kernel_on_20000_uniform_random_cases():
    """Broad coverage at little cost beside hypothesis's search for edges."""
    import numpy as np
    rng = np.random.default_rng(19)
    for _ in range(20_000):
        u_max = rng.uniform(0.1, 24.0)
        fc = rng.uniform(0.0, 5.0, 2)
        ctrl = (float(rng.integers(3)), float(rng.integers(3)), rng.uniform(0.0, 0.5),
                rng.uniform(1e-4, 0.1), 12.0 / 255.0, 0.0)
        gains = (rng.uniform(0, 500), rng.uniform(0, 5e3), rng.uniform(0, 5), u_max,
                 -u_max, float(rng.integers(3)), rng.choice([math.inf, rng.uniform(1e-4, 1)]))
        comp = (fc[0] + rng.uniform(0, 5), fc[0], rng.uniform(0, 1), rng.uniform(1e-3, 2),
                fc[1] + rng.uniform(0, 5), fc[1], rng.uniform(0, 1), rng.uniform(1e-3, 2))
        args = (ctrl, gains, comp, rng.uniform(-30, 30), rng.uniform(1e-4, 0.1),
                *rng.uniform(-4, 4, 1), *rng.uniform(-20, 20, 1), *rng.uniform(-4, 4, 1),
                *rng.uniform(-20, 20, 1), rng.uniform(-15, 15))
        args = tuple(float(a) if not isinstance(a, tuple) else tuple(map(float, a))
                     for a in args)
        assert same_bits(firmware.c_control_joint(*args), kernel.control_joint(*args)), args


@settings(max_examples=300, deadline=None)
@given(ctrl=control_rows(), model=model_rows, q=st.tuples(finite, finite),
       qd=st.tuples(speeds, speeds), qdd=st.tuples(finite, finite))
def test_the_feedforward_on_the_host_is_the_kernels_bit_for_bit(ctrl, model, q, qd, qdd):
    args = (ctrl, model, q[0], q[1], qd[0], qd[1], qdd[0], qdd[1])
    assert same_bits(firmware.c_feedforward_volts(*args), kernel.feedforward_volts(*args))


@settings(max_examples=300, deadline=None)
@given(pwm=st.one_of(st.floats(-400.0, 400.0), st.sampled_from([0.5, -0.5, 254.5, -0.0])))
def test_the_duty_the_device_drives_is_the_kernels(pwm):
    assert bits(firmware.c_pwm_duty(pwm, 255.0)) == bits(kernel.pwm_duty(pwm, 255.0))


@settings(max_examples=300, deadline=None)
@given(ends=st.tuples(*[st.tuples(finite, st.floats(-30.0, 30.0), st.floats(-300.0, 300.0))
                        for _ in range(4)]),
       span_us=st.integers(1000, 100_000), at=st.floats(0.0, 1.0),
       t0_us=st.integers(0, 2**32 - 1))
def test_the_devices_reference_between_points_is_the_trajectorys_quintic(ends, span_us, at,
                                                                         t0_us):
    """tl_ref_between (points sparser than the tick) against point_trajectory's quintic
    segment, the one joint_trajectory is interpolated with on the host: the same within
    rounding (products on the device, powers here), also across the 32-bit clock's wrap."""
    from twolink_core.control.point_trajectory import segment_at
    tau_us = int(at * span_us)
    a0, a1, b0, b1 = ends
    got = firmware.c_ref_between((t0_us, (a0[0], a1[0]), (a0[1], a1[1]), (a0[2], a1[2])),
                                 (t0_us + span_us, (b0[0], b1[0]), (b0[1], b1[1]),
                                  (b0[2], b1[2])), t0_us + tau_us)
    for j, (a, b) in enumerate(((a0, b0), (a1, b1))):
        want = segment_at(tau_us * 1e-6, span_us * 1e-6, a, b, 'quintic')
        for k in range(3):
            scale = 1.0 + sum(abs(x) for x in (*a, *b)) * (1e6 / span_us) ** k
            assert math.isclose(got[k][j], want[k], rel_tol=1e-9, abs_tol=1e-9 * scale), \
                (j, k, got[k][j], want[k])


def recorded_run(mode: str, trajectory: dict, seconds: float = 2.0):
    """Every control sample of an offline closed-loop run (ArmController's own inputs and
    output), recorded as the controller saw it."""
    scenario = Scenario.from_dict({'controller': {'mode': mode}, 'trajectory': trajectory,
                                   'duration_s': seconds})
    loop = LoopStep(scenario)
    samples = []
    update = loop.controller.update

    def recording(*args, **kwargs):
        out = update(*args, **kwargs)
        samples.append((args, out))
        return out
    loop.controller.update = recording
    for _ in range(scenario.n_steps):
        loop.advance()
    return scenario, samples


RUNS = {
    'setpoint': ('pid_friction', {'kind': 'step'}),
    'tracking': ('pid_friction_feedforward', {'kind': 'sinusoid'}),
}


def as_dict(out) -> dict:
    return {name: getattr(out, 'pwm' if name == 'pwm' else name)
            for name in firmware.CONTROL_OUTPUT_FIELDS}


@pytest.mark.parametrize('run', sorted(RUNS))
def test_the_controller_on_the_host_is_the_kernels_along_a_recorded_run(run):
    scenario, samples = recorded_run(*RUNS[run])
    device = firmware.DeviceController(scenario.controller, scenario.believed_robot)
    dt = scenario.timing.control_period_s
    for k, (args, out) in enumerate(samples):
        got = device.update(*args, dt_s=dt)
        for name, want in as_dict(out).items():
            assert same_bits(got[name], want), (k, name, got[name], want)
    # a non-finite sample holds the last output; a gain change keeps the integral
    held = device.update((math.nan, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), dt)
    assert same_bits(held['voltage'], samples[-1][1].voltage)
    before = device.i_term
    device.set_config(scenario.controller)
    assert same_bits(device.i_term, before)


# -- Cortex-M3 in QEMU ---------------------------------------------------------------------

@pytest.fixture(scope='module')
def m3_programs():
    return firmware.build_qemu_programs()


def test_firmware_core_unit_tests_pass_on_a_cortex_m3_in_qemu(m3_programs):
    done = firmware.run_in_qemu(m3_programs / 'test_core.elf')
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'all checks passed' in done.stdout


def vector_file(path, scenario, samples) -> None:
    rows = firmware.control_rows(scenario.controller, scenario.believed_robot)
    dt = scenario.timing.control_period_s
    with open(path, 'w') as f:
        f.write(firmware.control_vector_line('config', rows))
        for args, _ in samples:
            f.write(firmware.control_vector_line('sample', (*args, dt)))


def relative_error(got: float, want: float) -> float:
    if got == want:
        return 0.0
    return abs(got - want) / max(abs(got), abs(want))


def test_the_controller_on_a_cortex_m3_is_the_kernels_within_1e_12(m3_programs, tmp_path):
    worst = {}
    for run in sorted(RUNS):
        scenario, samples = recorded_run(*RUNS[run])
        path = tmp_path / f'{run}.vec'
        vector_file(path, scenario, samples)
        done = firmware.run_in_qemu(m3_programs / 'control_vectors.elf', [path])
        assert done.returncode == 0, done.stderr
        outputs = firmware.parse_control_outputs(done.stdout)
        assert len(outputs) == len(samples)
        exact = 0
        for got, (_, out) in zip(outputs, samples):
            want = as_dict(out)
            exact += all(same_bits(got[n], want[n]) for n in want)
            for name in want:
                for j in (0, 1):
                    err = relative_error(got[name][j], want[name][j])
                    worst[name] = max(worst.get(name, 0.0), err)
        print(f'FIGURE m3_{run}_samples_bit_exact={exact}/{len(samples)}')
    print('FIGURE m3_worst_relative_error=' + ', '.join(f'{n}:{e:.2g}'
                                                       for n, e in worst.items()))
    assert max(worst.values()) <= M3_RELATIVE_TOLERANCE, worst


def test_one_control_update_fits_the_tick_on_a_cortex_m3(m3_programs, tmp_path):
    """Instructions of one update (feedforward, both joints) counted in QEMU (-icount:
    one instruction a virtual ns; SysTick counts 40 of them a tick): deterministic, so
    an assertion against the budget, and a figure for the README. Instructions, not
    cycles: a Cortex-M3 takes 1 or more cycles per instruction, flash wait states more."""
    scenario, samples = recorded_run(*RUNS['tracking'], seconds=0.5)
    path = tmp_path / 'tracking.vec'
    vector_file(path, scenario, samples)
    done = firmware.run_in_qemu(m3_programs / 'control_vectors.elf', [path, '--cycles'],
                                icount=True)
    assert done.returncode == 0, done.stderr
    counts = [int(line.split()[1]) for line in done.stdout.splitlines()
              if line.startswith('instructions ')]
    assert len(counts) == len(samples)
    median, worst = statistics.median(counts), max(counts)
    print(f'FIGURE m3_update_instructions_median={median:.0f}')
    print(f'FIGURE m3_update_instructions_max={worst}')
    print(f'FIGURE m3_update_share_of_1ms_tick_at_96MHz={worst / TICK_BUDGET_CYCLES:.1%}')
    assert 0 < worst < TICK_BUDGET_CYCLES


@pytest.mark.parametrize('mode,step_us', [('pid_friction', 1000),
                                          ('pid_friction_feedforward', 1000),
                                          ('pid_friction_feedforward', 10000)])
def test_the_device_loops_whole_tick_fits_the_1_ms_budget_on_a_cortex_m3(m3_programs, mode,
                                                                         step_us):
    """firmware/test/device_tick.c: tl_device_tick with the loop on the device (measure,
    reference, law, duty, STATE and TERMS framed) and the receipt of a tick's host frames
    (REF and a keepalive), instructions counted in QEMU over 200 ticks. Deterministic, so
    a point a tick (the paper's stream) is held to issue 19's aim: a quarter of the
    budget, the worst tick and receipt summed. With points every 10 ms the ticks between
    interpolate (tl_ref_between: 3,000 instructions) and a segment's first tick computes
    its coefficients (6,900 more): 34.7 % when measured, held to 40 %."""
    done = firmware.run_in_qemu(m3_programs / 'device_tick.elf', ['200', mode, str(step_us)],
                                icount=True)
    assert done.returncode == 0, done.stderr
    counts = {kind: [int(line.split()[1]) for line in done.stdout.splitlines()
                     if line.startswith(f'{kind}_instructions ')] for kind in ('tick', 'rx')}
    assert len(counts['tick']) == len(counts['rx']) == 200
    worst = max(counts['tick']) + max(counts['rx'])
    name = f'{mode}_points_every_{step_us}us'
    print(f'FIGURE m3_device_tick_{name}_instructions_median='
          f'{statistics.median(counts["tick"]):.0f}+rx {statistics.median(counts["rx"]):.0f}')
    print(f'FIGURE m3_device_tick_{name}_share_of_1ms_at_96MHz={worst / TICK_BUDGET_CYCLES:.1%}')
    share = 0.25 if step_us == 1000 else 0.40
    assert worst <= TICK_BUDGET_CYCLES * share, (max(counts['tick']), max(counts['rx']))
