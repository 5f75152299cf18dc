"""``twolink up``: run the node graph as separate processes, without ros2 launch."""
from __future__ import annotations

import argparse
import faulthandler
import os
import signal
import time

from twolink_cli.common import CliError
from twolink_cli.common import finite_float
from twolink_core import interfaces
from twolink_core.errors import ParameterError
from twolink_core.graph.arrangement import ISOLATED
from twolink_core.graph.arrangement import parse_arrangement
from twolink_core.parameter_file import load_parameter_file
from twolink_core.parameter_file import load_scenario
from twolink_core.timing.rates import LOOP_MODES
from twolink_runner.processes import eprint


def add_parsers(subparsers) -> None:
    up = subparsers.add_parser('up', help='start the graph (plant, bridge, controller, '
                               'trajectory) and run it')
    add_graph_options(up)
    up.add_argument('--duration', type=finite_float, default=None,
                    help='simulated seconds to run, then stop (default: until Ctrl-C)')
    up.add_argument('--nodes', metavar='LIST', default=None,
                    help='the nodes this host runs, comma-separated (default: all); the '
                    'others are awaited from other hosts on the same domain and namespace '
                    '(with --network), e.g. plant,driver_bridge,recorder here and '
                    'controller,trajectory_generator there')
    up.add_argument('--record', metavar='BAG', default=None,
                    help='record the run to BAG (the recorder runs on this host; also '
                    'when --nodes names recorder, default twolink_YYYY_MM_DD-HH_MM_SS)')
    up.add_argument('--foxglove', nargs='?', const=8765, type=int, default=None,
                    metavar='PORT', help='serve the run live to the Foxglove app over its '
                    'WebSocket protocol on 127.0.0.1:PORT (default 8765): frames, the arm, '
                    'the URDF, every loop signal, the log')
    up.add_argument('--foxglove-host', default='127.0.0.1', metavar='HOST',
                    help='address the live view binds (default 127.0.0.1: this machine only)')
    up.add_argument('--foxglove-rate', type=finite_float, default=50.0, metavar='HZ',
                    help='live view rate in graph time (default 50 Hz)')
    up.add_argument('--respawn', action='store_true',
                    help='start a process that exited again (launch\'s respawn); default: '
                    'report it and keep the others running')
    up.add_argument('--respawn-delay', type=finite_float, default=1.0, metavar='S',
                    help='seconds at least between an exit and the respawn, which also '
                    'waits for the dead process to leave the graph (its DDS lease, 3 s) '
                    '(default 1)')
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
                        help='discover on the subnet (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET; '
                        'default: localhost only)')
    parser.add_argument('--static-peers', metavar='HOSTS', default=None,
                        help='ROS_STATIC_PEERS: ";"-separated hosts to discover by unicast '
                        '(a network without multicast); implies --network')
    parser.add_argument('--hardware', metavar='PORT', default=None,
                        help='drive the device on PORT (a path or pyserial URL) instead of '
                        'the plant node, in realtime; "sim": start a virtual MCU for it; '
                        '"qemu": the firmware cross-compiled, on an emulated Cortex-M3 '
                        '(mps2-an385, README)')
    add_arrangement_options(parser)


