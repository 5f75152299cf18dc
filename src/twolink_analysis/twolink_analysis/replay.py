"""``twolink bag replay-controller``: a recorded run's encoder samples and references fed
to a fresh controller, its PWM compared with the recorded PWM sample by sample. The
regression check before changing a controller: an unchanged controller on a lockstep bag
gives the recorded PWM exactly; a changed one (gains, mode) shows where and by how much
it departs.

The fresh controller is the core's :class:`~twolink_core.control.controller.ArmController`, the
object the controller node runs, fed with the node's lockstep rules (one sample per
control step, the reference of :class:`~twolink_core.control.sampling.ReferenceBuffer`). A
realtime bag replays only approximately: there the node used each sample's real dt and
skipped samples it was late for.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twolink_analysis.bagread import read_bag
from twolink_bag.bagio import BagError
from twolink_core import interfaces
from twolink_core.control.controller import ArmController
from twolink_core.control.sampling import ReferenceBuffer
from twolink_core.control.trajectory import ReferenceSample
from twolink_core.sim.simulation import Scenario


@dataclass
class ReplayResult:
    """Per joint: the largest |PWM difference| [counts], how many samples differ beyond
    ``tolerance``, and the first such sample (index and time); both PWM series."""
    samples: int
    tolerance: float
    max_abs_diff: tuple[float, float]
    differing: tuple[int, int]
    first_time_s: tuple[float | None, float | None]
    time_s: np.ndarray
    recorded_pwm: np.ndarray
    replayed_pwm: np.ndarray

    @property
    def identical(self) -> bool:
        return self.differing == (0, 0)

    def summary(self) -> dict:
        return {'samples': self.samples, 'tolerance': self.tolerance,
                'identical': self.identical,
                'joints': {name: {'max_abs_diff_counts': self.max_abs_diff[j],
                                  'differing_samples': self.differing[j],
                                  'first_difference_s': self.first_time_s[j]}
                           for j, name in enumerate(interfaces.JOINT_NAMES)}}


def _series(bag, relative: str, what: str):
    topic = bag.find(relative)
    if topic is None or len(topic) == 0:
        raise BagError(f'{bag.path}: no {relative} ({what}): not a run of this graph')
    return topic


def replay_controller(bag_path: str, scenario: Scenario,
                      tolerance: float = 0.0) -> ReplayResult:
    """Replay the bag at ``bag_path`` through the controller of ``scenario``."""
    bag = read_bag(bag_path)
    enc = _series(bag, interfaces.ENCODER_STATES, 'encoder samples')
    ref = _series(bag, interfaces.REFERENCE, 'references')
    pwm = [_series(bag, t, 'recorded PWM').fields['data'] for t in interfaces.PWM]
    timing = scenario.timing
    controller = ArmController(scenario.controller, scenario.believed_robot,
                               timing.control_period_s)
    refs = ReferenceBuffer(timing, capacity=len(ref) + 1)
    for k in range(len(ref)):
        refs.add(int(ref.stamp[k]), ReferenceSample(
            ref.stamp[k] / 1e9, tuple(ref.fields['position'][k]),
            tuple(ref.fields['velocity'][k]), tuple(ref.fields['effort'][k])))
    stamps = enc.stamp
    control = np.array([timing.is_control_step(int(s) // timing.plant_period_ns)
                        for s in stamps])
    n = min(int(control.sum()), len(pwm[0]), len(pwm[1]))
    replayed = np.zeros((n, 2))
    times = np.zeros(n)
    for i, k in enumerate(np.flatnonzero(control)[:n]):
        r = refs.for_sample(int(stamps[k]))
        if r is None:
            raise BagError(f'{bag_path}: no reference at or before {stamps[k] / 1e9:g} s')
        out = controller.update(r.position, r.velocity, r.acceleration,
                                tuple(enc.fields['position'][k]),
                                tuple(enc.fields['velocity'][k]))
        replayed[i] = out.pwm
        times[i] = stamps[k] / 1e9
    recorded = np.column_stack([pwm[0][:n], pwm[1][:n]])
    diff = np.abs(replayed - recorded)
    beyond = diff > tolerance
    first = tuple(float(times[np.argmax(beyond[:, j])]) if beyond[:, j].any() else None
                  for j in (0, 1))
    return ReplayResult(n, tolerance, tuple(float(diff[:, j].max()) if n else 0.0
                                            for j in (0, 1)),
                        tuple(int(beyond[:, j].sum()) for j in (0, 1)), first, times,
                        recorded, replayed)
