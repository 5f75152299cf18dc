"""The inertial base parameters (twolink_core.ident.inertia): the regressor is the
kernel's inverse dynamics, the excitation's derivatives are exact, and the fit of an
excitation run recovers the true parameters of plants unlike the nominal one (link
density +-20 %, elbow motor +-30 %, a 0-100 g payload) that the program does not know."""
import functools
import math

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
import pytest

from twolink_core.ident import inertia
from twolink_core.ident.program import run_offline
from twolink_core.loop import kernel
from twolink_core.model.dynamics import plant_row
from twolink_core.sim.simulation import Scenario

angle = st.floats(-math.pi, math.pi)
rate = st.floats(-5.0, 5.0)


@settings(max_examples=200, deadline=None)
@given(angle, angle, rate, rate, rate, rate)
def test_the_regressor_times_the_base_parameters_is_the_kernels_inverse_dynamics(
        q1, q2, qd1, qd2, qdd1, qdd2):
    robot = Scenario().robot
    row = plant_row(robot)
    tau = inertia.regressor([[q1, q2]], [[qd1, qd2]], [[qdd1, qdd2]])[0] @ \
        inertia.base_parameters(robot)
    want = kernel.inverse_dynamics(row, q1, q2, qd1, qd2, qdd1, qdd2)
    assert tau == pytest.approx(want, rel=1e-12, abs=1e-12)


@functools.cache
def nominal_excitation():
    """The default design for the nominal arm (what three tests take; 200 candidates)."""
    return inertia.design_excitation(Scenario().robot)


def test_the_motor_voltage_of_many_samples_is_the_sample_by_sample_one():
    robot = Scenario().robot
    rng = np.random.default_rng(4)
    q, qd, qdd = (rng.uniform(-3.0, 3.0, (300, 2)) for _ in range(3))
    qd[:5] = 0.0                                       # friction's set-valued point
    volts = inertia.MotorVolts(robot)
    want = np.array([volts.at(*sample) for sample in zip(q, qd, qdd)])
    assert np.allclose(volts(q, qd, qdd), want, rtol=1e-12, atol=1e-12)


def test_the_excitations_rates_and_accelerations_are_its_derivatives():
    exc = inertia.design_excitation(Scenario().robot, candidates=5)
    t = np.linspace(0.0, exc.period_s, 2001)
    q, qd, qdd = exc.at(t)
    h = t[1] - t[0]
    assert np.allclose(np.gradient(q, h, axis=0)[1:-1], qd[1:-1], atol=1e-4)
    assert np.allclose(np.gradient(qd, h, axis=0)[1:-1], qdd[1:-1], atol=1e-3)
    assert np.allclose(q[0], q[-1]) and np.allclose(qd[0], qd[-1])        # periodic


def test_the_designed_excitation_keeps_its_limits_and_is_well_conditioned():
    robot = Scenario().robot
    exc = nominal_excitation()        # the defaults: half_range_rad=(1.2, 1.5),
    # max_speed_rad_s=2.0, max_volts=10.0, the limits checked here
    t = np.linspace(0.0, exc.period_s, 1000, endpoint=False)
    q, qd, qdd = exc.at(t)
    assert np.all(np.abs(q - np.array(exc.centre)) <= np.array([1.2, 1.5]) + 1e-9)
    assert np.all(np.abs(qd) <= 2.0 + 1e-9)
    assert np.max(np.abs(inertia.motor_volts(robot, q, qd, qdd))) <= 10.0 + 0.05
    cond = inertia.condition(exc, inertia.base_parameters(robot))
    print(f'FIGURE excitation_condition={cond:.1f}')
    assert cond < 300.0


