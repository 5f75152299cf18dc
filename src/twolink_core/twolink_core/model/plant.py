"""The simulated plant: two gearmotors, gearbox friction and the link dynamics.

State ``x = (q1, q2, qd1, qd2)`` plus, for LuGre, the bristle states ``(z1, z2)``.
Inputs are the two motor terminal voltages, held constant over a step (zero-order hold,
as the PWM bridge holds its duty). Each step is ``substeps`` classical RK4 sub-steps.

Static friction (eq. 42) is integrated with a stick-slip constraint so the arm sticks
without chattering. At the start of every sub-step:

1. a joint whose speed is below ``stick_velocity_rad_s`` is a *stick candidate*;
2. the friction torque needed to hold all candidates still is solved from the equations
   of motion with those joints locked;
3. a candidate whose required friction is within its breakaway force Fs stays locked
   (velocity and acceleration exactly zero through the sub-step); otherwise it breaks
   away in the direction of the net torque, with friction starting at Fs;
4. the sliding direction of each moving joint is frozen for the sub-step, and a joint
   whose velocity crosses zero during it ends the sub-step at rest, to be re-examined
   (the other joint keeping its generalised momentum: an impulse at the stopped joint
   only).

:class:`Plant` steps one arm with the kernel's :func:`~twolink_core.loop.kernel.plant_substep`
as plain Python (fast enough for the 1 kHz node loop); :mod:`twolink_core.sim.batch` runs the
same function compiled, for many arms. LuGre (not compiled) is integrated here, with the
kernel's dynamics terms.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike

from twolink_core.errors import ParameterError
from twolink_core.loop import kernel
from twolink_core.loop.kernel import P_K_TAU
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import plant_row
from twolink_core.model.friction import lugre_rates
from twolink_core.model.params import RobotParams


@dataclass(frozen=True)
class PlantState:
    """Snapshot of the plant: time, joint angles, rates, and torques at the joints."""

    time_s: float
    position: tuple[float, float]
    velocity: tuple[float, float]
    motor_torque: tuple[float, float]
    friction_torque: tuple[float, float]
    stuck: tuple[bool, bool]


class Plant:
    """One simulated arm, stepped at a fixed ``dt_s`` (scalar, allocation-free hot path)."""

    def __init__(self, robot: RobotParams, dt_s: float, substeps: int = 1,
                 position: ArrayLike = (0.0, 0.0), velocity: ArrayLike = (0.0, 0.0)) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ParameterError('dt_s', dt_s, 'must be a positive finite step')
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ParameterError('substeps', substeps, 'must be an integer >= 1')
        self.robot = robot
        self.model = ArmModel.from_params(robot.arm, robot.motor)
        self.dt_s = float(dt_s)
        self.substeps = substeps
        fr = robot.friction
        self._friction_model = fr.model
        self._fric = (fr.joint1, fr.joint2)
        self._sigma0 = fr.lugre.sigma0_nm_rad
        self._sigma1 = fr.lugre.sigma1_nm_s_rad
        self._row = plant_row(robot)
        self._fric_rows = (kernel.stribeck_row(fr.joint1), kernel.stribeck_row(fr.joint2))
        self.reset(position, velocity)

    def reset(self, position: ArrayLike = (0.0, 0.0), velocity: ArrayLike = (0.0, 0.0),
              time_s: float = 0.0) -> None:
        """Put the arm at rest (or at a given velocity) at a pose, clear friction state."""
        q = [float(v) for v in np.asarray(position, dtype=float).reshape(2)]
        qd = [float(v) for v in np.asarray(velocity, dtype=float).reshape(2)]
        for name, values in (('position', q), ('velocity', qd)):
            if not all(math.isfinite(v) for v in values):
                raise ParameterError(name, values, 'must be finite')
        self.q1, self.q2 = q
        self.qd1, self.qd2 = qd
        self.z1 = self.z2 = 0.0
        self.time_s = float(time_s)
        self.steps = 0
        self.voltage = (0.0, 0.0)
        self._stuck = [False, False]
        self._tau_f = [0.0, 0.0]

    # -- dynamics -------------------------------------------------------------------
    def step(self, voltage1: float, voltage2: float,
             external_nm: tuple[float, float] = (0.0, 0.0)) -> None:
        """Advance one ``dt_s`` with the terminal voltages held constant, and joint
        torques ``external_nm`` from outside the arm (a push at the tip:
        :func:`~twolink_core.model.tip_load.tip_joint_torques`) held the same way. The
        kernel's motor line is ``k_tau (V - k_emf w)``; an external torque ``e`` enters it
        as ``e / k_tau`` more volts, the same sum, so that no kernel function changes
        (with none, the arithmetic is the one it always was)."""
        self.voltage = (voltage1, voltage2)
        if external_nm[0] != 0.0 or external_nm[1] != 0.0:
            k_tau = self._row[P_K_TAU]
            voltage1 += external_nm[0] / k_tau
            voltage2 += external_nm[1] / k_tau
        h = self.dt_s / self.substeps
        if self._friction_model == 'lugre':
            for _ in range(self.substeps):
                self._substep_lugre(h, voltage1, voltage2)
        else:
            p, (fr1, fr2) = self._row, self._fric_rows
            stribeck_on = self._friction_model == 'stribeck'
            q1, q2, qd1, qd2 = self.q1, self.q2, self.qd1, self.qd2
            for _ in range(self.substeps):
                q1, q2, w1, w2, lock1, lock2, side1, side2, req1, req2 = \
                    kernel.plant_substep_detail(p, fr1, fr2, stribeck_on, h, voltage1,
                                                voltage2, q1, q2, qd1, qd2)
                qd1, qd2 = kernel.end_of_substep(p, q2, w1, w2, lock1, lock2, side1, side2)
            self.q1, self.q2, self.qd1, self.qd2 = q1, q2, qd1, qd2
            self._tau_f = [kernel.friction_torque(fr1, stribeck_on, w1, lock1, side1, req1),
                           kernel.friction_torque(fr2, stribeck_on, w2, lock2, side2, req2)]
            self._stuck = [lock1, lock2]
        self.steps += 1
        self.time_s = self.steps * self.dt_s

    def _substep_lugre(self, h: float, v1: float, v2: float) -> None:
        p1, p2 = self._fric
        p = self._row
        s0, s1 = self._sigma0, self._sigma1

        def deriv6(x):
            q1, q2, w1, w2, z1, z2 = x
            zd1, f1 = lugre_rates(w1, z1, p1, s0, s1)
            zd2, f2 = lugre_rates(w2, z2, p2, s0, s1)
            b1, b2 = kernel.bias(p, q1, q2, w1, w2, v1, v2)
            a1, a2 = kernel.accel(p, math.cos(q2), b1 - f1, b2 - f2)
            return (w1, w2, a1, a2, zd1, zd2)
        x = (self.q1, self.q2, self.qd1, self.qd2, self.z1, self.z2)
        k1 = deriv6(x)
        k2 = deriv6(tuple(a + 0.5 * h * b for a, b in zip(x, k1)))
        k3 = deriv6(tuple(a + 0.5 * h * b for a, b in zip(x, k2)))
        k4 = deriv6(tuple(a + h * b for a, b in zip(x, k3)))
        x = tuple(a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e)
                  for a, b, c, d, e in zip(x, k1, k2, k3, k4))
        self.q1, self.q2, self.qd1, self.qd2, self.z1, self.z2 = x
        self._tau_f = [lugre_rates(self.qd1, self.z1, p1, s0, s1)[1],
                       lugre_rates(self.qd2, self.z2, p2, s0, s1)[1]]

    # -- outputs --------------------------------------------------------------------
    @property
    def position(self) -> tuple[float, float]:
        """Joint angles [rad]."""
        return self.q1, self.q2

    @property
    def velocity(self) -> tuple[float, float]:
        """Joint rates [rad/s]."""
        return self.qd1, self.qd2

    def motor_torque(self) -> tuple[float, float]:
        """Motor output torque at the current speed with the last voltages [N*m]."""
        return (kernel.motor_torque(self._row, self.voltage[0], self.qd1),
                kernel.motor_torque(self._row, self.voltage[1], self.qd2))

    def snapshot(self) -> PlantState:
        """The current state as an immutable :class:`PlantState`."""
        return PlantState(self.time_s, self.position, self.velocity, self.motor_torque(),
                          (self._tau_f[0], self._tau_f[1]),
                          (self._stuck[0], self._stuck[1]))
