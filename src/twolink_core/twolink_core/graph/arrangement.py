"""How the graph's nodes are spread over processes (ROS-free: the runner and the CLI).

An arrangement is a tuple of process groups, each a tuple of node names run in one
process under one executor. Written as text: groups separated by ``,``, nodes in a group
joined by ``+``; ``composed`` and ``isolated`` are shorthands::

    composed                                  every node in one process
    isolated                                  one process per node
    plant,driver_bridge+controller+trajectory_generator

A node the text does not name runs alone in its own process, so ``plant`` alone means
"the plant on its own, every other node in a process of its own".
"""
from __future__ import annotations

from collections.abc import Sequence

from twolink_core import interfaces
from twolink_core.errors import ParameterError

COMPOSED = 'composed'
ISOLATED = 'isolated'
#: The default per ``timing.mode``, chosen by ``benchmarks/graph_speed.py`` on a 2-core
#: machine. Lockstep: every node, the recorder included, in one process under one
#: executor (no process hand-offs; messages between them never leave the process, so
#: the recorder cannot fall behind them). Realtime: the plant stands for the hardware
#: and runs in its own process, as the device would, its timer undisturbed by the
#: control path's callbacks; the control path in a second; the recorder in a third, as
#: against a device (:data:`HARDWARE_DEFAULT`): composed with the control path it took
#: the process's one interpreter from it (measured with the recorder composed: the
#: process at 94 % of a core, 43 % of the 1 kHz samples unanswered, set points off by
#: up to 32 deg; with the recorder apart: 1.2 deg at worst).
DEFAULTS = {'lockstep': COMPOSED,
            'realtime': f'{interfaces.PLANT_NODE},{interfaces.RECORDER_NODE},'
                        f'{interfaces.BRIDGE_NODE}+{interfaces.CONTROLLER_NODE}+'
                        f'{interfaces.TRAJECTORY_NODE}'}

Arrangement = tuple[tuple[str, ...], ...]


def parse_arrangement(text: str, nodes: Sequence[str]) -> Arrangement:
    """Process groups for ``nodes`` (in their order) from an arrangement text.

    Names must be known nodes, each named once; named nodes that are not among ``nodes``
    (skipped by the caller) are left out; nodes not named get a process each.
    """
    text = (text or '').strip()
    wanted = list(nodes)
    unknown = [n for n in wanted if n not in interfaces.NODES]
    if unknown:
        raise ParameterError('nodes', unknown, 'unknown node')
    order = {n: i for i, n in enumerate(wanted)}

    def in_start_order(groups) -> Arrangement:
        return tuple(sorted(groups, key=lambda g: min(order[n] for n in g)))
    if text == ISOLATED:
        return tuple((n,) for n in wanted)
    if text == COMPOSED:
        return (tuple(wanted),) if wanted else ()
    if not text:
        raise ParameterError('arrangement', text, f'empty; give {COMPOSED}, {ISOLATED} or '
                             'groups like plant,driver_bridge+controller')
    groups: list[tuple[str, ...]] = []
    seen: set[str] = set()
    for part in text.split(','):
        names = tuple(n.strip() for n in part.split('+'))
        for name in names:
            if name not in interfaces.NODES:
                raise ParameterError('arrangement', text, f'unknown node {name!r} (known: '
                                     + ', '.join(interfaces.NODES) + ')')
            if name in seen:
                raise ParameterError('arrangement', text, f'{name!r} named twice')
            seen.add(name)
        kept = tuple(n for n in names if n in wanted)
        if kept:
            groups.append(kept)
    groups.extend((n,) for n in wanted if n not in seen)
    return in_start_order(groups)


#: against a device (no plant): the control path alone in its process, with the serial
#: I/O thread; the recorder beside it (in one process it took the GIL from the control
#: path long enough to trip the device's 50 ms watchdog)
HARDWARE_DEFAULT = (f'{interfaces.RECORDER_NODE},{interfaces.BRIDGE_NODE}+'
                    f'{interfaces.CONTROLLER_NODE}+{interfaces.TRAJECTORY_NODE}')


def default_arrangement(mode: str, hardware: bool = False) -> str:
    """The default arrangement text for a ``timing.mode`` (and a device instead of the
    plant)."""
    return HARDWARE_DEFAULT if hardware else DEFAULTS[mode]


def describe(arrangement: Arrangement) -> str:
    """The arrangement as text (round-trips through :func:`parse_arrangement`)."""
    return ','.join('+'.join(group) for group in arrangement)
