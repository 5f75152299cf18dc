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
   whose velocity crosses zero during it ends the sub-step at rest, to be re-examined.

:class:`Plant` is the scalar implementation (one arm, plain floats: fast enough for the
1 kHz node loop). :mod:`twolink_core.batch` is the same algorithm compiled for many arms,
for studies; the tests hold the two equal bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from twolink_core.dynamics import ArmModel
from twolink_core.errors import ParameterError
from twolink_core.friction import lugre_rates
from twolink_core.params import RobotParams
from twolink_core.params import StribeckParams


@dataclass(frozen=True)
class PlantState:
    """Snapshot of the plant: time, joint angles, rates, and torques at the joints."""

    time_s: float
    position: tuple[float, float]
    velocity: tuple[float, float]
    motor_torque: tuple[float, float]
    friction_torque: tuple[float, float]
    stuck: tuple[bool, bool]


def _side_params(p: StribeckParams, side: float) -> tuple[float, float, float, float]:
    """(Fs, Fc, Fv, vs) of the side given by sign ``side``."""
    if side > 0.0:
        return p.fs_pos, p.fc_pos, p.fv_pos, p.vs_pos
    return p.fs_neg, p.fc_neg, p.fv_neg, p.vs_neg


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
        self._v_stick = fr.stick_velocity_rad_s
        m = robot.motor
        self._k_tau = m.torque_per_volt
        self._k_emf = m.back_emf_v_s_rad
        mdl = self.model
        self._a = mdl.m1 * mdl.lg1 ** 2 + mdl.I1 + mdl.m2 * (mdl.l1 ** 2 + mdl.lg2 ** 2) \
            + mdl.I2 + mdl.armature1
        self._b = mdl.m2 * mdl.l1 * mdl.lg2
        self._d = mdl.m2 * mdl.lg2 ** 2 + mdl.I2
        self._g1 = (mdl.m1 * mdl.lg1 + mdl.m2 * mdl.l1) * mdl.g
        self._g2 = mdl.m2 * mdl.lg2 * mdl.g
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
    def _accel(self, q2: float, qd1: float, qd2: float, rhs1: float,
               rhs2: float) -> tuple[float, float]:
        """Solve M(q) qdd = rhs for both joints free."""
        c2 = math.cos(q2)
        m11 = self._a + 2.0 * self._b * c2
        m12 = self._d + self._b * c2
        m22 = self._d + self.model.armature2
        det = m11 * m22 - m12 * m12
        return (m22 * rhs1 - m12 * rhs2) / det, (m11 * rhs2 - m12 * rhs1) / det

    def _bias(self, q1: float, q2: float, qd1: float, qd2: float, v1: float,
              v2: float) -> tuple[float, float, float, float]:
        """Motor torques and rhs = tau_motor - h - G (friction not included)."""
        s2 = math.sin(q2)
        h = -self._b * s2
        cor1 = h * qd2 * qd2 + 2.0 * h * qd1 * qd2
        cor2 = -h * qd1 * qd1
        g12 = self._g2 * math.cos(q1 + q2)
        tm1 = self._k_tau * (v1 - self._k_emf * qd1)
        tm2 = self._k_tau * (v2 - self._k_emf * qd2)
        return tm1, tm2, tm1 - cor1 - self._g1 * math.cos(q1) - g12, tm2 - cor2 - g12

    def _sliding(self, index: int, v: float, side: float) -> float:
        """Eq. (42) on the frozen side ``side`` (continuous through v = 0)."""
        fs, fc, fv, vs = _side_params(self._fric[index], side)
        return side * (fc + (fs - fc) * math.exp(-max(side * v, 0.0) / vs)) + fv * v

    def _locked_accel(self, q2: float, rhs1: float, rhs2: float, f1: float, f2: float,
                      lock1: bool, lock2: bool) -> tuple[float, float, float, float]:
        """Accelerations with some joints locked, and the friction that locks them."""
        c2 = math.cos(q2)
        if lock1 and lock2:
            return 0.0, 0.0, rhs1, rhs2
        if lock1:
            qdd2 = (rhs2 - f2) / (self._d + self.model.armature2)
            return 0.0, qdd2, rhs1 - (self._d + self._b * c2) * qdd2, f2
        if lock2:
            qdd1 = (rhs1 - f1) / (self._a + 2.0 * self._b * c2)
            return qdd1, 0.0, f1, rhs2 - (self._d + self._b * c2) * qdd1
        qdd1, qdd2 = self._accel(q2, 0.0, 0.0, rhs1 - f1, rhs2 - f2)
        return qdd1, qdd2, f1, f2

    def step(self, voltage1: float, voltage2: float) -> None:
        """Advance one ``dt_s`` with the terminal voltages held constant."""
        self.voltage = (voltage1, voltage2)
        h = self.dt_s / self.substeps
        for _ in range(self.substeps):
            if self._friction_model == 'stribeck':
                self._substep_stribeck(h, voltage1, voltage2)
            elif self._friction_model == 'lugre':
                self._substep_lugre(h, voltage1, voltage2)
            else:
                self._substep_free(h, voltage1, voltage2)
        self.steps += 1
        self.time_s = self.steps * self.dt_s

    def _rk4(self, h: float, deriv, lock1: bool = False, lock2: bool = False) -> None:
        """Classical RK4 on (q1, q2, qd1, qd2); locked joints keep qd = 0."""
        q1, q2, w1, w2 = self.q1, self.q2, self.qd1, self.qd2
        a1, a2 = deriv(q1, q2, w1, w2)
        k1 = (w1, w2, a1, a2)
        b1, b2 = deriv(q1 + 0.5 * h * k1[0], q2 + 0.5 * h * k1[1],
                       w1 + 0.5 * h * k1[2], w2 + 0.5 * h * k1[3])
        k2 = (w1 + 0.5 * h * a1, w2 + 0.5 * h * a2, b1, b2)
        c1, c2 = deriv(q1 + 0.5 * h * k2[0], q2 + 0.5 * h * k2[1],
                       w1 + 0.5 * h * k2[2], w2 + 0.5 * h * k2[3])
        k3 = (w1 + 0.5 * h * b1, w2 + 0.5 * h * b2, c1, c2)
        d1, d2 = deriv(q1 + h * k3[0], q2 + h * k3[1], w1 + h * k3[2], w2 + h * k3[3])
        k4 = (w1 + h * c1, w2 + h * c2, d1, d2)
        s = h / 6.0
        self.q1 = q1 + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        self.q2 = q2 + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        self.qd1 = 0.0 if lock1 else w1 + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        self.qd2 = 0.0 if lock2 else w2 + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])

    def _substep_free(self, h: float, v1: float, v2: float) -> None:
        def deriv(q1, q2, w1, w2):
            _, _, r1, r2 = self._bias(q1, q2, w1, w2, v1, v2)
            return self._accel(q2, w1, w2, r1, r2)
        self._rk4(h, deriv)
        self._tau_f = [0.0, 0.0]

    def _substep_stribeck(self, h: float, v1: float, v2: float) -> None:
        w = (self.qd1, self.qd2)
        cand = [abs(w[i]) < self._v_stick for i in (0, 1)]
        side = [1.0 if w[i] > 0.0 else -1.0 for i in (0, 1)]
        qw = (0.0 if cand[0] else w[0], 0.0 if cand[1] else w[1])
        _, _, r1, r2 = self._bias(self.q1, self.q2, qw[0], qw[1], v1, v2)
        lock = list(cand)
        for _ in range(2):                    # at most one break-away changes the other
            f = [0.0 if lock[i] else self._sliding(i, qw[i], side[i]) for i in (0, 1)]
            _, _, req1, req2 = self._locked_accel(self.q2, r1, r2, f[0], f[1], *lock)
            req = (req1, req2)
            changed = False
            for i in (0, 1):
                if lock[i]:
                    direction = 1.0 if req[i] > 0.0 else -1.0
                    fs = _side_params(self._fric[i], direction)[0]
                    if abs(req[i]) > fs:
                        lock[i] = False
                        side[i] = direction
                        changed = True
            if not changed:
                break
        lock1, lock2 = lock
        if lock1 and lock2:           # both stuck: RK4 would add exactly zero, skip it
            self.qd1 = self.qd2 = 0.0
            self._stuck = [True, True]
            self._tau_f = [req[0], req[1]]
            return

        def deriv(q1, q2, w1, w2):
            w1 = 0.0 if lock1 else w1
            w2 = 0.0 if lock2 else w2
            _, _, b1, b2 = self._bias(q1, q2, w1, w2, v1, v2)
            f1 = 0.0 if lock1 else self._sliding(0, w1, side[0])
            f2 = 0.0 if lock2 else self._sliding(1, w2, side[1])
            a1, a2, _, _ = self._locked_accel(q2, b1, b2, f1, f2, lock1, lock2)
            return a1, a2
        if lock1:
            self.qd1 = 0.0
        if lock2:
            self.qd2 = 0.0
        self._rk4(h, deriv, lock1, lock2)
        self._stuck = [lock1, lock2]
        self._tau_f = [req[0] if lock1 else self._sliding(0, self.qd1, side[0]),
                       req[1] if lock2 else self._sliding(1, self.qd2, side[1])]
        # a joint that reversed inside the sub-step ends it at rest (re-examined next time)
        if not lock1 and self.qd1 * side[0] < 0.0:
            self.qd1 = 0.0
        if not lock2 and self.qd2 * side[1] < 0.0:
            self.qd2 = 0.0

    def _substep_lugre(self, h: float, v1: float, v2: float) -> None:
        p1, p2 = self._fric
        s0, s1 = self._sigma0, self._sigma1

        def deriv6(x):
            q1, q2, w1, w2, z1, z2 = x
            zd1, f1 = lugre_rates(w1, z1, p1, s0, s1)
            zd2, f2 = lugre_rates(w2, z2, p2, s0, s1)
            _, _, b1, b2 = self._bias(q1, q2, w1, w2, v1, v2)
            a1, a2 = self._accel(q2, w1, w2, b1 - f1, b2 - f2)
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
        return (self._k_tau * (self.voltage[0] - self._k_emf * self.qd1),
                self._k_tau * (self.voltage[1] - self._k_emf * self.qd2))

    def snapshot(self) -> PlantState:
        """The current state as an immutable :class:`PlantState`."""
        return PlantState(self.time_s, self.position, self.velocity, self.motor_torque(),
                          (self._tau_f[0], self._tau_f[1]),
                          (self._stuck[0], self._stuck[1]))
