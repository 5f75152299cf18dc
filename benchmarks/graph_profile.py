#!/usr/bin/env python3
"""Where a lockstep step's time goes in the composed graph: a sampling profile of the
graph's process (py-spy, ``requirements/bench.txt``) while it runs, in shares of the
samples of its executor thread, by node and by kind of work. Figures only, beside the
run's own pace.

Kinds: ``publish`` (rclpy's Publisher.publish: serialization of a message object and the
DDS write, in C++, to readers in other processes), ``hand-over`` (the queue of
:mod:`twolink_ros.intra_process` between nodes of the process), ``executor`` (the
EventsExecutor's own C++: taking a message and dispatching a callback, or waiting),
``wire`` (our CDR encoding, decoding and validation,
``twolink_core.wire``, ``twolink_ros.messages``, ``node_support``), ``math`` (the
loop's arithmetic: the rest of ``twolink_core``) and ``node`` (the rest of the nodes'
Python). A sample is counted under the node whose callback it is in (the file of the
outermost twolink node frame).

Run with the workspace sourced: ``python benchmarks/graph_profile.py [--seconds S]``.
The profiled process runs slower than it would alone (py-spy samples it at 250 Hz).
"""
from __future__ import annotations

import argparse
import collections
import os
import subprocess
import sys
import tempfile
import time

from twolink_runner.session import GraphSession

DOMAIN = 98
NODES = {'twolink_plant/': 'plant', 'driver_bridge_node': 'driver_bridge',
         'controller_node': 'controller', 'trajectory_node': 'trajectory_generator',
         'recorder_node': 'recorder', 'serial_backend': 'driver_bridge'}


def kind_of(frame: str) -> str | None:
    """The kind of work of the innermost frame of ours or rclpy's that names one."""
    if 'rclpy/publisher.py' in frame:
        return 'publish'
    if 'twolink_ros/intra_process.py' in frame:
        return 'hand-over'
    if 'twolink_core/wire/' in frame or 'twolink_ros/messages.py' in frame or \
            'twolink_ros/node_support.py' in frame:
        return 'wire'
    if 'twolink_core/' in frame:
        return 'math'
    if any(key in frame for key in NODES):
        return 'node'
    if 'spin_nodes' in frame:
        return 'executor'
    return None


def shares(raw_path: str) -> tuple[int, dict, dict]:
    """(samples, {node: share}, {kind: share}) of a py-spy raw (collapsed) file."""
    by_node, by_kind = collections.Counter(), collections.Counter()
    total = 0
    with open(raw_path) as stream:
        for line in stream:
            stack, _, count = line.rstrip('\n').rpartition(' ')
            n = int(count)
            frames = stack.split(';')
            if not any('spin_nodes' in f for f in frames):
                continue                       # not the executor's thread
            total += n
            node = next((name for f in frames for key, name in NODES.items() if key in f),
                        'executor')
            kind = next((k for f in reversed(frames) if (k := kind_of(f))), 'executor')
            by_node[node] += n
            by_kind[kind] += n
    return total, {k: v / max(total, 1) for k, v in by_node.most_common()}, \
        {k: v / max(total, 1) for k, v in by_kind.most_common()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=6.0,
                        help='wall seconds sampled (default 6)')
    parser.add_argument('--record', action='store_true', help='with the recorder')
    args = parser.parse_args()
    folder = tempfile.mkdtemp(prefix='graph_profile_')
    run_s = 1000.0                                     # the run outlasts the sampling
    session = GraphSession(domain_id=DOMAIN, log_dir=os.path.join(folder, 'logs'),
                           overrides=[f'plant.stop_after_s:={run_s}'], watch_clock=True,
                           record_to=os.path.join(folder, 'bag') if args.record else None)
    raw = os.path.join(folder, 'profile.txt')
    try:
        session.start()
        session.run_until_sim_time(1.0, timeout_s=60, clock_topic=None)
        pid = session.graph.node('plant').pid
        t0, sim0 = time.monotonic(), session.now_ns(None)
        done = subprocess.run(['py-spy', 'record', '--pid', str(pid), '--rate', '250',
                               '--duration', str(int(args.seconds)), '--format', 'raw',
                               '--output', raw],
                              capture_output=True, text=True)
        session.take_now()                 # what has arrived, now: no waiting window
        pace = (session.now_ns(None) - sim0) / 1e9 / (time.monotonic() - t0)
    finally:
        session.close()
    if done.returncode != 0:
        print(done.stderr, file=sys.stderr)
        return 1
    total, nodes, kinds = shares(raw)
    print(f'composed lockstep{" with the recorder" if args.record else ""}, profiled: '
          f'{pace:.2f} x real time; {total} samples of the executor thread')
    print('  by node: ' + ', '.join(f'{k} {100 * v:.0f} %' for k, v in nodes.items()))
    print('  by kind: ' + ', '.join(f'{k} {100 * v:.0f} %' for k, v in kinds.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
