"""Physical parameters of the arm, motors, driver, encoder and friction, with paper defaults.

Sources of the defaults (``../shared/paper.md``):

* Table 1: links 260 x 30 x 10 mm and 230 x 30 x 10 mm. The paper says "metal links";
  we assume aluminium (2700 kg/m^3). The 30 mm side lies in the plane of motion.
  The centre of mass of each bar is mid-link.
* Section 4.1/5: Pololu 37D 12 V, 100:1 metal gearmotors with a 64 CPR quadrature
  encoder, 6533 counts per output revolution, driven by an L298N bridge at 12 V.
  Data sheet figures (Pololu item 1107): stall torque 1.5 N·m (the paper's figure),
  stall current 5 A, no-load speed 100 rpm at the output.
* The elbow motor (about 0.2 kg for this gearmotor with encoder) sits at the elbow on
  link 1; the shoulder motor is fixed to the base and does not move.
* g = 9.8062 m/s^2 (section 3.3).
* Table 2: friction in PWM counts and deg/s (see :class:`PwmFrictionTable`).

The rotor inertia is not in the data sheet: 8e-7 kg·m^2 gives a motor mechanical time
constant of about 15 ms with the data-sheet line, typical of this motor class. Through the
100:1 gearbox it adds N^2·J = 8e-3 kg·m^2 to each joint (the paper's eq. 15-24 omit it).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import functools
import math

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.errors import ParameterError
from twolink_core.units import RAD_PER_DEG
from twolink_core.units import RPM_TO_RAD_S

ALUMINIUM_DENSITY_KG_M3 = 2700.0
GRAVITY_M_S2 = 9.8062


@dataclass(frozen=True)
class RigidLink:
    """Planar rigid body: mass, centre of mass along the link x axis, inertia about it."""

    mass_kg: float
    com_m: float
    inertia_kg_m2: float
    length_m: float


@dataclass(frozen=True)
class RigidBody3D:
    """A link in 3-D (for the URDF): mass, centre of mass on the link's x axis, principal
    inertias (ixx, iyy, izz) about it; the link frame's axes are principal."""

    mass_kg: float
    com_m: float
    principal_kg_m2: tuple[float, float, float]


@dataclass(frozen=True)
class ArmParams(Config):
    """Geometry and mass of the two links (Table 1) and gravity."""

    link1_length_m: float = spec(0.260, 'Joint 1 to joint 2 distance (Table 1)',
                                 lo=0.0, lo_open=True, hi=10.0, unit='m')
    link2_length_m: float = spec(0.230, 'Joint 2 to tip distance (Table 1)',
                                 lo=0.0, lo_open=True, hi=10.0, unit='m')
    link_width_m: float = spec(0.030, 'Bar width, in the plane of motion (Table 1)',
                               lo=0.0, lo_open=True, hi=1.0, unit='m')
    link_thickness_m: float = spec(0.010, 'Bar thickness, along the joint axes (Table 1)',
                                   lo=0.0, lo_open=True, hi=1.0, unit='m')
    link_density_kg_m3: float = spec(ALUMINIUM_DENSITY_KG_M3,
                                     'Bar density; default aluminium',
                                     lo=0.0, lo_open=True, hi=30000.0, unit='kg/m^3')
    elbow_motor_mass_kg: float = spec(0.200, 'Elbow gearmotor mass, a point mass at joint 2',
                                      lo=0.0, hi=100.0, unit='kg')
    payload_mass_kg: float = spec(0.0, 'Point mass at the tip of link 2',
                                  lo=0.0, hi=100.0, unit='kg')
    gravity_m_s2: float = spec(GRAVITY_M_S2, 'Gravitational acceleration along -y',
                               lo=0.0, hi=100.0, unit='m/s^2')

    def bar_mass_kg(self, length_m: float) -> float:
        """Mass of one rectangular bar of the given length."""
        return self.link_density_kg_m3 * length_m * self.link_width_m * self.link_thickness_m

    def links(self) -> tuple[RigidLink, RigidLink]:
        """The two moving rigid bodies, point masses merged in (parallel-axis theorem).

        Link 1 is bar 1 plus the elbow motor at x = l1; link 2 is bar 2 plus the payload
        at x = l2. Inertia of a bar about its centre: m (L^2 + w^2) / 12.
        """
        out = []
        for length, point_mass in ((self.link1_length_m, self.elbow_motor_mass_kg),
                                   (self.link2_length_m, self.payload_mass_kg)):
            bar = self.bar_mass_kg(length)
            mass = bar + point_mass
            com = (bar * length / 2.0 + point_mass * length) / mass
            inertia = (bar * (length ** 2 + self.link_width_m ** 2) / 12.0
                       + bar * (length / 2.0 - com) ** 2 + point_mass * (length - com) ** 2)
            out.append(RigidLink(mass, com, inertia, length))
        return out[0], out[1]

    def inertia_tensors(self) -> tuple[RigidBody3D, RigidBody3D]:
        """:meth:`links` in 3-D: each bar a box L x w x t (w in the plane of motion, t
        along the joint axis) plus its point mass on the x axis. ``izz`` is exactly
        :meth:`links`' planar inertia; about x a point mass on the axis adds nothing."""
        w, t = self.link_width_m, self.link_thickness_m
        out = []
        for link, point_mass in zip(self.links(), (self.elbow_motor_mass_kg,
                                                   self.payload_mass_kg)):
            length = link.length_m
            bar = self.bar_mass_kg(length)
            ixx = bar * (w ** 2 + t ** 2) / 12.0
            iyy = (bar * (length ** 2 + t ** 2) / 12.0 + bar * (length / 2.0 - link.com_m) ** 2
                   + point_mass * (length - link.com_m) ** 2)
            out.append(RigidBody3D(link.mass_kg, link.com_m, (ixx, iyy, link.inertia_kg_m2)))
        return out[0], out[1]


