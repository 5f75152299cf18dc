"""Studies over many arms: gain sweeps, plant/model mismatch and Monte Carlo (no ROS).

A study is a base :class:`~twolink_core.sim.simulation.Scenario` plus

* sweeps ``NAME=START:STOP:N`` (or ``NAME=V1,V2,...``), crossed into a grid. ``NAME`` is
  a dotted scenario parameter (``controller.joint1.p``, ``timing.control_rate_hz``,
  ``robot.arm.payload_mass_kg``: the arm really is like that, and the controller knows it),
  ``true.<robot parameter>`` (only the simulated plant changes; the controller keeps the
  base model, e.g. an unknown payload), or one of :data:`MISMATCH_KNOBS`: the plant's
  friction or masses off by a percentage from what the compensator and feedforward assume;
* a Monte Carlo count: at every grid point, ``n`` plants whose link masses and joint
  friction are drawn around the base values (normal, relative standard deviations), the
  controller still holding the base model.

:func:`run_study` runs every arm through the compiled batch (:mod:`twolink_core.sim.batch`),
in chunks so that it can report progress, and the LuGre plant (not compiled) through
:func:`~twolink_core.sim.simulation.simulate` in a process pool. The result is a table, one
row per arm: the study's inputs, then the metrics.
"""
from __future__ import annotations

from collections.abc import Callable
from collections.abc import Iterator
from collections.abc import Sequence
import concurrent.futures
from dataclasses import dataclass
from itertools import product
import math
import os
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twolink_core.config import Config
from twolink_core.config import flatten
from twolink_core.config import spec
from twolink_core.errors import ParameterError
from twolink_core.model.params import RobotParams
from twolink_core.sim.batch import BatchResult
from twolink_core.sim.batch import compatible
from twolink_core.sim.batch import simulate_batch
from twolink_core.sim.batch import warm_up
from twolink_core.sim.metrics import series_figures
from twolink_core.sim.simulation import Scenario
from twolink_core.sim.simulation import simulate
from twolink_core.units import DEG_PER_RAD

#: Plant-only changes in percent: the controller's compensator and model stay at the base.
MISMATCH_KNOBS = {
    'plant_friction_error_pct': 'plant friction (Fs, Fc, Fv of both joints, both sides) '
                                'this many percent above what the compensator assumes',
    'plant_mass_error_pct': 'plant link, elbow-motor and payload masses this many percent '
                            'above the controller model',
}
TRUE_PREFIX = 'true.'
MAX_ARMS = 1_000_000


@dataclass(frozen=True)
class Sweep:
    """One study axis: a parameter name and the values it takes."""

    name: str
    values: tuple[float, ...]


def parse_sweep(text: str) -> Sweep:
    """``NAME=START:STOP:N`` (N evenly spaced values, ends included) or ``NAME=V1,V2,...``."""
    name, sep, spec_text = text.partition('=')
    name = name.strip()
    if not sep or not name:
        raise ParameterError('--sweep', text, 'must be NAME=START:STOP:N or NAME=V1,V2,...')
    try:
        if ':' in spec_text:
            parts = spec_text.split(':')
            if len(parts) != 3:
                raise ValueError
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1:
                raise ParameterError('--sweep', text, 'N must be at least 1')
            values = tuple(float(v) for v in np.linspace(start, stop, count))
        else:
            values = tuple(float(v) for v in spec_text.split(','))
    except ValueError:
        raise ParameterError('--sweep', text, 'must be NAME=START:STOP:N or '
                             'NAME=V1,V2,... with numbers') from None
    if not values or not all(math.isfinite(v) for v in values):
        raise ParameterError('--sweep', text, 'values must be finite numbers')
    return Sweep(name, values)


