"""The order gate every stamped input passes (twolink_core.wire.streams.StampGate)."""
import pytest

from twolink_core.errors import InputError as MessageError
from twolink_core.wire.streams import StampGate

MS = 1_000_000


def test_lockstep_gate_takes_only_the_next_step():
    gate = StampGate(MS)
    assert [gate.check(k * MS) for k in range(3)] == ['new'] * 3
    assert gate.check(2 * MS) == 'duplicate'
    for bad, needle in ((5 * MS, 'skips 2 steps'), (MS, 'older'), (3 * MS + 7, 'grid')):
        with pytest.raises(MessageError, match=needle):
            gate.check(bad)
    assert gate.check(0) == 'restart'                # a restarted plant begins at 0


def test_three_continuing_messages_resynchronise():
    gate = StampGate(MS)
    gate.check(0)
    for k in (10, 11):
        with pytest.raises(MessageError):
            gate.check(k * MS)
    assert gate.check(12 * MS) == 'restart' and gate.check(13 * MS) == 'new'


def test_realtime_gate_takes_a_short_gap_and_refuses_a_far_jump():
    gate = StampGate(MS, max_gap_steps=250)
    gate.check(0)
    assert gate.check(4 * MS) == 'new' and gate.skipped == 3
    with pytest.raises(MessageError, match='skips'):
        gate.check(1000 * MS)                        # a rogue far-future stamp
    assert gate.check(5 * MS) == 'new'
