"""Reference trajectories: position, velocity and acceleration of both joints at time t.

* ``step``: the paper's set-point test (Fig. 14-15): ``initial`` before ``start_time_s``,
  ``target`` after (velocity and acceleration zero; the controller's derivative acts on
  the measured velocity, so the step causes no derivative kick).
* ``sinusoid``: ``offset + amplitude sin(2 pi f t + phase)`` per joint, the paper's 0.5 Hz
  tracking test (Fig. 16-19), as control_toolbox's ``Sinusoid``.
* ``move``: a rest-to-rest quintic ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` from
  ``initial`` to ``target`` over ``duration_s``; :data:`PAPER_MOVES` holds Fig. 6-8.

Angles are radians (the paper's degrees are converted where the presets are defined).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.errors import ParameterError
from twolink_core.loop import kernel
from twolink_core.loop.codes import TRAJECTORY_KINDS as KINDS
from twolink_core.units import RAD_PER_DEG

#: The paper's set point: a 60 degree step of each joint (Fig. 14-15).
SETPOINT_STEP_RAD = 60.0 * RAD_PER_DEG
#: Rest pose of the unpowered vertical arm: hanging down, q = (-90 deg, 0). The paper's
#: incremental encoders read 0 there at power-up, so its "0 -> 60 deg" is this pose plus
#: 60 deg on each joint in our absolute frame (q1 from the horizontal, eq. 1-2).
REST_POSE_RAD = (-90.0 * RAD_PER_DEG, 0.0)
#: Quintic duration of the Fig. 6-8 moves: 1 s reproduces the paper's 1.55-1.6 N*m peaks.
MOVE_DURATION_S = 1.0

#: Fig. 6-8 joint-space moves: (q1 start, q1 end, q2 start, q2 end) in degrees.
PAPER_MOVES_DEG: dict[str, tuple[float, float, float, float]] = {
    'fig6': (0.0, 30.0, 30.0, 60.0),
    'fig7': (0.0, 90.0, 90.0, 180.0),
    'fig8': (0.0, 90.0, 90.0, 360.0),
}


@dataclass(frozen=True)
class JointTrajectoryConfig(Config):
    """Per-joint trajectory numbers (which ones are used depends on the kind).

    Defaults are joint 1's: a 60 deg step up from the rest pose, and a 0.5 Hz sinusoid
    spanning the same 60 deg, starting at rest at the bottom.
    """

    initial_rad: float = spec(REST_POSE_RAD[0], 'step/move: value before the step or move',
                              lo=-100.0, hi=100.0, unit='rad')
    target_rad: float = spec(REST_POSE_RAD[0] + SETPOINT_STEP_RAD, 'step/move: set point',
                             lo=-100.0, hi=100.0, unit='rad')
    amplitude_rad: float = spec(SETPOINT_STEP_RAD / 2.0, 'sinusoid: amplitude', lo=0.0,
                                hi=100.0, unit='rad')
    frequency_hz: float = spec(0.5, 'sinusoid: frequency (paper: 0.5 Hz)', lo=0.0,
                               hi=1000.0, unit='Hz')
    offset_rad: float = spec(REST_POSE_RAD[0] + SETPOINT_STEP_RAD / 2.0, 'sinusoid: offset',
                             lo=-100.0, hi=100.0, unit='rad')
    phase_rad: float = spec(-math.pi / 2.0, 'sinusoid: phase (-pi/2 starts at the bottom, '
                            'at rest)', lo=-100.0, hi=100.0, unit='rad')


def _joint_defaults(rest_rad: float) -> JointTrajectoryConfig:
    return JointTrajectoryConfig(initial_rad=rest_rad, target_rad=rest_rad + SETPOINT_STEP_RAD,
                                 offset_rad=rest_rad + SETPOINT_STEP_RAD / 2.0)


@dataclass(frozen=True)
class TrajectoryConfig(Config):
    """The reference of both joints."""

    kind: str = spec('step', 'Trajectory kind', choices=KINDS)
    start_time_s: float = spec(0.0, 'Time of the step / start of the move', lo=0.0,
                               hi=1.0e6, unit='s')
    duration_s: float = spec(MOVE_DURATION_S, 'move: duration of the quintic', lo=0.0,
                             lo_open=True, hi=1.0e6, unit='s')
    lead_s: float = spec(0.0, 'Publish each reference this far ahead of the graph\'s time '
                         '(for controller.location device, which streams it to the '
                         'device\'s queue of 256 points: 0.25 s at 1 kHz; at a lower '
                         'timing.trajectory_rate_hz the device interpolates and the lead '
                         'can be longer, 2.5 s at 100 Hz; 0: at its own time, as the host '
                         'controller needs)', lo=0.0, hi=2.5, unit='s')
    joint1: JointTrajectoryConfig = spec(_joint_defaults(REST_POSE_RAD[0]), 'Joint 1')
    joint2: JointTrajectoryConfig = spec(_joint_defaults(REST_POSE_RAD[1]), 'Joint 2')
    position_limit_rad: float = spec(2.0 * math.pi, 'joint_trajectory input: points beyond '
                                     '+- this angle are refused', lo=0.0, lo_open=True,
                                     hi=100.0, unit='rad')
    velocity_limit_rad_s: float = spec(100.0 * 2.0 * math.pi / 60.0, 'joint_trajectory '
                                       'input: point velocities beyond +- this are refused '
                                       '(default: the motor\'s no-load speed)', lo=0.0,
                                       lo_open=True, hi=1000.0, unit='rad/s')

    tip_elbow: str = spec('keep', 'tip_target / tip_path input: the elbow branch of the '
                          'inverse kinematics (keep: the one the arm is on)',
                          choices=('keep', 'up', 'down'))
    tip_speed_m_s: float = spec(0.1, 'tip_target / tip_path input: peak tip speed of a '
                                'straight segment without a time', lo=0.0, lo_open=True,
                                hi=10.0, unit='m/s')
    tip_singular_margin: float = spec(0.05, 'tip_target / tip_path input: paths coming '
                                      'nearer the straight or folded arm than this |sin q2| '
                                      'are refused', lo=0.0, lo_open=True, hi=0.9)

    def joint(self, index: int) -> JointTrajectoryConfig:
        """Per-joint numbers of joint ``index``."""
        return (self.joint1, self.joint2)[index]


def paper_move(name: str, duration_s: float = MOVE_DURATION_S) -> TrajectoryConfig:
    """The Fig. 6-8 move ``name`` ('fig6', 'fig7', 'fig8') as a quintic trajectory."""
    if name not in PAPER_MOVES_DEG:
        raise ParameterError('move', name, 'must be one of ' + ', '.join(PAPER_MOVES_DEG))
    a1, b1, a2, b2 = (v * RAD_PER_DEG for v in PAPER_MOVES_DEG[name])
    return TrajectoryConfig(kind='move', duration_s=duration_s,
                            joint1=JointTrajectoryConfig(initial_rad=a1, target_rad=b1),
                            joint2=JointTrajectoryConfig(initial_rad=a2, target_rad=b2))


def quintic(tau: float) -> tuple[float, float, float]:
    """Rest-to-rest quintic s, ds/dtau, d2s/dtau2 on tau in [0, 1] (clamped outside)."""
    return kernel.quintic(tau)


@dataclass(frozen=True)
class ReferenceSample:
    """Desired position, velocity and acceleration of both joints at one instant."""

    time_s: float
    position: tuple[float, float]
    velocity: tuple[float, float]
    acceleration: tuple[float, float]


class Trajectory:
    """Evaluate a :class:`TrajectoryConfig` analytically at any time."""

    def __init__(self, config: TrajectoryConfig) -> None:
        self.config = config
        self._row = kernel.trajectory_row(config)

    def sample(self, t: float) -> ReferenceSample:
        """The reference at time ``t`` [s] (:func:`twolink_core.loop.kernel.reference`)."""
        a = kernel.reference(self._row, 0, t)
        b = kernel.reference(self._row, 1, t)
        return ReferenceSample(t, (a[0], b[0]), (a[1], b[1]), (a[2], b[2]))

    def initial_position(self) -> tuple[float, float]:
        """Where the reference starts (a natural plant start pose)."""
        return self.sample(0.0).position
