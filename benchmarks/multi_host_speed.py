#!/usr/bin/env python3
"""The graph on one host against the graph split over two, measured in one run (root).

Prints figures only (no pass/fail). Two network namespaces joined by a veth pair
(:class:`twolink_runner.netns.TwoHosts`) stand for two computers; `twolink up --network`
runs in them:

* one host: every node in host a (the default realtime arrangement);
* two hosts: plant, driver bridge and recorder in host a, controller and trajectory
  generator in host b, every sample crossing the veth twice (encoder out, PWM back);

each in realtime (1 kHz) on the 60 deg set point, and in lockstep (the pace: simulated
seconds per wall second). Realtime figures: the bridge's encoder->command latency p50 and
p99, the share of encoder samples the controller never answered, the plant's late steps,
beside a bare 1 ms sleep loop measured in the same run.
"""
from __future__ import annotations

import argparse
import os
import re
import tempfile
import time

from graph_speed import bare_loop
from graph_speed import show_bare
from twolink_runner.netns import TwoHosts
from twolink_runner.netns import available

DOMAIN = 87


def stats(text: str, key: str) -> dict:
    lines = [ln for ln in text.splitlines() if key in ln]
    return {k: float(v) for k, v in re.findall(r'(\w+)=([-0-9.]+)', lines[-1])} if lines \
        else {}


def run(hosts: TwoHosts, split: bool, mode: str, seconds: float) -> dict:
    folder = tempfile.mkdtemp(prefix=f'twolink-multihost-{mode}-')
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    common = ['twolink', 'up', '--network', '--mode', mode, '--duration', str(seconds)]
    procs = []
    if split:
        procs.append(hosts.start('a', [*common, '--nodes', 'plant,driver_bridge,recorder',
                                       '--record', f'{folder}/bag', '--log-dir',
                                       f'{folder}/a'], f'{folder}/a.out', env))
        procs.append(hosts.start('b', [*common, '--nodes', 'controller,trajectory',
                                       '--log-dir', f'{folder}/b'], f'{folder}/b.out', env))
    else:
        procs.append(hosts.start('a', [*common, '--record', f'{folder}/bag', '--log-dir',
                                       f'{folder}/a'], f'{folder}/a.out', env))
    start = None
    while start is None:
        text = open(f'{folder}/a.out').read()
        if 'graph matched' in text:
            start = time.monotonic()
        time.sleep(0.01)
    for proc in procs:
        proc.wait(300)
    wall = time.monotonic() - start
    logs = ''
    for sub in ('a', 'b'):
        if os.path.isdir(f'{folder}/{sub}'):
            for name in os.listdir(f'{folder}/{sub}'):
                logs += open(f'{folder}/{sub}/{name}').read()
    return {'wall_s': wall, 'bridge': stats(logs, 'driver_bridge]: realtime stats:'),
            'plant': stats(logs, 'plant]: realtime stats:')}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=8.0)
    args = parser.parse_args()
    reason = available()
    if reason:
        print(f'cannot run: {reason}')
        return 1
    hosts = TwoHosts().create()
    try:
        print(f'realtime, {args.seconds:g} s at 1 kHz, {os.cpu_count()} cores')
        show_bare('bare 1 ms sleep loop (this run)', bare_loop(5.0))
        for split in (False, True):
            r = run(hosts, split, 'realtime', args.seconds)
            b, p = r['bridge'], r['plant']
            unanswered = 100.0 * b.get('unanswered', 0) / max(1.0, b.get('samples', 1))
            late = 100.0 * p.get('late', 0) / max(1.0, p.get('steps', 1))
            print(f'  {"two hosts" if split else "one host "}: latency p50 '
                  f'{b.get("latency_p50_ms", float("nan")):.3f} ms, p99 '
                  f'{b.get("latency_p99_ms", float("nan")):.3f} ms, max '
                  f'{b.get("latency_max_ms", float("nan")):.1f} ms; unanswered '
                  f'{unanswered:.1f} %; plant late {late:.2f} %')
        print(f'lockstep, {args.seconds:g} s simulated')
        for split in (False, True):
            r = run(hosts, split, 'lockstep', args.seconds)
            print(f'  {"two hosts" if split else "one host "}: '
                  f'{args.seconds / r["wall_s"]:.2f} x real time')
    finally:
        hosts.close()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
