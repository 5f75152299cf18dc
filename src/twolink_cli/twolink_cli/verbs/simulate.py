"""``twolink simulate``: the offline batch simulator (no ROS), for sweeps and Monte Carlo.

The scenario is read from the same parameter file and ``--set NAME:=VALUE`` overrides the
graph takes, so a simulation and a graph run of the same settings are the same run (the
graph tests hold them equal bit for bit).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from twolink_cli.common import CliError
from twolink_cli.common import finite_float
from twolink_core.errors import ParameterError

DEFAULT_OUT = os.path.join('results', 'simulate')


def add_parsers(subparsers) -> None:
    s = subparsers.add_parser(
        'simulate', help='offline batch simulator: one arm, gain sweeps, plant/model '
        'mismatch and Monte Carlo, compiled and on every core')
    s.add_argument('--params', metavar='FILE', help='parameter file (default: the '
                   'installed defaults, as the graph)')
    s.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE',
                   help='parameter override, as for the graph (repeatable)')
    s.add_argument('--duration', type=finite_float, default=3.0,
                   help='simulated seconds per arm (default 3)')
    s.add_argument('--sweep', action='append', default=[], metavar='NAME=START:STOP:N',
                   help='study axis (repeatable; several are crossed into a grid). NAME: a '
                   'scenario parameter (controller.joint1.p), true.<robot parameter> '
                   '(plant only), plant_friction_error_pct or plant_mass_error_pct. '
                   'Values: START:STOP:N or V1,V2,...')
    s.add_argument('--monte-carlo', type=int, default=0, metavar='N',
                   help='N uncertain plants at every grid point (controller keeps the base '
                   'model)')
    s.add_argument('--mass-sd', type=finite_float, default=10.0, metavar='PCT',
                   help='Monte Carlo: relative SD of the masses (default 10 %%)')
    s.add_argument('--friction-sd', type=finite_float, default=20.0, metavar='PCT',
                   help='Monte Carlo: relative SD of each joint\'s friction (default 20 %%)')
    s.add_argument('--seed', type=int, default=1, help='Monte Carlo seed (default 1)')
    s.add_argument('--threads', type=int, default=None,
                   help='worker threads (default: every core)')
    s.add_argument('--cluster', metavar='ADDRESS', default=None,
                   help='run the chunks on a Dask cluster: a scheduler tcp://HOST:PORT, or '
                   'local:N for N worker processes here (same rows as a local run)')
    s.add_argument('--chunk-arms', type=int, default=None, metavar='N',
                   help='arms per chunk (a task on a cluster; default: about 1/20 of the '
                   'study, at most 1024)')
    s.add_argument('--record-period', type=finite_float, default=0.01, metavar='S',
                   help='sample period of the recorded signals (default 0.01 s)')
    s.add_argument('--out', default=DEFAULT_OUT, help=f'results folder (default {DEFAULT_OUT})')
    s.add_argument('--no-plots', action='store_true', help='table and summary only')
    s.add_argument('--list-parameters', action='store_true',
                   help='print every sweepable name with its value, and exit')
    s.add_argument('--quiet', action='store_true', help='no progress lines')
    s.add_argument('--json', action='store_true', help='print the summary as JSON')
    s.set_defaults(func=run_simulate)


def build_scenario(params: str | None, overrides: list[str], duration_s: float):
    """The scenario the graph would run with this file and these overrides; a bad file or
    override is a one-line :class:`CliError`."""
    from twolink_core.parameter_file import build_scenario as build
    try:
        return build(params, overrides, duration_s)
    except ParameterError as err:
        raise CliError(str(err)) from None


def _progress_printer(quiet: bool):
    last = [0.0]

    def show(p) -> None:
        now = time.monotonic()
        if quiet or (now - last[0] < 0.5 and p.done < p.total):
            return
        last[0] = now
        eta = (p.total - p.done) / (p.done / p.elapsed_s) if p.done and p.elapsed_s else 0.0
        sys.stderr.write(f'twolink simulate: {p.done}/{p.total} arms '
                         f'({100.0 * p.done / p.total:.0f} %), '
                         f'{p.arm_seconds_per_s:,.0f} arm-s/s, eta {eta:.1f} s\n')
    return show


def _run(study, arms, args: argparse.Namespace):
    """The study, here or on the --cluster (opened and closed around it)."""
    options = dict(record_period_s=args.record_period, threads=args.threads,
                   chunk_arms=args.chunk_arms, progress=_progress_printer(args.quiet))
    if args.cluster is None:
        return study.run_study(arms, **options)
    from twolink_core.studies.cluster import DaskChunks
    try:
        runner = DaskChunks(args.cluster)
    except ParameterError as err:
        raise CliError(str(err)) from None
    with runner:
        if not args.quiet:
            sys.stderr.write(f'twolink simulate: cluster {runner.name}, {runner.threads} '
                             'worker thread(s)\n')
        return study.run_study(arms, **options, runner=runner)


def run_simulate(args: argparse.Namespace) -> int:
    from twolink_core.studies import study
    if not 0.0 < args.duration <= 1.0e5:
        raise CliError(f'--duration must be within (0, 1e5] s, got {args.duration}')
    if args.threads is not None and args.threads < 1:
        raise CliError(f'--threads must be >= 1, got {args.threads}')
    if args.chunk_arms is not None and args.chunk_arms < 1:
        raise CliError(f'--chunk-arms must be >= 1, got {args.chunk_arms}')
    if args.cluster is not None:
        from twolink_core.studies.cluster import parse_address
        try:
            parse_address(args.cluster)
        except ParameterError as err:
            raise CliError(str(err)) from None
    base = build_scenario(args.params, args.set, args.duration)
    if args.list_parameters:
        print('\n'.join(study.describe_parameters(base)))
        return 0
    sweeps = [study.parse_sweep(text) for text in args.sweep]
    mc = study.MonteCarlo(count=args.monte_carlo, mass_sd_pct=args.mass_sd,
                          friction_sd_pct=args.friction_sd, seed=args.seed)
    arms = study.build_arms(base, sweeps, mc)
    if args.record_period < base.timing.plant_period_s:
        raise CliError(f'--record-period must be at least the plant step '
                       f'{base.timing.plant_period_s} s')
    if not args.quiet:
        sys.stderr.write(f'twolink simulate: {len(arms)} arms x {args.duration:g} s '
                         f'(compiling on first use; cached afterwards)\n')
    result = _run(study, arms, args)
    settings = {'params': args.params, 'set': args.set, 'duration_s': args.duration,
                'sweeps': args.sweep, 'monte_carlo': mc.to_dict()}
    from twolink_analysis.study_report import write_study
    try:
        files = write_study(result, args.out, settings, plots=not args.no_plots)
    except OSError as err:
        raise CliError(f'cannot write {args.out}: {err}') from None
    with open(files['summary']) as stream:
        info = json.load(stream)
    if args.json:
        print(json.dumps({**info, 'files': files}, indent=2))
        return 0
    print(f'{result.n_arms} arms x {result.duration_s:g} s in {result.wall_s:.2f} s: '
          f'{result.arm_seconds_per_s:,.0f} arm-s/s ({result.threads} threads, '
          f'{result.runner}, {result.chunks} chunks)')
    for name in ('rmse_deg_j1', 'rmse_deg_j2', 'final_error_deg_j1', 'final_error_deg_j2',
                 'saturation_fraction_j1'):
        if name in info['metrics']:
            m = info['metrics'][name]
            print(f'  {name:24s} min {m["min"]:.4g}  median {m["median"]:.4g}  '
                  f'max {m["max"]:.4g}  (worst arm {m["worst_arm"]})')
    print(f'results: {files["table"]}' + (f', report: {files["report"]}'
                                          if 'report' in files else ''))
    return 0
