"""``twolink experiment NAME``: the paper's experiments through the real graph."""
from __future__ import annotations

import argparse
from collections.abc import Callable
import json
import os
import time

from twolink_cli.common import CliError
from twolink_cli.verbs.up import add_arrangement_options
from twolink_cli.verbs.up import arrangement_of
from twolink_cli.verbs.up import check_params_file
from twolink_core.errors import ParameterError
from twolink_core.parameter_file import build_scenario
from twolink_runner.processes import eprint

NAMES = ('setpoint', 'tracking', 'friction-id', 'friction-bench', 'inverse-dynamics',
         'admittance', 'paper')
#: the experiments whose run length --seconds sets
SECONDS_EXPERIMENTS = ('setpoint', 'tracking', 'admittance')


def add_parsers(subparsers) -> None:
    e = subparsers.add_parser('experiment', help='run an experiment of the paper through '
                              'the node graph, with bag, metrics, plots and report')
    e.add_argument('name', choices=NAMES)
    e.add_argument('--out', help='results folder (default: results/<name>)')
    add_graph_arguments(e, 'friction-id')
    e.add_argument('--seconds', type=float, default=None, metavar='S',
                   help='setpoint, tracking, admittance: simulated seconds of each run '
                   '(default: the experiment\'s own, 5, 4 and 9)')
    e.add_argument('--json', action='store_true', help='print the summary as JSON')
    e.set_defaults(func=run_experiment)


def add_graph_arguments(parser, plan_for: str) -> None:
    """The options of a verb that runs the graph for a program or an experiment:
    --params, --set, --domain-id, --isolated/--arrangement, --hardware, --plan."""
    parser.add_argument('--params', metavar='FILE', help='parameter file for the graph')
    parser.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE',
                        help='parameter override for every run (repeatable)')
    parser.add_argument('--domain-id', type=int, default=None)
    add_arrangement_options(parser)
    parser.add_argument('--hardware', metavar='PORT', default=None,
                        help='run against the device on PORT (a path or pyserial URL) '
                        'instead of the plant node, in realtime; "sim": a virtual MCU '
                        '(twolink mcu-sim); "qemu": the firmware cross-compiled, on an '
                        'emulated Cortex-M3 (mps2-an385)')
    parser.add_argument('--plan', action='append', default=[], metavar='NAME:=VALUE',
                        help=f'{plan_for}: a setting of the identification plan, e.g. '
                        'speeds:=16, max_speed_rad_s:=[0.6,1.2], joints:=[2] (repeatable; '
                        'see twolink_core.ident.program.IdentificationPlan)')


def check_graph_inputs(args):
    """The parameter file, every --set and the plan checked before anything runs (a
    CliError names the first bad one); returns the identification plan."""
    check_params_file(args.params)
    for item in args.set:
        if ':=' not in item:
            raise CliError(f'--set takes NAME:=VALUE, got {item!r}')
    try:
        build_scenario(args.params, args.set)          # every override checked at once
    except ParameterError as err:
        raise CliError(str(err)) from None
    return identification_plan(args.plan, args.params, args.set)


def identification_plan(items, params: str | None, overrides):
    """The identification plan from --plan NAME:=VALUE items, checked against the arm
    (an unreachable speed is refused here, before anything runs)."""
    from twolink_core.ident.program import IdentificationPlan
    from twolink_core.ident.program import check_reachable
    from twolink_core.parameter_file import parse_override
    values = {}
    try:
        for item in items:
            if ':=' not in item:
                raise CliError(f'--plan takes NAME:=VALUE, got {item!r}')
            name, value = parse_override(item)
            values[name] = value
        plan = IdentificationPlan.from_dict(values, 'plan.')
        check_reachable(plan, build_scenario(params, overrides).believed_robot)
    except ParameterError as err:
        raise CliError(str(err)) from None
    return plan


def graph_context(args: argparse.Namespace, out: str, plan, **extra):
    """The runner's context of a graph run from the verb's arguments. The runner (rclpy,
    matplotlib) is imported only here, once the input has passed: a refusal stays cheap."""
    from twolink_runner import experiments
    return experiments.Context(out=out, params=args.params, domain_id=args.domain_id,
                               set=list(args.set), arrangement=arrangement_of(args),
                               hardware=args.hardware, plan=plan, **extra)


def report_run(label: str, work: Callable[[], dict], as_json: bool,
               lines: Callable[[dict], list[str]]) -> int:
    """Run ``work`` (a graph run returning its summary): a failure is one line (CliError);
    then the time it took, and the summary as JSON or as ``lines(summary)``."""
    started = time.monotonic()
    try:
        summary = work()
    except (TimeoutError, RuntimeError, ParameterError) as err:
        raise CliError(str(err)) from None
    eprint(f'{label}: finished in {time.monotonic() - started:.0f} s')
    print(json.dumps(summary, indent=2, default=float) if as_json
          else '\n'.join(lines(summary)))
    return 0


def claim_lines(summary: dict) -> list[str]:
    """Each claim of the paper beside what was measured, then the report's path."""
    return [f'- {claim["claim"]}\n    measured: {claim["measured"]}\n'
            f'    verdict: {claim["verdict"]}' for claim in summary['claims']] + \
        [f'report: {summary["report"]}']


def run_experiment(args: argparse.Namespace) -> int:
    plan = check_graph_inputs(args)
    if args.seconds is not None:
        if args.name not in SECONDS_EXPERIMENTS:
            raise CliError(f'--seconds applies to {" and ".join(SECONDS_EXPERIMENTS)}, '
                           f'not {args.name}')
        if not (args.seconds > 0.0 and args.seconds < 1e6):
            raise CliError(f'--seconds must be a positive number of seconds, got '
                           f'{args.seconds:g}')
    out = args.out or os.path.join('results', args.name)
    ctx = graph_context(args, out, plan, seconds=args.seconds)
    from twolink_runner import experiments
    eprint(f'twolink experiment {args.name}: results in {out}')
    return report_run(f'twolink experiment {args.name}',
                      lambda: experiments.run(args.name, ctx), args.json, claim_lines)