def unlike_nominal(seed):
    """A plant the program does not know: link density, elbow motor, payload."""
    rng = np.random.default_rng(seed)
    base = Scenario()
    arm = base.robot.arm
    arm = arm.replace(link_density_kg_m3=arm.link_density_kg_m3 * rng.uniform(0.8, 1.2),
                      elbow_motor_mass_kg=arm.elbow_motor_mass_kg * rng.uniform(0.7, 1.3),
                      payload_mass_kg=rng.uniform(0.0, 0.1))
    return base, base.replace(robot=base.robot.replace(arm=arm))


@pytest.mark.parametrize('seed', [1, 2])
def test_the_fit_recovers_the_base_parameters_of_a_plant_unlike_the_nominal(seed):
    """The program tracks with the nominal model (what the controller knows); the fit
    takes the plant's friction as the friction identification gives it. Gravity moments
    within 1 %, the inertias within 6 % (d22, the smallest, the least well determined);
    each within four of the standard deviations the fit reports."""
    base, scenario = unlike_nominal(seed)
    exc = nominal_excitation()                          # base.robot is the nominal arm
    program = inertia.ExcitationProgram(exc, base.robot, base.timing.control_period_s,
                                        periods=2)
    record = run_offline(program, scenario)
    fit = inertia.fit_base_parameters(record, scenario.robot, program)
    true = inertia.base_parameters(scenario.robot)
    nominal = inertia.base_parameters(base.robot)
    rel = (fit.theta - true) / true
    print('FIGURE base_parameter_error_pct=' + ','.join(f'{x:.2f}' for x in 100 * rel),
          ' nominal_off_pct=' + ','.join(f'{x:.1f}' for x in 100 * (nominal - true) / true))
    assert np.all(np.abs(rel[4:]) < 0.01), rel
    assert np.all(np.abs(rel[:4]) < 0.06), rel
    assert np.all(np.abs(fit.theta - true) < 4.0 * fit.std), (fit.theta - true) / fit.std
    assert fit.to_dict()['theta']['a'] == fit.theta[0]
    assert fit.b_over_g2_ratio == pytest.approx(1.0, abs=0.05)
    # closing the loop: 0.5 Hz tracking with the feedforward of the identified model (its
    # parameter section), of the plant's true model and of the nominal one
    rmse = {name: tracking_rmse_deg(scenario, model, theta) for name, model, theta in (
        ('identified', base.robot, fit.controller_section()['ros__parameters'][
            'controller']['model_base_parameters']),
        ('true', scenario.robot, ()), ('nominal', base.robot, ()))}
    print(f'FIGURE inertia_tracking_rmse_deg_seed{seed}=' + ' '.join(
        f'{k}:{v[0]:.3f}/{v[1]:.3f}' for k, v in rmse.items()))
    assert np.all(rmse['identified'] <= 1.1 * rmse['true']), rmse


def test_a_record_that_leaves_a_base_parameter_undetermined_is_refused_in_words():
    """Joint 2 stood still (its samples held, say, by a device that lost its reference):
    joint 1's rows alone cannot tell a from b; a one-line refusal, not numpy's
    "Singular matrix" out of the covariance (a 1 s host stall did that before the device
    interpolated its points)."""
    from twolink_core.errors import ParameterError
    from twolink_core.ident.program import Record
    base, scenario = unlike_nominal(1)
    program = inertia.ExcitationProgram(nominal_excitation(), base.robot,
                                        base.timing.control_period_s, periods=1)
    record = run_offline(program, scenario)
    held = record.position.copy()
    held[:, 1] = held[0, 1]
    with pytest.raises(ParameterError, match='determine only [0-5] of the 6 base'):
        inertia.fit_base_parameters(Record(record.time, held, record.voltage), scenario.robot,
                                    program)


