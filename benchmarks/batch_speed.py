#!/usr/bin/env python3
"""Offline simulator speed against MuJoCo, for the same arm, measured in one run.

Prints figures only (no pass/fail). Simulated arm-seconds per wall second at 1 kHz:

* MuJoCo ``mj_step`` (RK4, 1 ms) on an MJCF model of this arm, built from the same
  :class:`~twolink_core.model.dynamics.ArmModel` (masses, centres of mass, inertias, rotor
  armature; the motor's back-EMF as joint damping): alone with a constant command, and with
  a Python PID computing the command every step (what a Python user's loop costs);
  ``mujoco.rollout`` (C loop, no Python per step) for the batch when available;
* twolink: the compiled closed loop (encoder, PID + friction compensator, PWM bridge,
  stick-slip plant) for one arm and for a batch of 1000 tracking the 0.5 Hz sinusoid
  (always moving: the hard case), for 1000 arms on the 60 deg set point (they settle and
  stick, and a stuck step skips the integration), and for reference the scalar Python
  plant alone.

Before timing, the two models are checked to be the same arm: a friction-free, unpowered
swing from the horizontal, integrated by both for 1 s, must agree closely (printed).
"""
from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.params import FrictionParams
from twolink_core.model.params import RobotParams
from twolink_core.model.plant import Plant
from twolink_core.sim import batch
from twolink_core.sim.simulation import Scenario


def mjcf(robot: RobotParams, with_damping: bool = True) -> str:
    """The arm as MJCF: hinges about y, links along x, gravity along -z (our -y)."""
    m = ArmModel.from_params(robot.arm, robot.motor)
    damping = robot.motor.torque_per_volt * robot.motor.back_emf_v_s_rad if with_damping else 0
    tiny = 1e-6                        # inertia about the axes that cannot move (unused)
    return f"""<mujoco model="twolink">
  <option timestep="0.001" integrator="RK4" gravity="0 0 -{m.g}"/>
  <worldbody>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 -1 0" damping="{damping}"
             armature="{m.armature1}"/>
      <inertial pos="{m.lg1} 0 0" mass="{m.m1}" diaginertia="{tiny} {m.I1} {m.I1}"/>
      <body name="link2" pos="{m.l1} 0 0">
        <joint name="joint2" type="hinge" axis="0 -1 0" damping="{damping}"
               armature="{m.armature2}"/>
        <inertial pos="{m.lg2} 0 0" mass="{m.m2}" diaginertia="{tiny} {m.I2} {m.I2}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="joint1"/>
    <motor joint="joint2"/>
  </actuator>
</mujoco>"""


def check_same_arm(mujoco) -> float:
    """Max angle difference [rad] after a 1 s unpowered, friction-free swing."""
    robot = RobotParams(friction=FrictionParams(model='none'))
    model = mujoco.MjModel.from_xml_string(mjcf(robot, with_damping=False))
    data = mujoco.MjData(model)
    q0 = (0.0, 0.5)
    data.qpos[:] = q0
    plant = Plant(robot.replace(motor=robot.motor), 1e-3, 1, q0)
    # the plant always has back-EMF damping at 0 V; give MuJoCo the same damping
    model.dof_damping[:] = robot.motor.torque_per_volt * robot.motor.back_emf_v_s_rad
    worst = 0.0
    for _ in range(1000):
        mujoco.mj_step(model, data)
        plant.step(0.0, 0.0)
        worst = max(worst, float(np.max(np.abs(np.array(plant.position) - data.qpos))))
    return worst


