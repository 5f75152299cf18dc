#!/usr/bin/env python3
"""The friction and gravity identification's accuracy against its time of motion, offline,
over plants it does not know (``twolink_core.ident.trial``): random plants (seeds), flat
dips (Fc 2 % below Fs on every side) and a plant with 30 % more friction than Table 2.

Prints figures only (no pass/fail): per plant the motion and every parameter's error,
then the worst per parameter kind beside the issue's aims, for each plan given.

    python benchmarks/identification_plans.py                          # the default plan
    python benchmarks/identification_plans.py --plan runs_together=false --plan settle_s=0.3
    python benchmarks/identification_plans.py --seeds 1,2,3 --flat 3 --workers 2

A ``--plan`` is one plan (comma-separated ``name=value`` of IdentificationPlan); give it
more than once to compare plans on the same plants in one run.
"""
from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import math
import os
import time

from twolink_core.ident import program
from twolink_core.ident import trial
from twolink_core.sim.simulation import Scenario
from twolink_core.studies.study import _scaled_friction

#: the issue's aims, percent
AIMS = {'fs': 5.0, 'fc': 5.0, 'fv': 5.0, 'vs': 5.0, 'gravity': 2.0}


def plan_from(text: str) -> program.IdentificationPlan:
    values = {}
    for item in filter(None, text.split(',')):
        name, _, raw = item.partition('=')
        if raw.lower() in ('true', 'false'):
            values[name] = raw.lower() == 'true'
        elif ':' in raw:
            values[name] = tuple(float(x) for x in raw.split(':'))
        else:
            for kind in (int, float, str):
                try:
                    values[name] = kind(raw)
                    break
                except ValueError:
                    continue
    return program.IdentificationPlan(**values)


def plant(name: str) -> Scenario:
    kind, _, seed = name.partition(':')
    if kind == 'seed':
        return trial.random_plant(int(seed))
    if kind == 'flat':
        return trial.random_plant(int(seed), flat_dip=0.02)
    base = Scenario(duration_s=1.0)
    return base.replace(robot=_scaled_friction(base.robot, (1.3, 1.3)),
                        controller_model=base.robot)


def one(job: tuple) -> tuple:
    plan_text, name = job
    os.environ.setdefault('NUMBA_NUM_THREADS', '1')
    scenario = plant(name)
    t0 = time.perf_counter()
    result, record = trial.identify_offline(scenario, plan_from(plan_text))
    wall = time.perf_counter() - t0
    unresolved = {(u.joint, u.side) for u in result.unresolved_vs}
    errors = trial.errors_percent(result, scenario.robot)
    for j, side in unresolved:                   # reported as such: not an error figure
        errors.pop(f'joint{j + 1}.vs_{side}', None)
    failed = [p for p in result.problems if 'not used' not in p and
              'vs not identifiable' not in p]
    return plan_text, name, float(record.time[-1]), wall, errors, failed, len(unresolved)


def kind_of(key: str) -> str:
    return 'gravity' if key.startswith('gravity') else key.split('.')[-1][:2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--plan', action='append', default=None,
                        help='name=value,... of IdentificationPlan (repeatable)')
    parser.add_argument('--seeds', default='1,2,3,4,5,6,7,8,9')
    parser.add_argument('--flat', default='1,2,3', help='seeds drawn with a flat dip')
    parser.add_argument('--no-heavy', action='store_true',
                        help='leave out the plant with 30 %% more friction')
    parser.add_argument('--workers', type=int, default=2)
    args = parser.parse_args()
    plans = args.plan or ['']
    names = [f'seed:{s}' for s in filter(None, args.seeds.split(','))]
    names += [f'flat:{s}' for s in filter(None, args.flat.split(','))]
    names += [] if args.no_heavy else ['heavy']
    for text in plans:
        plan_from(text)                                     # a bad plan stops here
    jobs = [(text, name) for text in plans for name in names]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(one, jobs))
    for text in plans:
        rows = [r for r in results if r[0] == text]
        print(f'\nplan: {text or "default"}')
        worst = {k: 0.0 for k in AIMS}
        for _, name, motion, wall, errors, failed, unresolved in rows:
            for key, err in errors.items():
                worst[kind_of(key)] = max(worst[kind_of(key)], abs(err))
            top = max(errors, key=lambda k: abs(errors[k])) if errors else '-'
            print(f'  {name:8s} motion {motion:6.1f} s (offline {wall:5.1f} s wall) '
                  f'worst {top} {errors.get(top, math.nan):+.2f} %, vs unresolved '
                  f'{unresolved}' + (f'  FAILED: {failed}' if failed else ''))
        motions = [r[2] for r in rows]
        print(f'  motion {min(motions):.0f}-{max(motions):.0f} s; worst ' + ', '.join(
            f'{k} {v:.1f} % (aim {AIMS[k]:g})' + ('' if v <= AIMS[k] else ' MISSED')
            for k, v in worst.items()))


if __name__ == '__main__':
    main()