def tracking_rmse_deg(scenario, believed, theta, seconds=4.0):
    """0.5 Hz tracking RMSE per joint [deg] after the first second, offline (the graph
    equals it), the controller in pid_friction_feedforward believing ``believed`` with
    ``controller.model_base_parameters`` = ``theta``."""
    from twolink_core.control.trajectory import TrajectoryConfig
    from twolink_core.sim.simulation import simulate
    controller = scenario.controller.replace(mode='pid_friction_feedforward',
                                             model_base_parameters=tuple(theta))
    run = scenario.replace(duration_s=seconds, controller=controller, controller_model=believed,
                           trajectory=TrajectoryConfig(kind='sinusoid'))
    res = simulate(run)
    err = np.degrees(res.position - res.reference_position)[1000:]
    return np.sqrt((err ** 2).mean(axis=0))


def pinocchio_arm(robot):
    """The arm as a pinocchio model: two z revolutes, links along x, gravity along -y,
    the rotor armature on both joints."""
    import pinocchio as pin

    from twolink_core.model.dynamics import ArmModel
    m = ArmModel.from_params(robot.arm, robot.motor)
    model = pin.Model()
    parent = 0
    for joint, (mass, com, inertia_zz, placed_at) in enumerate(
            ((m.m1, m.lg1, m.I1, 0.0), (m.m2, m.lg2, m.I2, m.l1))):
        parent = model.addJoint(parent, pin.JointModelRZ(),
                                pin.SE3(np.eye(3), np.array([placed_at, 0.0, 0.0])),
                                f'joint{joint + 1}')
        model.appendBodyToJoint(parent, pin.Inertia(mass, np.array([com, 0.0, 0.0]),
                                                    np.diag([1e-6, 1e-6, inertia_zz])),
                                pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, -m.g, 0.0])
    model.armature = np.array([m.armature1, m.armature2])
    return model


def test_the_base_parameters_are_pinocchios_dynamics_and_a_minimal_set():
    """On a plant unlike the nominal: our regressor times the base parameters is
    pinocchio's joint-torque regressor times its standard parameters (plus the armature);
    and for links whose centres of mass lie on their axes (the model's bars and point
    masses), pinocchio's columns of mass, first moment along the link and inertia about z
    of both links, with the two armatures, span 5 dimensions (rank over many samples):
    our b and g2 are one physical parameter, m2 lg2, times the known l1 and g, kept apart
    in the fit as a check of the model (b g = l1 g2 holds for the true model)."""
    import pinocchio as pin
    _, scenario = unlike_nominal(3)
    model = pinocchio_arm(scenario.robot)
    data = model.createData()
    standard = np.concatenate([model.inertias[i].toDynamicParameters() for i in (1, 2)])
    theta = inertia.base_parameters(scenario.robot)
    rng = np.random.default_rng(0)
    stacked = []
    for _ in range(50):
        q, v, a = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2)
        y_pin = pin.computeJointTorqueRegressor(model, data, q, v, a)
        tau_pin = y_pin @ standard + model.armature * a
        assert np.allclose(tau_pin, pin.rnea(model, data, q, v, a), rtol=1e-12, atol=1e-12)
        ours = inertia.regressor(q[None], v[None], a[None])[0] @ theta
        assert ours == pytest.approx(tau_pin, rel=1e-10, abs=1e-12)
        on_axis = y_pin[:, [0, 1, 9, 10, 11, 19]]          # m, m c_x, I_zz of each link
        stacked.append(np.hstack([on_axis, np.diag(a)]))
    assert np.linalg.matrix_rank(np.vstack(stacked), tol=1e-9) == 5
    ours = np.vstack([inertia.regressor(*(rng.uniform(-3, 3, (50, 2)) for _ in range(3)))
                      .reshape(-1, 6)])
    assert np.linalg.matrix_rank(ours) == 6                 # each of the six identifiable
    arm = scenario.robot.arm
    assert theta[1] * arm.gravity_m_s2 == pytest.approx(arm.link1_length_m * theta[5])


def test_an_excitation_no_voltage_allows_is_refused_naming_the_limit():
    from twolink_core.errors import ParameterError
    with pytest.raises(ParameterError, match='max_volts'):
        inertia.design_excitation(Scenario().robot, max_volts=0.5, candidates=3)


