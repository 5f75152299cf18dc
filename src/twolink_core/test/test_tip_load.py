"""A wrench at the tip (twolink_core.model.tip_load): the joint torques it gives, the
schedule of scripted and message pushes, and the plant and offline loop taking it."""
import math

import numpy as np
import pytest

from twolink_core.errors import ParameterError
from twolink_core.model import kinematics
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import forward_dynamics
from twolink_core.model.params import RobotParams
from twolink_core.model.plant import Plant
from twolink_core.model.tip_load import TipLoad
from twolink_core.model.tip_load import TipWrench
from twolink_core.model.tip_load import tip_joint_torques
from twolink_core.model.tip_load import wrench_problem
from twolink_core.sim.batch import simulate_batch
from twolink_core.sim.simulation import PlantConfig
from twolink_core.sim.simulation import Scenario
from twolink_core.sim.simulation import simulate

ROBOT = RobotParams()
L1, L2 = ROBOT.arm.link1_length_m, ROBOT.arm.link2_length_m


def test_joint_torques_do_the_work_the_wrench_does():
    """Virtual work: tau . qd equals F . (tip velocity) plus tz times the tip's angular
    rate, at random poses and rates."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        q, qd = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        w = TipWrench(*rng.uniform(-5, 5, 3))
        tau = tip_joint_torques(*q, L1, L2, w)
        tip_rate = kinematics.jacobian(*q, L1, L2) @ qd
        power = w.fx_n * tip_rate[0] + w.fy_n * tip_rate[1] + w.tz_nm * (qd[0] + qd[1])
        assert float(np.dot(tau, qd)) == pytest.approx(power, abs=1e-12)
    assert tip_joint_torques(0.3, 0.2, L1, L2, TipWrench()) == (0.0, 0.0)


def test_messages_apply_from_their_stamps_in_stamp_order_and_add_to_the_push():
    load = TipLoad(TipWrench(1.0, 0.0), push_start_s=0.002, push_duration_s=0.002)
    load.command(5_000_000, TipWrench(0.0, 0.0))            # arrives first, acts later
    load.command(3_000_000, TipWrench(0.0, 2.0))
    got = [load.at(k * 1_000_000) for k in range(7)]
    assert got == [TipWrench(), TipWrench(), TipWrench(1.0, 0.0), TipWrench(1.0, 2.0),
                   TipWrench(0.0, 2.0), TipWrench(), TipWrench()]
    load.command(0, TipWrench(0.5, 0.0))                     # 0 (or past): the next step
    assert load.at(7_000_000) == TipWrench(0.5, 0.0)


def test_bad_wrenches_are_named():
    assert wrench_problem(math.nan, 0.0, 0.0, 20.0)[0] == 'force.x'
    assert wrench_problem(0.0, 0.0, math.inf, 20.0)[0] == 'torque.z'
    assert 'max_tip_force_n' in wrench_problem(15.0, 15.0, 0.0, 20.0)[1]
    assert wrench_problem(3.0, -4.0, 0.1, 20.0) is None
    with pytest.raises(ParameterError, match='push_force_n'):
        PlantConfig(push_force_n=(30.0, 0.0))
    with pytest.raises(ParameterError, match='push_force_n'):
        PlantConfig(push_force_n=(1.0,))


def test_the_plant_accelerates_as_the_dynamics_say_under_a_push():
    """A frictionless arm at rest, 0 V, a 2 N push along +x at the tip: its first small
    step's acceleration is M^-1 (J^T F - G), eq. (15)."""
    robot = ROBOT.replace(friction=ROBOT.friction.replace(model='none'))
    q = (-1.2, 0.7)
    dt = 1e-6
    plant = Plant(robot, dt, 1, q)
    wrench = TipWrench(2.0, 0.0)
    tau = tip_joint_torques(*q, L1, L2, wrench)
    plant.step(0.0, 0.0, external_nm=tau)
    model = ArmModel.from_params(robot.arm, robot.motor)
    want = forward_dynamics(model, np.array(q), np.zeros(2), np.array(tau))
    assert np.array(plant.velocity) / dt == pytest.approx(want, rel=1e-5)


def test_the_offline_loop_takes_the_scripted_push_and_the_batch_refuses_it():
    base = Scenario(duration_s=1.0)
    pushed = base.replace(plant=base.plant.replace(push_force_n=(1.5, 0.0), push_start_s=0.4,
                                                   push_duration_s=0.3))
    a, b = simulate(base), simulate(pushed)
    k0 = 400
    assert np.array_equal(a.position[:k0 + 1], b.position[:k0 + 1])
    assert not np.array_equal(a.position[k0 + 2], b.position[k0 + 2])
    with pytest.raises(ParameterError, match='push'):
        simulate_batch([pushed])
