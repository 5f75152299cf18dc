"""``twolink identify``: the arm's friction, gravity and inertia from its own motion,
through the node graph, into a parameter file the controller takes
(:mod:`twolink_runner.identify`)."""
from __future__ import annotations

import argparse
import os

from twolink_cli.common import CliError
from twolink_cli.verbs.experiment import add_graph_arguments
from twolink_cli.verbs.experiment import check_graph_inputs
from twolink_cli.verbs.experiment import graph_context
from twolink_cli.verbs.experiment import report_run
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
    ctx = graph_context(args, args.out, check_graph_inputs(args))
    from twolink_runner.identify import identify_model
    from twolink_runner.identify import summary_lines
    eprint(f'twolink identify: {", ".join(w for w in WHAT if w in what)}; results in '
           f'{args.out}')
    return report_run('twolink identify', lambda: identify_model(ctx, what, args.periods),
                      args.json, summary_lines)
