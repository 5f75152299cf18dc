#!/usr/bin/env python3
"""The live view's cost to the lockstep loop, measured in one run.

Prints figures only (no pass/fail): the lockstep pace (simulated seconds per wall second)
of `twolink up --duration S` without the live view, and with `--foxglove` and a client
subscribed to every channel (a plain WebSocket client reading as fast as it can),
alternated twice so that drift in the machine shows.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import threading
import time

from websockets.sync.client import connect

DOMAIN = 86
PORT = 8799


def subscriber(stop: threading.Event, counts: list) -> None:
    for _ in range(200):
        try:
            ws = connect(f'ws://127.0.0.1:{PORT}', subprotocols=['foxglove.sdk.v1'])
            break
        except OSError:
            time.sleep(0.1)
    else:
        return
    subscribed = set()
    while not stop.is_set():
        try:
            msg = ws.recv(timeout=0.5)
        except TimeoutError:
            continue
        except Exception:
            break
        if isinstance(msg, str):
            data = json.loads(msg)
            if data['op'] == 'advertise':
                new = [c['id'] for c in data['channels'] if c['id'] not in subscribed]
                subscribed.update(new)
                ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                    {'id': cid, 'channelId': cid} for cid in new]}))
        else:
            counts[0] += 1
    ws.close()


def pace(seconds: float, live: bool) -> tuple[float, int]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    argv = ['twolink', 'up', '--duration', str(seconds)]
    if live:
        argv += ['--foxglove', str(PORT)]
    stop, counts = threading.Event(), [0]
    thread = threading.Thread(target=subscriber, args=(stop, counts)) if live else None
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env)
    if thread:
        thread.start()
    started = None
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if 'graph matched' in line:
            started = time.monotonic()
        if 'reached' in line and started is not None:
            wall = time.monotonic() - started
    proc.wait()
    stop.set()
    if thread:
        thread.join()
    if started is None or not any('reached' in ln for ln in lines):
        raise RuntimeError(''.join(lines[-5:]))
    return seconds / wall, counts[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    print(f'lockstep, {args.seconds:g} s simulated, {os.cpu_count()} cores')
    for _ in range(2):
        for live in (False, True):
            x, n = pace(args.seconds, live)
            label = 'with --foxglove and a client' if live else 'without the live view  '
            extra = f' ({n} messages to the client)' if live else ''
            print(f'  {label}: {x:.2f} x real time{extra}')


if __name__ == '__main__':
    main()
