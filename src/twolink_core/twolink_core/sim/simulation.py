"""Offline closed loop: the node graph's lockstep schedule, without ROS.

:class:`LoopStep` is the schedule the lockstep graph runs, one plant step at a time; both
the nodes and :func:`simulate` follow it, which is why the four-process graph reproduces
this simulation to the last bit:

1. the plant state at ``t_k = k * dt`` is published (joint_states);
2. the bridge measures it with the encoder model (every plant step);
3. at trajectory steps the reference at ``t_k`` is evaluated;
4. at control steps the controller maps (latest reference, encoder sample) to PWM;
5. the bridge turns PWM into an integer duty and a voltage, held until the next command;
6. the plant integrates from ``t_k`` to ``t_{k+1}`` with those voltages.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field

import numpy as np
from numpy.typing import NDArray

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.control.controller import ArmController
from twolink_core.control.controller import ControllerConfig
from twolink_core.control.trajectory import REST_POSE_RAD
from twolink_core.control.trajectory import Trajectory
from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.errors import ParameterError
from twolink_core.model.encoder import Encoder
from twolink_core.model.motor import pwm_to_voltage
from twolink_core.model.params import RobotParams
from twolink_core.model.plant import Plant
from twolink_core.model.tip_load import TipLoad
from twolink_core.model.tip_load import wrench_problem
from twolink_core.timing.rates import NS_PER_S
from twolink_core.timing.rates import LoopTiming


@dataclass(frozen=True)
class PlantConfig(Config):
    """Plant-node settings beyond the physics: start pose and integration sub-steps."""

    initial_position_rad: tuple = spec(REST_POSE_RAD, 'Start pose (q1, q2), at rest; '
                                       'default hanging down', unit='rad')
    substeps: int = spec(1, 'RK4 sub-steps per plant step (LuGre wants 10 or more)',
                         lo=1, hi=1000)
    stop_after_s: float = spec(0.0, 'Stop stepping at this simulated time (0: never); the '
                               'graph then idles, so a runner can stop it with nothing in '
                               'flight', lo=0.0, hi=1.0e9, unit='s')
    autostart: bool = spec(True, 'Start when the graph is matched; false: wait for a call '
                           'of the ~/start service')
    startup_settle_s: float = spec(0.5, 'After every loop topic has a publisher and a '
                                   'subscriber, wait this long (wall) before the first step',
                                   lo=0.0, hi=60.0, unit='s')
    push_force_n: tuple = spec((0.0, 0.0), 'Scripted push: a force at the tip (x, y in the '
                               'base frame) from push_start_s for push_duration_s',
                               unit='N')
    push_start_s: float = spec(0.0, 'Scripted push: start (graph time)', lo=0.0, hi=1.0e9,
                               unit='s')
    push_duration_s: float = spec(0.0, 'Scripted push: how long (0: no push)', lo=0.0,
                                  hi=1.0e9, unit='s')
    max_tip_force_n: float = spec(20.0, 'Largest tip force taken from tip_wrench or the '
                                  'scripted push (the motors hold about 10 N at the tip)',
                                  lo=0.0, lo_open=True, hi=1000.0, unit='N')

    def validate(self) -> None:
        q = self.initial_position_rad
        if len(q) != 2 or not all(isinstance(v, (int, float)) and np.isfinite(v) for v in q):
            raise ParameterError('initial_position_rad', q, 'must be two finite angles')
        object.__setattr__(self, 'initial_position_rad', (float(q[0]), float(q[1])))
        f = self.push_force_n
        if len(f) != 2 or not all(isinstance(v, (int, float)) for v in f):
            raise ParameterError(self._prefix + 'push_force_n', f, 'must be two forces (x, y)')
        problem = wrench_problem(float(f[0]), float(f[1]), 0.0, self.max_tip_force_n)
        if problem is not None:
            raise ParameterError(self._prefix + 'push_force_n', list(f), problem[1])
        object.__setattr__(self, 'push_force_n', (float(f[0]), float(f[1])))


@dataclass(frozen=True)
class Scenario(Config):
    """One complete run: physics, plant start, controller, reference, rates, duration."""

    robot: RobotParams = spec(RobotParams(), 'Physical parameters')
    plant: PlantConfig = spec(PlantConfig(), 'Plant start and integration')
    controller: ControllerConfig = spec(ControllerConfig(), 'Controller')
    trajectory: TrajectoryConfig = spec(TrajectoryConfig(), 'Reference')
    timing: LoopTiming = spec(LoopTiming(), 'Loop rates')
    duration_s: float = spec(3.0, 'Simulated time', lo=0.0, lo_open=True, hi=1.0e6,
                             unit='s')
    controller_model: RobotParams | None = spec(None, 'What the controller believes the '
                                                'plant is (default: the plant itself)')

    @property
    def n_steps(self) -> int:
        """Plant steps of the run."""
        return int(round(self.duration_s * self.timing.plant_rate_hz))

    @property
    def believed_robot(self) -> RobotParams:
        """The controller's model of the plant."""
        return self.controller_model if self.controller_model is not None else self.robot


