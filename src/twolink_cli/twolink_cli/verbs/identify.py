"""``twolink identify``: the arm's friction, gravity and inertia from its own motion,
through the node graph, into a parameter file the controller takes
(:mod:`twolink_runner.identify`)."""
from __future__ import annotations

import argparse
import json
import os
import time

from twolink_cli.common import CliError
from twolink_cli.verbs.experiment import add_graph_arguments
from twolink_cli.verbs.experiment import check_graph_inputs
from twolink_cli.verbs.up import arrangement_of
from twolink_core.errors import ParameterError
from twolink_core.ident import WHAT
from twolink_runner.processes import eprint


def add_parsers(subparsers) -> None:
    p = subparsers.add_parser('identify', help='identify friction, gravity and inertia '
                              'through the node graph; writes identified.yaml and a report')
    p.add_argument('--what', default=','.join(WHAT), metavar='LIST',
                   help='comma-separated: friction, gravity, inertia (default: all)')
    p.add_argument('--out', default=os.path.join('results', 'identify'),
                   help='results folder (default: results/identify)')
    add_graph_arguments(p, 'friction and gravity')
    p.add_argument('--periods', type=int, default=3, metavar='N',
                   help='inertia: periods of the 10 s excitation (default 3)')
    p.add_argument('--json', action='store_true', help='print the summary as JSON')
    p.set_defaults(func=run_identify)


def parse_what(text: str) -> set[str]:
    """``friction,inertia`` -> the set of what to identify (CliError naming a bad one)."""
    items = {w.strip() for w in text.split(',') if w.strip()}
    unknown = sorted(items - set(WHAT))
    if unknown or not items:
        raise CliError(f'--what: {", ".join(unknown) or "nothing"} is not one of '
                       + ', '.join(WHAT))
    return items


def run_identify(args: argparse.Namespace) -> int:
    what = parse_what(args.what)
    if not 1 <= args.periods <= 100:
        raise CliError(f'--periods must be within 1-100, got {args.periods}')
    plan = check_graph_inputs(args)
    # the runner (rclpy, matplotlib) only for input that passed: a refusal stays cheap
    from twolink_runner import experiments
    from twolink_runner.identify import identify_model
    from twolink_runner.identify import summary_lines
    ctx = experiments.Context(out=args.out, params=args.params, domain_id=args.domain_id,
                              set=list(args.set), arrangement=arrangement_of(args),
                              hardware=args.hardware, plan=plan)
    started = time.monotonic()
    eprint(f'twolink identify: {", ".join(w for w in WHAT if w in what)}; results in '
           f'{args.out}')
    try:
        summary = identify_model(ctx, what, args.periods)
    except (TimeoutError, RuntimeError, ParameterError) as err:
        raise CliError(str(err)) from None
    eprint(f'twolink identify: finished in {time.monotonic() - started:.0f} s')
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
        return 0
    print('\n'.join(summary_lines(summary)))
    return 0
