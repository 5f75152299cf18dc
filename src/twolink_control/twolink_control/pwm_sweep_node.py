"""The paper's friction bench (Section 4.1, Fig. 9) as a node in the controller's place:
an open-loop sinusoidal PWM on one joint, 0 on the other.

Answers every control step's ``encoder/joint_states`` sample with ``joint{1,2}/pwm``
(std_msgs/Float64, counts) at the sample's stamp,
:func:`twolink_core.control.bench.sweep_pwm`; in lockstep the bridge waits for it as for
the controller, so composed with the graph the bench runs at the graph's pace instead of
a round trip to the runner's process per step. Against the real arm (realtime,
``driver.backend: serial``) it is the paper's bench run: ``ros2 run twolink_control
pwm_sweep`` beside the bridge, with the arm free to turn. Parameters: ``bench.*``
(changeable while it runs), ``robot.driver.*`` and ``timing.*`` (read-only).
"""
from __future__ import annotations

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from twolink_core import interfaces
from twolink_core.control.bench import sweep_pwm
from twolink_core.graph.health import OK
from twolink_core.parameter_file import NODE_SECTIONS
from twolink_core.timing.rates import NS_PER_S
from twolink_core.wire.cdr import encode_float64
from twolink_ros import qos
from twolink_ros.messages import parse_joint_state
from twolink_ros.node_support import CountingNode
from twolink_ros.node_support import NodeDiagnostics
from twolink_ros.node_support import StampedInput
from twolink_ros.node_support import Throttled
from twolink_ros.parameters import ConfigParameters
from twolink_ros.process import run_node


class PwmSweepNode(CountingNode):
    """Thin ROS wrapper around :func:`twolink_core.control.bench.sweep_pwm`."""

    def __init__(self) -> None:
        super().__init__(interfaces.BENCH_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[interfaces.BENCH_NODE],
                                        read_only=('robot', 'timing'),
                                        node_kind=interfaces.BENCH_NODE)
        self.timing = self._params.configs['timing']
        self._limit = float(self._params.configs['robot.driver'].pwm_max_counts)
        self._warn = Throttled(self)
        self._pwm_pubs = [self.create_counted_publisher(Float64, t, qos.LOOP)
                          for t in interfaces.PWM]
        self._diagnostics = NodeDiagnostics(self, self._warn, self._status, self._published)
        self._encoder = StampedInput(self, interfaces.ENCODER_STATES, self._warn,
                                     self.timing.plant_period_ns)
        # realtime: only the newest encoder sample matters; a backlog is skipped
        self.create_subscription(JointState, interfaces.ENCODER_STATES, self._on_encoder,
                                 qos.loop_input(self.timing.mode), raw=True)
        bench = self._params.configs['bench']
        self.get_logger().info(f'open-loop PWM on joint {bench.joint}: '
                               f'{bench.amplitude_counts:g} counts at {bench.frequency_hz:g} Hz')

    def _on_encoder(self, msg: bytes) -> None:
        got = self._encoder.accept(lambda: parse_joint_state(msg, need=()))
        if got is None:
            return
        _, stamp, _ = got
        if not self.timing.is_control_step(stamp // self.timing.plant_period_ns):
            return
        pwm = sweep_pwm(stamp / NS_PER_S, self._params.configs['bench'])
        for j in (0, 1):
            self._pwm_pubs[j].publish(encode_float64(max(-self._limit,
                                                         min(self._limit, pwm[j]))))

    def _status(self) -> tuple[int, str, dict]:
        """``/diagnostics`` output task."""
        bench = self._params.configs['bench']
        return OK, f'open-loop PWM sweep on joint {bench.joint}', {}


def main(args=None) -> int:
    return run_node(PwmSweepNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