@dataclass
class SimulationResult:
    """Named arrays of one closed-loop run, one row per plant step (python-control style)."""

    time: NDArray
    position: NDArray
    velocity: NDArray
    encoder_position: NDArray
    encoder_velocity: NDArray
    reference_position: NDArray
    reference_velocity: NDArray
    pwm: NDArray
    voltage: NDArray
    motor_torque: NDArray
    friction_torque: NDArray
    parts: dict[str, NDArray] = field(default_factory=dict)


class LoopStep:
    """The closed loop's components wired in the lockstep order (see module docstring)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        timing = scenario.timing
        self.timing = timing
        self.plant = Plant(scenario.robot, timing.plant_period_s, scenario.plant.substeps,
                           scenario.plant.initial_position_rad)
        self.encoder = Encoder(scenario.robot.encoder, timing.plant_period_s)
        self.controller = ArmController(scenario.controller, scenario.believed_robot,
                                        timing.control_period_s)
        self.trajectory = Trajectory(scenario.trajectory)
        self.reference = self.trajectory.sample(0.0)
        self.pwm = (0.0, 0.0)
        self.voltage = (0.0, 0.0)
        self.step_index = 0
        self.tip_load = TipLoad.from_config(scenario.plant)
        arm = scenario.robot.arm
        self._links_m = (arm.link1_length_m, arm.link2_length_m)
        self.tip_wrench = self.tip_load.at(0)

    def advance(self) -> None:
        """Run one plant step of the schedule."""
        k = self.step_index
        t = self.timing.stamp_ns(k) / NS_PER_S
        q_enc, qd_enc = self.encoder.measure(self.plant.q1, self.plant.q2)
        self.q_enc, self.qd_enc = q_enc, qd_enc
        if self.timing.is_trajectory_step(k):
            self.reference = self.trajectory.sample(t)
        if self.timing.is_control_step(k):
            ref = self.reference
            out = self.controller.update(ref.position, ref.velocity, ref.acceleration,
                                         q_enc, qd_enc)
            drv = self.scenario.robot.driver
            self.pwm = out.pwm
            self.voltage = (pwm_to_voltage(out.pwm[0], drv), pwm_to_voltage(out.pwm[1], drv))
        self.tip_wrench, external = self.tip_load.torques_at(
            self.timing.stamp_ns(k), self.plant.q1, self.plant.q2, self._links_m)
        self.plant.step(*self.voltage, external_nm=external)
        self.step_index += 1


#: :attr:`SimulationResult.parts`, (n, 2) each: the command's terms [V], the observer's
#: external torques [N m], and in mode admittance the admitted reference [rad, rad/s],
#: the joint torques [N m] and tip force [N] its virtual system took (zeros otherwise)
PART_NAMES = ('p', 'i', 'd', 'friction', 'feedforward', 'external_torque',
              'admittance_position', 'admittance_velocity', 'admittance_torque',
              'admittance_force')


def simulate(scenario: Scenario) -> SimulationResult:
    """Run ``scenario`` offline; row k holds the signals at ``t_k`` and the command after."""
    loop = LoopStep(scenario)
    n = scenario.n_steps
    cols = {name: np.zeros((n, 2)) for name in (
        'position', 'velocity', 'encoder_position', 'encoder_velocity', 'reference_position',
        'reference_velocity', 'pwm', 'voltage', 'motor_torque', 'friction_torque',
        *PART_NAMES)}
    time = np.zeros(n)
    for k in range(n):
        time[k] = loop.timing.stamp_ns(k) / NS_PER_S
        cols['position'][k] = loop.plant.position
        cols['velocity'][k] = loop.plant.velocity
        loop.advance()
        cols['encoder_position'][k] = loop.q_enc
        cols['encoder_velocity'][k] = loop.qd_enc
        cols['reference_position'][k] = loop.reference.position
        cols['reference_velocity'][k] = loop.reference.velocity
        cols['pwm'][k] = loop.pwm
        cols['voltage'][k] = loop.voltage
        cols['motor_torque'][k] = loop.plant.motor_torque()
        cols['friction_torque'][k] = loop.plant.snapshot().friction_torque
        last = loop.controller.last
        if last is not None:
            for name in ('p', 'i', 'd', 'friction', 'feedforward'):
                cols[name][k] = getattr(last, name)
        if loop.controller.observer is not None:
            cols['external_torque'][k] = loop.controller.observer.estimate
        admittance = loop.controller.admittance
        if admittance is not None and admittance.admitted is not None:
            cols['admittance_position'][k] = admittance.admitted[0]
            cols['admittance_velocity'][k] = admittance.admitted[1]
            cols['admittance_torque'][k] = admittance.taken_nm
            cols['admittance_force'][k] = admittance.force_n
    parts = {name: cols.pop(name) for name in PART_NAMES}
    return SimulationResult(time=time, parts=parts, **cols)
