"""PID gains chosen with the compiled batch simulator, robust over uncertain plants (no ROS).

:func:`tune` searches the six gains (Kp, Ki, Kd of both joints) by the cross-entropy
method in log space: every generation draws candidates around the current mean, runs each
on the same Monte Carlo plants (masses and friction drawn around the nominal arm with the
stated spreads; the controller keeps the nominal model) in two runs each - the 0.5 Hz
sinusoid and the 60 deg set point - all in one :func:`twolink_core.studies.study.run_study` (so
on every core, or on a Dask cluster), scores them and moves the mean to the best. The
score of a candidate is the mean over plants of, per joint, the tracking RMSE plus
``setpoint_weight`` times the set-point error (mean over the last 0.5 s), in degrees;
candidates whose worst plant overshoots the set point by more than ``max_overshoot_deg``
or whose tracking runs saturate the PWM more than ``max_saturation`` of the time are
infeasible (ranked after every feasible one, by how far they are over). Table 3's gains
are candidate 0 of the first generation, so they are scored on the same plants.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field
import math
import time

import numpy as np
from numpy.typing import NDArray

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.control.pid import PidGains
from twolink_core.errors import ParameterError
from twolink_core.sim.simulation import Scenario
from twolink_core.studies import study
from twolink_core.units import DEG_PER_RAD

GAIN_NAMES = ('p', 'i', 'd')
#: lower bounds of the search (log space needs them above 0) [V/rad, V/(rad s), V s/rad]
GAIN_FLOOR = {'p': 0.5, 'i': 0.1, 'd': 1e-5}
GAIN_CEILING = {'p': 1000.0, 'i': 20000.0, 'd': 5.0}
KINDS = ('sinusoid', 'step')


@dataclass(frozen=True)
class TuneConfig(Config):
    """How :func:`tune` searches and what it asks of the gains."""

    plants: int = spec(8, 'Monte Carlo plants every candidate runs on', lo=1, hi=10000)
    mass_sd_pct: float = spec(10.0, 'Relative SD of the plants\' masses', lo=0.0, hi=50.0,
                              unit='%')
    friction_sd_pct: float = spec(20.0, 'Relative SD of each joint\'s friction', lo=0.0,
                                  hi=50.0, unit='%')
    seed: int = spec(1, 'Seed of the plants and of the search', lo=0, hi=2 ** 32 - 1)
    candidates: int = spec(24, 'Candidates per generation', lo=4, hi=10000)
    generations: int = spec(8, 'Generations of the search', lo=1, hi=1000)
    elite_fraction: float = spec(0.25, 'Share of a generation the next one is drawn around',
                                 lo=0.05, hi=0.9)
    initial_spread: float = spec(1.0, 'Initial standard deviation of the log gains '
                                 '(1: a factor e)', lo=0.01, hi=5.0)
    duration_s: float = spec(4.0, 'Simulated seconds of each run', lo=1.0, hi=60.0, unit='s')
    setpoint_weight: float = spec(1.0, 'Weight of the set-point error in the score',
                                  lo=0.0, hi=1000.0)
    max_overshoot_deg: float = spec(2.0, 'Largest set-point overshoot allowed on any plant',
                                    lo=0.0, hi=90.0, unit='deg')
    max_saturation: float = spec(0.35, 'Largest share of tracking samples at full PWM '
                                 'allowed on any plant', lo=0.0, hi=1.0)


@dataclass
class Evaluation:
    """One candidate's gains and figures (per joint, degrees; worst or mean over plants)."""

    gains: NDArray                   #: (2, 3): Kp, Ki, Kd per joint
    score: float
    feasible: bool
    violation: float                 #: how far over the limits (0 if feasible)
    tracking_rmse_deg: NDArray       #: mean over plants, per joint
    setpoint_error_deg: NDArray      #: mean over plants, per joint
    overshoot_deg: NDArray           #: worst plant, per joint
    saturation: NDArray              #: worst plant, per joint (tracking)
    generation: int


@dataclass
class TuneResult:
    """The search's outcome: the best feasible candidate, Table 3 on the same plants, every
    evaluation, and timing."""

    best: Evaluation
    table3: Evaluation
    evaluations: list[Evaluation] = field(default_factory=list)
    plants: list = field(default_factory=list)
    wall_s: float = 0.0
    simulated_arm_s: float = 0.0

    @property
    def evaluations_per_s(self) -> float:
        """Candidates scored per wall second (each on every plant, both runs)."""
        return len(self.evaluations) / self.wall_s if self.wall_s > 0 else math.inf

    def gains(self) -> dict:
        """The tuned gains as the controller section of a parameter file."""
        return {f'joint{j + 1}': {name: float(self.best.gains[j, k])
                                  for k, name in enumerate(GAIN_NAMES)} for j in (0, 1)}


def draw_plants(base: Scenario, config: TuneConfig) -> list[Scenario]:
    """The Monte Carlo plants (scenarios whose controller keeps the base model)."""
    mc = study.MonteCarlo(count=config.plants, mass_sd_pct=config.mass_sd_pct,
                          friction_sd_pct=config.friction_sd_pct, seed=config.seed)
    return [arm.scenario for arm in study.build_arms(base, (), mc)]


