"""Friction and gravity identification with gravity on (twolink_core.ident), on
plants unlike Table 2: every friction parameter of both joints scaled at random by
0.7-1.3 (each side on its own), the link density, elbow motor and payload changed. The
draws are seeded and printed (``FIGURE`` lines, ``pytest -s``)."""
import functools
import math

import numpy as np
import pytest

from twolink_core.errors import ParameterError
from twolink_core.ident import fit as ident_fit
from twolink_core.ident import program as ident_program
from twolink_core.ident import trial as ident_trial
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import gravity
from twolink_core.model.dynamics import gravity_moments
from twolink_core.model.dynamics import mass_matrix
from twolink_core.parameter_file import load_scenario
from twolink_core.parameter_file import node_key
from twolink_core.parameter_file import with_overrides
from twolink_core.sim.simulation import Scenario
from twolink_core.sim.simulation import simulate
from twolink_core.studies.study import _scaled_friction

FRICTION_NAMES = ('fs', 'fc', 'fv', 'vs')


random_plant = ident_trial.random_plant
identify = ident_trial.identify_offline
#: the tests that read one whole seeded identification run (it takes 5-8 s), on one
#: pytest-xdist worker so that it runs once
SHARED_RUN = pytest.mark.xdist_group('identification_seeded_runs')


@functools.cache
def identified(seed, flat_dip=None):
    """(scenario, result, record) of the whole program on ``random_plant(seed, flat_dip)``,
    run once per process."""
    scenario = random_plant(seed, flat_dip=flat_dip)
    return (scenario, *identify(scenario))


def gravity_truth(robot):
    return gravity_moments(ArmModel.from_params(robot.arm, robot.motor))


def pct(a, b):
    return 100.0 * (a - b) / b


@SHARED_RUN
@pytest.mark.timeout(120)
@pytest.mark.parametrize('seed, flat_dip', [(1, None), (3, 0.02)])
def test_identification_on_a_random_plant(seed, flat_dip):
    """Seed 1: a plant unlike Table 2, every parameter identified. Seed 3 with a flat dip
    (Fs - Fc = 2 % of Fs on every side): Fs, Fc, Fv and gravity still are; each side's vs,
    which the runs cannot resolve there, is reported as such with its bound (measured on
    seeds 1-3: 4-74 % relative deviation or unbounded, against 0.4-1.0 % on ordinary
    dips; the criterion is fit.VS_RESOLVED_REL)."""
    scenario, result, record = identified(seed, flat_dip)
    unresolved = {(u.joint, u.side) for u in result.unresolved_vs}
    # what may be reported: runs left out (stick-slip, below the fit's range), probes
    # off the others' fit, an unresolved vs; nothing that stops a parameter (or the
    # parameter file) from being identified
    assert not [p for p in result.problems
                if 'not used' not in p and 'vs not identifiable' not in p], result.problems
    assert all(f is not None for f in result.friction)
    if flat_dip is None:
        assert not unresolved, result.problems
    else:
        assert unresolved, 'a 2 % dip resolved?'
        assert all('N m' in p and 'rad/s' in p for p in result.problems
                   if 'vs not identifiable' in p)
    errors = {}
    for j in (0, 1):
        true = scenario.robot.friction.joint(j)
        for side in ('pos', 'neg'):
            for name in FRICTION_NAMES:
                if name == 'vs' and (j, side) in unresolved:
                    continue
                key = f'{name}_{side}'
                errors[f'joint{j + 1}.{key}'] = pct(getattr(result.friction[j], key),
                                                    getattr(true, key))
    for i, truth in enumerate(gravity_truth(scenario.robot)):
        errors[f'gravity_theta{i + 1}'] = pct(result.gravity_nm[i], truth)
    print(f'FIGURE identification_seed={seed} flat_dip={flat_dip} '
          f'seconds={record.time[-1]:.0f} unresolved_vs={sorted(unresolved)} ' + ' '.join(
        f'{k}={v:+.1f}%' for k, v in errors.items()))
    for key, err in errors.items():
        name = key.split('.')[-1][:2]
        # the aim for every parameter (met on seeds 1-9: Fs 1.2 %, Fc 0.4 %,
        # Fv 0.5 %, vs 4.8 % at worst), gravity 2 %
        limit = 2.0 if key.startswith('gravity') else 5.0
        assert abs(err) <= limit, (key, err)
    # at least 12 speeds per direction and joint, from below vs (the fit's range starts
    # at 1.3 vs) to the top speed
    for j in (0, 1):
        for direction in (1.0, -1.0):
            speeds = sorted(r.commanded_rad_s for r in result.runs
                            if r.joint == j and r.direction == direction)
            assert len(speeds) >= 12
            assert speeds[0] < 0.5 * scenario.robot.friction.joint(j).vs_pos


