"""``twolink fk`` and ``twolink ik``: forward and inverse kinematics (eq. 1-7)."""
from __future__ import annotations

import argparse

from twolink_cli.common import add_angle_unit
from twolink_cli.common import emit
from twolink_cli.common import finite_float
from twolink_cli.common import from_rad
from twolink_cli.common import to_rad
from twolink_core.model import kinematics
from twolink_core.model.params import ArmParams


def add_parsers(subparsers) -> None:
    fk = subparsers.add_parser('fk', help='tip position from joint angles (eq. 1-2)')
    fk.add_argument('q1', type=finite_float)
    fk.add_argument('q2', type=finite_float)
    add_angle_unit(fk)
    fk.set_defaults(func=run_fk)
    ik = subparsers.add_parser('ik', help='joint angles for a tip position (eq. 3-7)')
    ik.add_argument('x', type=finite_float, help='tip x [m]')
    ik.add_argument('y', type=finite_float, help='tip y [m], up')
    ik.add_argument('--elbow', choices=('up', 'down'), default='up')
    add_angle_unit(ik)
    ik.set_defaults(func=run_ik)


def run_fk(args: argparse.Namespace) -> int:
    arm = ArmParams()
    q1, q2 = to_rad([args.q1, args.q2], args.rad)
    x, y = kinematics.forward(q1, q2, arm.link1_length_m, arm.link2_length_m)
    unit = 'rad' if args.rad else 'deg'
    emit({'q': [args.q1, args.q2], 'angle_unit': unit, 'x_m': float(x), 'y_m': float(y)},
         args.json, f'x = {float(x):.6f} m, y = {float(y):.6f} m')
    return 0


def run_ik(args: argparse.Namespace) -> int:
    arm = ArmParams()
    q = kinematics.inverse(args.x, args.y, arm.link1_length_m, arm.link2_length_m, args.elbow)
    q1, q2 = from_rad(q, args.rad)
    unit = 'rad' if args.rad else 'deg'
    emit({'x_m': args.x, 'y_m': args.y, 'elbow': args.elbow, 'angle_unit': unit,
          'q': [q1, q2]}, args.json,
         f'q1 = {q1:.6f} {unit}, q2 = {q2:.6f} {unit} (elbow {args.elbow})')
    return 0