@dataclass(frozen=True)
class MotorParams(Config):
    """One DC gearmotor, described by its data-sheet line at the output shaft.

    Quasi-static electrical model (inductance neglected: L/R is well under the 1 ms step):
    ``i = (V - k_e w) / R`` and ``tau = k_t i``, both constants referred to the output.
    ``R = V_nom / I_stall``, ``k_t = tau_stall / I_stall`` (gear losses included) and
    ``k_e = V_nom / w_no_load``. The rotor inertia is reflected as ``N^2 J``.
    """

    nominal_voltage_v: float = spec(12.0, 'Rated voltage of the data-sheet figures',
                                    lo=0.0, lo_open=True, hi=1000.0, unit='V')
    stall_torque_nm: float = spec(1.5, 'Stall torque at the output shaft at rated voltage',
                                  lo=0.0, lo_open=True, hi=1000.0, unit='N*m')
    stall_current_a: float = spec(5.0, 'Stall current at rated voltage',
                                  lo=0.0, lo_open=True, hi=1000.0, unit='A')
    no_load_speed_rad_s: float = spec(100.0 * RPM_TO_RAD_S,
                                      'No-load output speed at rated voltage (100 rpm)',
                                      lo=0.0, lo_open=True, hi=1.0e4, unit='rad/s')
    gear_ratio: float = spec(100.0, 'Gearbox reduction N (motor turns per output turn)',
                             lo=0.0, lo_open=True, hi=1.0e5)
    rotor_inertia_kg_m2: float = spec(8.0e-7, 'Rotor inertia at the motor shaft',
                                      lo=0.0, hi=1.0, unit='kg*m^2')

    @property
    def resistance_ohm(self) -> float:
        """Terminal resistance R = V_nom / I_stall."""
        return self.nominal_voltage_v / self.stall_current_a

    @property
    def torque_constant_nm_a(self) -> float:
        """Output torque per ampere, gear losses included."""
        return self.stall_torque_nm / self.stall_current_a

    @property
    def back_emf_v_s_rad(self) -> float:
        """Back-EMF per output rad/s."""
        return self.nominal_voltage_v / self.no_load_speed_rad_s

    @property
    def reflected_inertia_kg_m2(self) -> float:
        """Rotor inertia seen at the joint, N^2 J."""
        return self.gear_ratio ** 2 * self.rotor_inertia_kg_m2

    @property
    def torque_per_volt(self) -> float:
        """Stall torque per volt, k_t / R [N*m/V]."""
        return self.torque_constant_nm_a / self.resistance_ohm


@dataclass(frozen=True)
class DriverParams(Config):
    """L298N H-bridge: signed integer duty in counts to an average output voltage."""

    supply_voltage_v: float = spec(12.0, 'Bridge supply voltage', lo=0.0, lo_open=True,
                                   hi=1000.0, unit='V')
    pwm_max_counts: int = spec(255, 'Full-scale PWM duty (8-bit timer)', lo=1, hi=65535)


