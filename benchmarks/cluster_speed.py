#!/usr/bin/env python3
"""A study on a Dask cluster against the same study here, measured in one run.

Prints figures only (no pass/fail): simulated arm-seconds per wall second of one study
(a Monte Carlo of the 0.5 Hz sinusoid, compiled batch) run

* here: :class:`~twolink_core.studies.study.LocalChunks`, every chunk on every core (the baseline);
* on ``local:N`` (N worker processes on this machine, one thread each, started and warmed
  up before the clock starts) with the same chunks;

and the cluster's overhead per chunk: the same study cut into many small chunks against a
few large ones, (wall_small - wall_large) / (chunks_small - chunks_large). Every cluster
run's rows are checked equal to the local run's (printed).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.sim.simulation import Scenario
from twolink_core.studies import study
from twolink_core.studies.cluster import DaskChunks


def same_rows(a, b) -> bool:
    return all(np.array_equal(a.metrics[k], b.metrics[k]) for k in a.metrics) and \
        np.array_equal(a.position, b.position)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--arms', type=int, default=2000)
    parser.add_argument('--duration', type=float, default=4.0)
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 2)
    parser.add_argument('--chunk-arms', type=int, default=250)
    parser.add_argument('--small-chunk-arms', type=int, default=25)
    args = parser.parse_args()
    base = Scenario(duration_s=args.duration, trajectory=TrajectoryConfig(kind='sinusoid'))
    arms = study.build_arms(base, (), study.MonteCarlo(count=args.arms, seed=1))
    work = args.arms * args.duration
    print(f'{args.arms} arms x {args.duration:g} s, {os.cpu_count()} cores')
    study.run_study(arms[:4], threads=os.cpu_count())                  # compile / cache
    t0 = time.perf_counter()
    local = study.run_study(arms, chunk_arms=args.chunk_arms)
    local_s = time.perf_counter() - t0
    print(f'  here, {local.threads} threads, {local.chunks} chunks: '
          f'{work / local_s:10,.0f} arm-s/s  ({local_s:.2f} s)')
    t0 = time.perf_counter()
    with DaskChunks(f'local:{args.workers}') as runner:
        start_s = time.perf_counter() - t0
        warm_s = runner.warm_up()
        walls = {}
        for size in (args.chunk_arms, args.small_chunk_arms):
            t0 = time.perf_counter()
            res = study.run_study(arms, chunk_arms=size, runner=runner)
            walls[size] = (time.perf_counter() - t0, res.chunks)
            print(f'  local:{args.workers} cluster, {res.chunks:4d} chunks: '
                  f'{work / walls[size][0]:10,.0f} arm-s/s  ({walls[size][0]:.2f} s; rows '
                  f'{"equal" if same_rows(local, res) else "DIFFER"})')
    (w_big, c_big), (w_small, c_small) = walls[args.chunk_arms], walls[args.small_chunk_arms]
    per_chunk_ms = 1e3 * (w_small - w_big) / max(1, c_small - c_big)
    print(f'  cluster start {start_s:.2f} s, worker warm-up {warm_s:.2f} s; '
          f'overhead per chunk {per_chunk_ms:.1f} ms')
    print(f'  cluster / here (large chunks): {local_s / w_big:.2f} x')


if __name__ == '__main__':
    main()
