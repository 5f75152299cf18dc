"""The device loop's configuration on the wire (controller.location device, no
I/O): the control law's CONFIG sections, their handshake
(:class:`DeviceLoopSetup`), and the ``controller/device_config`` and
``device/terms`` messages' data (also with the loop on the host: :func:`pack_applied`).
:class:`~twolink_core.device.link.DeviceLink` runs it.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from twolink_core.control.controller import model_row
from twolink_core.device import protocol as proto
from twolink_core.errors import InputError
from twolink_core.errors import ParameterError
from twolink_core.loop import kernel


@dataclass(frozen=True)
class DeviceTerms:
    """One TERMS: the device loop's command and its parts at one tick."""
    mcu_time_us: int                    #: as sent (u32)
    ref_time_us: int
    flags: proto.TermsFlags
    values: dict                        #: {name: (joint1, joint2)}, :data:`TERMS_PAIRS`


def law_sections(controller, robot) -> list[tuple[proto.Section, int, tuple]]:
    """The CONFIG sections of the control law (section, joint, values): the rows
    :class:`~twolink_core.control.controller.ArmController` computes with (the bridge adds
    :func:`encoder_section`)."""
    ctrl = kernel.control_row(controller, robot)
    model = model_row(controller, robot)
    gains = (kernel.gain_row(controller.joint1), kernel.gain_row(controller.joint2))
    curves = (controller.compensator.joint1.row, controller.compensator.joint2.row)
    return ([(proto.Section.CONTROL, 0, ctrl), (proto.Section.MODEL, 0, model)]
            + [(proto.Section.GAINS, j, gains[j]) for j in (0, 1)]
            + [(proto.Section.CURVE, j, curves[j]) for j in (0, 1)])


#: the message field :func:`unpack_law` names in its refusals
DEVICE_CONFIG_FIELD = 'controller/device_config.data'


def pack_law(sections, watchdog_ms: int) -> list[float]:
    """The ``controller/device_config`` message's data: the device watchdog [ms], then per
    section: section, joint, count of values, the values."""
    data = [float(watchdog_ms)]
    for sec, joint, values in sections:
        data += [float(int(sec)), float(joint), float(len(values)), *map(float, values)]
    return data


def unpack_law(data) -> tuple[list[tuple[proto.Section, int, tuple]], int]:
    """(sections, watchdog_ms) of :func:`pack_law`'s data; a malformed message is an
    :class:`~twolink_core.errors.InputError` naming what is wrong."""
    data = list(data)
    if not data or not (1.0 <= data[0] <= 65535.0):
        raise InputError(f'{DEVICE_CONFIG_FIELD}: the watchdog (ms) must come first, '
                         f'1 to 65535, got {data[:1]}')
    sections, k = [], 1
    while k < len(data):
        if k + 3 > len(data):
            raise InputError(f'{DEVICE_CONFIG_FIELD}: a section header cut short at {k}')
        sec, joint, n = (int(x) for x in data[k:k + 3])
        if sec not in proto.Section._value2member_map_ or joint not in (0, 1) or \
                not 0 < n <= proto.CONFIG_VALUES or k + 3 + n > len(data):
            raise InputError(f'{DEVICE_CONFIG_FIELD}: bad section header {data[k:k + 3]} '
                             f'at {k}')
        sections.append((proto.Section(sec), joint, tuple(data[k + 3:k + 3 + n])))
        k += 3 + n
    return sections, int(data[0])


def pack_terms(stamp_ns: int, terms: DeviceTerms, ref_stamp_ns: int) -> list[float]:
    """The ``device/terms`` message's data: the tick's graph stamp [ns], its flags, the
    reference point's graph stamp [ns] (-1: none), then the TERMS pairs (joint 1, 2) in
    :data:`~twolink_core.device.protocol.TERMS_PAIRS` order."""
    data = [float(stamp_ns), float(int(terms.flags)), float(ref_stamp_ns)]
    for name in proto.TERMS_PAIRS:
        data += list(terms.values[name])
    return data