def errors_of(scenario, section, kind):
    """Set-point error (mean over the last 0.5 s) or tracking RMSE (after 1 s) per joint
    [deg] of the graph's lockstep run, offline, with the controller given ``section``."""
    data = with_overrides(None, [f'trajectory.kind:={kind}'])
    data['/**/plant'] = {'ros__parameters': {'robot': scenario.robot.to_dict()}}
    if section is not None:
        data[node_key('controller')] = section
    res = simulate(load_scenario(data, duration_s=5.0))
    err = np.degrees(np.abs(res.position - res.reference_position))
    if kind == 'step':
        return err[-500:].mean(axis=0)
    return np.sqrt((err[1000:] ** 2).mean(axis=0))


@pytest.mark.timeout(120)
def test_identified_parameters_control_like_the_truth_and_better_than_table2():
    """A plant with 30 % more friction than Table 2: the parameter section the
    identification writes gives the controller what the plant's true friction gives it,
    and more than Table 2 does."""
    base = Scenario(duration_s=1.0)
    scenario = base.replace(robot=_scaled_friction(base.robot, (1.3, 1.3)),
                            controller_model=base.robot)
    result, _ = identify(scenario)
    section = ident_fit.controller_section(ident_fit.identified_robot(base.robot, result))
    true_section = ident_fit.controller_section(scenario.robot)
    count_deg = math.degrees(scenario.robot.encoder.rad_per_count)
    for kind in ('sinusoid', 'step'):
        mine = errors_of(scenario, section, kind)
        true = errors_of(scenario, true_section, kind)
        table2 = errors_of(scenario, None, kind)
        print(f'FIGURE closing_loop_{kind}_deg identified={np.round(mine, 3).tolist()} '
              f'true={np.round(true, 3).tolist()} table2={np.round(table2, 3).tolist()}')
        if kind == 'sinusoid':
            assert np.all(mine <= 1.2 * true) and np.all(mine < table2)
        else:
            # at standstill the error is a few encoder counts whatever the curve: within
            # 1.2 x the truth's or one count of it
            assert np.all(mine <= np.maximum(1.2 * true, true + count_deg))


def test_the_section_is_a_parameter_file_the_graph_reads():
    base = Scenario()
    section = ident_fit.controller_section(base.robot)
    data = with_overrides(None, [])
    data[node_key('controller')] = section
    scen = load_scenario(data)
    assert scen.controller.compensator.joint1 == \
        ident_fit.compensator_curve(base.robot.friction.joint1, base.robot)
    # Table 2's own curve comes back from the plant's Table-2 friction (one conversion)
    assert scen.controller.compensator.joint1.to_dict() == pytest.approx(
        Scenario().controller.compensator.joint1.to_dict(), rel=1e-12)


def test_a_joint_that_never_breaks_away_stops_the_program_with_the_reason():
    base = Scenario(duration_s=1.0)
    stuck = base.robot.friction.joint1.replace(fs_pos=5.0)
    scenario = base.replace(robot=base.robot.replace(
        friction=base.robot.friction.replace(joint1=stuck)), controller_model=base.robot)
    plan = ident_program.IdentificationPlan(ramp_limit_v=4.0)
    program = ident_program.IdentificationProgram(plan, base.robot,
                                                  scenario.timing.control_period_s)
    record = ident_program.run_offline(program, scenario)
    assert program.done and 'joint 1 never broke away up' in program.failure
    assert record.time[-1] < 20.0                         # it stopped there
    result = ident_fit.analyze(record, base.robot, plan)
    assert result.friction[0] is None


def test_too_few_samples_and_unreachable_speeds_are_refused_with_the_reason():
    scenario = Scenario(duration_s=1.0)
    plan = ident_program.IdentificationPlan()
    program = ident_program.IdentificationProgram(plan, scenario.robot,
                                          scenario.timing.control_period_s)
    record = ident_program.run_offline(program, scenario, max_s=40.0)     # probes only, no runs
    result = ident_fit.analyze(record, scenario.robot, plan)
    assert result.friction == [None, None]
    assert any('too few sliding runs' in p for p in result.problems)
    with pytest.raises(ParameterError, match='unreachable'):
        ident_program.IdentificationProgram(
            ident_program.IdentificationPlan(max_speed_rad_s=(4.0, 1.5)), scenario.robot, 1e-3)
    with pytest.raises(ParameterError, match='speeds'):
        ident_program.IdentificationPlan(speeds=6)
    with pytest.raises(ParameterError, match='odd'):
        ident_program.IdentificationPlan(poses=8)     # no probe at the hanging pose


