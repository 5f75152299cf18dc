"""``twolink tune``: PID gains from the compiled batch simulator, robust over uncertain
plants, verified through the node graph (:mod:`twolink_core.studies.tuning`)."""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from twolink_cli.common import CliError
from twolink_cli.common import finite_float
from twolink_core.errors import ParameterError

DEFAULT_OUT = os.path.join('results', 'tune')


def add_parsers(subparsers) -> None:
    t = subparsers.add_parser('tune', help='choose PID gains with the batch simulator over '
                              'Monte Carlo plants; parameter file, trade-off report, '
                              'graph check')
    t.add_argument('--params', metavar='FILE', help='parameter file (default: installed)')
    t.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE')
    t.add_argument('--plants', type=int, default=8, help='Monte Carlo plants (default 8)')
    t.add_argument('--mass-sd', type=finite_float, default=10.0, metavar='PCT')
    t.add_argument('--friction-sd', type=finite_float, default=20.0, metavar='PCT')
    t.add_argument('--candidates', type=int, default=24, help='per generation (default 24)')
    t.add_argument('--generations', type=int, default=8, help='(default 8)')
    t.add_argument('--duration', type=finite_float, default=4.0,
                   help='simulated seconds of each run (default 4)')
    t.add_argument('--max-overshoot', type=finite_float, default=2.0, metavar='DEG')
    t.add_argument('--max-saturation', type=finite_float, default=0.35, metavar='SHARE')
    t.add_argument('--setpoint-weight', type=finite_float, default=1.0)
    t.add_argument('--seed', type=int, default=1)
    t.add_argument('--threads', type=int, default=None)
    t.add_argument('--cluster', metavar='ADDRESS', default=None,
                   help='evaluate on a Dask cluster (as twolink simulate --cluster)')
    t.add_argument('--verify', type=int, default=1, metavar='N',
                   help='run the tuned and Table 3 gains through the node graph on the '
                   'first N plants and compare with the simulator (default 1; 0: skip)')
    t.add_argument('--domain-id', type=int, default=None)
    t.add_argument('--out', default=DEFAULT_OUT, help=f'results folder ({DEFAULT_OUT})')
    t.add_argument('--quiet', action='store_true')
    t.set_defaults(func=run_tune)


def verify(result, data: dict, config, count: int, domain_id, out: str) -> list:
    """Tuned and Table 3 gains through the lockstep graph on the first ``count`` plants,
    beside the simulator's figures for the same runs (equal in lockstep: the graph is the
    simulator bit for bit)."""
    from twolink_core.studies import tuning
    from twolink_runner.verify import graph_metrics
    from twolink_runner.verify import graph_run_file
    rows = []
    evaluated = {'tuned': result.best, 'Table 3': result.table3}
    for p, plant in enumerate(result.plants[:count]):
        for label, ev in evaluated.items():
            gains = {f'joint{j + 1}': dict(zip(tuning.GAIN_NAMES, map(float, ev.gains[j])))
                     for j in (0, 1)}
            sim = tuning.evaluate([ev.gains], [plant], config, 0)[0]
            for kind in tuning.KINDS:
                got = graph_metrics(graph_run_file(data, plant, gains, kind), config.duration_s,
                                    domain_id, os.path.join(out, 'graph_logs'))
                if kind == 'sinusoid':
                    rows.append({'gains': label, 'plant': p, 'kind': kind,
                                 'figure': 'tracking RMSE [deg]', 'graph': got['rmse_deg'],
                                 'simulator': sim.tracking_rmse_deg})
                else:
                    rows.append({'gains': label, 'plant': p, 'kind': kind,
                                 'figure': 'set-point error [deg]',
                                 'graph': got['final_error_deg'],
                                 'simulator': sim.setpoint_error_deg})
                rows[-1]['difference'] = float(np.max(np.abs(
                    np.asarray(rows[-1]['graph']) - np.asarray(rows[-1]['simulator']))))
                sys.stderr.write(f'twolink tune: graph, {label}, plant {p}, {kind}: '
                                 f'{np.round(rows[-1]["graph"], 4).tolist()} (simulator '
                                 f'{np.round(rows[-1]["simulator"], 4).tolist()}, '
                                 f'difference {rows[-1]["difference"]:.1e} deg)\n')
    return rows