def pack_applied(stamp_ns: int, volts: tuple) -> list[float]:
    """``device/terms`` data with the loop on the host: the voltage of the duty the device
    applied at the tick (its STATE's), the law's parts NaN (the host has them), no flags
    and no reference point."""
    data = [float(stamp_ns), 0.0, -1.0, float(volts[0]), float(volts[1])]
    return data + [math.nan] * (2 * (len(proto.TERMS_PAIRS) - 1))


def unpack_terms(data) -> tuple[int, proto.TermsFlags, int, dict]:
    """(stamp_ns, flags, ref_stamp_ns, {name: (joint1, joint2)}) of :func:`pack_terms`."""
    data = list(data)
    want = 3 + 2 * len(proto.TERMS_PAIRS)
    if len(data) != want:
        raise InputError(f'device/terms.data: {len(data)} values, expected {want}')
    values = {name: (data[3 + 2 * k], data[4 + 2 * k])
              for k, name in enumerate(proto.TERMS_PAIRS)}
    return int(data[0]), proto.TermsFlags(int(data[1])), int(data[2]), values


#: the trajectory's lead with controller.location device (unless trajectory.lead_s is
#: given): the device queues 256 points, 0.256 s at 1 kHz; 0.25 s rides out host stalls
#: up to 0.25 s without a hold
DEVICE_LEAD_S = 0.25

#: the reference points the device queues (TL_REF_CAPACITY); it interpolates between
#: them (tl_ref_between), so at a lower timing.trajectory_rate_hz they reach further ahead
DEVICE_REF_CAPACITY = 256
#: points the trajectory's lead may fill, the rest a margin for the one in force and the
#: message's way
DEVICE_REF_LEAD_MAX = DEVICE_REF_CAPACITY - 6


def check_device_lead(lead_s: float, trajectory_rate_hz: float) -> None:
    """Refuse a ``trajectory.lead_s`` whose points would not fit the device's queue at
    ``timing.trajectory_rate_hz`` (the points past it would be dropped: a hold)."""
    points = lead_s * trajectory_rate_hz
    if points > DEVICE_REF_LEAD_MAX + 1e-9:
        raise ParameterError('trajectory.lead_s', lead_s,
                             f'is {points:g} points at timing.trajectory_rate_hz '
                             f'{trajectory_rate_hz:g} Hz; the device queues '
                             f'{DEVICE_REF_LEAD_MAX} ahead (lower the lead, or the rate: '
                             'the device interpolates between its points)')

#: the longest velocity window the device keeps, in samples (TL_VELOCITY_WINDOW_MAX)
DEVICE_WINDOW_MAX = 64


def encoder_section(rad_per_count: float, home_counts, window_steps: int,
                    period_s: float) -> tuple[proto.Section, int, tuple]:
    """The ENCODER section: the scale and home counts (angles as
    :class:`~twolink_core.device.link.DeviceTimeline` makes them) and the velocity window of
    :class:`~twolink_core.model.encoder.Encoder`."""
    if window_steps > DEVICE_WINDOW_MAX:
        raise ParameterError('robot.encoder.velocity_window_s', window_steps * period_s,
                             f'the device keeps at most {DEVICE_WINDOW_MAX} samples '
                             f'({DEVICE_WINDOW_MAX * period_s:g} s) for controller.location '
                             'device')
    return (proto.Section.ENCODER, 0, (rad_per_count, float(home_counts[0]),
                                       float(home_counts[1]), float(window_steps), period_s))


def config_fields(section: proto.Section, joint: int, values) -> dict:
    """CONFIG's payload fields for one section (unused values 0)."""
    padded = tuple(float(v) for v in values) + (0.0,) * (proto.CONFIG_VALUES - len(values))
    return {'section': int(section), 'joint': joint,
            **{f'v{k + 1}': v for k, v in enumerate(padded)}}