@dataclass(frozen=True)
class EncoderParams(Config):
    """Quadrature encoder on the output shaft."""

    counts_per_rev: int = spec(6533, 'Counts per output revolution (64 CPR x 102.08:1)',
                               lo=1, hi=10 ** 9)
    velocity_window_s: float = spec(0.01, 'Velocity estimate: count difference over this '
                                    'window', lo=0.0, lo_open=True, hi=10.0, unit='s')

    @property
    def rad_per_count(self) -> float:
        """Angle of one encoder count."""
        return 2.0 * math.pi / self.counts_per_rev


@dataclass(frozen=True)
class StribeckParams(Config):
    """Eq. (42) friction map, separate magnitudes for positive and negative velocity.

    ``F(v) = (Fc + (Fs - Fc) exp(-|v| / vs)) sign(v) + Fv v`` with the ``_pos`` set for
    v > 0 and the ``_neg`` set for v < 0. Units are set by the user of the object: N·m and
    rad/s in the plant, PWM counts and deg/s in :class:`PwmFrictionTable`.
    """

    fs_pos: float = spec(0.0, 'Static (breakaway) friction, v > 0', lo=0.0)
    fc_pos: float = spec(0.0, 'Coulomb friction, v > 0', lo=0.0)
    fv_pos: float = spec(0.0, 'Viscous coefficient, v > 0', lo=0.0)
    vs_pos: float = spec(1.0, 'Stribeck velocity, v > 0', lo=0.0, lo_open=True)
    fs_neg: float = spec(0.0, 'Static (breakaway) friction magnitude, v < 0', lo=0.0)
    fc_neg: float = spec(0.0, 'Coulomb friction magnitude, v < 0', lo=0.0)
    fv_neg: float = spec(0.0, 'Viscous coefficient, v < 0', lo=0.0)
    vs_neg: float = spec(1.0, 'Stribeck velocity, v < 0', lo=0.0, lo_open=True)

    @functools.cached_property
    def row(self) -> tuple:
        """The eq. (42) row the kernel takes (:func:`twolink_core.loop.kernel.stribeck_row`)."""
        from twolink_core.loop.kernel import stribeck_row
        return stribeck_row(self)

    def validate(self) -> None:
        for side in ('pos', 'neg'):
            fs, fc = getattr(self, 'fs_' + side), getattr(self, 'fc_' + side)
            if fs < fc:
                raise ParameterError(self._prefix + 'fs_' + side, fs,
                                     f'static friction must be >= Coulomb friction ({fc})')