def _set_path(tree: dict, dotted: str, value: Any, what: str) -> None:
    node = tree
    *parents, leaf = dotted.split('.')
    for part in parents:
        child = node.get(part)
        if not isinstance(child, dict):
            raise ParameterError(what, dotted, 'unknown parameter (see `twolink params`)')
        node = child
    if leaf not in node or isinstance(node[leaf], dict):
        raise ParameterError(what, dotted, 'unknown parameter (see `twolink params`)')
    old = node[leaf]
    if isinstance(old, bool):
        raise ParameterError(what, dotted, 'is true/false: not a sweepable number')
    if isinstance(old, int) and float(value).is_integer():
        value = int(value)
    elif isinstance(old, str) or isinstance(old, list):
        raise ParameterError(what, dotted, 'is not a number')
    node[leaf] = value


def _scaled_friction(robot: RobotParams, factors: Sequence[float]) -> RobotParams:
    """Joint 1's Fs, Fc, Fv (both sides) times ``factors[0]``, joint 2's times ``factors[1]``."""
    fr = robot.friction
    joints = []
    for joint, factor in zip((fr.joint1, fr.joint2), factors):
        changes = {f'{k}_{side}': getattr(joint, f'{k}_{side}') * factor
                   for k in ('fs', 'fc', 'fv') for side in ('pos', 'neg')}
        joints.append(joint.replace(**changes))
    return robot.replace(friction=fr.replace(joint1=joints[0], joint2=joints[1]))


def _scaled_mass(robot: RobotParams, factor: float) -> RobotParams:
    arm = robot.arm
    return robot.replace(arm=arm.replace(
        link_density_kg_m3=arm.link_density_kg_m3 * factor,
        elbow_motor_mass_kg=arm.elbow_motor_mass_kg * factor,
        payload_mass_kg=arm.payload_mass_kg * factor))


def apply(scenario: Scenario, name: str, value: float) -> Scenario:
    """The scenario with study parameter ``name`` set to ``value`` (validated)."""
    if name in MISMATCH_KNOBS:
        if not value > -100.0:
            raise ParameterError(name, value, 'must be > -100 %')
        belief = scenario.believed_robot
        factor = 1.0 + value / 100.0
        robot = (_scaled_friction(scenario.robot, (factor, factor))
                 if name == 'plant_friction_error_pct' else _scaled_mass(scenario.robot, factor))
        return scenario.replace(robot=robot, controller_model=belief)
    if name.startswith(TRUE_PREFIX):
        path = name[len(TRUE_PREFIX):]
        if not path.startswith('robot.'):
            raise ParameterError(name, value, 'true. applies to robot.* parameters only')
        tree = scenario.robot.to_dict()
        _set_path({'robot': tree}, path, value, '--sweep')
        return scenario.replace(robot=RobotParams.from_dict(tree, 'robot.'),
                                controller_model=scenario.believed_robot)
    tree = scenario.to_dict()
    if name.startswith('controller_model.') and scenario.controller_model is None:
        tree['controller_model'] = scenario.robot.to_dict()
    _set_path(tree, name, value, '--sweep')
    return Scenario.from_dict(tree)


@dataclass(frozen=True)
class MonteCarlo(Config):
    """Uncertain plants around the base: relative standard deviations, normal draws."""

    count: int = spec(0, 'Plants drawn at every grid point (0: none)', lo=0, hi=MAX_ARMS)
    mass_sd_pct: float = spec(10.0, 'Relative standard deviation of the link, elbow-motor '
                              'and payload masses (one factor per plant)', lo=0.0, hi=50.0,
                              unit='%')
    friction_sd_pct: float = spec(20.0, 'Relative standard deviation of each joint\'s '
                                  'friction (Fs, Fc, Fv scaled together)', lo=0.0, hi=50.0,
                                  unit='%')
    seed: int = spec(1, 'Random seed (the same seed draws the same plants)', lo=0,
                     hi=2 ** 32 - 1)


@dataclass
class StudyArm:
    """One arm of a study: the inputs that made it, and its scenario."""

    inputs: dict[str, float]
    scenario: Scenario


