#!/usr/bin/env python3
"""What the batch simulator would gain from LLVM's fast-math, and what it would lose.

Prints figures only (no pass/fail). The same kernel source
(:mod:`twolink_core.loop.kernel`) compiled twice in one run: as the batch runs it (numba
without ``fastmath``: bit for bit the scalar classes and the graph), and with
``fastmath=True`` on every function (contraction into FMA, reassociation, no NaN/inf
checks). Both run the same Monte Carlo study (masses +-10 %, friction +-20 %, 1 SD) on
the 0.5 Hz sinusoid (the arms always move) and on the 60 deg set point (they settle and
stick); printed: arm-seconds per wall second of each, and how far each arm's recorded
angles (every plant step) end up from the exact path's.

Issue 22 asked for a fast path within 1e-9 rad of the exact one. A last-bit difference
stays a last-bit difference while the arm moves, but where it decides an encoder count
or whether a joint sticks, the two runs part (a count is 0.96 mrad here). The fast
functions are made for this benchmark only, from the kernel's code objects with their
own globals and no on-disk cache (numba's cache index does not key on fastmath).
"""
from __future__ import annotations

import argparse
import math
import os
import types

import numpy as np

from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.loop import kernel
from twolink_core.sim import batch
from twolink_core.sim.simulation import Scenario
from twolink_core.studies.study import MonteCarlo
from twolink_core.studies.study import build_arms


def fastmath_run_batch():
    """The kernel's ``run_batch``, every function it calls compiled with fastmath."""
    import numba
    kernel.compile_kernel()
    space = dict(vars(kernel))
    options = dict(fastmath=True, error_model='numpy')

    def remade(func):
        return types.FunctionType(func.__code__, space, func.__name__, func.__defaults__,
                                  func.__closure__)
    for func in kernel._JITABLE:
        space[func.__name__] = numba.njit(inline='always', **options)(remade(func))
    for name, (func, extra) in kernel._COMPILED.items():
        space[name] = numba.njit(**options, **extra)(remade(func))
    space['prange'] = numba.prange
    return space['run_batch']


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--arms', type=int, default=1000)
    parser.add_argument('--seconds', type=float, default=5.0, help='simulated s per arm')
    parser.add_argument('--repeats', type=int, default=3, help='best of')
    parser.add_argument('--seed', type=int, default=1, help='Monte Carlo seed')
    args = parser.parse_args()
    exact = kernel.compile_kernel()['run_batch']
    fast = fastmath_run_batch()
    print(f'machine: {os.cpu_count()} cores; {args.arms} Monte Carlo arms (seed '
          f'{args.seed}) x {args.seconds:g} s at 1 kHz, best of {args.repeats}')
    print(f'{"case":34s} {"arm-s/s":>9s} {"x exact":>8s} {"max |dq| rad":>13s} '
          f'{"arms > 1e-9 rad":>16s}')
    try:
        for kind in ('sinusoid', 'step'):
            base = Scenario(duration_s=args.seconds, trajectory=TrajectoryConfig(kind=kind))
            arms = [a.scenario for a in build_arms(base, (), MonteCarlo(count=args.arms,
                                                                         seed=args.seed))]
            runs = {}
            for label, function in (('exact', exact), ('fastmath', fast)):
                kernel.run_batch = function
                batch.simulate_batch(arms[:2], record_period_s=0.01)          # compile
                best, result = math.inf, None
                for _ in range(args.repeats):
                    result = batch.simulate_batch(arms, record_period_s=0.001)
                    best = min(best, result.wall_s)
                runs[label] = (args.arms * args.seconds / best, result)
            apart = np.abs(runs['exact'][1].position
                           - runs['fastmath'][1].position).max(axis=(1, 2))
            for label, (rate, _) in runs.items():
                case = f'{"tracking" if kind == "sinusoid" else "set point"}, {label}'
                tail = '' if label == 'exact' else \
                    f' {apart.max():13.2e} {int((apart > 1e-9).sum()):9d} of {args.arms}'
                print(f'{case:34s} {rate:9,.0f} {rate / runs["exact"][0]:8.2f}{tail}')
    finally:
        kernel.run_batch = exact


if __name__ == '__main__':
    main()
