"""``twolink dynamics`` and ``twolink inverse-dynamics``: joint torques of the model."""
from __future__ import annotations

import argparse
import os

import numpy as np

from twolink_cli.common import add_angle_unit
from twolink_cli.common import emit
from twolink_cli.common import finite_float
from twolink_cli.common import to_rad
from twolink_core.control.torque_profile import torque_profile
from twolink_core.control.trajectory import MOVE_DURATION_S
from twolink_core.control.trajectory import PAPER_MOVES_DEG
from twolink_core.control.trajectory import paper_move
from twolink_core.model import dynamics as dyn
from twolink_core.model.params import RobotParams


def add_parsers(subparsers) -> None:
    d = subparsers.add_parser('dynamics', help='torques at one state, Lagrange and '
                              'Newton-Euler, with M(q) and G(q)')
    d.add_argument('--q', nargs=2, type=finite_float, required=True, metavar=('Q1', 'Q2'))
    d.add_argument('--qd', nargs=2, type=finite_float, default=[0.0, 0.0],
                   metavar=('QD1', 'QD2'))
    d.add_argument('--qdd', nargs=2, type=finite_float, default=[0.0, 0.0],
                   metavar=('QDD1', 'QDD2'))
    _add_model_options(d)
    add_angle_unit(d)
    d.set_defaults(func=run_dynamics)
    i = subparsers.add_parser('inverse-dynamics', help='torque profile of a Fig. 6-8 move')
    i.add_argument('move', choices=sorted(PAPER_MOVES_DEG))
    i.add_argument('--duration', type=finite_float, default=MOVE_DURATION_S,
                   help=f'quintic duration [s] (default {MOVE_DURATION_S})')
    i.add_argument('--out', default='results', help='folder for the plot (default results)')
    i.add_argument('--no-plot', action='store_true')
    _add_model_options(i)
    i.add_argument('--json', action='store_true', help='machine-readable output')
    i.set_defaults(func=run_inverse_dynamics)


def _add_model_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--rotor', action='store_true',
                        help='include the reflected rotor inertia N^2 J (the paper omits it)')


def _model(args: argparse.Namespace) -> tuple[dyn.ArmModel, RobotParams]:
    robot = RobotParams()
    return dyn.ArmModel.from_params(robot.arm, robot.motor if args.rotor else None), robot


def run_dynamics(args: argparse.Namespace) -> int:
    model, _ = _model(args)
    q = np.array(to_rad(args.q, args.rad))
    qd = np.array(to_rad(args.qd, args.rad))
    qdd = np.array(to_rad(args.qdd, args.rad))
    lagrange = dyn.inverse_dynamics(model, q, qd, qdd)
    newton = dyn.newton_euler(model, q, qd, qdd)
    m = dyn.mass_matrix(model, q)
    g = dyn.gravity(model, q)
    h = dyn.coriolis(model, q, qd)
    payload = {'tau_lagrange_nm': lagrange, 'tau_newton_euler_nm': newton,
               'mass_matrix_kg_m2': m, 'gravity_nm': g, 'coriolis_nm': h,
               'max_abs_difference_nm': float(np.max(np.abs(lagrange - newton))),
               'rotor_inertia_included': bool(args.rotor)}
    text = '\n'.join([
        f'tau (Lagrange)     = [{lagrange[0]: .6f}, {lagrange[1]: .6f}] N*m',
        f'tau (Newton-Euler) = [{newton[0]: .6f}, {newton[1]: .6f}] N*m',
        f'|difference|       = {payload["max_abs_difference_nm"]:.3e} N*m',
        f'M(q) = [[{m[0, 0]:.6e}, {m[0, 1]:.6e}], [{m[1, 0]:.6e}, {m[1, 1]:.6e}]] kg*m^2',
        f'G(q) = [{g[0]: .6f}, {g[1]: .6f}] N*m',
        f'h(q, qd) = [{h[0]: .6f}, {h[1]: .6f}] N*m'])
    emit(payload, args.json, text)
    return 0


def run_inverse_dynamics(args: argparse.Namespace) -> int:
    model, robot = _model(args)
    if args.duration <= 0:
        from twolink_cli.common import CliError
        raise CliError(f'--duration must be positive, got {args.duration}')
    profile = torque_profile(paper_move(args.move, args.duration), model,
                             robot.motor.stall_torque_nm)
    plot_path = None
    if not args.no_plot:
        from twolink_cli import plots
        os.makedirs(args.out, exist_ok=True)
        plot_path = os.path.join(args.out, f'inverse_dynamics_{args.move}.png')
        plots.torque_profile(profile, args.move, plot_path)
    payload = {'move': args.move, 'move_deg': PAPER_MOVES_DEG[args.move],
               'duration_s': args.duration, 'rotor_inertia_included': bool(args.rotor),
               'initial_torque_nm': profile.initial_torque,
               'peak_abs_torque_nm': profile.peak_abs_torque, 'peak_time_s': profile.peak_time,
               'motor_limit_nm': profile.motor_limit_nm,
               'exceeds_limit': profile.exceeds_limit,
               'lagrange_newton_euler_max_gap_nm': profile.formulation_gap, 'plot': plot_path}
    a1, b1, a2, b2 = PAPER_MOVES_DEG[args.move]
    lines = [f'move {args.move}: q1 {a1:g}->{b1:g} deg, q2 {a2:g}->{b2:g} deg, quintic over '
             f'{args.duration:g} s' + (' (with rotor inertia)' if args.rotor else '')]
    for j in (0, 1):
        flag = 'EXCEEDS' if profile.exceeds_limit[j] else 'within'
        lines.append(f'joint {j + 1}: initial {profile.initial_torque[j]: .3f} N*m, peak |tau| '
                     f'{profile.peak_abs_torque[j]:.3f} N*m at {profile.peak_time[j]:.3f} s, '
                     f'{flag} the {profile.motor_limit_nm:g} N*m motor')
    lines.append(f'Lagrange vs Newton-Euler: max gap {profile.formulation_gap:.2e} N*m')
    if plot_path:
        lines.append(f'plot: {plot_path}')
    emit(payload, args.json, '\n'.join(lines))
    return 0
