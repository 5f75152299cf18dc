"""Rigid-body dynamics of the two-link arm in a vertical plane (paper section 3).

Two independent formulations of the same model:

* :func:`inverse_dynamics` / :func:`mass_matrix` / :func:`coriolis` / :func:`gravity`:
  the closed-form Lagrangian equations (15)-(24), vectorised over any leading batch shape.
* :func:`newton_euler`: the recursive Newton-Euler algorithm of section 3.3 (eq. 25-40),
  written with 3-D rotation matrices and vectors for links of arbitrary mass, centre of
  mass and inertia (not only the paper's equal uniform links of eq. 39-40).

Sign convention: ``tau = M(q) qdd + h(q, qd) + G(q)`` is the torque the actuators must
apply; gravity acts along -y, so ``G1 = +m g lg cos(q1) + ...`` as in eq. (23).
The reflected rotor inertia ``N^2 J`` (not in the paper) is added to the diagonal of M by
both formulations when the model is built with a motor.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from numpy.typing import NDArray

from twolink_core.model.params import ArmParams
from twolink_core.model.params import MotorParams
from twolink_core.model.params import RigidLink


@dataclass(frozen=True)
class ArmModel:
    """Lumped inertial parameters of eq. (15)-(24) plus the reflected rotor inertia.

    ``m_i`` mass, ``lg_i`` centre-of-mass distance from joint i, ``I_i`` inertia about the
    centre of mass, ``armature_i`` = N^2 J of the motor at joint i.
    """

    l1: float
    l2: float
    m1: float
    lg1: float
    I1: float
    m2: float
    lg2: float
    I2: float
    g: float
    armature1: float = 0.0
    armature2: float = 0.0

    @classmethod
    def from_params(cls, arm: ArmParams, motor: MotorParams | None = None) -> ArmModel:
        """Build from :class:`ArmParams`; with a motor, add its reflected rotor inertia."""
        link1, link2 = arm.links()
        armature = motor.reflected_inertia_kg_m2 if motor is not None else 0.0
        return cls(l1=arm.link1_length_m, l2=arm.link2_length_m,
                   m1=link1.mass_kg, lg1=link1.com_m, I1=link1.inertia_kg_m2,
                   m2=link2.mass_kg, lg2=link2.com_m, I2=link2.inertia_kg_m2,
                   g=arm.gravity_m_s2, armature1=armature, armature2=armature)

    def rigid_links(self) -> tuple[RigidLink, RigidLink]:
        """The two links as rigid bodies (for :func:`newton_euler`)."""
        return (RigidLink(self.m1, self.lg1, self.I1, self.l1),
                RigidLink(self.m2, self.lg2, self.I2, self.l2))


def _split(q: ArrayLike) -> tuple[NDArray, NDArray]:
    q = np.asarray(q, dtype=float)
    return q[..., 0], q[..., 1]


def mass_matrix(model: ArmModel, q: ArrayLike) -> NDArray:
    """Inertia matrix M(q), eq. (19)-(21); shape (..., 2, 2)."""
    _, q2 = _split(q)
    c2 = np.cos(q2)
    m, lg1, lg2, l1 = model.m2, model.lg1, model.lg2, model.l1
    m22 = m * lg2 ** 2 + model.I2
    m12 = m * (lg2 ** 2 + l1 * lg2 * c2) + model.I2
    m11 = (model.m1 * lg1 ** 2 + model.I1
           + m * (l1 ** 2 + lg2 ** 2 + 2.0 * l1 * lg2 * c2) + model.I2)
    out = np.empty(np.shape(q2) + (2, 2))
    out[..., 0, 0] = m11 + model.armature1
    out[..., 0, 1] = m12
    out[..., 1, 0] = m12
    out[..., 1, 1] = m22 + model.armature2
    return out


def coriolis(model: ArmModel, q: ArrayLike, qd: ArrayLike) -> NDArray:
    """Coriolis and centrifugal torques h(q, qd) = C(q, qd) qd, eq. (17)-(18) and (22)."""
    _, q2 = _split(q)
    qd1, qd2 = _split(qd)
    h = -model.m2 * model.l1 * model.lg2 * np.sin(q2)      # h122 = h112 = -h211, eq. (22)
    return np.stack([h * qd2 ** 2 + 2.0 * h * qd1 * qd2, -h * qd1 ** 2], axis=-1)


def gravity_moments(model: ArmModel) -> tuple[float, float]:
    """The two numbers gravity depends on, eq. (23)-(24): ``g (m1 lg1 + m2 l1)`` and
    ``g m2 lg2`` [N m], so that ``G1 = theta1 cos q1 + theta2 cos(q1 + q2)`` and
    ``G2 = theta2 cos(q1 + q2)`` (what static holds can identify)."""
    return (model.g * (model.m1 * model.lg1 + model.m2 * model.l1),
            model.g * model.m2 * model.lg2)


def gravity(model: ArmModel, q: ArrayLike) -> NDArray:
    """Gravity torques G(q), eq. (23)-(24), batch over leading axes."""
    q1, q2 = _split(q)
    return np.stack(gravity_at(model, q1, q2), axis=-1)


def gravity_at(model: ArmModel, q1, q2) -> tuple:
    """(G1, G2) of eq. (23)-(24) at joint angles ``q1``, ``q2`` (floats or arrays): the
    one formula, which :func:`gravity` stacks."""
    c1, c12 = np.cos(q1), np.cos(q1 + q2)
    g2 = model.m2 * model.g * model.lg2 * c12
    g1 = model.m1 * model.g * model.lg1 * c1 + model.m2 * model.g * model.l1 * c1 + g2
    return g1, g2


def inverse_dynamics(model: ArmModel, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> NDArray:
    """Joint torques tau = M qdd + h + G (Lagrange, eq. 15-16), batch over leading axes."""
    qdd = np.asarray(qdd, dtype=float)
    return (np.einsum('...ij,...j->...i', mass_matrix(model, q), qdd)
            + coriolis(model, q, qd) + gravity(model, q))


def forward_dynamics(model: ArmModel, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> NDArray:
    """Joint accelerations qdd = M^-1 (tau - h - G), batch over leading axes."""
    m = mass_matrix(model, q)
    rhs = np.asarray(tau, dtype=float) - coriolis(model, q, qd) - gravity(model, q)
    det = m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    qdd1 = (m[..., 1, 1] * rhs[..., 0] - m[..., 0, 1] * rhs[..., 1]) / det
    qdd2 = (m[..., 0, 0] * rhs[..., 1] - m[..., 1, 0] * rhs[..., 0]) / det
    return np.stack([qdd1, qdd2], axis=-1)


def energy(model: ArmModel, q: ArrayLike, qd: ArrayLike) -> tuple[NDArray, NDArray]:
    """Kinetic (eq. 8, 13, plus rotors) and potential (eq. 9, 14) energy [J]."""
    q1, q2 = _split(q)
    qd = np.asarray(qd, dtype=float)
    kinetic = 0.5 * np.einsum('...i,...ij,...j->...', qd, mass_matrix(model, q), qd)
    potential = model.g * (model.m1 * model.lg1 * np.sin(q1)
                           + model.m2 * (model.l1 * np.sin(q1) + model.lg2 * np.sin(q1 + q2)))
    return kinetic, potential


def _rot_z(angle: float) -> NDArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def newton_euler_single(links: tuple[RigidLink, RigidLink], gravity_m_s2: float,
                        q: ArrayLike, qd: ArrayLike, qdd: ArrayLike,
                        armature: tuple[float, float] = (0.0, 0.0)) -> NDArray:
    """Recursive Newton-Euler inverse dynamics for one state, eq. (25)-(40).

    Frame i sits at the distal end of link i with x along the link (Fig. 4); ``p*_i`` is
    (l_i, 0, 0) and the centre of mass offset ``s_i`` is (lg_i - l_i, 0, 0) in frame i.
    Gravity enters as a base acceleration ``v0_dot = (0, g, 0)`` (section 3.3).
    """
    q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
    z0 = np.array([0.0, 0.0, 1.0])
    rotations = [_rot_z(q[0]), _rot_z(q[1])]               # ^{i-1}R_i, eq. (25)
    omega = np.zeros(3)
    omega_dot = np.zeros(3)
    v_dot = np.array([0.0, gravity_m_s2, 0.0])
    forces, moments, p_star, s_bar = [], [], [], []
    for i, link in enumerate(links):
        r_t = rotations[i].T                               # ^iR_{i-1}, eq. (26)
        omega_prev = omega
        omega = r_t @ (omega_prev + z0 * qd[i])                                   # (27-28)
        omega_dot = r_t @ (omega_dot + z0 * qdd[i] + np.cross(omega_prev, z0 * qd[i]))
        p = np.array([link.length_m, 0.0, 0.0])
        v_dot = (np.cross(omega_dot, p) + np.cross(omega, np.cross(omega, p))
                 + r_t @ v_dot)                                                    # (31-32)
        s = np.array([link.com_m - link.length_m, 0.0, 0.0])
        a_com = np.cross(omega_dot, s) + np.cross(omega, np.cross(omega, s)) + v_dot
        inertia = np.diag([0.0, link.inertia_kg_m2, link.inertia_kg_m2])
        forces.append(link.mass_kg * a_com)                                        # F_i
        moments.append(inertia @ omega_dot + np.cross(omega, inertia @ omega))    # N_i
        p_star.append(p)
        s_bar.append(s)
    tau = np.zeros(2)
    f_next = np.zeros(3)
    n_next = np.zeros(3)
    rot_next = np.eye(3)
    for i in (1, 0):                                                               # (36-38)
        p_in_next = rot_next.T @ p_star[i]
        f = rot_next @ f_next + forces[i]
        n = (rot_next @ (n_next + np.cross(p_in_next, f_next))
             + np.cross(p_star[i] + s_bar[i], forces[i]) + moments[i])
        z_i = rotations[i].T @ z0
        tau[i] = n @ z_i + armature[i] * qdd[i]                                    # (39-40)
        f_next, n_next, rot_next = f, n, rotations[i]
    return tau


def newton_euler(model: ArmModel, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> NDArray:
    """:func:`newton_euler_single` over a batch of states with leading shape (...)."""
    q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
    shape = q.shape[:-1]
    flat = [a.reshape(-1, 2) for a in (q, qd, qdd)]
    links = model.rigid_links()
    armature = (model.armature1, model.armature2)
    out = np.array([newton_euler_single(links, model.g, *row, armature=armature)
                    for row in zip(*flat)])
    return out.reshape(shape + (2,))


def rk4_step(model: ArmModel, q: NDArray, qd: NDArray, tau: NDArray | Callable,
             h: float) -> tuple[NDArray, NDArray]:
    """One classical RK4 step of the rigid arm, batch over leading axes.

    ``tau`` is a torque array held over the step, or a function ``tau(q, qd)``.
    """
    def accel(q_, qd_):
        torque = tau(q_, qd_) if callable(tau) else tau
        return forward_dynamics(model, q_, qd_, torque)
    a1 = accel(q, qd)
    a2 = accel(q + 0.5 * h * qd, qd + 0.5 * h * a1)
    v2 = qd + 0.5 * h * a1
    a3 = accel(q + 0.5 * h * v2, qd + 0.5 * h * a2)
    v3 = qd + 0.5 * h * a2
    a4 = accel(q + h * v3, qd + h * a3)
    v4 = qd + h * a3
    q_next = q + h / 6.0 * (qd + 2.0 * v2 + 2.0 * v3 + v4)
    qd_next = qd + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return q_next, qd_next


def integrate(model: ArmModel, q0: ArrayLike, qd0: ArrayLike, tau: NDArray | Callable,
              dt_s: float, steps: int) -> tuple[NDArray, NDArray]:
    """Fixed-step RK4 trajectory of the rigid arm: arrays of shape (steps + 1, ..., 2)."""
    q = np.asarray(q0, dtype=float)
    qd = np.asarray(qd0, dtype=float)
    qs, qds = [q], [qd]
    for _ in range(steps):
        q, qd = rk4_step(model, q, qd, tau, dt_s)
        qs.append(q)
        qds.append(qd)
    return np.stack(qs), np.stack(qds)


def plant_row(robot) -> tuple:
    """The kernel's plant row (:data:`twolink_core.loop.kernel.PLANT_FIELDS`) of a
    :class:`~twolink_core.model.params.RobotParams`: the lumped inertias and gravity moments of
    eq. (15)-(24) with the rotor armature, the motor line and the stick velocity."""
    m = ArmModel.from_params(robot.arm, robot.motor)
    a = m.m1 * m.lg1 ** 2 + m.I1 + m.m2 * (m.l1 ** 2 + m.lg2 ** 2) + m.I2 + m.armature1
    d = m.m2 * m.lg2 ** 2 + m.I2
    return (a, m.m2 * m.l1 * m.lg2, d, d + m.armature2, (m.m1 * m.lg1 + m.m2 * m.l1) * m.g,
            m.m2 * m.lg2 * m.g, robot.motor.torque_per_volt, robot.motor.back_emf_v_s_rad,
            robot.friction.stick_velocity_rad_s)
