"""The rclpy internals twolink relies on (twolink_ros.rclpy_compat) still behave as
assumed: if an rclpy release changes one, this fails loudly, naming it."""
import time

import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from twolink_core.wire.cdr import decode_float64
from twolink_ros import rclpy_compat

pytestmark = pytest.mark.ros


@pytest.fixture
def context(domain_id):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_rclerror_is_rclpys_exception_type():
    from rclpy.impl.implementation_singleton import rclpy_implementation
    assert rclpy_compat.RCLError is rclpy_implementation.RCLError


def test_parameter_overrides_are_the_nodes_given_parameters(context):
    node = Node('compat', context=context,
                parameter_overrides=[Parameter('some.name', value=1.5)],
                automatically_declare_parameters_from_overrides=False)
    try:
        assert rclpy_compat.parameter_overrides(node)['some.name'].value == 1.5
    finally:
        node.destroy_node()


def test_take_waiting_takes_every_waiting_message_in_order(context):
    node = Node('compat', context=context)
    try:
        got = []
        sub = node.create_subscription(Float64, 'compat_topic', got.append, 10, raw=True)
        pub = node.create_publisher(Float64, 'compat_topic', 10)
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
            assert time.monotonic() < deadline, 'the reader and writer never matched'
            time.sleep(0.001)
        for value in (1.0, 2.0, 3.0):
            pub.publish(Float64(data=value))
        assert pub.wait_for_all_acked(Duration(seconds=10))    # in the reader's history
        taken = list(rclpy_compat.take_waiting(sub))
        assert [decode_float64(b) for b in taken] == [1.0, 2.0, 3.0]
        before_ns = time.time_ns()
        pub.publish(Float64(data=4.0))
        assert pub.wait_for_all_acked(Duration(seconds=10))
        time.sleep(0.05)                   # taken later than received: the time says so
        [(raw, received_ns)] = rclpy_compat.take_waiting_received(sub)
        assert decode_float64(raw) == 4.0
        assert before_ns <= received_ns <= time.time_ns() - 40_000_000
    finally:
        node.destroy_node()


def test_raised_in_take_tells_a_take_error_from_a_callback_error():
    def spin_nodes(fail):                            # the name our run loop has
        try:
            fail()
        except RuntimeError as err:
            return rclpy_compat.raised_in_take(err, 'spin_nodes')

    def _take_subscription():                        # rclpy's SingleThreadedExecutor frame
        raise RuntimeError('Unable to convert call argument')

    def callback():
        raise RuntimeError('a bug')
    assert spin_nodes(_take_subscription)
    assert not spin_nodes(callback)
    assert rclpy.executors.Executor._take_subscription.__name__ == rclpy_compat.TAKE_FRAME