class DeviceLoopSetup:
    """The device loop's configuration, as a handshake: every CONFIG section, each until
    its CONFIG_ACK (resent after :attr:`RESEND_S`), then LOCATION device; ready once that
    is acknowledged. A section or location the device refuses ends it in
    :attr:`refusal`, one line naming the section, the joint and the reason. While ready,
    :meth:`update` sends only the sections that changed (the device takes them at its
    next tick, integrals kept)."""

    RESEND_S = 0.1

    def __init__(self, sections, watchdog_ms: int) -> None:
        self.sections = {(int(sec), joint): tuple(values) for sec, joint, values in sections}
        self.watchdog_ms = watchdog_ms
        self.state = 'idle'                  # configuring, locating, ready, refused
        self.refusal = ''
        self._unacked: dict[tuple[int, int], float] = {}

    @property
    def ready(self) -> bool:
        return self.state == 'ready'

    def start(self, now_s: float) -> list[tuple[proto.MsgType, dict]]:
        """After a handshake: every section again (a device reset has lost them)."""
        self.state, self.refusal = 'configuring', ''
        self._unacked = dict.fromkeys(self.sections, now_s)
        return [(proto.MsgType.CONFIG, config_fields(sec, joint, values))
                for (sec, joint), values in self.sections.items()]

    def update(self, sections, now_s: float) -> list[tuple[proto.MsgType, dict]]:
        """New rows (a parameter change): CONFIG for each section that changed."""
        changed = {(int(sec), joint): tuple(values) for sec, joint, values in sections
                   if self.sections.get((int(sec), joint)) != tuple(values)}
        self.sections.update(changed)
        if self.state in ('idle', 'refused'):
            return []
        for key in changed:
            self._unacked[key] = now_s
        return [(proto.MsgType.CONFIG, config_fields(sec, joint, values))
                for (sec, joint), values in changed.items()]

    def poll(self, now_s: float) -> list[tuple[proto.MsgType, dict]]:
        """What to resend: unacknowledged sections (or the LOCATION) after RESEND_S."""
        out = []
        for key, sent in list(self._unacked.items()):
            if now_s - sent < self.RESEND_S:
                continue
            self._unacked[key] = now_s
            out.append(self._message(key))
        return out

    def _message(self, key) -> tuple[proto.MsgType, dict]:
        if key[0] == proto.Section.LOCATION:
            return proto.MsgType.LOCATION, {'location': int(proto.Location.DEVICE),
                                            'watchdog_ms': self.watchdog_ms}
        return proto.MsgType.CONFIG, config_fields(key[0], key[1], self.sections[key])

    def acknowledged(self, section: int, joint: int, result: int,
                     now_s: float) -> list[tuple[proto.MsgType, dict]]:
        """A CONFIG_ACK; returns what to send next (the LOCATION once all are in)."""
        key = (section, joint if section != proto.Section.LOCATION else
               int(proto.Location.DEVICE))
        if key not in self._unacked:
            return []                              # a repeated answer
        del self._unacked[key]
        if result != proto.ConfigResult.OK:
            name = proto.Section(section).name.lower() if section in \
                proto.Section._value2member_map_ else f'section {section}'
            why = proto.ConfigResult(result).name.lower() if result in \
                proto.ConfigResult._value2member_map_ else f'result {result}'
            self.state = 'refused'
            self.refusal = (f'the device refused CONFIG {name}'
                            + (f' joint {joint + 1}' if section in (proto.Section.GAINS,
                                                                    proto.Section.CURVE)
                               else '') + f': {why}')
            self._unacked.clear()
            return []
        if self.state == 'configuring' and not self._unacked:
            self.state = 'locating'
            key = (int(proto.Section.LOCATION), int(proto.Location.DEVICE))
            self._unacked[key] = now_s
            return [self._message(key)]
        if self.state == 'locating' and section == proto.Section.LOCATION:
            self.state = 'ready'
        return []
