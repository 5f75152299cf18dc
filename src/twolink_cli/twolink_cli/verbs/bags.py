"""``twolink analyze BAG``, ``twolink bag info BAG`` and ``twolink bag recover BAG``."""
from __future__ import annotations

import argparse
import os

from twolink_cli.common import CliError
from twolink_cli.common import emit
from twolink_cli.verbs.up import check_params_file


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
    p = verbs.add_parser('play', help='republish a bag\'s messages on their topics with '
                         'their recorded QoS (and a /clock), as ros2 bag play does')
    p.add_argument('bag')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed (default 1)')
    p.add_argument('--topics', nargs='+', default=[], metavar='TOPIC',
                   help='only these topics (default: all)')
    p.add_argument('--loop', action='store_true', help='start again at the end')
    p.add_argument('--clock', type=float, default=0.0, metavar='HZ', nargs='?', const=100.0,
                   help='publish /clock with the bag\'s time at HZ (default 100 if given)')
    p.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                   help='skip the first S seconds of the bag')
    p.add_argument('--wait-for-subscribers', type=int, default=1, metavar='N',
                   help='before the first message, wait until every played topic has N '
                   'matched subscribers and every subscriber the graph shows is matched '
                   '(default 1; 0 plays at once)')
    p.add_argument('--subscriber-timeout', type=float, default=10.0, metavar='S',
                   help='play anyway after S seconds of that wait, naming the topics '
                   'without subscribers (default 10)')
    p.add_argument('-d', '--delay', type=float, default=0.0, metavar='S',
                   help='then wait S seconds more before playing (as ros2 bag play)')
    p.add_argument('--wait-for-all-acked', type=float, default=5000.0, metavar='MS',
                   help='at the end, wait up to MS milliseconds for every subscriber to '
                   'acknowledge every reliable message (as ros2 bag play; 0: no bound, '
                   '-1: no wait; default 5000)')
    p.set_defaults(func=run_play)
    rc = verbs.add_parser('replay-controller', help='feed a recorded run\'s encoder samples '
                          'and references to a fresh controller and compare its PWM with '
                          'the recorded PWM, sample by sample (exact for lockstep bags)')
    rc.add_argument('bag')
    rc.add_argument('--params', metavar='FILE', help='the controller to try (default: the '
                    'defaults)')
    rc.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE',
                    help='parameter override, e.g. controller.joint1.p:=30 (repeatable)')
    rc.add_argument('--tolerance', type=float, default=0.0, metavar='COUNTS',
                    help='a difference above this counts (default 0: bit for bit)')
    rc.add_argument('--json', action='store_true')
    rc.set_defaults(func=run_replay_controller)
    r = verbs.add_parser('recover', help='rebuild a readable bag from a truncated MCAP '
                         '(its writer killed mid-write)')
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


def run_play(args: argparse.Namespace) -> int:
    import sys

    from twolink_bag.bagio import BagError
    from twolink_bag.play import PlayOptions
    options = PlayOptions(rate=args.rate, topics=tuple(args.topics), loop=args.loop,
                          clock_hz=args.clock or 0.0, start_offset_s=args.start_offset,
                          wait_for_subscribers=args.wait_for_subscribers,
                          subscriber_timeout_s=args.subscriber_timeout, delay_s=args.delay,
                          wait_for_all_acked_s=args.wait_for_all_acked / 1000.0)
    try:
        options.check()                  # before rclpy's import: a refusal stays cheap
    except BagError as err:
        raise CliError(str(err)) from None
    from twolink_bag.player import play
    try:
        sent = play(args.bag, options, report=lambda text: print(
            f'twolink bag play: {text}', file=sys.stderr))
    except BagError as err:
        raise CliError(str(err)) from None
    print(f'twolink bag play: published {sent} messages', file=sys.stderr)
    return 0


def run_replay_controller(args: argparse.Namespace) -> int:
    from twolink_analysis.replay import replay_controller
    from twolink_bag.bagio import BagError
    from twolink_core.parameter_file import build_scenario
    check_params_file(args.params)
    if not args.tolerance >= 0.0:
        raise CliError(f'--tolerance must be >= 0, got {args.tolerance:g}')
    scenario = build_scenario(args.params, args.set)
    try:
        result = replay_controller(args.bag, scenario, args.tolerance)
    except BagError as err:
        raise CliError(str(err)) from None
    summary = result.summary()
    if result.identical:
        text = (f'identical: {result.samples} control samples, the replayed PWM equals '
                'the recorded PWM' + (f' within {args.tolerance:g}' if args.tolerance
                                      else ' bit for bit'))
    else:
        text = '\n'.join(
            [f'differs: {result.samples} control samples'] +
            [f'  {name}: {j["differing_samples"]} samples beyond {args.tolerance:g} counts, '
             f'max |diff| {j["max_abs_diff_counts"]:.4g} counts, first at '
             f'{j["first_difference_s"]} s' for name, j in summary['joints'].items()])
    emit(summary, args.json, text)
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
