"""The small state machines of the loop: arrangements, reference matching, sample
intervals, latency figures, the encoder with missing samples."""
import math

import pytest

from twolink_core import interfaces
from twolink_core.control.sampling import ReferenceBuffer
from twolink_core.control.sampling import SampleClock
from twolink_core.control.trajectory import ReferenceSample
from twolink_core.errors import ParameterError
from twolink_core.graph.arrangement import describe
from twolink_core.graph.arrangement import parse_arrangement
from twolink_core.model.encoder import Encoder
from twolink_core.model.params import EncoderParams
from twolink_core.timing.loopstats import SampleAnswers
from twolink_core.timing.rates import LoopTiming

ALL = (interfaces.RECORDER_NODE, *interfaces.LOOP_NODES)


def test_arrangements():
    assert parse_arrangement('composed', ALL) == (ALL,)
    assert parse_arrangement('isolated', ALL) == tuple((n,) for n in ALL)
    mixed = parse_arrangement('plant,recorder+driver_bridge+controller', ALL)
    assert mixed == (('recorder', 'driver_bridge', 'controller'),
                     ('trajectory_generator',), ('plant',))
    assert parse_arrangement(describe(mixed), ALL) == mixed
    # named but not running: left out; the recorder first (it must see every message)
    assert parse_arrangement('plant+recorder', interfaces.LOOP_NODES)[-1] == ('plant',)
    for bad, needle in (('plant,plant', 'twice'), ('plnt', 'unknown node'), ('', 'empty')):
        with pytest.raises(ParameterError, match=needle):
            parse_arrangement(bad, ALL)


def test_reference_buffer_matches_the_lockstep_schedule():
    timing = LoopTiming(control_rate_hz=500.0, trajectory_rate_hz=250.0)
    buf = ReferenceBuffer(timing)
    assert not buf.ready(0) and buf.latest() is None
    for k in (0, 4, 8):                                 # trajectory every 4 ms
        buf.add(k * 1_000_000, ReferenceSample(k * 1e-3, (k, 0.0), (0.0, 0.0), (0.0, 0.0)))
    assert buf.required_stamp(6_000_000) == 4_000_000
    assert buf.ready(6_000_000) and not buf.ready(12_000_000)
    assert buf.for_sample(6_000_000).time_s == 4e-3
    buf.drop_after(4_000_000)
    assert buf.latest().time_s == 4e-3


def test_sample_clock_uses_the_real_interval_and_restarts_after_a_long_gap():
    timing = LoopTiming()
    clock = SampleClock(timing, max_gap_s=0.25)
    assert clock.interval(0).dt_s == timing.control_period_s
    assert clock.interval(1_000_000).dt_s == timing.control_period_s   # same float
    step = clock.interval(4_000_000)                   # two samples missed
    assert step.missed == 2 and step.dt_s == 3 * timing.control_period_s and not step.restart
    step = clock.interval(400_000_000)                 # longer than the watchdog: restart
    assert step.restart and step.dt_s == timing.control_period_s
    assert clock.missed == 2 + 395 and clock.restarts == 1
    clock.reset()
    assert clock.interval(0).dt_s == timing.control_period_s


def test_sample_answers_count_latency_and_unanswered_samples():
    answers = SampleAnswers()
    answers.sample_sent(1.0)
    answers.command(0, 1.0005)
    answers.command(1, 1.0006)
    answers.sample_sent(1.001)                          # never answered
    answers.sample_sent(1.002)
    answers.command(1, 1.0021)
    summary = answers.stats.summary()
    assert summary['count'] == 2 and summary['unanswered'] == 1
    assert summary['max_ms'] == pytest.approx(0.5)


def test_encoder_velocity_over_the_real_span_when_samples_are_missing():
    enc = Encoder(EncoderParams(), 0.001)
    rpc = EncoderParams().rad_per_count
    uniform = Encoder(EncoderParams(), 0.001)
    for k in range(30):                                 # by default: one step per call
        q = 100 * k * rpc + rpc / 2
        assert enc.measure(q, 0.0, step=k) == uniform.measure(q, 0.0)
    # a gap of 20 steps: the velocity spans the gap, not 10 steps
    q_new = 100 * 49 * rpc + rpc / 2
    _, vel = enc.measure(q_new, 0.0, step=49)
    assert vel[0] == pytest.approx(100 * rpc / 0.001)


def test_realtime_streams_may_skip_up_to_the_watchdog_timeout():
    lockstep = LoopTiming()
    realtime = LoopTiming(mode='realtime', command_timeout_s=0.25)
    assert lockstep.max_gap_steps(1_000_000) == 0
    assert realtime.max_gap_steps(1_000_000) == 250
    assert realtime.max_gap_steps(4_000_000) == 62


def test_count_interpolator_follows_a_steady_slide_between_counts():
    """A joint sliding at 0.03 rad/s (a count every 32 ms) seen once per ms: between
    counts the estimate is the true angle and speed (after the first interval), never
    outside the current count; a joint that stops decays towards 0 rad/s."""
    from twolink_core.model.encoder import CountInterpolator
    rpc = EncoderParams().rad_per_count
    est = CountInterpolator(rpc)
    speed = -0.03
    for k in range(1, 400):
        t = k * 1e-3
        true = -1.5 + speed * t
        q = math.floor(true / rpc) * rpc
        est.update(t, q)
        if t > 0.1:
            assert est.velocity(t) == pytest.approx(speed, rel=0.05)
            # (a change is seen up to a sample late: 0.03 rad/s x 1 ms = 0.03 counts)
            assert est.angle(t) == pytest.approx(true, abs=0.1 * rpc)
        assert q - 1e-12 <= est.angle(t) <= q + rpc + 1e-12
    stopped = 0.399
    assert abs(est.velocity(stopped + 1.0)) < 0.1 * abs(speed)
    assert est.still_for_s(stopped + 1.0) > 1.0


def test_count_interpolator_ignores_a_sample_that_is_not_newer():
    """A sample older than the last count change (another graph's, or a replay) leaves
    the estimate alone, and a second change at one stamp gives no division by zero."""
    from twolink_core.model.encoder import CountInterpolator
    rpc = EncoderParams().rad_per_count
    est = CountInterpolator(rpc)
    est.update(0.010, rpc)
    est.update(0.020, 2 * rpc)
    before = est.velocity(0.020), est.angle(0.020)
    est.update(0.015, -3 * rpc)                   # older
    assert (est.velocity(0.020), est.angle(0.020)) == before
    est.update(0.020, 5 * rpc)                    # same stamp, other count
    assert est.velocity(0.020) == 0.0 and math.isfinite(est.angle(0.020))
