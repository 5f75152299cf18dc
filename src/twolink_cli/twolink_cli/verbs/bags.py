"""``twolink analyze BAG``, ``twolink bag info BAG`` and ``twolink bag recover BAG``."""
from __future__ import annotations

import argparse
import os

from twolink_cli.common import CliError
from twolink_cli.common import emit


def add_parsers(subparsers) -> None:
    a = subparsers.add_parser('analyze', help='metrics, aligned CSV, plots and an HTML '
                              'report from a rosbag2 bag (MCAP or sqlite3)')
    a.add_argument('bag')
    a.add_argument('--out', help='results folder (default: <bag>_analysis)')
    a.add_argument('--json', action='store_true', help='print the metrics as JSON')
    a.set_defaults(func=run_analyze)
    b = subparsers.add_parser('bag', help='bag utilities')
    verbs = b.add_subparsers(dest='bag_verb', required=True, parser_class=type(b))
    i = verbs.add_parser('info', help='what ros2 bag info prints: storage, duration, '
                         'start, end, messages, per-topic type, count and QoS')
    i.add_argument('bag')
    i.add_argument('--json', action='store_true')
    i.set_defaults(func=run_info)
    r = verbs.add_parser('recover', help='rebuild a readable bag from a truncated MCAP '
                         '(a recorder killed mid-write)')
    r.add_argument('bag')
    r.add_argument('-o', '--output', help='new bag (default: <bag>_recovered)')
    r.add_argument('--json', action='store_true')
    r.set_defaults(func=run_recover)


def run_analyze(args: argparse.Namespace) -> int:
    from twolink_analysis.analysis import analyze
    from twolink_bag.bagio import BagError
    out = args.out or os.path.normpath(args.bag) + '_analysis'
    try:
        result = analyze(args.bag, out)
    except BagError as err:
        raise CliError(str(err)) from None
    lines = [f'{result.signals.time[-1]:.3f} s, {len(result.signals.time)} steps; '
             f'report: {result.files["report"]}']
    for joint, m in result.metrics.items():
        shown = {k: v for k, v in m.items() if v is not None}
        lines.append(f'{joint}: ' + ', '.join(
            f'{k} {v:.4g}' if isinstance(v, float) else f'{k} {v}' for k, v in shown.items()))
    emit({'metrics': result.metrics, 'files': result.files}, args.json, '\n'.join(lines))
    return 0


def run_info(args: argparse.Namespace) -> int:
    from twolink_bag.bagio import BagError
    from twolink_bag.info import bag_info
    try:
        info = bag_info(args.bag)
    except BagError as err:
        raise CliError(str(err)) from None
    emit(info.as_dict(), args.json, info.text())
    return 0


def run_recover(args: argparse.Namespace) -> int:
    from twolink_bag.bagio import BagError
    from twolink_bag.bagio import recover
    try:
        report = recover(args.bag, args.output)
    except BagError as err:
        raise CliError(str(err)) from None
    emit(report.__dict__, args.json,
         f'recovered {report.messages} messages from {report.complete_chunks} complete '
         f'chunk(s) into {report.output} ({report.truncated_bytes} truncated bytes dropped)')
    return 0
