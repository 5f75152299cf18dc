#!/usr/bin/env python3
"""Benchmark of the node graph: prints figures beside baselines measured in the same run
(never a pass/fail test).

* baseline: a bare Python 1 ms sleep loop (share of periods over 2 ms, p99, p99.9,
  max), at normal scheduling and at the realtime priority the plant uses, at the start
  and at the end of the run;
* lockstep with the recorder recording every loop topic: simulated seconds per wall
  second for the default (composed, intra-process) arrangement, the same with every
  message over DDS, the isolated one and both under rclpy's SingleThreadedExecutor
  (what every node used before);
* realtime, 1 kHz plant: late plant cycles, dropped steps and the encoder -> voltage
  latency at a probe, at control rates of 1000 and 500 Hz;
* realtime control quality: the 60 deg set point (pid_friction) and 0.5 Hz tracking
  (pid_friction_feedforward), each beside the same case in lockstep;
* the recorder in realtime: every message each publisher sent, against the bag.

Run with the workspace sourced: ``python benchmarks/graph_speed.py [--quick]``.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time

import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from twolink_analysis.analysis import analyze
from twolink_analysis.bagread import read_bag
from twolink_core import interfaces
from twolink_core.timing.rates import LoopTiming
from twolink_core.wire.cdr import header_stamp_ns
from twolink_runner.session import GraphSession

DOMAIN = 97


def bare_loop(seconds: float, priority: int = 0, period_s: float = 0.001) -> dict:
    """A 1 ms sleep loop: how late each wake-up is (what the machine gives any loop)."""
    old = os.sched_getscheduler(0), os.sched_getparam(0)
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except PermissionError:
            return {}
    try:
        start = time.monotonic()
        due = start
        late = []
        while due - start < seconds:
            due += period_s
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            late.append(time.monotonic() - due)
    finally:
        os.sched_setscheduler(0, old[0], old[1])
    late_ms = np.array(late) * 1e3
    return {'over_2ms_pct': 100.0 * float(np.mean(late_ms > 1.0)),
            'p99_ms': float(np.percentile(late_ms, 99)) + 1.0,
            'p999_ms': float(np.percentile(late_ms, 99.9)) + 1.0,
            'max_ms': float(late_ms.max()) + 1.0}


def show_bare(label: str, figures: dict) -> None:
    if not figures:
        print(f'  {label}: not permitted')
        return
    print(f'  {label}: periods over 2 ms {figures["over_2ms_pct"]:.2f} %, period p99 '
          f'{figures["p99_ms"]:.2f} ms, p99.9 {figures["p999_ms"]:.2f} ms, max '
          f'{figures["max_ms"]:.1f} ms')


def progress_seconds(raw: bytes) -> float:
    return header_stamp_ns(raw) / 1e9


def lockstep(seconds: float, tmp: str, arrangement: str | None, executor: str = 'events',
             intra_process: bool = True) -> float:
    """Simulated s per wall s past the first second, with the recorder on every topic."""
    os.environ['TWOLINK_EXECUTOR'] = executor
    os.environ['TWOLINK_INTRA_PROCESS'] = '1' if intra_process else '0'
    try:
        with GraphSession(domain_id=DOMAIN, log_dir=os.path.join(tmp, 'logs'),
                          record_to=os.path.join(tmp, 'bag'), arrangement=arrangement,
                          overrides=[f'plant.stop_after_s:={seconds}']) as session:
            progress = session.record(interfaces.RECORDER_PROGRESS, Clock)
            session.start()
            session.spin_until(lambda: progress.raw and progress_seconds(progress.raw[-1])
                               >= seconds - 0.05, 60 + 60 * seconds, 'the recorder')
    finally:
        os.environ.pop('TWOLINK_EXECUTOR')
        os.environ.pop('TWOLINK_INTRA_PROCESS')
    sim = np.array([progress_seconds(b) for b in progress.raw])
    wall = np.array(progress.received_ns) / 1e9
    keep = sim >= 1.0
    return float((sim[keep][-1] - sim[keep][0]) / (wall[keep][-1] - wall[keep][0]))


def realtime_timing(seconds: float, control_hz: float, tmp: str, probe: bool = False
                    ) -> dict:
    """Late plant cycles (the plant's own log), the encoder sample -> command latency (the
    bridge's own log: no probe scheduling in it) and the share of control samples the
    controller computed. ``probe``: also measure encoder -> voltage at a probe (which
    subscribes two loop topics from another process, and so adds load)."""
    overrides = ['timing.mode:=realtime', f'timing.control_rate_hz:={control_hz}',
                 f'timing.trajectory_rate_hz:={control_hz}']
    with GraphSession(domain_id=DOMAIN, log_dir=os.path.join(tmp, 'logs'),
                      overrides=overrides) as session:
        if probe:
            enc = session.record(interfaces.ENCODER_STATES, JointState)
            volt = session.record(interfaces.VOLTAGE[0], Float64)
        session.start()
        session.spin(seconds)
        arrangement = session.arrangement
    logs = ''.join(open(os.path.join(tmp, 'logs', f)).read()
                   for f in os.listdir(os.path.join(tmp, 'logs')))
    m = re.search(r'steps=(\d+) late=(\d+) dropped=(\d+) max_lateness_ms=([\d.]+)', logs)
    b = re.search(r'samples=(\d+) unanswered=(\d+) latency_p50_ms=([\d.]+) '
                  r'latency_p99_ms=([\d.]+) latency_max_ms=([\d.]+)', logs)
    computed = int(re.search(r'published: \S*joint1/pwm=(\d+)', logs)[1])
    out = {'arrangement': arrangement, 'steps': int(m[1]), 'late': int(m[2]),
           'dropped': int(m[3]), 'max_lateness_ms': float(m[4]),
           'samples': int(b[1]), 'computed': computed, 'bridge_p50_ms': float(b[3]),
           'bridge_p99_ms': float(b[4]), 'bridge_max_ms': float(b[5])}
    if probe:
        enc_t = np.array(enc.received_ns)
        stamps = np.array([header_stamp_ns(r) for r in enc.raw], dtype=np.int64)
        period_ns = int(round(1e9 / control_hz))
        ctl_t = enc_t[stamps % period_ns == 0]
        volt_t = np.array(volt.received_ns)
        idx = np.searchsorted(ctl_t, volt_t) - 1
        ok = idx >= 0
        latency_ms = (volt_t[ok] - ctl_t[idx[ok]]) / 1e6
        out['probe_p50_ms'] = float(np.percentile(latency_ms, 50))
        out['probe_p99_ms'] = float(np.percentile(latency_ms, 99))
    return out


def control_case(mode: str, seconds: float, tmp: str, overrides: list[str]) -> dict:
    """One recorded run analysed like an experiment: per-joint metrics."""
    with GraphSession(domain_id=DOMAIN, log_dir=os.path.join(tmp, 'logs'),
                      record_to=os.path.join(tmp, 'bag'),
                      overrides=[f'timing.mode:={mode}', f'plant.stop_after_s:={seconds}']
                      + overrides) as session:
        states = session.record(interfaces.JOINT_STATES, JointState)
        session.start()
        session.run_until_sim_time(seconds, timeout_s=60 + 60 * seconds)
        session.settle_last_step()        # plant/idle: the last step is out and answered
        del states
    result = analyze(os.path.join(tmp, 'bag'), os.path.join(tmp, 'analysis'), title=mode)
    return result.metrics


def recorder_loss(seconds: float, tmp: str) -> dict:
    """Realtime, nothing pacing the plant: each publisher's count against the bag's."""
    bag = os.path.join(tmp, 'bag')
    with GraphSession(domain_id=DOMAIN, log_dir=os.path.join(tmp, 'logs'), record_to=bag,
                      overrides=['timing.mode:=realtime',
                                 f'plant.stop_after_s:={seconds}']) as session:
        session.start()
        # the run's length, then plant/idle (its last step out and answered): the nodes'
        # exits wait for the recorder's acknowledgements
        session.settle_last_step(timeout_s=seconds + 60.0)
    logs = ''.join(open(os.path.join(tmp, 'logs', f)).read()
                   for f in os.listdir(os.path.join(tmp, 'logs')))
    sent: dict[str, int] = {}
    for line in re.findall(r'published: (.*)', logs):
        for item in line.split(', '):
            topic, count = item.rsplit('=', 1)
            sent[topic] = sent.get(topic, 0) + int(count)
    got = read_bag(bag).counts
    return {topic: (count, got.get(topic, 0)) for topic, count in sorted(sent.items())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='per timing case')
    parser.add_argument('--recorder-seconds', type=float, default=60.0)
    parser.add_argument('--quick', action='store_true', help='short cases (a smoke run)')
    args = parser.parse_args()
    if args.quick:
        args.seconds, args.recorder_seconds = 4.0, 5.0
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    priority = LoopTiming().realtime_priority
    print('baseline: bare Python 1 ms sleep loop on this machine, now')
    show_bare('normal scheduling', bare_loop(5.0))
    show_bare(f'SCHED_FIFO {priority}', bare_loop(5.0, priority))
    with tempfile.TemporaryDirectory() as root:
        def tmp(name: str) -> str:
            return os.path.join(root, name)
        print('lockstep, 1 kHz plant, recorder on every loop topic (simulated s per wall s)')
        for label, arrangement, executor, intra in (
                ('composed (default), EventsExecutor, intra-process', None, 'events', True),
                ('composed, EventsExecutor, every message over DDS '
                 '(TWOLINK_INTRA_PROCESS=0)', None, 'events', False),
                ('isolated, EventsExecutor', 'isolated', 'events', True),
                ('composed, SingleThreadedExecutor, intra-process', None, 'single', True),
                ('isolated, SingleThreadedExecutor (the first graph)', 'isolated',
                 'single', True)):
            rate = lockstep(args.seconds, tmp(f'ls_{arrangement}_{executor}_{intra}'),
                            arrangement, executor, intra)
            print(f'  {label}: {rate:.2f} x real time')
        print('realtime, 1 kHz plant, default arrangement')
        for hz in (1000.0, 500.0):
            rt = realtime_timing(args.seconds, hz, tmp(f'rt{hz:g}'))
            print(f'  controller {hz:g} Hz ({rt["arrangement"]}): late cycles '
                  f'{100 * rt["late"] / max(rt["steps"], 1):.2f} % of {rt["steps"]}, dropped '
                  f'{rt["dropped"]}, max lateness {rt["max_lateness_ms"]:.1f} ms')
            print(f'    encoder sample -> command, at the bridge: p50 {rt["bridge_p50_ms"]:.2f} '
                  f'ms, p99 {rt["bridge_p99_ms"]:.2f} ms, max {rt["bridge_max_ms"]:.1f} ms; '
                  f'controller computed {rt["computed"]} of {rt["samples"]} control samples '
                  '(the rest were skipped for a newer one)')
        rt = realtime_timing(args.seconds, 1000.0, tmp('rt_probe'), probe=True)
        print(f'  controller 1000 Hz, with a probe on the encoder and voltage topics: late '
              f'cycles {100 * rt["late"] / max(rt["steps"], 1):.2f} %; encoder -> voltage at '
              f'the probe p50 {rt["probe_p50_ms"]:.2f} ms, p99 {rt["probe_p99_ms"]:.2f} ms '
              f'(bridge p99 {rt["bridge_p99_ms"]:.2f} ms)')
        print('control quality, realtime beside lockstep (same settings)')
        cases = (('set point 60 deg, pid_friction, steady-state error', 5.0,
                  ['controller.mode:=pid_friction', 'trajectory.kind:=step'],
                  'steady_state_error_deg'),
                 ('0.5 Hz tracking, pid_friction_feedforward, RMSE', 4.0,
                  ['controller.mode:=pid_friction_feedforward',
                   'trajectory.kind:=sinusoid'], 'rmse_deg'))
        for label, seconds, overrides, key in cases:
            figures = {}
            for mode in ('lockstep', 'realtime'):
                metrics = control_case(mode, seconds, tmp(f'q_{key}_{mode}'), overrides)
                figures[mode] = [metrics[j][key] for j in interfaces.JOINT_NAMES]
            print(f'  {label}: realtime {figures["realtime"][0]:.3f} / '
                  f'{figures["realtime"][1]:.3f} deg, lockstep {figures["lockstep"][0]:.3f} / '
                  f'{figures["lockstep"][1]:.3f} deg (joint 1 / 2)')
        print(f'recorder in realtime, {args.recorder_seconds:g} s at the full graph rate '
              '(sent by each publisher / in the bag)')
        counts = recorder_loss(args.recorder_seconds, tmp('loss'))
        lost = sum(max(0, s - g) for s, g in counts.values())
        for topic, (sent, got) in counts.items():
            print(f'  {topic}: {sent} / {got}')
        print(f'  lost: {lost}')
    print('baseline again, at the end')
    show_bare('normal scheduling', bare_loop(5.0))
    show_bare(f'SCHED_FIFO {priority}', bare_loop(5.0, priority))
    return 0


if __name__ == '__main__':
    sys.exit(main())
