"""Aligned signals of a run and the metrics the paper's readers expect (pure numpy).

:func:`align` puts every topic on the plant's time axis (joint_states stamps): stamped
topics by stamp, headerless ones (PWM, voltage, controller terms) by the recorder's log
time, both as a zero-order hold, except the reference between two of its points, which
follows the quintic through both (:func:`_reference_on`). :func:`compute_metrics` derives
per-joint figures.
"""
from __future__ import annotations

from dataclasses import asdict
from dataclasses import dataclass
from dataclasses import field

import numpy as np
from numpy.typing import NDArray

from twolink_analysis.bagread import BagData
from twolink_analysis.bagread import TopicData
from twolink_bag.bagio import BagError
from twolink_core import interfaces
from twolink_core.control.point_trajectory import segment_at
from twolink_core.model.params import RobotParams
from twolink_core.sim.metrics import series_figures


@dataclass
class Signals:
    """Every signal of a run on one time axis (rows: plant steps; columns: joints)."""

    time: NDArray
    position: NDArray
    velocity: NDArray
    effort: NDArray
    reference_position: NDArray | None = None
    reference_velocity: NDArray | None = None
    encoder_position: NDArray | None = None
    encoder_velocity: NDArray | None = None
    pwm: NDArray | None = None
    voltage: NDArray | None = None
    terms: dict[str, NDArray] = field(default_factory=dict)
    #: every PWM command as sent (one row per control sample, not held on the time axis)
    pwm_commands: NDArray | None = None

    def columns(self) -> dict[str, NDArray]:
        """Flat name -> 1-D column mapping (for the CSV)."""
        out = {'time_s': self.time}
        for name in ('position', 'velocity', 'effort', 'reference_position',
                     'reference_velocity', 'encoder_position', 'encoder_velocity', 'pwm',
                     'voltage'):
            value = getattr(self, name)
            if value is not None:
                for j, joint in enumerate(interfaces.JOINT_NAMES):
                    out[f'{name}_{joint}'] = value[:, j]
        for term, value in self.terms.items():
            for j, joint in enumerate(interfaces.JOINT_NAMES):
                out[f'term_{term}_{joint}'] = value[:, j]
        return out


def _hold(src_t: NDArray, values: NDArray, t: NDArray) -> NDArray:
    """Zero-order hold of ``values`` sampled at ``src_t`` onto ``t`` (NaN before)."""
    order = np.argsort(src_t, kind='stable')
    src_t, values = src_t[order], values[order]
    idx = np.searchsorted(src_t, t, side='right') - 1
    out = values[np.clip(idx, 0, None)].astype(float)
    out[idx < 0] = np.nan
    return out


def _reference_on(ref: TopicData, t: NDArray) -> tuple[NDArray, NDArray]:
    """The reference's position and velocity at the stamps ``t``: at a point its own
    values; between two points the quintic through both (their positions, velocities
    and accelerations, the reference's ``effort``: joint_trajectory's segment, which the
    device interpolates sparse points with), so a reference sparser than the plant (e.g.
    100 Hz) reads as the trajectory, not as a staircase; held where it carries no
    velocity or acceleration, and after its last point. With a point at every stamp (the
    default) each value is the point's own."""
    order = np.argsort(ref.stamp, kind='stable')
    src_t = ref.stamp[order]
    pos = _joint_columns(ref, 'position')[order]
    vel = _joint_columns(ref, 'velocity')[order]
    acc = _joint_columns(ref, 'effort')[order]
    held_pos, held_vel = _hold(src_t, pos, t), _hold(src_t, vel, t)
    idx = np.searchsorted(src_t, t, side='right') - 1
    k = np.clip(idx, 0, len(src_t) - 2) if len(src_t) > 1 else np.zeros_like(idx)
    nxt = np.minimum(k + 1, len(src_t) - 1)
    span = (src_t[nxt] - src_t[k]) * 1e-9
    tau = (t - src_t[k]) * 1e-9
    between = (idx >= 0) & (idx + 1 < len(src_t)) & (span > 0.0) & (tau > 0.0)
    ends = np.column_stack([pos[k], vel[k], acc[k], pos[nxt], vel[nxt], acc[nxt]])
    between &= np.all(np.isfinite(ends), axis=1)
    if not between.any():
        return held_pos, held_vel
    out_pos, out_vel = held_pos.copy(), held_vel.copy()
    w = np.flatnonzero(between)
    for j in (0, 1):
        q, v, _ = segment_at(tau[w], span[w], (pos[k[w], j], vel[k[w], j], acc[k[w], j]),
                             (pos[nxt[w], j], vel[nxt[w], j], acc[nxt[w], j]), 'quintic')
        out_pos[w, j], out_vel[w, j] = q, v
    return out_pos, out_vel


