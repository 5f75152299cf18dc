"""Inverse-dynamics torque profiles of a joint-space move (paper Fig. 6-8).

Both formulations are evaluated on every sample so the profile also reports how well
Lagrange (eq. 15-24) and Newton-Euler (eq. 25-40) agree along the move.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twolink_core.control.trajectory import Trajectory
from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import inverse_dynamics
from twolink_core.model.dynamics import newton_euler


@dataclass
class TorqueProfile:
    """Named arrays of a move's required joint torques (python-control style result)."""

    time: NDArray
    position: NDArray
    velocity: NDArray
    acceleration: NDArray
    torque_lagrange: NDArray
    torque_newton_euler: NDArray
    motor_limit_nm: float

    @property
    def initial_torque(self) -> NDArray:
        """Torques at t = 0 [N*m] (the paper's 'initial torque')."""
        return self.torque_lagrange[0]

    @property
    def peak_abs_torque(self) -> NDArray:
        """max |tau| per joint over the move [N*m]."""
        return np.max(np.abs(self.torque_lagrange), axis=0)

    @property
    def peak_time(self) -> NDArray:
        """Time of the peak |tau| per joint [s]."""
        return self.time[np.argmax(np.abs(self.torque_lagrange), axis=0)]

    @property
    def formulation_gap(self) -> float:
        """max |tau_Lagrange - tau_Newton-Euler| over the move [N*m]."""
        return float(np.max(np.abs(self.torque_lagrange - self.torque_newton_euler)))

    @property
    def exceeds_limit(self) -> NDArray:
        """Per joint, whether the peak exceeds the motor's stall torque."""
        return self.peak_abs_torque > self.motor_limit_nm


def torque_profile(config: TrajectoryConfig, model: ArmModel, motor_limit_nm: float,
                   rate_hz: float = 1000.0, hold_s: float = 0.0) -> TorqueProfile:
    """Sample the move at ``rate_hz`` (from its start to its end plus ``hold_s``)."""
    traj = Trajectory(config)
    end = config.start_time_s + config.duration_s + hold_s
    time = np.arange(int(round(end * rate_hz)) + 1) / rate_hz
    samples = [traj.sample(t) for t in time]
    q = np.array([s.position for s in samples])
    qd = np.array([s.velocity for s in samples])
    qdd = np.array([s.acceleration for s in samples])
    return TorqueProfile(time, q, qd, qdd, inverse_dynamics(model, q, qd, qdd),
                         newton_euler(model, q, qd, qdd), motor_limit_nm)
