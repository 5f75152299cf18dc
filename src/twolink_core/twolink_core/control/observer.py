"""A sensorless estimate of the external joint torques: the generalized-momentum observer
of De Luca and Mattone (2003), from encoder samples and the arm's own command.

With the momentum ``p = M(q) qd`` the dynamics of eq. (15) read
``dp/dt = tau_m - tau_f + tau_ext + C(q, qd)^T qd - G(q)`` (since ``dM/dt = C + C^T``), so

    r = K (p - p(0) - integral (tau_m - tau_f + C^T qd - G + r) dt)

follows ``tau_ext`` through a first-order lag of bandwidth ``K`` [1/s], without an
acceleration. Here ``tau_m = k_tau (V - k_emf qd)`` is the motor line of the voltage the
bridge applied (the command's duty), ``tau_f`` eq. (42) of the friction the controller
believes (``robot.friction`` of its model) at the velocity, and ``M``, ``C``, ``G`` the
controller's model (eq. 15-24 with the rotor armature; an identified one if given).

Where it is blind: at standstill static friction holds whatever is within +-Fs, and the
model's friction there is 0, so the estimate is the external torque plus the static
friction that holds the joint (up to Fs: 0.2-0.3 N m here, 0.4-1 N at the tip); moving,
what it adds is the friction model's error. The tip wrench follows from
``F = J^-T tau_ext`` where the arm is not straight or folded.
"""
from __future__ import annotations

from collections import deque
import math

from twolink_core.loop import kernel
from twolink_core.loop.kernel import P_B
from twolink_core.loop.kernel import P_K_EMF
from twolink_core.loop.kernel import P_K_TAU

#: the arm is taken as straight or folded (J singular) within this |sin q2|
MIN_ABS_SIN_Q2 = 0.05


class MomentumObserver:
    """Per control sample: encoder angles and the applied voltages -> the estimated
    external joint torques [N m], ``window`` samples late.

    The velocity is the central difference of the encoder angles over ``window`` samples,
    taken with the angles and voltages of the window's middle: the difference over a
    window is the velocity at its middle to second order (as a velocity now it lags by
    half a window, which the observer's gain turns into a torque error), and its
    quantisation, one count over the window, enters the estimate as ``K M`` times it
    (40 samples: 0.024 rad/s)."""

    def __init__(self, gain_per_s: float, model_row: tuple, friction_rows_nm: tuple,
                 window: int = 40) -> None:
        self.gain_per_s = gain_per_s
        self.window = max(2, 2 * (window // 2))   # even: a middle sample
        self._row = model_row
        self._friction = friction_rows_nm         #: eq. (42) per joint [N m, rad/s]
        self.reset()

    def reset(self) -> None:
        """Start again (the window refills; the first full one is the reference)."""
        self._p0: tuple[float, float] | None = None
        self._integral = [0.0, 0.0]
        self._samples: deque = deque(maxlen=self.window + 1)
        self.estimate = (0.0, 0.0)
        self.ready = False
        #: the angles and velocity of the sample the estimate is at
        self.at_q = self.at_qd = (0.0, 0.0)

    def momentum(self, q: tuple, qd: tuple, g: tuple) -> tuple[float, float]:
        """``M(q) qd``, from the kernel's inverse dynamics (``M qd + G``) less the gravity
        ``g`` at ``q``."""
        mg = kernel.inverse_dynamics(self._row, q[0], q[1], 0.0, 0.0, qd[0], qd[1])
        return mg[0] - g[0], mg[1] - g[1]

    def update(self, q: tuple, volts: tuple, dt_s: float) -> tuple[float, float]:
        """Take one sample (encoder angles, the voltages applied until the next); returns
        the estimate at the sample ``window / 2`` back (0 until the window is full)."""
        self._samples.append((q, volts))
        if len(self._samples) <= self.window:
            return self.estimate
        first, last = self._samples[0][0], self._samples[-1][0]
        span = self.window * dt_s
        qd = ((last[0] - first[0]) / span, (last[1] - first[1]) / span)
        q_mid, volts_mid = self._samples[self.window // 2]
        self.estimate = self._step(q_mid, qd, volts_mid, dt_s)
        self.at_q, self.at_qd = q_mid, qd
        self.ready = True
        return self.estimate

    @property
    def delay_samples(self) -> int:
        """How many samples back the estimate is (half the window)."""
        return self.window // 2

    def _step(self, q: tuple, qd: tuple, volts: tuple, dt_s: float) -> tuple[float, float]:
        """The observer at one sample: its residual, then the sample's signals integrated
        over ``dt_s`` (held, as the voltages are) for the next."""
        row = self._row
        g = kernel.inverse_dynamics(row, q[0], q[1], 0.0, 0.0, 0.0, 0.0)
        p = self.momentum(q, qd, g)
        if self._p0 is None:
            self._p0 = p
        k_tau, k_emf = row[P_K_TAU], row[P_K_EMF]
        h = -row[P_B] * math.sin(q[1])
        ctq = (0.0, h * qd[0] * (qd[0] + qd[1]))            # C(q, qd)^T qd
        out = []
        for j in (0, 1):
            tau_m = k_tau * (volts[j] - k_emf * qd[j])
            tau_f = kernel.stribeck(qd[j], self._friction[j])
            r = self.gain_per_s * (p[j] - self._p0[j] - self._integral[j])
            self._integral[j] += (tau_m - tau_f + ctq[j] - g[j] + r) * dt_s
            out.append(r)
        return out[0], out[1]


def tip_force_estimate(q1: float, q2: float, l1: float, l2: float,
                       tau_ext: tuple, min_abs_sin_q2: float = MIN_ABS_SIN_Q2
                       ) -> tuple[float, float] | None:
    """The tip force ``F = J^-T tau_ext`` [N] (base frame x, y; ``J`` as
    :func:`twolink_core.model.kinematics.jacobian`, inverted in closed form), or None
    where the arm is within ``|sin q2| < min_abs_sin_q2`` of straight or folded (J
    singular there)."""
    if abs(math.sin(q2)) < min_abs_sin_q2:
        return None
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    a, b = -l1 * s1 - l2 * s12, -l2 * s12            # J = [[a, b], [c, d]]
    c, d = l1 * c1 + l2 * c12, l2 * c12
    det = a * d - b * c                              # = l1 l2 sin q2
    t1, t2 = tau_ext                                 # J^T F = tau
    return (d * t1 - c * t2) / det, (-b * t1 + a * t2) / det