def rate(fn, arm_seconds: float, repeats: int) -> float:
    """Best of ``repeats`` runs, in simulated arm-seconds per wall second."""
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return arm_seconds / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='simulated s per arm')
    parser.add_argument('--arms', type=int, default=1000, help='batch size')
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    import mujoco
    robot = RobotParams()
    steps = int(round(args.seconds * 1000))
    print(f'machine: {os.cpu_count()} cores; mujoco {mujoco.__version__}; '
          f'{args.seconds:g} s per arm at 1 kHz, best of {args.repeats}')
    print(f'same arm: max |q_mujoco - q_twolink| after a 1 s swing = '
          f'{check_same_arm(mujoco):.2e} rad')

    model = mujoco.MjModel.from_xml_string(mjcf(robot))
    data = mujoco.MjData(model)

    def mj_alone():
        mujoco.mj_resetData(model, data)
        data.qpos[:] = (-math.pi / 2, 0.0)
        data.ctrl[:] = (0.3, 0.1)
        for _ in range(steps):
            mujoco.mj_step(model, data)

    def mj_with_pid():
        mujoco.mj_resetData(model, data)
        data.qpos[:] = (-math.pi / 2, 0.0)
        target = (-math.pi / 2 + 1.0, 1.0)
        integral = [0.0, 0.0]
        for _ in range(steps):
            for j in (0, 1):
                e = target[j] - data.qpos[j]
                integral[j] += e * 1e-3
                data.ctrl[j] = 4.0 * e + 2.0 * integral[j] - 0.05 * data.qvel[j]
            mujoco.mj_step(model, data)

    figures = {}
    figures['mujoco mj_step, 1 arm (constant command)'] = rate(mj_alone, args.seconds,
                                                               args.repeats)
    figures['mujoco mj_step + Python PID, 1 arm'] = rate(mj_with_pid, args.seconds,
                                                         args.repeats)
    try:
        from mujoco import rollout
        n = args.arms
        state_size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        init = np.zeros((n, state_size))
        mujoco.mj_resetData(model, data)
        data.qpos[:] = (-math.pi / 2, 0.0)
        state = np.zeros(state_size)
        mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        init[:] = state
        ctrl = np.tile(np.array([0.3, 0.1]), (n, steps, 1))
        datas = [mujoco.MjData(model) for _ in range(os.cpu_count() or 1)]

        def mj_rollout():
            rollout.rollout(model, datas, init, ctrl)
        figures[f'mujoco rollout (C loop, {len(datas)} threads), {n} arms'] = rate(
            mj_rollout, n * args.seconds, args.repeats)
    except Exception as err:                       # older mujoco: no threaded rollout
        print(f'(mujoco rollout not measured: {err})')

    base = Scenario(duration_s=args.seconds, trajectory=TrajectoryConfig(kind='sinusoid'))
    batch.warm_up()
    for threads in (1, os.cpu_count() or 1):
        figures[f'twolink compiled closed loop, 1 arm, {threads} thread(s)'] = rate(
            lambda threads=threads: batch.simulate_batch([base], record_period_s=0.01,
                                                         threads=threads),
            args.seconds, args.repeats)
    arms = [base] * args.arms
    for threads in sorted({1, os.cpu_count() or 1}):
        figures[f'twolink compiled closed loop, {args.arms} arms, {threads} thread(s)'] = \
            rate(lambda threads=threads: batch.simulate_batch(arms, record_period_s=0.01,
                                                                threads=threads),
                 args.arms * args.seconds, args.repeats)
    # the 60 deg set point: the arms settle and stick, and stuck steps skip the RK4
    step = [Scenario(duration_s=args.seconds)] * args.arms
    threads = os.cpu_count() or 1
    figures[f'twolink compiled, {args.arms} arms, set point, {threads} thread(s)'] = rate(
        lambda: batch.simulate_batch(step, record_period_s=0.01, threads=threads),
        args.arms * args.seconds, args.repeats)
    short = min(args.seconds, 1.0)
    plant = Plant(robot, 1e-3, 1, (-math.pi / 2, 0.0))
    figures['twolink scalar Python plant (no controller), 1 arm'] = rate(
        lambda: [plant.step(3.0, 1.0) for _ in range(int(short * 1000))], short, 1)

    mj1 = figures['mujoco mj_step, 1 arm (constant command)']
    width = max(len(k) for k in figures)
    print(f'{"":{width}s}  arm-s/s   x mj_step (1 arm)')
    for name, value in figures.items():
        print(f'{name:{width}s}  {value:9,.0f}   {value / mj1:7.1f}')


if __name__ == '__main__':
    main()
