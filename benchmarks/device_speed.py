#!/usr/bin/env python3
"""Benchmark of the graph against the device: the serial driver bridge, controller and
trajectory in realtime against ``twolink mcu-sim`` (the firmware core on a pty), at each
supported stream rate. Printed figures beside a baseline measured in the same run (never
a pass/fail test):

* baseline: a bare Python sleep loop at the stream period (share of periods over twice
  the period, p99, max), at the start and at the end;
* frames per second each way (STATE device -> host, CMD host -> device), from the
  virtual MCU's own counts over the run;
* encoder-to-PWM latency through the graph: from the bridge publishing a STATE's
  encoder sample to the controller's command for it arriving back (median, p99);
* late cycles against the device: the share of its timer ticks, while armed, with no new
  frame from the host since the previous tick; and the share of samples the controller
  did not answer (the bridge then resent the last command);
* the 60 deg set point's error at the end, beside lockstep's 0.10 / 0.07 deg.

Run with the workspace sourced: ``python benchmarks/device_speed.py [--seconds S]``.
"""
from __future__ import annotations

import argparse
import glob
import re
import tempfile

import numpy as np
from sensor_msgs.msg import JointState

from graph_speed import bare_loop
from twolink_core import interfaces
from twolink_core.control.trajectory import TrajectoryConfig
from twolink_runner.session import GraphSession

DOMAIN = 96
RATES_HZ = (1000, 500)


def stats_line(text: str, key: str) -> dict:
    """``key: a=1 b=2`` fields of the last such line."""
    lines = [ln for ln in text.splitlines() if key in ln]
    if not lines:
        return {}
    return {k: float(v) for k, v in re.findall(r'(\w+)=([-0-9.]+)', lines[-1])}


def run_rate(rate_hz: int, seconds: float) -> dict:
    log_dir = tempfile.mkdtemp(prefix=f'twolink-device-{rate_hz}-')
    overrides = [f'timing.plant_rate_hz:={float(rate_hz)}',
                 f'timing.control_rate_hz:={float(rate_hz)}',
                 f'timing.trajectory_rate_hz:={float(rate_hz)}', 'trajectory.kind:=step']
    session = GraphSession(overrides=overrides, domain_id=DOMAIN, log_dir=log_dir,
                           hardware='sim')
    try:
        states = session.record(interfaces.JOINT_STATES, JointState)
        session.start(timeout_s=60)
        session.run_until_sim_time(seconds, timeout_s=60 + 3 * seconds)
        # the run's trips, read before the close: the device trips once the host stops
        trips = open(session.mcu.log_path).read().count('watchdog tripped')
    finally:
        session.close()
    mcu = stats_line(open(session.mcu.log_path).read(), 'stats:')
    bridge_text = ''.join(open(p).read() for p in glob.glob(f'{log_dir}/*.log'))
    rt = stats_line(bridge_text, 'realtime stats:')
    dev = stats_line(bridge_text, 'device stats:')
    pos = np.array([list(m.position) for m in states.messages[-rate_hz:]])
    target = np.array([TrajectoryConfig().joint1.target_rad,
                       TrajectoryConfig().joint2.target_rad])
    return {'state_per_s': mcu['frames_out'] / mcu['seconds'],
            'cmd_per_s': mcu['frames_in'] / mcu['seconds'],
            'late_share': mcu['late_share'], 'p50_ms': rt['latency_p50_ms'],
            'p99_ms': rt['latency_p99_ms'], 'max_ms': rt['latency_max_ms'],
            'unanswered_share': rt['unanswered'] / max(1.0, rt['samples']),
            'resent': dev.get('cycles_resent', float('nan')),
            'error_deg': np.degrees(np.abs(target - pos).mean(axis=0)),
            'trips': trips}


def show_bare(label: str, period_s: float, figures: dict) -> None:
    print(f'  {label}: periods over {2 * period_s * 1e3:g} ms '
          f'{figures["over_2ms_pct"]:.2f} %, p99 {figures["p99_ms"]:.2f} ms, '
          f'max {figures["max_ms"]:.1f} ms')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    args = parser.parse_args()
    for rate in RATES_HZ:
        period = 1.0 / rate
        base = bare_loop(10.0, period_s=period) if period == 0.001 else None
        if base is not None:
            print('baseline: bare Python 1 ms sleep loop, now')
            show_bare('normal priority', period, base)
        fig = run_rate(rate, args.seconds)
        print(f'{rate} Hz stream, {args.seconds:g} s, against the virtual MCU:')
        print(f'  frames/s: STATE device->host {fig["state_per_s"]:.0f}, CMD host->device '
              f'{fig["cmd_per_s"]:.0f}')
        print(f'  encoder -> PWM latency through the graph: p50 {fig["p50_ms"]:.2f} ms, '
              f'p99 {fig["p99_ms"]:.2f} ms, max {fig["max_ms"]:.1f} ms')
        print(f'  late cycles at the device: {100 * fig["late_share"]:.1f} % of armed '
              f'ticks without a new frame; controller missed '
              f'{100 * fig["unanswered_share"]:.1f} % of samples ({fig["resent"]:.0f} '
              f'cycles answered by the bridge\'s resend); device watchdog trips '
              f'{fig["trips"]}')
        print(f'  60 deg set point, mean error over the last second: '
              f'{fig["error_deg"][0]:.3f} / {fig["error_deg"][1]:.3f} deg '
              '(lockstep 0.10 / 0.07)')
    print('baseline again, at the end')
    show_bare('normal priority', 0.001, bare_loop(10.0))


if __name__ == '__main__':
    main()
