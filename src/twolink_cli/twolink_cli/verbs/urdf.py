"""``twolink urdf``: the arm's URDF from the parameters the plant uses."""
from __future__ import annotations

import argparse
import os

from twolink_cli.common import CliError
from twolink_cli.verbs.up import check_params_file
from twolink_core.model.urdf import urdf_text
from twolink_core.parameter_file import build_scenario


def add_parsers(subparsers) -> None:
    p = subparsers.add_parser('urdf', help='write the arm\'s URDF (from the same robot '
                              'parameters as the plant)')
    p.add_argument('--params', metavar='FILE', help='parameter file (default: the defaults)')
    p.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE',
                   help='parameter override (repeatable)')
    p.add_argument('--out', metavar='FILE', help='write here (default: stdout)')
    p.set_defaults(func=run_urdf)


def run_urdf(args: argparse.Namespace) -> int:
    check_params_file(args.params)
    text = urdf_text(build_scenario(args.params, args.set).robot)   # validates first
    if args.out is None:
        print(text, end='')
        return 0
    folder = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(folder):
        raise CliError(f'--out: no such folder: {folder}')
    tmp = f'{args.out}.tmp'
    with open(tmp, 'w') as f:                       # nothing half-written
        f.write(text)
    os.replace(tmp, args.out)
    return 0
