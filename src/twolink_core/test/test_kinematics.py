"""Kinematics, eq. (1)-(7): round trips, both elbow branches, reachability, Jacobian."""
import numpy as np
import pytest

from twolink_core.errors import UnreachableError
from twolink_core.model import kinematics as kin

L1, L2 = 0.26, 0.23


def test_forward_known_poses():
    assert np.allclose(kin.forward(0.0, 0.0, L1, L2), (0.49, 0.0))
    assert np.allclose(kin.forward(np.pi / 2, 0.0, L1, L2), (0.0, 0.49))
    assert np.allclose(kin.forward(0.0, np.pi / 2, L1, L2), (0.26, 0.23))


@pytest.mark.parametrize('elbow', ['up', 'down'])
def test_inverse_round_trip_random_reachable_points(elbow):
    rng = np.random.default_rng(1)
    r = rng.uniform(abs(L1 - L2) + 1e-3, L1 + L2 - 1e-3, 500)
    phi = rng.uniform(-np.pi, np.pi, 500)
    for x, y in zip(r * np.cos(phi), r * np.sin(phi)):
        q1, q2 = kin.inverse(x, y, L1, L2, elbow)
        assert (q2 <= 0.0) if elbow == 'up' else (q2 >= 0.0)
        assert np.allclose(kin.forward(q1, q2, L1, L2), (x, y), atol=1e-12)


def test_forward_then_inverse_recovers_joint_angles():
    rng = np.random.default_rng(2)
    for q1, q2 in rng.uniform([-np.pi, 0.05], [np.pi, np.pi - 0.05], (300, 2)):
        x, y = kin.forward(q1, q2, L1, L2)
        got = kin.inverse(float(x), float(y), L1, L2, 'down')
        assert np.allclose(np.angle(np.exp(1j * (np.array(got) - (q1, q2)))), 0, atol=1e-9)


def test_reachability_says_why():
    assert 'too far' in kin.reachability(0.6, 0.0, L1, L2).reason
    assert 'too near' in kin.reachability(0.01, 0.0, L1, L2).reason
    with pytest.raises(UnreachableError, match='too far'):
        kin.inverse(1.0, 1.0, L1, L2)
    with pytest.raises(UnreachableError, match='too near'):
        kin.inverse(0.0, 0.0, L1, L2)


def test_jacobian_matches_finite_differences():
    q = np.array([0.3, -1.1])
    eps = 1e-7
    numeric = np.zeros((2, 2))
    for j in range(2):
        dq = np.zeros(2)
        dq[j] = eps
        plus = np.array(kin.forward(*(q + dq), L1, L2))
        minus = np.array(kin.forward(*(q - dq), L1, L2))
        numeric[:, j] = (plus - minus) / (2 * eps)
    assert np.allclose(kin.jacobian(*q, L1, L2), numeric, atol=1e-8)
