"""Compiled closed loop for many arms: the lockstep schedule of :mod:`twolink_core.sim.simulation`.

:func:`simulate_batch` runs a list of :class:`~twolink_core.sim.simulation.Scenario` (one per
arm; physics, gains and compensator may all differ per arm) through
:func:`twolink_core.loop.kernel.run_arm`, compiled with numba when it is installed
(``parallel``: one arm per thread, every core). The loop's arithmetic is the kernel's,
the same functions the scalar classes and so the node graph call, and numba is not given
``fastmath``: the batch reproduces :func:`~twolink_core.sim.simulation.simulate` - and the
graph - bit for bit by construction (and tested). Without numba the same code runs as
Python. This module only packs the core's config objects into the kernel's rows and
turns the accumulated figures into metrics (:func:`twolink_core.sim.metrics.tracking_figures`).
The LuGre plant is not compiled: :func:`simulate_batch` refuses it, and the study runner
(:mod:`twolink_core.studies.study`) sends those arms to
:func:`~twolink_core.sim.simulation.simulate`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
import time

import numpy as np
from numpy.typing import NDArray

from twolink_core.control.controller import model_row
from twolink_core.errors import ParameterError
from twolink_core.loop import kernel
from twolink_core.loop.codes import ADMITTANCE
from twolink_core.model.dynamics import plant_row
from twolink_core.model.encoder import Encoder
from twolink_core.model.tip_load import TipLoad
from twolink_core.sim.metrics import tracking_figures
from twolink_core.sim.simulation import Scenario
from twolink_core.timing.rates import NS_PER_S

#: Plant friction models the kernel runs (LuGre goes through the scalar simulator).
FRICTION_CODES = {'none': 0, 'stribeck': 1}
HAVE_NUMBA = kernel.HAVE_NUMBA

@dataclass
class BatchResult:
    """Per-arm figures and recorded signals of one batch (python-control style names).

    Metrics have shape (n_arms, 2) (one column per joint): ``rmse_rad`` and
    ``max_error_rad`` of the true angle against the reference over the run,
    ``final_error_rad`` the mean absolute error over the final window,
    ``saturation_fraction`` the share of control samples at full PWM,
    ``final_position_rad`` the angles at the last sample (t = duration - dt). Signals have
    shape (n_arms, n_records, 2), sampled every ``record_period_s``.
    """

    time: NDArray
    position: NDArray
    reference: NDArray
    voltage: NDArray
    rmse_rad: NDArray
    max_error_rad: NDArray
    final_error_rad: NDArray
    saturation_fraction: NDArray
    final_position_rad: NDArray
    duration_s: float
    wall_s: float

    @property
    def n_arms(self) -> int:
        """Number of arms simulated."""
        return int(self.rmse_rad.shape[0])

    @property
    def arm_seconds_per_s(self) -> float:
        """Simulated arm-seconds per wall-clock second."""
        return self.n_arms * self.duration_s / self.wall_s if self.wall_s > 0 else math.inf


def _batch_key(scenario: Scenario) -> tuple:
    """What every arm of one compiled batch must share."""
    return (scenario.timing.plant_period_ns, scenario.timing.control_divisor,
            scenario.n_steps, scenario.plant.substeps, scenario.robot.friction.model)


def compatible(scenario: Scenario) -> bool:
    """Whether :func:`simulate_batch` can run this scenario (not LuGre, no push at the
    tip, not the admittance mode: the compiled kernel has no external load and no force
    estimate; :func:`simulate` has them)."""
    return scenario.robot.friction.model in FRICTION_CODES and \
        not TipLoad.from_config(scenario.plant).scripted and \
        scenario.controller.mode != ADMITTANCE


def warm_up() -> float:
    """Compile the kernel (or load it from numba's cache) now: a tiny batch and one
    identification plant step (:func:`twolink_core.loop.kernel.plant_step`); returns the
    seconds taken. ``python -m twolink_core.sim.batch`` runs it (the set-up does, once)."""
    from twolink_core.model.params import RobotParams
    start = time.perf_counter()
    simulate_batch([Scenario(duration_s=0.002)])
    robot = RobotParams()
    kernel.plant_step(plant_row(robot), kernel.stribeck_row(robot.friction.joint1),
                      kernel.stribeck_row(robot.friction.joint2), True, 1, 1e-3, 0.0, 0.0,
                      0.0, 0.0, 0.0, 0.0)
    return time.perf_counter() - start


def simulate_batch(scenarios: Sequence[Scenario], record_period_s: float | None = None,
                   final_window_s: float = 0.5, threads: int | None = None) -> BatchResult:
    """Run every scenario as one arm of a compiled, parallel batch.

    All arms must share rates, duration, sub-steps and friction model (else a
    ParameterError names the field); anything else may differ. ``record_period_s``
    (default: every plant step) must be a whole number of plant steps.
    """
    if not scenarios:
        raise ParameterError('scenarios', [], 'need at least one arm')
    first = scenarios[0]
    key = _batch_key(first)
    names = ('timing.plant_rate_hz', 'timing.control_rate_hz', 'duration_s',
             'plant.substeps', 'robot.friction.model')
    for scen in scenarios:
        for name, mine, theirs in zip(names, _batch_key(scen), key):
            if mine != theirs:
                raise ParameterError(name, mine, f'must be equal in a batch ({theirs})')
    if first.robot.friction.model not in FRICTION_CODES:
        raise ParameterError('robot.friction.model', first.robot.friction.model,
                             'the compiled batch runs stribeck and none; use simulate()')
    for scen in scenarios:
        if TipLoad.from_config(scen.plant).scripted:
            raise ParameterError('plant.push_force_n', list(scen.plant.push_force_n),
                                 'the compiled batch has no push at the tip; use simulate()')
        if scen.controller.mode == ADMITTANCE:
            raise ParameterError('controller.mode', ADMITTANCE, 'the compiled batch has no '
                                 'force estimate; use simulate()')
    timing = first.timing
    dt = timing.plant_period_s
    n_steps = first.n_steps
    every = 1 if record_period_s is None else int(round(record_period_s / dt))
    if every < 1 or abs(every * dt - (record_period_s or dt)) > 1e-9:
        raise ParameterError('record_period_s', record_period_s,
                             f'must be a positive multiple of the plant step {dt}')
    n_rec = (n_steps + every - 1) // every
    final_from = max(0, n_steps - int(round(final_window_s / dt)))
    n = len(scenarios)
    plant = np.array([plant_row(s.robot) for s in scenarios])
    fric = np.array([[kernel.stribeck_row(s.robot.friction.joint1),
                      kernel.stribeck_row(s.robot.friction.joint2)] for s in scenarios])
    ctrl = np.array([kernel.control_row(s.controller, s.believed_robot) for s in scenarios])
    gains = np.array([[kernel.gain_row(s.controller.joint1),
                       kernel.gain_row(s.controller.joint2)] for s in scenarios])
    comp = np.array([[kernel.stribeck_row(s.controller.compensator.joint1),
                      kernel.stribeck_row(s.controller.compensator.joint2)] for s in scenarios])
    models = np.array([model_row(s.controller, s.believed_robot) for s in scenarios])
    q_init = np.array([s.plant.initial_position_rad for s in scenarios], dtype=float)
    drive = np.array([[s.robot.driver.pwm_max_counts, s.robot.driver.supply_voltage_v]
                      for s in scenarios], dtype=float)
    encoders = [Encoder(s.robot.encoder, timing.plant_period_s) for s in scenarios]  # checks
    encoder = np.array([[e.params.rad_per_count, e.window_steps] for e in encoders],
                       dtype=float)
    rec_q = np.zeros((n, n_rec, 2))
    rec_ref = np.zeros((n, n_rec, 2))
    rec_v = np.zeros((n, n_rec, 2))
    acc = np.zeros((n, len(kernel.METRIC_FIELDS), 2))
    controls = np.zeros(n, dtype=np.int64)
    if kernel.HAVE_NUMBA and threads is not None:
        import numba
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    start = time.perf_counter()
    kernel.run_batch(plant, fric, FRICTION_CODES[first.robot.friction.model] == 1,
                     first.plant.substeps, dt, ctrl, gains, comp, models,
                     timing.control_period_s, timing.control_divisor,
                     np.array([kernel.trajectory_row(s.trajectory) for s in scenarios]),
                     timing.trajectory_divisor, timing.plant_period_ns, n_steps, q_init,
                     drive, encoder, every, final_from, rec_q, rec_ref, rec_v, acc, controls)
    wall = time.perf_counter() - start
    figures = tracking_figures(acc, n_steps, n_steps - final_from, controls)
    return BatchResult(
        time=np.arange(n_rec) * every * timing.plant_period_ns / NS_PER_S,
        position=rec_q, reference=rec_ref, voltage=rec_v,
        rmse_rad=figures['rmse'], max_error_rad=figures['max_error'],
        final_error_rad=figures['final_error'],
        saturation_fraction=figures['saturation_fraction'],
        final_position_rad=acc[:, kernel.M_FINAL_POSITION], duration_s=n_steps * dt,
        wall_s=wall)



if __name__ == '__main__':
    # the set-up runs this once: the kernel compiled into numba's on-disk cache
    warm_up()
