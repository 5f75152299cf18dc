"""Dynamics: Lagrange (eq. 15-24) against recursive Newton-Euler (eq. 25-40), energy."""
import numpy as np
import pytest

from twolink_core.model import dynamics as dyn
from twolink_core.model.params import ArmParams
from twolink_core.model.params import MotorParams

RNG = np.random.default_rng(42)


def random_states(n):
    return (RNG.uniform(-np.pi, np.pi, (n, 2)), RNG.uniform(-10, 10, (n, 2)),
            RNG.uniform(-50, 50, (n, 2)))


@pytest.mark.parametrize('with_motor', [False, True])
def test_lagrange_and_newton_euler_agree(with_motor):
    model = dyn.ArmModel.from_params(ArmParams(), MotorParams() if with_motor else None)
    q, qd, qdd = random_states(2000)
    lagrange = dyn.inverse_dynamics(model, q, qd, qdd)
    newton = dyn.newton_euler(model, q, qd, qdd)
    assert np.max(np.abs(lagrange - newton)) < 1e-10


def test_newton_euler_reduces_to_paper_eq_39_40_for_equal_uniform_links():
    # equal uniform thin links: l1 = l2 = l, centre of mass at l/2, I = m l^2 / 12
    m1, m2, l, g = 0.3, 0.2, 0.25, 9.8062      # noqa: E741 (the paper's symbol l)
    model = dyn.ArmModel(l1=l, l2=l, m1=m1, lg1=l / 2, I1=m1 * l * l / 12,
                         m2=m2, lg2=l / 2, I2=m2 * l * l / 12, g=g)
    q, qd, qdd = random_states(200)
    tau = dyn.newton_euler(model, q, qd, qdd)
    c1, c2, s2, c12 = np.cos(q[:, 0]), np.cos(q[:, 1]), np.sin(q[:, 1]), np.cos(q.sum(1))
    a1, a2, w1, w2 = qdd[:, 0], qdd[:, 1], qd[:, 0], qd[:, 1]
    tau2 = (m2 * l * l * (a1 + a2) / 3 + m2 * l * l * c2 * a1 / 2 + m2 * g * l * c12 / 2
            + m2 * l * l * s2 * w1 ** 2 / 2)                                        # eq. (39)
    tau1 = (m1 * l * l * a1 / 3 + 4 * m2 * l * l * a1 / 3 + m2 * l * l * a2 / 3
            + m2 * c2 * l * l * a1 + m2 * l * l * c2 * a2 / 2 - m2 * s2 * l * l * w1 * w2
            - m2 * s2 * l * l * w2 ** 2 / 2 + m1 * g * l * c1 / 2 + m2 * g * l * c12 / 2
            + m2 * g * l * c1)                                                      # eq. (40)
    assert np.max(np.abs(tau[:, 0] - tau1)) < 1e-10
    assert np.max(np.abs(tau[:, 1] - tau2)) < 1e-10


def test_mass_matrix_symmetric_positive_definite():
    model = dyn.ArmModel.from_params(ArmParams(), MotorParams())
    q = RNG.uniform(-np.pi, np.pi, (1000, 2))
    m = dyn.mass_matrix(model, q)
    assert np.array_equal(m, np.swapaxes(m, -1, -2))
    assert np.all(np.linalg.eigvalsh(m) > 0)


def test_forward_dynamics_inverts_inverse_dynamics():
    model = dyn.ArmModel.from_params(ArmParams(), MotorParams())
    q, qd, qdd = random_states(500)
    tau = dyn.inverse_dynamics(model, q, qd, qdd)
    assert np.allclose(dyn.forward_dynamics(model, q, qd, tau), qdd, atol=1e-9)


def test_static_torque_reproduces_paper_initial_torque():
    # Fig. 6 starts at q = (0, 30 deg): the paper reads about 1.4 N*m at joint 1
    model = dyn.ArmModel.from_params(ArmParams())
    tau = dyn.gravity(model, [0.0, np.radians(30.0)])
    assert tau[0] == pytest.approx(1.435, abs=5e-3)
    assert tau[1] == pytest.approx(0.182, abs=5e-3)


def test_unforced_frictionless_arm_conserves_energy():
    """RK4 at 1 ms over 10 s of free swinging: relative energy drift below 1e-6."""
    model = dyn.ArmModel.from_params(ArmParams(), MotorParams())
    q0 = np.array([[0.0, 0.5], [0.3, -1.0], [-1.2, 2.0]])
    q, qd = dyn.integrate(model, q0, np.zeros_like(q0), np.zeros_like(q0), 1e-3, 10000)
    kinetic, potential = dyn.energy(model, q, qd)
    total = kinetic + potential
    swing = np.ptp(potential, axis=0)              # energy exchanged, the natural scale
    drift = np.max(np.abs(total - total[0]), axis=0) / swing
    assert np.all(swing > 0.05)
    assert np.all(drift < 1e-6), drift
