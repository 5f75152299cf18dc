"""``twolink up``: run the node graph as separate processes, without ros2 launch."""
from __future__ import annotations

import argparse
import os
import signal
import time

from twolink_cli.common import CliError
from twolink_cli.common import finite_float
from twolink_cli.graph import eprint
from twolink_cli.session import GraphSession
from twolink_core import interfaces
from twolink_core.parameter_file import load_parameter_file
from twolink_core.parameter_file import load_scenario
from twolink_core.timing import LOOP_MODES


def add_parsers(subparsers) -> None:
    up = subparsers.add_parser('up', help='start the graph (plant, bridge, controller, '
                               'trajectory) and run it')
    add_graph_options(up)
    up.add_argument('--duration', type=finite_float, default=None,
                    help='simulated seconds to run, then stop (default: until Ctrl-C)')
    up.set_defaults(func=run_up)


def add_graph_options(parser: argparse.ArgumentParser) -> None:
    """Options shared by every verb that runs the graph."""
    parser.add_argument('--params', metavar='FILE', help='parameter file (ros__parameters '
                        'form; default: the installed twolink_bringup/config/twolink.yaml)')
    parser.add_argument('--mode', choices=LOOP_MODES, help='override timing.mode')
    parser.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE',
                        help='parameter override for every node, e.g. '
                        'controller.mode:=pid (repeatable)')
    parser.add_argument('--namespace', default=interfaces.DEFAULT_NAMESPACE)
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: the environment\'s)')
    parser.add_argument('--log-dir', default=None, help='write each node\'s output here')
    parser.add_argument('--network', action='store_true',
                        help='discover beyond localhost (default: localhost only)')


def graph_overrides(args: argparse.Namespace) -> list[str]:
    """Validated -p overrides from --mode and --set."""
    out = []
    for item in args.set:
        if ':=' not in item or not item.split(':=', 1)[0]:
            raise CliError(f'--set takes NAME:=VALUE, got {item!r}')
        out.append(item)
    if args.mode:
        out.append(f'timing.mode:={args.mode}')
    return out


def check_params_file(path: str | None) -> None:
    """Fail early, in one line, on a missing or invalid parameter file."""
    if path is None:
        return
    if not os.path.isfile(path):
        raise CliError(f'no such parameter file: {path}')
    load_scenario(load_parameter_file(path))      # raises ParameterError naming the field


def run_up(args: argparse.Namespace) -> int:
    check_params_file(args.params)
    overrides = graph_overrides(args)
    if args.duration is not None:
        overrides.append(f'plant.stop_after_s:={args.duration}')
    session = GraphSession(params_file=args.params, overrides=overrides,
                           namespace=args.namespace, domain_id=args.domain_id,
                           log_dir=args.log_dir, localhost=not args.network,
                           watch_clock=True)
    started = time.monotonic()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, session.request_stop)
    try:
        eprint(f'twolink up: starting {len(interfaces.GRAPH)} nodes in {args.namespace} '
               f'(domain {session.domain_id})')
        session.start(timeout_s=60.0)
        pids = ', '.join(f'{p.name}={p.pid}' for p in session.graph.nodes)
        eprint(f'twolink up: graph matched and running ({pids}); Ctrl-C stops it')

        def progress(sim_s: float) -> None:
            wall = time.monotonic() - started
            eprint(f'  sim {sim_s:8.3f} s   wall {wall:7.1f} s')
        if args.duration is None:
            session.spin_until(lambda: False, float('inf'), 'Ctrl-C')
        else:
            session.run_until_sim_time(args.duration, timeout_s=max(60.0, 100 * args.duration),
                                       progress=progress, clock_topic=None)
            eprint(f'twolink up: reached {args.duration:g} s of simulated time')
    except KeyboardInterrupt:
        eprint('twolink up: interrupted')
    except (TimeoutError, RuntimeError) as err:
        raise CliError(str(err)) from None
    finally:
        codes = session.close()
        eprint('twolink up: stopped ' + ', '.join(f'{k} (exit {v})' for k, v in codes.items()))
    return 0