def build_arms(base: Scenario, sweeps: Sequence[Sweep] = (),
               monte_carlo: MonteCarlo | None = None) -> list[StudyArm]:
    """Cross the sweeps into a grid; at every grid point, draw the Monte Carlo plants."""
    names = [s.name for s in sweeps]
    if len(set(names)) != len(names):
        raise ParameterError('--sweep', names, 'each parameter may be swept once')
    total = math.prod(len(s.values) for s in sweeps) * max(1, monte_carlo.count
                                                             if monte_carlo else 1)
    if total > MAX_ARMS:
        raise ParameterError('study size', total, f'must be at most {MAX_ARMS} arms')
    rng = np.random.default_rng(monte_carlo.seed if monte_carlo else 0)
    arms = []
    for combo in product(*(s.values for s in sweeps)):
        scen = base
        for sweep, value in zip(sweeps, combo):
            scen = apply(scen, sweep.name, value)
        inputs = dict(zip(names, combo))
        if not monte_carlo or monte_carlo.count == 0:
            arms.append(StudyArm(inputs, scen))
            continue
        belief = scen.believed_robot
        for draw in range(monte_carlo.count):
            mass = max(0.1, 1.0 + rng.normal() * monte_carlo.mass_sd_pct / 100.0)
            fr = np.maximum(0.05, 1.0 + rng.normal(size=2) * monte_carlo.friction_sd_pct
                            / 100.0)
            robot = _scaled_friction(_scaled_mass(scen.robot, mass), fr)
            arms.append(StudyArm({**inputs, 'mc_draw': float(draw), 'mc_mass_factor': mass,
                                  'mc_friction_factor_j1': float(fr[0]),
                                  'mc_friction_factor_j2': float(fr[1])},
                                 scen.replace(robot=robot, controller_model=belief)))
    return arms


METRIC_COLUMNS = ('rmse_deg', 'max_error_deg', 'final_error_deg', 'saturation_fraction',
                  'final_position_deg')


@dataclass
class StudyResult:
    """A finished study: one row per arm (inputs, then metrics per joint), and timing."""

    input_names: list[str]
    inputs: NDArray
    metrics: dict[str, NDArray]
    time: NDArray
    position: NDArray
    reference: NDArray
    voltage: NDArray
    duration_s: float
    wall_s: float
    compiled_arms: int
    scalar_arms: int
    threads: int
    compile_s: float = 0.0
    runner: str = 'local'       #: where the chunks ran (local, or the cluster's address)
    chunks: int = 0             #: chunks (tasks) the study was cut into

    @property
    def n_arms(self) -> int:
        """Arms simulated."""
        return int(self.inputs.shape[0])

    @property
    def arm_seconds_per_s(self) -> float:
        """Simulated arm-seconds per wall second over the whole study."""
        return self.n_arms * self.duration_s / self.wall_s if self.wall_s > 0 else math.inf

    def columns(self) -> dict[str, NDArray]:
        """The results table as named columns (joint metrics split into _j1, _j2)."""
        out = {'arm': np.arange(self.n_arms, dtype=float)}
        for i, name in enumerate(self.input_names):
            out[name] = self.inputs[:, i]
        for name, values in self.metrics.items():
            out[name + '_j1'], out[name + '_j2'] = values[:, 0], values[:, 1]
        return out


def _metrics_deg(batch: BatchResult) -> dict[str, NDArray]:
    return {'rmse_deg': batch.rmse_rad * DEG_PER_RAD,
            'max_error_deg': batch.max_error_rad * DEG_PER_RAD,
            'final_error_deg': batch.final_error_rad * DEG_PER_RAD,
            'saturation_fraction': batch.saturation_fraction,
            'final_position_deg': batch.final_position_rad * DEG_PER_RAD}


