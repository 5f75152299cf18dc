#!/usr/bin/env python3
"""Benchmark of where the loop closes (``controller.location`` host or device) against
``twolink mcu-sim`` (the firmware core on a pty, the plant behind it), realtime, 0.5 Hz
tracking with the model feedforward. Printed figures beside baselines measured in the
same run (never a pass/fail test):

* baseline: a bare Python 1 ms sleep loop (share of periods over 2 ms, p99, max), at the
  start and at the end;
* tracking RMSE per joint, host and device location, without stalls;
* host stalls (SIGSTOP of the host's control process: bridge, controller and trajectory)
  of 50, 200 and 500 ms in the middle of the tracking, each location: the device's
  watchdog trips (the virtual MCU's log), underrun ticks (device: from device/terms),
  and the RMSE of the whole run beside the run without stalls.

Host location: the device's watchdog is its default 50 ms, so a stall longer than that
trips it (a latched stop: the rest of that run is at 0 V). Device location: its watchdog
is ``controller.device_watchdog_s`` (1 s) and the trajectory runs ``trajectory.lead_s``
(0.25 s) ahead, a point a tick. ``device-sparse``: the device location with 100 points a
second 2 s ahead (the device interpolates between them) and its watchdog at 2.5 s.

Run with the workspace sourced: ``python benchmarks/device_loop.py [--seconds S]
[--boards sim,qemu] [--locations host,device,device-sparse] [--stalls 0,0.05,...]``.
"""
from __future__ import annotations

import argparse
import tempfile

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from graph_speed import bare_loop
from graph_speed import show_bare
from twolink_core import interfaces
from twolink_core.control.trajectory import Trajectory
from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.device.loop_setup import unpack_terms
from twolink_core.device.protocol import TermsFlags
from twolink_runner.faults import stall_process
from twolink_runner.session import GraphSession

DOMAIN = 95
STALLS_S = (0.0, 0.05, 0.2, 0.5, 1.5)
#: each location's parameters beside the tracking's
LOCATIONS = {
    'host': ['controller.location:=host'],
    'device': ['controller.location:=device'],
    'device-sparse': ['controller.location:=device', 'timing.trajectory_rate_hz:=100.0',
                      'trajectory.lead_s:=2.0', 'controller.device_watchdog_s:=2.5'],
}


def run(board: str, location: str, stall_s: float, seconds: float) -> dict:
    log_dir = tempfile.mkdtemp(prefix=f'twolink-loop-{board}-{location}-')
    overrides = ['trajectory.kind:=sinusoid', 'controller.mode:=pid_friction_feedforward',
                 *LOCATIONS[location]]
    session = GraphSession(overrides=overrides, domain_id=DOMAIN, log_dir=log_dir,
                           hardware=board)
    try:
        states = session.record(interfaces.JOINT_STATES, JointState)
        device_terms = session.record(interfaces.DEVICE_TERMS, Float64MultiArray) \
            if location != 'host' else None
        session.start(timeout_s=60)
        session.run_until_sim_time(seconds / 2, timeout_s=60 + 3 * seconds)
        stalled_s = 0.0
        if stall_s > 0.0:
            # the fault itself, a host stall, timed above the graph's priority
            stalled_s = stall_process(session.graph.node(interfaces.BRIDGE_NODE).pid,
                                      stall_s)
        session.run_until_sim_time(seconds, timeout_s=60 + 3 * seconds)
        underruns = 0
        if device_terms is not None:
            underruns = sum(1 for m in device_terms.messages
                            if unpack_terms(m.data)[1] & TermsFlags.UNDERRUN)
        # the bridge names every latched stop the device reports (both boards); read
        # before the close, once the host stops sending the device trips as it should
        bridge_log = open(session.graph.node(interfaces.BRIDGE_NODE).log_path).read()
    finally:
        session.close()
    stamps = np.array([m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
                       for m in states.messages])
    pos = np.array([list(m.position) for m in states.messages])
    traj = Trajectory(TrajectoryConfig(kind='sinusoid'))
    ref = np.array([traj.sample(t / 1e9).position for t in stamps])
    keep = stamps >= 1e9                           # after the first second
    rmse = np.degrees(np.sqrt(np.mean((ref[keep] - pos[keep]) ** 2, axis=0)))
    trips = bridge_log.count('device disarmed (watchdog)')
    return {'rmse_deg': rmse, 'trips': trips, 'underruns': underruns, 'stalled_s': stalled_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=6.0)
    parser.add_argument('--boards', default='sim',
                        help='comma-separated: sim (the virtual MCU), qemu (the firmware '
                             'on an emulated Cortex-M3)')
    parser.add_argument('--locations', default=','.join(LOCATIONS),
                        help='comma-separated: ' + ', '.join(LOCATIONS))
    parser.add_argument('--stalls', default=','.join(f'{s:g}' for s in STALLS_S),
                        help='host stalls in s, comma-separated (0: none)')
    args = parser.parse_args()
    stalls = [float(s) for s in args.stalls.split(',')]
    show_bare('baseline (bare 1 ms sleep loop)', bare_loop(2.0))
    rows = {}
    for board in args.boards.split(','):
        for location in args.locations.split(','):
            for stall in stalls:
                rows[board, location, stall] = got = run(board, location, stall,
                                                         args.seconds)
                print(f'{board:4s} {location:13s} stall {stall * 1000:4.0f} ms '
                      f'(lasted {got["stalled_s"] * 1000:.0f}): RMSE '
                      f'{got["rmse_deg"][0]:.2f} / {got["rmse_deg"][1]:.2f} deg, watchdog '
                      f'trips {got["trips"]}, underrun ticks {got["underruns"]}', flush=True)
    show_bare('baseline again', bare_loop(2.0))
    for board in args.boards.split(','):
        if (board, 'host', 0.0) in rows and (board, 'device', 0.0) in rows:
            host = rows[board, 'host', 0.0]['rmse_deg']
            device = rows[board, 'device', 0.0]['rmse_deg']
            print(f'{board}: device / host RMSE without stalls: {device[0] / host[0]:.2f} / '
                  f'{device[1] / host[1]:.2f}')


if __name__ == '__main__':
    main()