def add_arrangement_options(parser: argparse.ArgumentParser) -> None:
    """--isolated or --arrangement GROUPS (read by :func:`arrangement_of`)."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--isolated', action='store_true',
                       help='one process per node (for fault isolation); default: the '
                       'fastest arrangement for the mode (lockstep: every node in one '
                       'process; realtime: the plant alone, the rest in one)')
    where.add_argument('--arrangement', metavar='GROUPS', default=None,
                       help='processes as groups: "," separates processes, "+" joins the '
                       'nodes of one, e.g. plant,driver_bridge+controller+'
                       'trajectory_generator; or composed, isolated')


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


def arrangement_of(args: argparse.Namespace) -> str | None:
    """The --isolated / --arrangement choice, checked (None: the mode's default)."""
    if getattr(args, 'isolated', False):
        return ISOLATED
    text = getattr(args, 'arrangement', None)
    if text is not None:
        try:
            parse_arrangement(text, (interfaces.RECORDER_NODE, *interfaces.LOOP_NODES))
        except ParameterError as err:
            raise CliError(f'--arrangement: {err}') from None
    return text


def check_params_file(path: str | None) -> None:
    """Fail early, in one line, on a missing or invalid parameter file."""
    if path is None:
        return
    if not os.path.isfile(path):
        raise CliError(f'no such parameter file: {path}')
    load_scenario(load_parameter_file(path))      # raises ParameterError naming the field


#: names --nodes accepts: the loop's nodes, the recorder, and the CLI's short forms
NODE_ALIASES = {'trajectory': interfaces.TRAJECTORY_NODE, 'bridge': interfaces.BRIDGE_NODE}


def local_nodes_of(args: argparse.Namespace) -> tuple[list[str] | None, str | None]:
    """(loop nodes this host runs or None for all, bag to record or None) from --nodes
    and --record, checked."""
    record = args.record
    if args.nodes is None:
        return None, record
    names = [NODE_ALIASES.get(n.strip(), n.strip()) for n in args.nodes.split(',')]
    known = (*interfaces.LOOP_NODES, interfaces.RECORDER_NODE)
    bad = [n for n in names if n not in known]
    if bad or not names or len(set(names)) != len(names):
        raise CliError(f'--nodes {args.nodes!r}: give each of ' + ', '.join(known) +
                       ' at most once' + (f' (unknown: {", ".join(bad)})' if bad else ''))
    if args.hardware is not None and interfaces.PLANT_NODE in names:
        raise CliError('--nodes: no plant node runs against --hardware (the device is the '
                       'plant)')
    if interfaces.RECORDER_NODE in names and record is None:
        record = time.strftime('twolink_%Y_%m_%d-%H_%M_%S')
    loop = [n for n in names if n != interfaces.RECORDER_NODE]
    if not loop and record is None:
        raise CliError('--nodes: names no node to run')
    return loop, record


def run_up(args: argparse.Namespace) -> int:
    check_params_file(args.params)
    overrides = graph_overrides(args)
    local, record = local_nodes_of(args)
    if record is not None and os.path.exists(record):
        raise CliError(f'--record: {record} exists (a bag is never overwritten)')
    if args.respawn_delay < 0.0:
        raise CliError(f'--respawn-delay must be >= 0, got {args.respawn_delay:g}')
    if args.duration is not None:
        overrides.append(f'plant.stop_after_s:={args.duration}')
    if args.foxglove is not None:
        # the writers feed the view at its rate: no 1 kHz stream leaves the graph for it
        overrides.append(f'timing.live_feed_hz:={args.foxglove_rate}')
    # rclpy only now: every other verb, and a refused `up`, starts without it
    from twolink_ros.process import STACK_DUMP_SIGNAL
    from twolink_runner.processes import Supervisor
    from twolink_runner.session import GraphSession
    session = GraphSession(params_file=args.params, overrides=overrides,
                           namespace=args.namespace, domain_id=args.domain_id,
                           log_dir=args.log_dir,
                           localhost=not (args.network or args.static_peers),
                           static_peers=args.static_peers, watch_clock=True,
                           arrangement=arrangement_of(args), hardware=args.hardware,
                           local_nodes=local, record_to=record)
    live = None
    if args.foxglove is not None:
        from twolink_core.errors import StartupError
        from twolink_runner.live import LiveView
        if not 0 <= args.foxglove < 65536:
            session.close()
            raise CliError(f'--foxglove: port {args.foxglove} is not a TCP port')
        try:
            from twolink_core.parameter_file import build_scenario
            live = LiveView(session, build_scenario(args.params, args.set).robot,
                            args.foxglove, args.foxglove_host, args.foxglove_rate)
        except StartupError as err:
            session.close()
            raise CliError(str(err)) from None
        eprint(f'twolink up: live view on ws://{args.foxglove_host}:{live.port} (Foxglove: '
               'Open connection > Foxglove WebSocket)')
    stale: dict[str, set[bytes]] = {}      # process -> its loop endpoints when it exited
    supervisor = Supervisor(session.graph, respawn=args.respawn,
                            respawn_delay_s=args.respawn_delay,
                            predecessor_gone=lambda proc: session.predecessor_gone(
                                stale.get(proc.name, set())))
    started = time.monotonic()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, session.request_stop)
    # where a runner that does not stop is: its threads' stacks on stderr, as a node's
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)

    def supervise() -> None:
        """Report exits, respawn, and release a respawned plant (it waits for ~/start)
        once the graph has matched it."""
        for event in supervisor.poll():
            eprint(f'twolink up: {event.text}')
            name = event.process.nodes[0]
            if event.kind == 'exited':
                stale[event.process.name] = session.loop_endpoints_of(name)
            elif event.kind == 'respawned':
                session.wait_for_restarted(stale.pop(event.process.name, set()))
                if event.process.hosts(interfaces.PLANT_NODE):
                    session.start_simulation()
        if args.hardware is not None or not session.runs_here(interfaces.PLANT_NODE):
            return                     # the device, or another host's plant, keeps time
        plant = session.graph.node(interfaces.PLANT_NODE)
        if not plant.alive() and not args.respawn and args.duration is not None:
            raise CliError(f'the plant exited (status {plant.popen.returncode}): simulated '
                           f'time cannot reach {args.duration:g} s')
    try:
        if session.hardware is not None:
            eprint(f'twolink up: the device on {session.hardware_port} replaces the plant '
                   '(realtime)')
        here = [n for group in session.processes() for n in group]
        remote = session.remote_nodes()
        eprint(f'twolink up: starting {len(here)} node(s) in '
               f'{len(session.processes())} process(es) '
               f'({",".join("+".join(g) for g in session.processes())}) in '
               f'{args.namespace} (domain {session.domain_id})'
               + (f'; awaiting {", ".join(remote)} from other hosts' if remote else '')
               + (f'; recording to {record}' if record else ''))
        session.start(timeout_s=120.0 if remote else 60.0)
        pids = ', '.join(f'{p.name}={p.pid}' for p in session.graph.nodes)
        eprint(f'twolink up: graph matched and running ({pids}); Ctrl-C stops it')
        last_report = [0.0]

        def done() -> bool:
            supervise()
            if args.duration is None:
                return False
            sim_s = max(session.now_ns(None), 0) / 1e9
            if time.monotonic() - last_report[0] > 1.0:
                last_report[0] = time.monotonic()
                eprint(f'  sim {sim_s:8.3f} s   wall {time.monotonic() - started:7.1f} s')
            # the plant's plant/idle (latched: one message, however starved this process
            # is beside realtime loops) says it stopped at the duration
            # (plant.stop_after_s); the newest joint_states can lag seconds behind it
            return sim_s >= args.duration - 1e-9 or session.idle_at_ns is not None
        timeout = float('inf') if args.duration is None else max(60.0, 100 * args.duration)
        session.spin_until(done, timeout, 'simulated time' if args.duration else 'Ctrl-C',
                           allow_dead=True)
        if args.duration is not None:
            eprint(f'twolink up: reached {args.duration:g} s of simulated time')
            session.settle_last_step()
    except KeyboardInterrupt:
        eprint('twolink up: interrupted')
    except TimeoutError as err:
        raise CliError(str(err)) from None
    finally:
        if live is not None:
            live.close()
        codes = session.close()
        eprint('twolink up: stopped ' + ', '.join(f'{k} (exit {v})' for k, v in codes.items()))
    return 0
