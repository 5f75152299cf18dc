"""``twolink params``: print (or check) the default parameter file."""
from __future__ import annotations

import argparse

from twolink_core.parameter_file import default_parameter_file
from twolink_core.parameter_file import dump_parameter_file
from twolink_core.parameter_file import load_parameter_file
from twolink_core.parameter_file import load_scenario


def add_parsers(subparsers) -> None:
    p = subparsers.add_parser('params', help='print the default parameter file, or '
                              'validate one (--check FILE)')
    p.add_argument('--check', metavar='FILE', help='validate FILE the way the nodes will')
    p.set_defaults(func=run_params)


def run_params(args: argparse.Namespace) -> int:
    if args.check:
        load_scenario(load_parameter_file(args.check))
        print(f'{args.check}: valid')
        return 0
    print(dump_parameter_file(default_parameter_file()), end='')
    return 0
