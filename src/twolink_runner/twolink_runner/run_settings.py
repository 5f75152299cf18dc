"""What a run is set to, read from its parameter file and overrides before any node starts
(the runner decides the mode, the device loop's lead and the plant's rate from them)."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from twolink_core import interfaces
from twolink_core.errors import ParameterError
from twolink_core.parameter_file import load_parameter_file
from twolink_core.parameter_file import node_parameters
from twolink_core.timing.rates import LoopTiming


def run_parameter(params_file: str | None, overrides: Sequence[str], name: str,
                  default: Any, node: str = interfaces.PLANT_NODE) -> str:
    """A parameter of a run's ``node`` (the plant by default), as text: the last override,
    else the file's, else ``default``."""
    for item in reversed(list(overrides)):
        given, sep, value = str(item).partition(':=')
        if sep and given == name:
            return value.strip()
    if params_file:
        data = load_parameter_file(params_file)
        return str(node_parameters(data, node).get(name, default))
    return str(default)


def device_loop_overrides(params_file: str | None, overrides: Sequence[str],
                          hardware: str | None) -> list[str]:
    """With ``controller.location`` device: the trajectory's lead (default
    :data:`~twolink_core.device.loop_setup.DEVICE_LEAD_S` unless given), refused when its
    points overfill the device's queue; without hardware that location is refused
    (nothing would run the law)."""
    from twolink_core.device.loop_setup import DEVICE_LEAD_S
    from twolink_core.device.loop_setup import check_device_lead
    location = run_parameter(params_file, overrides, 'controller.location', 'host',
                               interfaces.CONTROLLER_NODE)
    if location != 'device':
        return []
    if hardware is None:
        raise ParameterError('controller.location', location,
                             'needs a device (--hardware): the simulated plant has none '
                             'to run the law')
    lead = run_parameter(params_file, overrides, 'trajectory.lead_s', '',
                           interfaces.TRAJECTORY_NODE)
    rate = run_parameter(params_file, overrides, 'timing.trajectory_rate_hz',
                         LoopTiming().trajectory_rate_hz, interfaces.TRAJECTORY_NODE)
    # 0 (the file's default) leaves the device no points ahead: it means the default here
    given = float(lead or 0.0) > 0.0
    check_device_lead(float(lead) if given else DEVICE_LEAD_S, float(rate))
    return [] if given else [f'trajectory.lead_s:={DEVICE_LEAD_S}']


def loop_mode(params_file: str | None, overrides: Sequence[str]) -> str:
    """``timing.mode`` of a run: the last override, else the file's, else the default."""
    return run_parameter(params_file, overrides, 'timing.mode', LoopTiming().mode)