def scalar_metrics(scenario: Scenario, record_every: int,
                   final_window_s: float) -> tuple[dict[str, NDArray], NDArray, NDArray, NDArray]:
    """The batch's metrics for one arm from :func:`simulate` (the LuGre path), by the same
    definitions (:func:`twolink_core.sim.metrics.series_figures`)."""
    res = simulate(scenario)
    control = np.arange(len(res.time)) % scenario.timing.control_divisor == 0
    figures = series_figures(res.reference_position, res.position, res.pwm[control],
                             scenario.robot.driver.pwm_max_counts,
                             int(round(final_window_s * scenario.timing.plant_rate_hz)))
    metrics = {'rmse_deg': figures['rmse'] * DEG_PER_RAD,
               'max_error_deg': figures['max_error'] * DEG_PER_RAD,
               'final_error_deg': figures['final_error'] * DEG_PER_RAD,
               'saturation_fraction': figures['saturation_fraction'],
               'final_position_deg': figures['final_position'] * DEG_PER_RAD}
    return (metrics, res.position[::record_every], res.reference_position[::record_every],
            res.voltage[::record_every])


def _scalar_job(args: tuple) -> tuple:
    return scalar_metrics(*args)


def batch_chunk(scenarios: Sequence[Scenario], record_period_s: float, final_window_s: float,
                threads: int | None) -> tuple:
    """One chunk of compiled arms: (metrics in degrees, position, reference, voltage), the
    same tuple :func:`scalar_metrics` gives for one arm, with a leading arm axis. A pure
    function of its arguments (every arm is computed on its own), so where a chunk runs -
    this process, a pool, a cluster worker - never changes a row."""
    res = simulate_batch(scenarios, record_period_s=record_period_s,
                         final_window_s=final_window_s, threads=threads)
    return _metrics_deg(res), res.position, res.reference, res.voltage


class LocalChunks:
    """Runs a study's chunks on this machine: compiled chunks one after the other (each
    on every core), LuGre arms in a process pool. :mod:`twolink_core.studies.cluster` has the
    same two methods for a Dask cluster."""

    name = 'local'

    def __init__(self, threads: int) -> None:
        self.threads = threads

    def warm_up(self) -> float:
        """Compile the kernel (or load numba's cache); seconds taken."""
        return warm_up()

    def batch(self, chunks: Sequence[Sequence[Scenario]], record_period_s: float,
              final_window_s: float) -> Iterator[tuple[int, tuple]]:
        """(chunk index, :func:`batch_chunk` output), as each finishes."""
        for k, scenarios in enumerate(chunks):
            yield k, batch_chunk(scenarios, record_period_s, final_window_s, self.threads)

    def scalar(self, jobs: Sequence[tuple]) -> Iterator[tuple[int, tuple]]:
        """(job index, :func:`scalar_metrics` output), as each finishes."""
        workers = min(self.threads, len(jobs))
        if workers <= 1:
            for k, job in enumerate(jobs):
                yield k, _scalar_job(job)
            return
        with concurrent.futures.ProcessPoolExecutor(workers) as pool:
            yield from enumerate(pool.map(_scalar_job, jobs))


@dataclass
class Progress:
    """What :func:`run_study` reports after every chunk."""

    done: int
    total: int
    elapsed_s: float
    arm_seconds_per_s: float