def _joint_columns(topic: TopicData, field_name: str) -> NDArray:
    values = topic.fields.get(field_name)
    if values is None or values.shape[1] == 0:
        return np.full((len(topic), 2), np.nan)
    names = list(topic.joint_names)
    if sorted(names) != sorted(interfaces.JOINT_NAMES):
        raise BagError(f'{topic.name}: joints {names}, expected {list(interfaces.JOINT_NAMES)}')
    return values[:, [names.index(j) for j in interfaces.JOINT_NAMES]]


def align(bag: BagData) -> Signals:
    """Put the bag's topics on the joint_states time axis."""
    states = bag.find(interfaces.JOINT_STATES)
    if states is None or states.msgtype != 'sensor_msgs/msg/JointState' or not len(states):
        raise BagError(f'{bag.path}: no {interfaces.JOINT_STATES} topic '
                       '(sensor_msgs/msg/JointState) with messages: not a twolink run')
    order = np.argsort(states.stamp, kind='stable')
    t_ns = states.stamp[order]
    keep = np.concatenate([[True], np.diff(t_ns) > 0])      # drop duplicate stamps
    t_ns = t_ns[keep]
    sel = order[keep]
    sig = Signals(time=t_ns / 1e9, position=_joint_columns(states, 'position')[sel],
                  velocity=_joint_columns(states, 'velocity')[sel],
                  effort=_joint_columns(states, 'effort')[sel])
    ref = bag.find(interfaces.REFERENCE)
    if ref is not None and len(ref):
        sig.reference_position, sig.reference_velocity = _reference_on(ref, t_ns)
    enc = bag.find(interfaces.ENCODER_STATES)
    if enc is not None and len(enc):
        sig.encoder_position = _hold(enc.stamp, _joint_columns(enc, 'position'), t_ns)
        sig.encoder_velocity = _hold(enc.stamp, _joint_columns(enc, 'velocity'), t_ns)
    for attr, topics in (('pwm', interfaces.PWM), ('voltage', interfaces.VOLTAGE)):
        found = [bag.find(t) for t in topics]
        if all(f is not None and len(f) for f in found):
            setattr(sig, attr, np.stack([_hold(f.log_time, f.fields['data'], t_ns)
                                         for f in found], axis=1))
            if attr == 'pwm':
                n = min(len(f) for f in found)
                sig.pwm_commands = np.stack([f.fields['data'][:n] for f in found], axis=1)
    terms = bag.find(interfaces.CONTROLLER_TERMS)
    if terms is not None and len(terms):
        data = terms.fields['data']
        rows = interfaces.CONTROLLER_TERM_NAMES
        if data.shape[1] == 2 * len(rows):
            cube = data.reshape(len(data), len(rows), 2)
            for r, name in enumerate(rows):
                sig.terms[name] = _hold(terms.log_time, cube[:, r, :], t_ns)
    return sig


@dataclass
class JointMetrics:
    """Figures of one joint over a run (degrees, seconds, joules)."""

    kind: str
    steady_state_error_deg: float | None = None
    overshoot_percent: float | None = None
    rise_time_s: float | None = None
    settling_time_s: float | None = None
    rmse_deg: float | None = None
    max_error_deg: float | None = None
    pwm_saturated_share: float | None = None
    friction_share: float | None = None
    feedforward_share: float | None = None
    electrical_energy_j: float | None = None
    mechanical_work_j: float | None = None


def _f(value) -> float | None:
    return None if value is None or not np.isfinite(value) else float(value)