def with_gains(scenario: Scenario, gains: NDArray) -> Scenario:
    """The scenario's controller with these gains (limits and anti-windup kept)."""
    ctrl = scenario.controller
    joints = [getattr(ctrl, f'joint{j + 1}').replace(
        **{name: float(gains[j, k]) for k, name in enumerate(GAIN_NAMES)}) for j in (0, 1)]
    return scenario.replace(controller=ctrl.replace(joint1=joints[0], joint2=joints[1]))


def run_kind(scenario: Scenario, kind: str, duration_s: float) -> Scenario:
    """The scenario on the 0.5 Hz sinusoid or the 60 deg step (the paper's two tests)."""
    return scenario.replace(duration_s=duration_s,
                            trajectory=scenario.trajectory.replace(kind=kind))


def overshoot_deg(position: NDArray, target: NDArray, start: NDArray) -> NDArray:
    """How far each joint went past its set point, in the direction it moved [deg]."""
    direction = np.sign(target - start)
    beyond = (position - target[None, :]) * direction[None, :]
    return np.maximum(0.0, beyond.max(axis=0)) * DEG_PER_RAD


def table3_gains() -> NDArray:
    g = PidGains()
    return np.array([[g.p, g.i, g.d]] * 2)


def evaluate(candidates: list[NDArray], plants: list[Scenario], config: TuneConfig,
             generation: int, runner=None, threads: int | None = None) -> list[Evaluation]:
    """Score every candidate on every plant, both runs, in one study."""
    arms = []
    for gains in candidates:
        for plant in plants:
            for kind in KINDS:
                scen = run_kind(with_gains(plant, gains), kind, config.duration_s)
                arms.append(study.StudyArm({}, scen))
    res = study.run_study(arms, record_period_s=0.01, threads=threads, runner=runner)
    n_p = len(plants)
    out = []
    start = np.array(plants[0].plant.initial_position_rad)
    for c, gains in enumerate(candidates):
        track, sp, over, sat = [], [], [], []
        for p in range(n_p):
            i_track = (c * n_p + p) * 2
            i_step = i_track + 1
            track.append(res.metrics['rmse_deg'][i_track])
            sat.append(res.metrics['saturation_fraction'][i_track])
            sp.append(res.metrics['final_error_deg'][i_step])
            target = res.reference[i_step, -1]
            over.append(overshoot_deg(res.position[i_step], target, start))
        track, sp, over, sat = (np.array(x) for x in (track, sp, over, sat))
        score = float(np.sum(track.mean(axis=0) + config.setpoint_weight * sp.mean(axis=0)))
        worst_over, worst_sat = over.max(axis=0), sat.max(axis=0)
        violation = float(np.sum(np.maximum(0.0, worst_over - config.max_overshoot_deg))
                          + 10.0 * np.sum(np.maximum(0.0, worst_sat - config.max_saturation)))
        if not math.isfinite(score):
            score, violation = math.inf, math.inf
        out.append(Evaluation(np.array(gains), score, violation == 0.0, violation,
                              track.mean(axis=0), sp.mean(axis=0), worst_over, worst_sat,
                              generation))
    return out


def _rank_key(e: Evaluation) -> tuple:
    return (not e.feasible, e.violation if not e.feasible else 0.0, e.score)


def tune(base: Scenario, config: TuneConfig = TuneConfig(),
         progress: Callable[[int, Evaluation, float], None] | None = None,
         runner=None, threads: int | None = None) -> TuneResult:
    """Search the gains; ``progress(generation, best so far, elapsed s)`` after each."""
    if base.robot.friction.model == 'lugre':
        raise ParameterError('robot.friction.model', 'lugre', 'tuning needs the compiled '
                             'batch (stribeck or none)')
    start = time.perf_counter()
    plants = draw_plants(base, config)
    rng = np.random.default_rng(config.seed)
    lo = np.log([[GAIN_FLOOR[n] for n in GAIN_NAMES]] * 2)
    hi = np.log([[GAIN_CEILING[n] for n in GAIN_NAMES]] * 2)
    mean = np.clip(np.log(np.maximum(table3_gains(), np.exp(lo))), lo, hi)
    spread = np.full((2, 3), config.initial_spread)
    spread[:, 2] *= 2.0                      # Kd: the least known, Table 3's is tiny
    evaluations: list[Evaluation] = []
    table3 = None
    elite_n = max(2, int(round(config.elite_fraction * config.candidates)))
    for generation in range(config.generations):
        draws = [np.exp(np.clip(mean + spread * rng.standard_normal((2, 3)), lo, hi))
                 for _ in range(config.candidates)]
        if generation == 0:
            draws[0] = table3_gains()
        scored = evaluate(draws, plants, config, generation, runner, threads)
        if generation == 0:
            table3 = scored[0]
        evaluations += scored
        elites = sorted(scored, key=_rank_key)[:elite_n]
        logs = np.log(np.maximum(np.array([e.gains for e in elites]), np.exp(lo)))
        mean = logs.mean(axis=0)
        spread = np.maximum(logs.std(axis=0), 0.05)
        best = min(evaluations, key=_rank_key)
        if progress is not None:
            progress(generation, best, time.perf_counter() - start)
    best = min(evaluations, key=_rank_key)
    runs = len(evaluations) * len(plants) * len(KINDS)
    return TuneResult(best, table3, evaluations, plants, time.perf_counter() - start,
                      runs * config.duration_s)