def run_study(arms: Sequence[StudyArm], record_period_s: float = 0.01,
              final_window_s: float = 0.5, threads: int | None = None,
              chunk_arms: int | None = None,
              progress: Callable[[Progress], None] | None = None,
              runner=None) -> StudyResult:
    """Simulate every arm; returns the table and the recorded signals of every arm.

    ``runner`` decides where the chunks run (default :class:`LocalChunks`; a
    :class:`twolink_core.studies.cluster.DaskChunks` sends them to a cluster). Rows are stored by
    arm index as chunks complete, in any order; a row filled twice or left empty is an
    error, never a silent duplicate or gap.
    """
    if not arms:
        raise ParameterError('study', 0, 'has no arms')
    threads = threads or os.cpu_count() or 1
    runner = runner or LocalChunks(threads)
    durations = {a.scenario.duration_s for a in arms}
    rates = {a.scenario.timing.plant_rate_hz for a in arms}
    if len(durations) != 1 or len(rates) != 1:
        raise ParameterError('duration_s / timing.plant_rate_hz', sorted(durations | rates),
                             'must be the same for every arm of a study')
    first = arms[0].scenario
    dt = first.timing.plant_period_s
    every = max(1, int(round(record_period_s / dt)))
    n_steps = first.n_steps
    n_rec = (n_steps + every - 1) // every
    n = len(arms)
    input_names = sorted({k for a in arms for k in a.inputs},
                         key=lambda k: (k.startswith('mc_'), k))
    inputs = np.array([[a.inputs.get(k, math.nan) for k in input_names] for a in arms],
                      dtype=float).reshape(n, len(input_names))
    metrics = {name: np.zeros((n, 2)) for name in METRIC_COLUMNS}
    signals = [np.zeros((n, n_rec, 2)) for _ in range(3)]
    filled = np.zeros(n, dtype=bool)
    compiled = [i for i, a in enumerate(arms) if compatible(a.scenario)]
    scalar = [i for i, a in enumerate(arms) if not compatible(a.scenario)]
    compile_s = runner.warm_up() if compiled else 0.0
    start = time.perf_counter()
    done = 0

    def store(idx: list[int], out: tuple) -> None:
        nonlocal done
        if filled[idx].any():
            raise RuntimeError(f'study rows {np.flatnonzero(filled[idx])[:5]} '
                               'came back twice')
        values, *series = out
        for name, v in values.items():
            metrics[name][idx] = v
        for target, source in zip(signals, series):
            target[idx] = source
        filled[idx] = True
        done += len(idx)
        if progress is not None:
            elapsed = time.perf_counter() - start
            rate = done * first.duration_s / elapsed if elapsed > 0 else 0.0
            progress(Progress(done, n, elapsed, rate))

    # group compiled arms by what a batch must share, then cut each group into chunks
    groups: dict[tuple, list[int]] = {}
    for i in compiled:
        s = arms[i].scenario
        key = (s.timing.control_divisor, s.plant.substeps, s.robot.friction.model)
        groups.setdefault(key, []).append(i)
    size = chunk_arms or max(8 * threads, min(1024, math.ceil(n / 20)))
    chunks = [members[lo:lo + size] for members in groups.values()
              for lo in range(0, len(members), size)]
    if chunks:
        for k, out in runner.batch([[arms[i].scenario for i in idx] for idx in chunks],
                                   every * dt, final_window_s):
            store(chunks[k], out)
    if scalar:
        jobs = [(arms[i].scenario, every, final_window_s) for i in scalar]
        for k, (values, *series) in runner.scalar(jobs):
            store([scalar[k]], ({name: np.asarray(v)[None] for name, v in values.items()},
                                *(np.asarray(s)[None] for s in series)))
    if not filled.all():
        raise RuntimeError(f'{int((~filled).sum())} study rows never came back')
    wall = time.perf_counter() - start
    return StudyResult(input_names=input_names, inputs=inputs, metrics=metrics,
                       time=np.arange(n_rec) * every * dt, position=signals[0],
                       reference=signals[1], voltage=signals[2], duration_s=n_steps * dt,
                       wall_s=wall, compiled_arms=len(compiled), scalar_arms=len(scalar),
                       threads=getattr(runner, 'threads', threads), compile_s=compile_s,
                       runner=runner.name,
                       chunks=len(chunks) + len(scalar))


def describe_parameters(base: Scenario) -> list[str]:
    """Every sweepable name with its current value (for error messages and --list)."""
    names = [f'{k} = {v}' for k, (v, _) in flatten(base).items()
             if isinstance(v, (int, float)) and not isinstance(v, bool)]
    names += [f'{k}: {doc}' for k, doc in MISMATCH_KNOBS.items()]
    return names