def step_metrics(t: NDArray, q: NDArray, q0: float, target: float,
                 band_fraction: float = 0.02) -> dict:
    """Steady-state error (mean of the last 10 %), overshoot, 10-90 % rise, settling."""
    span = target - q0
    tail = q[int(0.9 * len(q)):]
    sse = abs(target - float(np.mean(tail)))
    out = {'steady_state_error_deg': np.degrees(sse)}
    if abs(span) < 1e-9:
        return out
    frac = (q - q0) / span
    out['overshoot_percent'] = max(0.0, float(np.max(frac)) - 1.0) * 100.0
    hit10, hit90 = np.nonzero(frac >= 0.1)[0], np.nonzero(frac >= 0.9)[0]
    if len(hit10) and len(hit90):
        out['rise_time_s'] = float(t[hit90[0]] - t[hit10[0]])
    outside = np.nonzero(np.abs(q - target) > band_fraction * abs(span))[0]
    if len(outside) == 0:
        out['settling_time_s'] = 0.0
    elif outside[-1] < len(q) - 1:
        out['settling_time_s'] = float(t[outside[-1] + 1] - t[0])
    return out


def compute_metrics(sig: Signals, robot: RobotParams | None = None) -> dict[str, JointMetrics]:
    """Per-joint metrics; the kind (step or tracking) is read off the reference."""
    robot = robot or RobotParams()
    out = {}
    dt = np.diff(sig.time, prepend=sig.time[0])
    # rmse, maximum error and PWM saturation: the definitions the batch and the studies
    # use (twolink_core.sim.metrics), the limit from the bridge's parameters
    reference = sig.reference_position if sig.reference_position is not None else \
        np.full_like(sig.position, np.nan)
    commands = sig.pwm_commands if sig.pwm_commands is not None else np.zeros((0, 2))
    figures = series_figures(reference, sig.position, commands,
                             robot.driver.pwm_max_counts, 0)
    for j, joint in enumerate(interfaces.JOINT_NAMES):
        m = JointMetrics(kind='none')
        if sig.reference_position is not None:
            ref = sig.reference_position[:, j]
            valid = np.isfinite(ref)
            levels = np.unique(np.round(ref[valid], 9))
            if len(levels) <= 2:
                m.kind = 'step'
                start = np.nonzero(valid)[0][0]
                jumps = np.nonzero(np.abs(np.diff(ref[valid])) > 0)[0]
                k0 = start + (jumps[0] + 1 if len(jumps) else 0)
                for key, value in step_metrics(sig.time[k0:] - sig.time[k0],
                                               sig.position[k0:, j], sig.position[k0, j],
                                               float(ref[-1])).items():
                    setattr(m, key, _f(value))
            else:
                m.kind = 'tracking'
            m.rmse_deg = _f(np.degrees(figures['rmse'][j]))
            m.max_error_deg = _f(np.degrees(figures['max_error'][j]))
        if sig.pwm_commands is not None and len(sig.pwm_commands):
            m.pwm_saturated_share = _f(figures['saturation_fraction'][j])
        if sig.terms:
            parts = [np.abs(sig.terms[k][:, j]) for k in ('p', 'i', 'd', 'friction',
                                                          'feedforward') if k in sig.terms]
            total = np.nansum(np.sum(parts, axis=0))
            if total > 0:
                m.friction_share = _f(np.nansum(np.abs(sig.terms['friction'][:, j])) / total)
                m.feedforward_share = _f(np.nansum(np.abs(sig.terms['feedforward'][:, j]))
                                         / total)
        if sig.voltage is not None:
            mot = robot.motor
            volts = np.nan_to_num(sig.voltage[:, j])
            current = (volts - mot.back_emf_v_s_rad * sig.velocity[:, j]) / mot.resistance_ohm
            m.electrical_energy_j = _f(np.sum(np.abs(volts * current) * dt))
        m.mechanical_work_j = _f(np.nansum(np.abs(sig.effort[:, j] * sig.velocity[:, j]) * dt))
        out[joint] = m
    return out


def metrics_dict(metrics: dict[str, JointMetrics]) -> dict:
    """JSON-ready form."""
    return {joint: asdict(m) for joint, m in metrics.items()}
