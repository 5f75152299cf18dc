#!/usr/bin/env python3
"""`twolink tune`'s search against the batch simulator's own throughput, in one run.

Prints figures only (no pass/fail): the default search (8 plants, 24 candidates, 8
generations, 4 s runs) - candidates scored per second, time to the tuned result,
simulated arm-seconds per wall second - beside the raw batch throughput of one
generation's arms (384 arms x 4 s, no scoring) measured just before it.
"""
from __future__ import annotations

import time

import numpy as np

from twolink_core.sim.simulation import Scenario
from twolink_core.studies import study
from twolink_core.studies import tuning


def main() -> None:
    config = tuning.TuneConfig()
    base = Scenario()
    plants = tuning.draw_plants(base, config)
    arms = [study.StudyArm({}, tuning.run_kind(tuning.with_gains(p, tuning.table3_gains()),
                                               kind, config.duration_s))
            for _ in range(config.candidates) for p in plants for kind in tuning.KINDS]
    study.run_study(arms[:4])                                      # compile / cache
    t0 = time.perf_counter()
    raw = study.run_study(arms)
    raw_s = time.perf_counter() - t0
    print(f'batch alone: {len(arms)} arms x {config.duration_s:g} s in {raw_s:.2f} s = '
          f'{len(arms) * config.duration_s / raw_s:,.0f} arm-s/s ({raw.threads} threads)')
    t0 = time.perf_counter()
    result = tuning.tune(base, config)
    wall = time.perf_counter() - t0
    print(f'tune: {len(result.evaluations)} candidates in {wall:.2f} s = '
          f'{result.evaluations_per_s:.1f} candidates/s, '
          f'{result.simulated_arm_s / wall:,.0f} arm-s/s '
          f'({100 * (result.simulated_arm_s / wall) / (len(arms) * config.duration_s / raw_s):.0f}'
          ' % of the batch alone)')
    print(f'  score Table 3 {result.table3.score:.3f} -> tuned {result.best.score:.3f}; '
          f'gains {np.round(result.best.gains, 4).tolist()}')


if __name__ == '__main__':
    main()