def run_tune(args: argparse.Namespace) -> int:
    from twolink_cli.verbs.simulate import build_scenario
    from twolink_core.parameter_file import dump_parameter_file
    from twolink_core.parameter_file import load_parameter_file
    from twolink_core.parameter_file import node_key
    from twolink_core.parameter_file import with_overrides
    from twolink_core.studies import tuning
    for name in ('plants', 'candidates', 'generations'):
        if getattr(args, name) < 1:
            raise CliError(f'--{name} must be >= 1, got {getattr(args, name)}')
    if args.verify < 0:
        raise CliError(f'--verify must be >= 0, got {args.verify}')
    try:
        config = tuning.TuneConfig(plants=args.plants, mass_sd_pct=args.mass_sd,
                                   friction_sd_pct=args.friction_sd, seed=args.seed,
                                   candidates=args.candidates, generations=args.generations,
                                   duration_s=args.duration,
                                   max_overshoot_deg=args.max_overshoot,
                                   max_saturation=args.max_saturation,
                                   setpoint_weight=args.setpoint_weight)
    except ParameterError as err:
        raise CliError(str(err)) from None
    base = build_scenario(args.params, args.set, args.duration)
    data = with_overrides(load_parameter_file(args.params) if args.params else None, args.set)
    runner = None
    if args.cluster is not None:
        from twolink_core.studies.cluster import DaskChunks
        try:
            runner = DaskChunks(args.cluster)
        except ParameterError as err:
            raise CliError(str(err)) from None

    def progress(generation, best, elapsed):
        if not args.quiet:
            sys.stderr.write(f'twolink tune: generation {generation + 1}/{config.generations}'
                             f', best score {best.score:.3f} deg '
                             f'({"feasible" if best.feasible else "over a limit"}), '
                             f'{elapsed:.1f} s\n')
    try:
        result = tuning.tune(base, config, progress, runner=runner, threads=args.threads)
    except ParameterError as err:
        raise CliError(str(err)) from None
    finally:
        if runner is not None:
            runner.close()
    if not result.best.feasible:
        raise CliError(f'no candidate met the limits (overshoot <= {args.max_overshoot:g} '
                       f'deg, saturation <= {args.max_saturation:g}); the least over: '
                       f'{result.best.violation:.3g}. Loosen them or search longer; no '
                       'parameter file written')
    section = dict(data.get(node_key('controller'), {}).get('ros__parameters', {}))
    section['controller'] = {**section.get('controller', {}), **result.gains()}
    data[node_key('controller')] = {'ros__parameters': section}
    rows = verify(result, data, config, args.verify, args.domain_id, args.out) \
        if args.verify else []
    from twolink_analysis.tune_report import write_tune
    settings = {'params': args.params, 'set': args.set, **config.to_dict()}
    files = write_tune(result, args.out, dump_parameter_file(data), settings, rows)
    b, t3 = result.best, result.table3
    print(f'{len(result.evaluations)} candidates x {len(result.plants)} plants in '
          f'{result.wall_s:.1f} s ({result.evaluations_per_s:.1f} candidates/s, '
          f'{result.simulated_arm_s / result.wall_s:,.0f} arm-s/s)')
    for label, e in (('Table 3', t3), ('tuned', b)):
        print(f'  {label:8s} tracking RMSE {np.round(e.tracking_rmse_deg, 3).tolist()} deg, '
              f'set point {np.round(e.setpoint_error_deg, 3).tolist()} deg, overshoot '
              f'{np.round(e.overshoot_deg, 2).tolist()} deg, score {e.score:.3f}')
    print(f'parameter file: {files["params"]} (twolink up --params {files["params"]}); '
          f'report: {files["report"]}')
    return 0
