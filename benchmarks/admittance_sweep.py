#!/usr/bin/env python3
"""Sweep of the admittance settings against the issue's four aims, on the offline loop
(which the graph equals bit for bit): the arm at (-90, 90) deg in mode admittance with
the experiment's settings (``twolink_runner.experiments.admittance_defaults``), a push
at the tip from 3 s for 3 s, 11 s in all, for each virtual stiffness K, damping ratio
zeta (D = 2 zeta sqrt(K M)), virtual mass M and push.

Per run, through ``twolink_core.control.admittance.push_response``: the estimate 100 ms
after the step within 10 % of the push, the tip over the push's last second within 10 %
of F / K, its peak to peak over the last 0.5 s within 10 % of F / K (no limit cycle),
and back within 1 mm of the target from 2 s after the release to the end; also whether
the virtual system's own offset was back within 1 mm then (the admitted reference the
offline loop records), which tells the standstill rule's part from the
set-point controller's. Settings the delay rule refuses are counted as refused; the
counts are printed for every setting and for those whose F / K lies within the offset
limit and whose slowest virtual pole decays at 4 rad/s or faster (the range the README
states).

Run with the workspace sourced: ``python benchmarks/admittance_sweep.py [--set NAME:=V
...] [--jobs N] [--json FILE]`` (about 30 s on two cores).
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
from multiprocessing import Pool

import numpy as np

STIFFNESS_N_PER_M = (20.0, 40.0, 60.0, 100.0)
DAMPING_RATIOS = (0.7, 1.0, 1.5)
MASSES_KG = (1.5, 3.0)
PUSHES_N = ((0.0, -3.0), (0.0, 3.0), (0.0, -2.0), (3.0, 0.0), (-3.0, 0.0))
PUSH_AT_S, PUSH_FOR_S, END_S = 3.0, 3.0, 11.0
#: the README's range: the slowest virtual pole at least this fast (the offset F / K
#: back within 1 mm in 2 s needs about this) and F / K within the offset limit
MIN_DECAY_RATE_PER_S = 4.0


def slowest_decay_per_s(k: float, zeta: float, m: float) -> float:
    """The decay rate of the virtual system's slower mode: zeta w_n when underdamped,
    w_n (zeta - sqrt(zeta^2 - 1)) otherwise."""
    w = math.sqrt(k / m)
    return w * (zeta - math.sqrt(zeta * zeta - 1.0)) if zeta >= 1.0 else zeta * w


def run(case: tuple) -> dict:
    """One setting and push: the four measures and the admitted offset's return."""
    from twolink_core.control.admittance import simulated_push_response
    from twolink_core.errors import ParameterError
    from twolink_core.model.kinematics import forward
    from twolink_core.parameter_file import build_scenario
    from twolink_core.sim.simulation import simulate
    from twolink_runner.experiments import admittance_defaults
    k, zeta, m, force, extra = case
    d = 2.0 * zeta * math.sqrt(k * m)
    row = {'k': k, 'zeta': zeta, 'm': m, 'force_n': list(force)}
    axes = [f'controller.admittance.{a}.{name}:={value}' for a in 'xy' for name, value in
            (('mass_kg', m), ('damping_n_s_per_m', d), ('stiffness_n_per_m', k))]
    try:
        scenario = build_scenario(None, [*admittance_defaults(), *extra, *axes,
                                         f'plant.push_force_n:={list(force)}',
                                         f'plant.push_start_s:={PUSH_AT_S}',
                                         f'plant.push_duration_s:={PUSH_FOR_S}'], END_S)
    except ParameterError as err:
        return {**row, 'refused': str(err)}
    res = simulate(scenario)
    r = simulated_push_response(scenario, res)
    arm = scenario.robot.arm
    links = (arm.link1_length_m, arm.link2_length_m)

    def tip(q):
        return np.stack(forward(q[:, 0], q[:, 1], *links), axis=1)

    nominal = tip(res.reference_position)
    admitted = tip(res.parts['admittance_position'])
    back = res.time >= PUSH_AT_S + PUSH_FOR_S + 2.0
    offset_back = np.hypot(*(admitted - nominal)[back].T).max()
    return {**row, 'estimate_error_percent': r.estimate_error_percent,
            'steady_error_percent': r.steady_error_percent,
            'peak_to_peak_m': r.steady_peak_to_peak_m,
            'f_over_k_m': math.hypot(*r.expected_offset_m),
            'returned_within_m': r.returned_within_m,
            'offset_returned_within_m': float(offset_back)}


AIMS = {'estimate': lambda o: o['estimate_error_percent'] <= 10.0,
        'displacement': lambda o: o['steady_error_percent'] <= 10.0,
        'no limit cycle': lambda o: o['peak_to_peak_m'] <= 0.1 * o['f_over_k_m'],
        'back within 1 mm': lambda o: o['returned_within_m'] <= 1e-3}


def summary(label: str, rows: list[dict]) -> str:
    ran = [o for o in rows if 'refused' not in o]
    counts = ', '.join(f'{name} {sum(map(aim, ran))}' for name, aim in AIMS.items())
    every = sum(all(aim(o) for aim in AIMS.values()) for o in ran)
    offset = sum(o['offset_returned_within_m'] <= 1e-3 for o in ran)
    worst = max((o['returned_within_m'] for o in ran), default=math.nan) * 1e3
    return (f'{label}: {len(rows)} settings, {len(rows) - len(ran)} refused, {len(ran)} '
            f'run; {counts}; all four {every}; the virtual offset back within 1 mm '
            f'{offset}; the worst return {worst:.2f} mm')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE',
                        help='a further setting for every run')
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--json', help='write every run here')
    args = parser.parse_args(argv)
    cases = [(k, z, m, f, tuple(args.set)) for k, z, m, f in
             itertools.product(STIFFNESS_N_PER_M, DAMPING_RATIOS, MASSES_KG, PUSHES_N)]
    with Pool(args.jobs) as pool:
        rows = pool.map(run, cases)
    if args.json:
        with open(args.json, 'w') as out:
            json.dump(rows, out, indent=1)
    print(summary('every setting', rows))
    stated = [o for o in rows if slowest_decay_per_s(o['k'], o['zeta'], o['m'])
              >= MIN_DECAY_RATE_PER_S and 'refused' not in o and
              o['f_over_k_m'] < 0.1]
    print(summary(f'slowest pole >= {MIN_DECAY_RATE_PER_S:g}/s, F / K within the offset '
                  'limit', stated))
    for o in rows:
        if 'refused' not in o and not all(aim(o) for aim in AIMS.values()):
            missed = [name for name, aim in AIMS.items() if not aim(o)]
            print(f"  K {o['k']:g} zeta {o['zeta']:g} M {o['m']:g} F {o['force_n']}: "
                  f"missed {', '.join(missed)} (estimate "
                  f"{o['estimate_error_percent']:.1f} %, displacement "
                  f"{o['steady_error_percent']:.1f} %, back "
                  f"{o['returned_within_m'] * 1e3:.2f} mm)")
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