def test_the_excitation_as_points_is_the_programs_reference_through_the_interpolation():
    """What a device's loop tracks: the program's reference sent as points every 20 ms,
    interpolated (quintic, as the trajectory generator does), within 1e-10 rad of the
    program's own reference at every control sample; first point the hanging pose at
    rest, last at the program's end."""
    from twolink_core.control.point_trajectory import PointTrajectory
    from twolink_core.control.point_trajectory import validate
    from twolink_core.control.trajectory import ReferenceSample
    from twolink_core.ident.program import HANGING
    base = Scenario()
    program = inertia.ExcitationProgram(nominal_excitation(), base.robot,
                                        base.timing.control_period_s, periods=1)
    points = inertia.excitation_points(program)
    assert points[0]['positions'] == pytest.approx(HANGING, abs=1e-15)
    assert points[0]['velocities'] == pytest.approx((0.0, 0.0), abs=1e-15)
    assert points[-1]['time_s'] == program.total_s()
    checked = validate(('joint1', 'joint2'), points, ('joint1', 'joint2'), 2 * math.pi, 10.0)
    held = ReferenceSample(0.0, HANGING, (0.0, 0.0), (0.0, 0.0))
    path = PointTrajectory(0.0, held, checked)
    for t in np.arange(0.0, program.total_s(), 0.001):
        assert path.sample(t).position == pytest.approx(tuple(program.reference(t)[0]),
                                                        abs=1e-10), t


def test_device_samples_pair_by_tick_and_count_what_was_held_or_lost():
    """Encoder samples and the device's terms meet at their tick's stamp; a sample whose
    terms were lost is counted and left out, terms outside the window are not taken, the
    voltage is the integer duty the law's volts give, and held ticks are counted."""
    from twolink_core.model.motor import pwm_to_voltage
    driver = Scenario().robot.driver
    ms = 1_000_000
    states = [(k * ms, (0.1 * k, -0.1 * k)) for k in range(10)]
    terms = [(k * ms, k == 6, (1.234 * k, -0.5)) for k in range(12) if k != 4]
    rec = inertia.pair_device_samples(2 * ms, 8 * ms, reversed(states), terms, driver)
    assert rec.time.tolist() == pytest.approx([0.0, 0.001, 0.003, 0.004, 0.005, 0.006])
    assert rec.position[0].tolist() == pytest.approx([0.2, -0.2])
    per_count = driver.supply_voltage_v / driver.pwm_max_counts
    assert rec.voltage[1, 0] == pwm_to_voltage(1.234 * 3 / per_count, driver)
    assert rec.voltage[1, 0] != 1.234 * 3                 # what the duty gives, not the law
    assert rec.unpaired_samples == 1 and rec.underrun_ticks == 1


def test_the_voltage_a_device_applied_pairs_back_exactly():
    """With the loop on the host the bridge reports the duty's voltage each STATE says was
    applied (``pack_applied``); paired with the samples it comes back unchanged, the
    law's parts NaN."""
    from twolink_core.device.loop_setup import pack_applied
    from twolink_core.device.loop_setup import unpack_terms
    from twolink_core.model.motor import duty_to_voltage
    driver = Scenario().robot.driver
    volts = [(duty_to_voltage(d, driver), duty_to_voltage(-3 * d, driver))
             for d in range(-40, 41)]
    terms = []
    for k, v in enumerate(volts):
        stamp, flags, ref, values = unpack_terms(pack_applied(k * 1_000_000, v))
        assert (stamp, int(flags), ref) == (k * 1_000_000, 0, -1)
        assert all(math.isnan(x) for name, pair in values.items() if name != 'voltage'
                   for x in pair)
        terms.append((stamp, False, values['voltage']))
    states = [(k * 1_000_000, (0.0, 0.0)) for k in range(len(volts))]
    rec = inertia.pair_device_samples(0, len(volts) * 1_000_000, states, terms, driver)
    assert rec.voltage.tolist() == [list(v) for v in volts]
