"""The nodes' inbound JointState check (twolink_ros.messages): what passes, and that a
bad value is refused naming its field and joint, in the loop's order and in any other."""
import math

import pytest

from twolink_core.wire.cdr import encode_joint_state
from twolink_ros.messages import MAX_ABS_VALUE
from twolink_ros.messages import MessageError
from twolink_ros.messages import parse_joint_state


def test_both_orders_give_the_loop_order():
    mine = encode_joint_state(5, ('joint1', 'joint2'), [0.1, 0.2], [0.3, 0.4], [0.5, 0.6])
    theirs = encode_joint_state(5, ('joint2', 'joint1'), [0.2, 0.1], [0.4, 0.3], [0.6, 0.5])
    for raw in (mine, theirs):
        stamp, out = parse_joint_state(raw, optional=('effort',))
        assert stamp == 5
        assert out == {'position': (0.1, 0.2), 'velocity': (0.3, 0.4), 'effort': (0.5, 0.6)}
    assert parse_joint_state(mine)[1] == {'position': (0.1, 0.2), 'velocity': (0.3, 0.4)}


@pytest.mark.parametrize('names', [('joint1', 'joint2'), ('joint2', 'joint1')])
@pytest.mark.parametrize('bad, why', [(math.nan, 'not finite'), (math.inf, 'not finite'),
                                      (-math.inf, 'not finite'),
                                      (2 * MAX_ABS_VALUE, 'out of range')])
@pytest.mark.parametrize('field', ['position', 'velocity', 'effort'])
def test_a_bad_value_is_refused_naming_field_and_joint(names, bad, why, field):
    arrays = {'position': [0.1, 0.2], 'velocity': [0.3, 0.4], 'effort': [0.5, 0.6]}
    arrays[field][0] = bad                      # the first name's value
    raw = encode_joint_state(5, names, arrays['position'], arrays['velocity'],
                             arrays['effort'])
    with pytest.raises(MessageError, match=rf'{field}\[{names[0]}\]: {why}'):
        parse_joint_state(raw)                  # effort is checked though not needed


@pytest.mark.parametrize('names, arrays, needle', [
    (('joint1', 'elbow'), ([0.1, 0.2], [0.3, 0.4]), 'name: expected'),
    (('joint1', 'joint2'), ([0.1], [0.3, 0.4]), 'position: 1 values for 2 names'),
    (('joint1', 'joint2'), ([0.1, 0.2], []), 'velocity: empty'),
])
def test_names_and_lengths_are_checked(names, arrays, needle):
    with pytest.raises(MessageError, match=needle):
        parse_joint_state(encode_joint_state(5, names, *arrays))