@dataclass(frozen=True)
class PwmFrictionTable(Config):
    """Table 2 as identified by the paper: PWM counts against velocity in deg/s.

    The identification drives the motor with a slow sinusoidal PWM and plots PWM
    against the encoder velocity (section 4.1, Fig. 10-11), then fits eq. (42).
    ``fs``/``fc`` are PWM counts, ``fv`` is counts per deg/s and ``vs`` is deg/s.
    """

    fs_pos: float = spec(39.0, 'Static friction, v > 0 (Table 2)', lo=0.0, unit='counts')
    fc_pos: float = spec(24.61, 'Coulomb friction, v > 0 (Table 2)', lo=0.0, unit='counts')
    fv_pos: float = spec(1.0, 'Viscous slope, v > 0 (Table 2)', lo=0.0,
                         unit='counts/(deg/s)')
    vs_pos: float = spec(1.765, 'Stribeck velocity, v > 0 (Table 2)', lo=0.0, lo_open=True,
                         unit='deg/s')
    fs_neg: float = spec(38.0, 'Static friction, v < 0 (Table 2)', lo=0.0, unit='counts')
    fc_neg: float = spec(23.89, 'Coulomb friction, v < 0 (Table 2)', lo=0.0, unit='counts')
    fv_neg: float = spec(1.326, 'Viscous slope, v < 0 (Table 2)', lo=0.0,
                         unit='counts/(deg/s)')
    vs_neg: float = spec(1.82, 'Stribeck velocity, v < 0 (Table 2)', lo=0.0, lo_open=True,
                         unit='deg/s')

    def as_stribeck(self) -> StribeckParams:
        """The same numbers as a unit-agnostic :class:`StribeckParams`."""
        return StribeckParams(**dataclasses.asdict(self))

    def to_torque(self, motor: MotorParams, driver: DriverParams) -> StribeckParams:
        """Convert the PWM identification to joint friction torque in N·m and rad/s.

        In the quasi-steady identification the bridge voltage at velocity ``v`` balances
        friction and back-EMF: ``V(v) = (R / k_t) tau_f(v) + k_e v``. So the static,
        Coulomb and Stribeck terms scale by ``k_t / R`` volts-to-torque, velocities by
        deg->rad, and the viscous slope loses the back-EMF part ``k_e`` first:
        ``Fv_torque = (k_t / R) (Fv_volts - k_e)``.
        """
        v_per_count = driver.supply_voltage_v / driver.pwm_max_counts
        nm_per_count = v_per_count * motor.torque_per_volt
        out = {}
        for side in ('pos', 'neg'):
            fv_volts = getattr(self, 'fv_' + side) * v_per_count / RAD_PER_DEG
            fv_mech = motor.torque_per_volt * (fv_volts - motor.back_emf_v_s_rad)
            if fv_mech < 0.0:
                raise ParameterError('fv_' + side, getattr(self, 'fv_' + side),
                                     'viscous slope is below the motor back-EMF slope '
                                     f'({motor.back_emf_v_s_rad / v_per_count * RAD_PER_DEG:.4g}'
                                     ' counts/(deg/s)): no mechanical friction left')
            out['fs_' + side] = getattr(self, 'fs_' + side) * nm_per_count
            out['fc_' + side] = getattr(self, 'fc_' + side) * nm_per_count
            out['fv_' + side] = fv_mech
            out['vs_' + side] = getattr(self, 'vs_' + side) * RAD_PER_DEG
        return StribeckParams(**out)

    @classmethod
    def from_torque(cls, friction: StribeckParams, motor: MotorParams,
                    driver: DriverParams) -> PwmFrictionTable:
        """Inverse of :meth:`to_torque`: what a PWM-vs-velocity identification would see."""
        v_per_count = driver.supply_voltage_v / driver.pwm_max_counts
        nm_per_count = v_per_count * motor.torque_per_volt
        out = {}
        for side in ('pos', 'neg'):
            fv_volts = getattr(friction, 'fv_' + side) / motor.torque_per_volt \
                + motor.back_emf_v_s_rad
            out['fs_' + side] = getattr(friction, 'fs_' + side) / nm_per_count
            out['fc_' + side] = getattr(friction, 'fc_' + side) / nm_per_count
            out['fv_' + side] = fv_volts / v_per_count * RAD_PER_DEG
            out['vs_' + side] = getattr(friction, 'vs_' + side) / RAD_PER_DEG
        return cls(**out)


@dataclass(frozen=True)
class LuGreParams(Config):
    """LuGre bristle parameters; its steady state is the Stribeck curve of the joint."""

    sigma0_nm_rad: float = spec(2000.0, 'Bristle stiffness sigma0', lo=0.0, lo_open=True,
                                unit='N*m/rad')
    sigma1_nm_s_rad: float = spec(2.0, 'Bristle damping sigma1', lo=0.0, unit='N*m*s/rad')


@dataclass(frozen=True)
class FrictionParams(Config):
    """Gearbox friction at each joint, in N·m and rad/s, and the model the plant uses.

    By default both joints carry Table 2 converted with :meth:`PwmFrictionTable.to_torque`.
    """

    model: str = spec('stribeck', 'Plant friction model', choices=('stribeck', 'lugre',
                                                                   'none'))
    joint1: StribeckParams = spec(None, 'Joint 1 friction, N*m and rad/s')
    joint2: StribeckParams = spec(None, 'Joint 2 friction, N*m and rad/s')
    lugre: LuGreParams = spec(LuGreParams(), 'LuGre bristle parameters (model: lugre)')
    stick_velocity_rad_s: float = spec(1.0e-6, 'Below this speed a joint may stick',
                                       lo=0.0, lo_open=True, hi=1.0, unit='rad/s')

    def __post_init__(self) -> None:
        default = PwmFrictionTable().to_torque(MotorParams(), DriverParams())
        for name in ('joint1', 'joint2'):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        super().__post_init__()

    def joint(self, index: int) -> StribeckParams:
        """Friction of joint ``index`` (0 or 1)."""
        return (self.joint1, self.joint2)[index]


@dataclass(frozen=True)
class RobotParams(Config):
    """Everything physical about the arm: the plant, the bridge and the model core."""

    arm: ArmParams = spec(ArmParams(), 'Link geometry and masses')
    motor: MotorParams = spec(MotorParams(), 'Gearmotor (both joints)')
    driver: DriverParams = spec(DriverParams(), 'L298N bridge (both joints)')
    encoder: EncoderParams = spec(EncoderParams(), 'Quadrature encoder (both joints)')
    friction: FrictionParams = spec(FrictionParams(), 'Gearbox friction')
