"""``twolink mcu-sim``: the virtual microcontroller (:mod:`twolink_hardware.mcu_sim`)."""
from __future__ import annotations

from twolink_cli.common import CliError


def add_parsers(subparsers) -> None:
    from twolink_hardware import mcu_sim
    parser = subparsers.add_parser('mcu-sim', help='a pseudo-terminal that behaves like the '
                                   'arm\'s microcontroller (prints its device path first)')
    mcu_sim.add_arguments(parser)
    parser.set_defaults(func=run_mcu_sim)


def run_mcu_sim(args) -> int:
    from twolink_hardware import mcu_sim
    try:
        return mcu_sim.run(args)
    except ValueError as err:
        raise CliError(str(err)) from None
