"""The arm controller: per-joint PID + friction compensator (Fig. 13) + model feedforward.

Modes (``ControllerConfig.mode``):

* ``pid``: eq. (41) alone, the paper's baseline.
* ``pid_friction``: PID plus the compensator of eq. (42), the paper's proposal.
* ``pid_friction_feedforward``: both, plus inverse-dynamics feedforward from the model
  ``tau_ff = M(q_d) qdd_d + h(q_d, qd_d) + G(q_d)`` (eq. 15-24 with rotor inertia), turned
  into volts through the motor model. The paper lacks it.
* ``admittance``: ``pid_friction`` on a reference that yields to the tip force the
  momentum observer estimates (:mod:`twolink_core.control.admittance`): the paper's
  future work. Needs the observer (``observer_gain_per_s`` > 0).

Every part is a voltage at the motor terminals; the command is converted to PWM counts
(the topic's unit) only at the output, and the total is clamped to the bridge's range with
the PID's anti-windup aware of it.

The compensator's curve is the paper's own: Table 2 is the PWM needed to move at a velocity
(friction and back-EMF together), so eq. (42) with those values, converted from counts and
deg/s to volts and rad/s, is the voltage feedforward that cancels both.
Which velocity drives it (the paper: "the velocity estimated from encoder") is a parameter:

* ``measured``: the encoder velocity; zero inside the dead zone.
* ``desired``: the reference velocity; zero inside the dead zone.
* ``hybrid`` (default): the reference velocity when it is outside the dead zone, else - at
  standstill - a Coulomb-level push in the direction of the position error, ramped
  linearly over ``standstill_error_band_rad`` so the arm does not hunt around the set
  point. This is what lets the compensator remove the steady-state error the paper saw
  with PID alone (at rest the velocity is zero and eq. 42 alone would output nothing).
  The measured velocity is not used: Table 2's viscous slope contains the back-EMF, so
  feeding it back cancels the loop's only damping (README).

The arithmetic of the compensator, the PID and the command is the kernel's
(:func:`twolink_core.loop.kernel.control_joint`), as is the feedforward's inverse dynamics.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.control.admittance import Admittance
from twolink_core.control.admittance import AdmittanceConfig
from twolink_core.control.observer import MomentumObserver
from twolink_core.control.pid import Pid
from twolink_core.control.pid import PidGains
from twolink_core.control.pid import PidTerms
from twolink_core.errors import ParameterError
from twolink_core.loop import kernel
from twolink_core.loop.codes import ADMITTANCE
from twolink_core.loop.codes import CONTROLLER_MODES
from twolink_core.loop.codes import LOCATIONS
from twolink_core.loop.codes import VELOCITY_SOURCES
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import plant_row
from twolink_core.model.motor import pwm_to_voltage
from twolink_core.model.params import DriverParams
from twolink_core.model.params import PwmFrictionTable
from twolink_core.model.params import RobotParams
from twolink_core.model.params import StribeckParams
from twolink_core.units import RAD_PER_DEG


def table_to_volts(table: PwmFrictionTable, supply_voltage_v: float,
                   pwm_max_counts: int) -> StribeckParams:
    """Table 2 (counts, deg/s) as the same curve in volts and rad/s."""
    vpc = supply_voltage_v / pwm_max_counts
    out = {}
    for side in ('pos', 'neg'):
        out['fs_' + side] = getattr(table, 'fs_' + side) * vpc
        out['fc_' + side] = getattr(table, 'fc_' + side) * vpc
        out['fv_' + side] = getattr(table, 'fv_' + side) * vpc / RAD_PER_DEG
        out['vs_' + side] = getattr(table, 'vs_' + side) * RAD_PER_DEG
    return StribeckParams(**out)


_TABLE2_VOLTS = table_to_volts(PwmFrictionTable(), DriverParams().supply_voltage_v,
                               DriverParams().pwm_max_counts)


@dataclass(frozen=True)
class CompensatorConfig(Config):
    """Friction compensator: eq. (42) in volts and rad/s, and the velocity that drives it."""

    velocity_source: str = spec('hybrid', 'Velocity fed to eq. (42)', choices=VELOCITY_SOURCES)
    dead_zone_rad_s: float = spec(0.1, 'Speeds below this count as standstill '
                                  '(about one encoder count per velocity window)',
                                  lo=0.0, hi=100.0, unit='rad/s')
    standstill_error_band_rad: float = spec(0.5 * RAD_PER_DEG, 'Hybrid mode at standstill: '
                                            'position error that gets the full Coulomb '
                                            'push', lo=0.0, lo_open=True, hi=1.0, unit='rad')
    joint1: StribeckParams = spec(_TABLE2_VOLTS, 'Joint 1 curve (default: Table 2 in V, '
                                  'rad/s)')
    joint2: StribeckParams = spec(_TABLE2_VOLTS, 'Joint 2 curve (default: Table 2 in V, '
                                  'rad/s)')

    def voltage(self, index: int, v_measured: float, v_desired: float,
                error: float) -> float:
        """Compensation voltage for joint ``index`` (0 or 1)
        (:func:`twolink_core.loop.kernel.compensator`)."""
        curve = (self.joint1, self.joint2)[index]
        return kernel.compensator(curve.row, VELOCITY_SOURCES.index(self.velocity_source),
                                  self.dead_zone_rad_s, self.standstill_error_band_rad,
                                  v_measured, v_desired, error)


@dataclass(frozen=True)
class ControllerConfig(Config):
    """Everything the controller is tuned with (the YAML's controller section)."""

    mode: str = spec('pid_friction', 'Control law', choices=CONTROLLER_MODES)
    joint1: PidGains = spec(PidGains(), 'Joint 1 PID (default: Table 3 at 1 kHz)')
    joint2: PidGains = spec(PidGains(), 'Joint 2 PID (default: Table 3 at 1 kHz)')
    compensator: CompensatorConfig = spec(CompensatorConfig(), 'Friction compensator')
    feedforward_gain: float = spec(1.0, 'Scale of the inverse-dynamics feedforward '
                                   '(mode pid_friction_feedforward)', lo=0.0, hi=2.0)
    location: str = spec('host', 'Where the loop closes: host (this node computes every '
                         'sample) or device (the microcontroller runs this law on '
                         'reference points streamed ahead by trajectory.lead_s; needs '
                         'the bridge\'s driver.backend serial)', choices=LOCATIONS,
                         read_only=True)
    device_watchdog_s: float = spec(1.0, 'location device: no frame from the host for this '
                                    'long stops the motors (latched); longer than '
                                    'trajectory.lead_s, so that a host stall within the '
                                    'lead is ridden out', lo=0.01, hi=60.0, unit='s')
    model_base_parameters: tuple[float, ...] = spec(
        (), 'The feedforward model\'s six base parameters a, b, d, d22 [kg m^2], g1, g2 '
        '[N m] (the kernel\'s plant row, eq. 19-24 with the rotor armature), as an inertia '
        'identification writes them; empty: from robot.*')
    observer_gain_per_s: float = spec(0.0, 'Momentum observer of the external torques '
                                      '(twolink_core.control.observer): its bandwidth K; '
                                      '0: off. On, the controller publishes '
                                      'external_torque_estimate and tip_wrench_estimate',
                                      lo=0.0, hi=1000.0, unit='1/s')
    observer_window_s: float = spec(0.08, 'The observer\'s velocity: the encoder angles\' '
                                    'central difference over this long (its estimate is '
                                    'half of it late)', lo=0.002, hi=1.0, unit='s')
    admittance: AdmittanceConfig = spec(AdmittanceConfig(), 'Mode admittance: the virtual '
                                        'mass-spring-damper at the tip')

    def validate(self) -> None:
        if self.observer_gain_per_s > 0.0 and self.location == 'device':
            raise ParameterError(self._prefix + 'observer_gain_per_s',
                                 self.observer_gain_per_s, 'the observer runs on the host '
                                 'with the command it sends: not with location device')
        if self.mode == ADMITTANCE:
            if self.observer_gain_per_s <= 0.0:
                raise ParameterError(self._prefix + 'mode', self.mode, 'admittance yields '
                                     'to the observer\'s force estimate: set '
                                     'observer_gain_per_s > 0 (e.g. 50)')
            self.admittance.check_delay(self.estimate_delay_s(),
                                        self._prefix + 'admittance')
        theta = self.model_base_parameters
        if not theta:
            return
        name = self._prefix + 'model_base_parameters'
        if len(theta) != 6 or not all(isinstance(x, (int, float)) and math.isfinite(x)
                                      for x in theta):
            raise ParameterError(name, list(theta), 'needs six finite numbers '
                                 '(a, b, d, d22 [kg m^2], g1, g2 [N m]) or none')
        a, b, d, d22 = theta[:4]
        # M(q2) = [[a + 2 b c, d + b c], [d + b c, d22]], c = cos q2: its determinant is
        # concave in c, so positive definite for every elbow angle iff at c = -1 and 1
        for c in (-1.0, 1.0):
            if d22 <= 0.0 or (a + 2.0 * b * c) * d22 - (d + b * c) ** 2 <= 0.0:
                raise ParameterError(name, list(theta), 'the mass matrix they give is not '
                                     f'positive definite (at cos q2 = {c:+g}): no arm has '
                                     'them')

    def estimate_delay_s(self) -> float:
        """How late the observer's estimate is: half its velocity window and its own
        first-order lag ``1 / K``."""
        return 0.5 * self.observer_window_s + 1.0 / self.observer_gain_per_s

    def estimate_settle_s(self) -> float:
        """How long a joint must slide before the observer's estimate has forgotten a
        stick: its whole velocity window and three time constants ``1 / K`` of its lag
        (e^-3, 5 % left)."""
        return self.observer_window_s + 3.0 / self.observer_gain_per_s

    def gains(self, index: int) -> PidGains:
        """PID gains of joint ``index``."""
        return (self.joint1, self.joint2)[index]


#: eq. (42) rows of an arm without friction (Fs = Fc = Fv = 0; vs 1, never divided by 0)
NO_FRICTION_ROWS = ((0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),) * 2


def model_row(config: ControllerConfig, robot: RobotParams) -> tuple:
    """The feedforward model's kernel row (:data:`twolink_core.loop.kernel.PLANT_FIELDS`):
    the believed ``robot``'s, with its six base parameters replaced by
    ``config.model_base_parameters`` when given (every path that computes the law uses
    this: the controller node, the offline and batch simulators, the device's law)."""
    row = plant_row(robot)
    theta = config.model_base_parameters
    return tuple(float(x) for x in theta) + row[6:] if theta else row


class ControlOutput(NamedTuple):
    """One controller update: PWM command and its parts in volts, per joint (a named
    tuple: one is made at every control sample)."""

    pwm: tuple[float, float]
    voltage: tuple[float, float]
    p: tuple[float, float]
    i: tuple[float, float]
    d: tuple[float, float]
    friction: tuple[float, float]
    feedforward: tuple[float, float]
    error: tuple[float, float]


class ArmController:
    """Two-joint controller over :class:`ControllerConfig`; sees only reference and encoder.

    ``robot`` is the controller's *belief* of the plant (for feedforward and the bridge
    scale); it may differ from the simulated plant in mismatch studies.
    """

    def __init__(self, config: ControllerConfig, robot: RobotParams, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ParameterError('dt_s', dt_s, 'must be a positive finite period')
        self.dt_s = dt_s
        self.robot = robot
        self.model = ArmModel.from_params(robot.arm, robot.motor)
        self._pids = (Pid(config.joint1), Pid(config.joint2))
        self.set_config(config)
        self.last: ControlOutput | None = None

    def set_config(self, config: ControllerConfig) -> None:
        """Swap the configuration; integral terms are kept (bumpless gain change)."""
        for pid, gains in zip(self._pids, (config.joint1, config.joint2)):
            pid.set_gains(gains)
        self.config = config
        self._ctrl_row = kernel.control_row(config, self.robot)
        self._model_row = model_row(config, self.robot)
        self._comp_rows = (config.compensator.joint1.row, config.compensator.joint2.row)
        window = max(2, round(config.observer_window_s / self.dt_s))
        key = (config.observer_gain_per_s, window, self._model_row)
        if config.observer_gain_per_s <= 0.0:
            self.observer = None
        elif getattr(self, '_observer_key', None) != key:
            friction = (tuple(kernel.stribeck_row(self.robot.friction.joint(j)) for j in (0, 1))
                        if self.robot.friction.model != 'none' else NO_FRICTION_ROWS)
            self.observer = MomentumObserver(config.observer_gain_per_s, self._model_row,
                                             friction, window)
        self._observer_key = key
        if config.mode != ADMITTANCE:
            self.admittance = None
        elif getattr(self, 'admittance', None) is None:
            arm, friction = self.robot.arm, self.robot.friction
            band = tuple(0.0 if friction.model == 'none' else
                         max(friction.joint(j).fs_pos, friction.joint(j).fs_neg)
                         for j in (0, 1))
            self.admittance = Admittance(config.admittance,
                                         (arm.link1_length_m, arm.link2_length_m), band,
                                         config.compensator.dead_zone_rad_s,
                                         config.estimate_settle_s())
        else:                                   # new M, D, K: the state goes on
            self.admittance.config = config.admittance
            self.admittance.dead_zone_rad_s = config.compensator.dead_zone_rad_s
            self.admittance.trust_s = config.estimate_settle_s()

    def reset(self) -> None:
        """Forget integral and derivative history (e.g. after a restart or a fault)."""
        for pid in self._pids:
            pid.reset()
        self.last = None
        if self.observer is not None:
            self.observer.reset()
        if self.admittance is not None:
            self.admittance.reset()

    def feedforward_torque(self, q_d, qd_d, qdd_d) -> tuple[float, float]:
        """Inverse-dynamics torque of the reference, eq. (15)-(16) with rotor inertia
        (:func:`twolink_core.loop.kernel.inverse_dynamics`)."""
        return kernel.inverse_dynamics(self._model_row, q_d[0], q_d[1], qd_d[0], qd_d[1],
                                       qdd_d[0], qdd_d[1])

    def update(self, q_d, qd_d, qdd_d, q_meas, qd_meas,
               dt_s: float | None = None) -> ControlOutput:
        """One control sample: reference (position, velocity, acceleration) and encoder.

        ``dt_s`` is the interval since the previous sample when it is not the nominal
        period (realtime, after a missed sample:
        :class:`~twolink_core.control.sampling.SampleClock`).
        Non-finite inputs hold the previous command.
        """
        dt = self.dt_s if dt_s is None else dt_s
        values = (*q_d, *qd_d, *qdd_d, *q_meas, *qd_meas, dt)
        if not all(math.isfinite(v) for v in values) or dt <= 0.0:
            if self.last is None:
                zero = (0.0, 0.0)
                self.last = ControlOutput(zero, zero, zero, zero, zero, zero, zero, zero)
            return self.last
        if self.admittance is not None:
            # the estimate of the samples before (the observer takes this one's command
            # below) moves the virtual system (or not: its standstill rule), whose
            # offset moves the reference
            observer = self.observer
            if observer is not None and observer.ready:
                self.admittance.update(observer.estimate, observer.at_q, qd_meas, dt)
            q_d, qd_d, qdd_d = self.admittance.reference(q_d, qd_d, qdd_d)
        ff = kernel.feedforward_volts(self._ctrl_row, self._model_row, q_d[0], q_d[1],
                                      qd_d[0], qd_d[1], qdd_d[0], qdd_d[1])
        out = [kernel.control_joint(self._ctrl_row, pid._row, comp, pid.i_term, dt, q_d[j],
                                    qd_d[j], q_meas[j], qd_meas[j], ff[j])
               for j, (pid, comp) in enumerate(zip(self._pids, self._comp_rows))]
        for j, pid in enumerate(self._pids):
            _, _, p, i_term, d, _, error, u_pid, unsat = out[j]
            pid.i_term = i_term
            pid._last_error = error
            pid.last = PidTerms(p, i_term, d, unsat, u_pid)
        self.last = ControlOutput(pwm=(out[0][0], out[1][0]), voltage=(out[0][1], out[1][1]),
                                  p=(out[0][2], out[1][2]), i=(out[0][3], out[1][3]),
                                  d=(out[0][4], out[1][4]), friction=(out[0][5], out[1][5]),
                                  feedforward=ff, error=(out[0][6], out[1][6]))
        if self.observer is not None:
            # the voltage the bridge applies for this command (its integer duty)
            drv = self.robot.driver
            self.observer.update(q_meas, (pwm_to_voltage(self.last.pwm[0], drv),
                                          pwm_to_voltage(self.last.pwm[1], drv)), dt)
        return self.last
