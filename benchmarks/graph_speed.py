#!/usr/bin/env python3
"""Benchmark of the node graph (prints figures; never a pass/fail test).

* lockstep: steps per second of the 1 kHz plant through the four processes, as a
  multiple of real time;
* realtime: 1 kHz plant with the controller at 1000 and 500 Hz: share of late plant
  cycles (a step taken more than one period after its due time) and the command latency
  encoder sample -> voltage, measured at a probe.

Run from a shell with the workspace sourced: ``python benchmarks/graph_speed.py``.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from twolink_cli.session import GraphSession
from twolink_cli.session import header_stamp_ns
from twolink_core import interfaces


def lockstep(seconds: float, domain: int, log_dir: str) -> dict:
    with GraphSession(domain_id=domain, log_dir=log_dir) as session:
        states = session.record(interfaces.JOINT_STATES, JointState)
        session.start()
        session.run_until_sim_time(seconds, timeout_s=30 * seconds + 60)
        stamps = np.array([header_stamp_ns(b) for b in states.raw])
        recv = np.array(states.received_ns)
    skip = stamps >= 1_000_000_000                       # past start-up
    steps = skip.sum() - 1
    wall = (recv[skip][-1] - recv[skip][0]) / 1e9
    return {'steps': int(steps), 'wall_s': wall, 'steps_per_s': steps / wall,
            'real_time_factor': steps / wall / 1000.0}


def realtime(seconds: float, control_hz: float, domain: int, log_dir: str) -> dict:
    """Late cycles from a run with no probe attached; latency from a second run whose
    probe records the encoder and voltage topics (the probe adds load of its own)."""
    overrides = ['timing.mode:=realtime', f'timing.control_rate_hz:={control_hz}',
                 f'timing.trajectory_rate_hz:={control_hz}']
    with GraphSession(domain_id=domain, log_dir=log_dir, overrides=overrides) as session:
        session.start()
        session.spin(seconds)
    plant_log = open(os.path.join(log_dir, 'plant.log')).read()
    with GraphSession(domain_id=domain, log_dir=log_dir + '_probe',
                      overrides=overrides) as session:
        enc = session.record(interfaces.ENCODER_STATES, JointState)
        volt = session.record(interfaces.VOLTAGE[0], Float64)
        session.start()
        session.spin(seconds)
        enc_t = np.array(enc.received_ns)
        enc_stamp = np.array([header_stamp_ns(b) for b in enc.raw])
        volt_t = np.array(volt.received_ns)
    m = re.search(r'steps=(\d+) late=(\d+) dropped=(\d+) max_lateness_ms=([\d.]+)', plant_log)
    steps, late, dropped, max_late = int(m[1]), int(m[2]), int(m[3]), float(m[4])
    period_ns = int(1e9 / control_hz)
    control = enc_stamp % period_ns == 0
    ctl_t = enc_t[control]
    idx = np.searchsorted(ctl_t, volt_t) - 1             # last control sample before
    ok = idx >= 0
    latency = (volt_t[ok] - ctl_t[idx[ok]]) / 1e6
    return {'control_hz': control_hz, 'plant_steps': steps,
            'late_share': late / max(steps, 1), 'dropped_steps': dropped,
            'max_lateness_ms': max_late, 'latency_p50_ms': float(np.percentile(latency, 50)),
            'latency_p99_ms': float(np.percentile(latency, 99)), 'samples': int(ok.sum())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--domain-id', type=int, default=97)
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    with tempfile.TemporaryDirectory() as tmp:
        ls = lockstep(args.seconds, args.domain_id, os.path.join(tmp, 'ls'))
        print(f'lockstep, 1 kHz plant, 4 processes: {ls["steps_per_s"]:.0f} steps/s = '
              f'{ls["real_time_factor"]:.2f} x real time ({ls["steps"]} steps in '
              f'{ls["wall_s"]:.1f} s)')
        for hz in (1000.0, 500.0):
            rt = realtime(args.seconds, hz, args.domain_id, os.path.join(tmp, f'rt{hz:g}'))
            print(f'realtime, 1 kHz plant, controller {hz:g} Hz: late cycles '
                  f'{100 * rt["late_share"]:.2f} % of {rt["plant_steps"]}, dropped '
                  f'{rt["dropped_steps"]}, max lateness {rt["max_lateness_ms"]:.1f} ms; '
                  f'command latency p50 {rt["latency_p50_ms"]:.3f} ms, p99 '
                  f'{rt["latency_p99_ms"]:.3f} ms ({rt["samples"]} samples)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