def test_window_balance_takes_speed_and_inertia_from_angles_alone():
    """On q = a + b t + c t^2 the windowed balance gives the mean speed and the inertia
    M (2c), with no derivative of the samples."""
    base = Scenario(duration_s=1.0)
    model = ArmModel.from_params(base.robot.arm, base.robot.motor)
    t = np.arange(0.0, 0.5, 1e-3)
    q = np.stack([-1.5 + 0.2 * t + 0.3 * t ** 2, np.full_like(t, 0.01)], axis=1)
    volts = np.full_like(t, 2.0)
    kt, ke = base.robot.motor.torque_per_volt, base.robot.motor.back_emf_v_s_rad
    tau, speed, g_mean, inertia = ident_fit.window_balance(t, q, volts, 0, model, kt, ke)
    w, _, _ = ident_fit.window_weights(t)
    area = np.trapezoid(w, t)
    # (exact in continuous time; the 1 kHz sums leave a few parts per million)
    assert speed == pytest.approx(np.trapezoid(w * (0.2 + 0.6 * t), t) / area, rel=1e-4)
    m11 = float(mass_matrix(model, q[len(q) // 2])[0, 0])
    assert inertia == pytest.approx(m11 * 0.6, rel=1e-3)
    assert tau == pytest.approx(kt * (2.0 - ke * speed), rel=1e-12)
    assert g_mean == pytest.approx(
        np.trapezoid(w * gravity(model, q)[:, 0], t) / area, rel=1e-12)


def test_breakaway_fit_resolves_below_a_duty_step_and_leaves_out_a_jolt():
    """Probes whose torques are known to a duty step only (the middle of the levels about
    the breakaway) give Fs to a fraction of the step, and gravity; one probe a few steps
    off (a jolt) is left out."""
    theta, fs = (1.2, 0.35), {0: (0.17, 0.16), 1: (0.21, 0.19)}
    step = 0.125 * 12.0 / 255.0
    probes = []
    for j in (0, 1):
        for pose in np.linspace(-0.5, 0.5, 21):
            q = [-math.pi / 2, 0.0]
            q[j] += pose
            g = [theta[0] * math.cos(q[0]) + theta[1] * math.cos(q[0] + q[1]),
                 theta[1] * math.cos(q[0] + q[1])][j]
            for d in (1.0, -1.0):
                exact = g + d * fs[j][0 if d > 0 else 1]
                level = math.ceil(exact / step) if d > 0 else math.floor(exact / step)
                probes.append(ident_fit.Probe(j, pose, d, (level - d * 0.5) * step, tuple(q)))
    probes[5] = ident_fit.Probe(0, probes[5].pose_rad, probes[5].direction,
                            probes[5].torque_nm - 5 * step, probes[5].angles)
    got_fs, got_theta, left_out = ident_fit.fit_breakaway(probes, step)
    assert left_out == [probes[5]]
    for j in (0, 1):
        assert np.allclose(got_fs[j], fs[j], atol=0.25 * step), (got_fs[j], fs[j])
    assert np.allclose(got_theta, theta, rtol=0.01)


def test_the_stribeck_fit_starts_inside_its_bounds():
    """A run can measure a negative friction, and slow speeds can lie outside vs's range:
    the fit still runs (scipy refuses a first guess outside the bounds)."""
    speeds = [0.05, 0.1, 0.2, 0.4, 0.8]
    fc, fv, vs, rms, _ = ident_fit.fit_stribeck_side(speeds, [-0.01, 0.1, 0.11, 0.12, 0.13],
                                                     0.15)
    assert 0.0 <= fc <= 0.15 and fv >= 0.0 and vs > 0.0 and math.isfinite(rms)
    fit = ident_fit.fit_stribeck_side([20.0, 30.0, 40.0, 50.0], [0.1, 0.1, 0.1, 0.1], 0.15)
    assert all(math.isfinite(x) for x in fit[:4])


def test_runs_pair_outside_the_vs_band_and_run_alone_inside_it():
    """Runs together: a speed index runs both joints at once where both speeds lie below
    or both above the band about the nominal vs, else one joint after the other; a pair
    shares its start, window and end, and joint 2 moves against joint 1."""
    robot = Scenario().robot
    plan = ident_program.IdentificationPlan()
    program = ident_program.IdentificationProgram(plan, robot, 1e-3)
    vs = [max(robot.friction.joint(j).vs_pos, robot.friction.joint(j).vs_neg) for j in (0, 1)]
    runs = [s for s in program.segments if s.kind == 'run']
    pairs = [s for s in runs if s.companion is not None]
    alone = [s for s in runs if s.companion is None]
    assert pairs and alone
    lo, hi = plan.solo_band_vs
    for s in pairs:
        c = s.companion
        assert (s.joint, c.joint) == (0, 1) and c.direction == -s.direction
        assert (s.window_s, s.duration_s, s.target) == (c.window_s, c.duration_s, c.target)
        below = s.speed_rad_s < lo * vs[0] and c.speed_rad_s < lo * vs[1]
        above = s.speed_rad_s > hi * vs[0] and c.speed_rad_s > hi * vs[1]
        assert below or above
    assert any(lo * vs[s.joint] <= s.speed_rad_s <= hi * vs[s.joint] for s in alone)
    # every joint still runs every speed of its list in both directions
    for j in (0, 1):
        for d in (1.0, -1.0):
            got = sorted(p.speed_rad_s for s in runs for p in s.with_companions()
                         if p.joint == j and p.direction == d)
            assert got == pytest.approx(list(plan.speed_list(j)))
    serial = ident_program.IdentificationProgram(
        plan.replace(runs_together=False), robot, 1e-3)
    run_s = [sum(s.duration_s for s in p.segments if s.kind == 'run')
             for p in (program, serial)]
    assert run_s[0] < 0.7 * run_s[1]


@SHARED_RUN
@pytest.mark.timeout(120)
def test_the_held_joint_stands_still_while_the_other_is_probed():
    """While a joint is probed the other is held without an integral (one that wound up
    against static friction held it at the edge of slipping: it hunted by a count, and
    a slip moved the probed joint's breakaway by up to 21 mN m): its count does not
    change during any ramp of seed 1's whole program (the run the test above reads), and
    every probe lies within a duty step of the truth."""
    scenario, _, record = identified(1, None)
    rpc = scenario.robot.encoder.rad_per_count
    ramps = [s for s in record.segments if s.kind == 'ramp' and not math.isnan(s.t_end)]
    assert {s.joint for s in ramps} == {0, 1}
    for s in ramps:
        sel = (record.time >= s.t_start) & (record.time <= s.t_end)
        other = np.floor(record.position[sel, 1 - s.joint] / rpc)
        assert other.min() == other.max(), (s.joint, s.pose_rad, s.direction)
    probes, _ = ident_fit._probes(record, scenario.believed_robot, rpc, 4)
    model = ArmModel.from_params(scenario.robot.arm, scenario.robot.motor)
    step_nm = scenario.robot.motor.torque_per_volt * 12.0 / 255
    for p in probes:
        side = scenario.robot.friction.joint(p.joint)
        fs = side.fs_pos if p.direction > 0 else side.fs_neg
        truth = gravity(model, np.array(p.angles))[p.joint] + p.direction * fs
        assert abs(p.torque_nm - truth) < step_nm, p


def test_a_probe_that_breaks_before_its_band_is_repeated_and_left_out():
    """With slow bands far narrower than the predictions are good, some probes break away
    in their fast part: each is repeated at once with the whole band, and the analysis
    takes the repeat, not it."""
    scenario = random_plant(2)
    plan = ident_program.IdentificationPlan(band_spreads=0.01, min_band_v=0.0)
    program = ident_program.IdentificationProgram(plan, scenario.believed_robot, 1e-3)
    record = ident_program.run_offline(program, scenario, max_s=40.0)
    ramps = [s for s in record.segments if s.kind == 'ramp' and not math.isnan(s.t_end)]
    superseded = [i for i, s in enumerate(ramps) if s.superseded]
    assert superseded
    for i in superseded:
        again = ramps[i + 1]
        assert again.repeat and not again.superseded
        assert (again.joint, again.pose_rad, again.direction) == \
            (ramps[i].joint, ramps[i].pose_rad, ramps[i].direction)
        assert again.band_v == plan.slow_ramp_band_v
    rpc = scenario.robot.encoder.rad_per_count
    probes, _ = ident_fit._probes(record, scenario.believed_robot, rpc, 4)
    assert len(probes) == len([s for s in ramps if s.broke and not s.superseded])


@SHARED_RUN
@pytest.mark.timeout(120)
def test_device_faults_void_their_segments_which_run_again():
    """A device whose watchdog trips (a stalled host) drives 0 V until it is armed again;
    the program, told so 80 ms later (:meth:`IdentificationProgram.interrupt`), voids what
    the fault touched, holds the pose again and repeats it. Three faults (in a probe's
    hold or ramp, in a run, wherever they fall) and the result is as good as without
    them: no segment the analysis reads overlaps a fault, every parameter within the
    issue's aim (5 %, gravity 2 %)."""
    scenario = random_plant(1)
    plan = ident_program.IdentificationPlan()
    program = ident_program.IdentificationProgram(plan, scenario.believed_robot,
                                                  scenario.timing.control_period_s)
    faults = tuple((t, t + 0.08) for t in (20.0, 61.3, 112.7))
    record = ident_program.run_offline(program, scenario, faults=faults)
    assert program.failure is None and len(program.interruptions) == 3
    for seg in record.segments:
        for part in seg.with_companions():
            if math.isnan(part.t_end):
                continue
            assert not any(part.t_start < seen and part.t_end > start
                           for start, seen in faults), (part.kind, part.t_start)
    result = ident_fit.analyze(record, scenario.believed_robot, plan)
    errors = ident_trial.errors_percent(result, scenario.robot)
    print(f'FIGURE identification_with_3_device_faults seconds={record.time[-1]:.0f} '
          + ' '.join(f'{k}={v:+.1f}%' for k, v in errors.items()))
    for key, err in errors.items():
        assert abs(err) <= (2.0 if key.startswith('gravity') else 5.0), (key, err)


def test_every_sample_holds_the_last_command_over_the_unanswered_ones():
    """A realtime run's record: every encoder sample, with the newest command at or
    before it (0 V before the first), as the bridge resends the last command."""
    t, q, v = ident_program.every_sample(
        [0.0, 0.001, 0.002, 0.003, 0.004], [(k, -k) for k in range(5)],
        [0.001, 0.003], [(1.0, -1.0), (2.0, -2.0)])
    assert t.tolist() == [0.0, 0.001, 0.002, 0.003, 0.004]
    assert q[2].tolist() == [2.0, -2.0]
    assert v[:, 0].tolist() == [0.0, 1.0, 1.0, 2.0, 2.0]


def test_lost_samples_are_not_a_stick_but_a_stop_is():
    """The count intervals of a run: a steady slide (1.6 ms a count, sampled at 1 kHz)
    reads steady also with stretches of samples lost (up to 15 ms, as through QEMU
    beside a busy core), and a slide with stops of 20 ms reads as stick-slip."""
    t = np.arange(0.0, 0.5, 0.001)
    counts = np.floor(t / 0.0016)
    lost = np.ones(len(t), dtype=bool)
    for start in range(20, 480, 37):
        lost[start:start + 1 + start % 15] = False
    raw_intervals = np.diff(t[lost][1:][np.diff(counts[lost]) != 0])
    assert raw_intervals.std() / raw_intervals.mean() > ident_fit.STICK_SLIP_CV
    for keep in (np.ones(len(t), dtype=bool), lost):
        intervals, steps = ident_fit.count_intervals(t[keep], counts[keep])
        assert ident_fit.interval_spread(intervals, steps) < 0.4
        assert intervals.max() < 2.0 * 0.0016 + 0.002
    stuck = np.floor((t - 0.02 * np.floor(t / 0.05)) / 0.0016)     # 20 ms stops
    intervals, steps = ident_fit.count_intervals(t, stuck)
    assert ident_fit.interval_spread(intervals, steps) > ident_fit.STICK_SLIP_CV
    assert ident_fit.interval_spread(intervals[:2], steps[:2]) == math.inf


def test_the_voltage_mean_holds_each_sample_over_a_gap():
    """The window's voltage mean holds each sample's voltage to the next sample, also over
    samples lost on the way, and equals the window mean of a held voltage sampled
    densely."""
    t = np.arange(0.0, 0.5005, 0.001)
    volts = np.where(t < 0.25, 1.0, 3.0)
    dense = ident_fit.held_mean(t, volts)
    keep = (t < 0.24) | (t >= 0.25)              # 10 ms lost before the step
    assert ident_fit.held_mean(t[keep], volts[keep]) == pytest.approx(dense, abs=1e-12)
    assert dense == pytest.approx(2.0, abs=2e-3)
    assert ident_fit.held_mean(t, np.full(len(t), 1.7)) == pytest.approx(1.7, rel=1e-12)
