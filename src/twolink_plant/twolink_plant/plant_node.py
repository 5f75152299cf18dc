"""Plant node: two gearmotors, gearbox friction and the two-link dynamics (the simulator).

Subscribes ``joint1/voltage``, ``joint2/voltage`` (std_msgs/Float64, V) and ``tip_wrench``
(geometry_msgs/WrenchStamped: a push at the tip, from its stamp on; with the scripted
``plant.push_*`` it is applied as joint torques J^T F, :mod:`twolink_core.model.tip_load`);
publishes ``joint_states`` (true position, velocity, effort = motor torque), ``/clock`` and,
when it changes, the wrench in force on ``plant/tip_wrench``.
It owns simulated time: step k is stamped ``k * plant_period``.

* lockstep (default): after publishing step k it integrates to k+1 only once both
  voltages for step k have arrived (at control steps; in between it holds the last
  voltages). Nothing depends on machine speed.
* realtime: a wall-clock timer steps the plant with the latest voltages (zero-order hold).

Start: with ``plant.autostart`` (default) it starts once every loop topic has both ends
plus ``plant.startup_settle_s``; otherwise it waits for a call of ``~/start``
(std_srvs/Trigger), so a runner can attach recorders and probes first.
Watchdog: realtime, a joint whose voltage is older than ``timing.command_timeout_s`` gets
0 V; lockstep, after twice ``timing.lockstep_timeout_s`` without the step's voltages (the
bridge's own watchdog acts first) the step is taken with 0 V. A recorder that reports
progress paces the lockstep plant (zero loss); one that makes no progress for
``timing.lockstep_timeout_s`` (killed, stalled) stops pacing it until it reports again.
Each with a warning. The state machines are :mod:`twolink_core.timing.pacing`'s.
Stop: at ``plant.stop_after_s`` the plant idles; once the commands answering its last
step are in (lockstep), it publishes that time on ``plant/idle`` (latched), so a runner
stops the graph on an event rather than after a guessed time.
Parameters: ``robot.*`` and ``timing.*`` (read-only), ``plant.*``.
"""
from __future__ import annotations

import time

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from twolink_core import interfaces
from twolink_core.control.tip_path import BASE_FRAME
from twolink_core.errors import InputError
from twolink_core.graph.health import ERROR
from twolink_core.graph.health import OK
from twolink_core.graph.health import WARN
from twolink_core.model.plant import Plant
from twolink_core.model.tip_load import TipLoad
from twolink_core.model.tip_load import TipWrench
from twolink_core.model.tip_load import wrench_problem
from twolink_core.parameter_file import NODE_SECTIONS
from twolink_core.timing.pacing import InputHold
from twolink_core.timing.pacing import LockstepStep
from twolink_core.timing.pacing import RealtimeClock
from twolink_core.timing.pacing import RecorderPacing
from twolink_core.timing.pacing import StartGate
from twolink_core.timing.rates import NS_PER_S
from twolink_core.wire.cdr import encode_clock
from twolink_ros import qos
from twolink_ros.messages import MessageError
from twolink_ros.messages import joint_state_bytes
from twolink_ros.messages import parse_clock
from twolink_ros.messages import parse_float64
from twolink_ros.node_support import CountingNode
from twolink_ros.node_support import LiveFeed
from twolink_ros.node_support import NodeDiagnostics
from twolink_ros.node_support import Throttled
from twolink_ros.parameters import ConfigParameters
from twolink_ros.process import raise_process_priority
from twolink_ros.process import run_node


class PlantNode(CountingNode):
    """Thin ROS wrapper around :class:`twolink_core.model.plant.Plant` and the pacing state
    machines of :mod:`twolink_core.timing.pacing`."""

    def __init__(self) -> None:
        super().__init__(interfaces.PLANT_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[interfaces.PLANT_NODE],
                                        read_only=('robot', 'timing', 'plant'),
                                        node_kind=interfaces.PLANT_NODE)
        cfg = self._params.configs
        self.timing = timing = cfg['timing']
        self.plant_cfg = cfg['plant']
        self.plant = Plant(cfg['robot'], timing.plant_period_s, self.plant_cfg.substeps,
                           self.plant_cfg.initial_position_rad)
        self._lockstep = timing.mode == 'lockstep'
        self._v_limit = cfg['robot'].driver.supply_voltage_v * (1.0 + 1e-9)
        self._warn = Throttled(self)
        self._diagnostics = NodeDiagnostics(self, self._warn, self._status, self._published)
        self._state_pub = self.create_counted_publisher(JointState, interfaces.JOINT_STATES,
                                                        qos.LOOP)
        self._clock_pub = self.create_counted_publisher(ClockMsg, interfaces.CLOCK, qos.CLOCK)
        self._idle_pub = self.create_publisher(ClockMsg, interfaces.PLANT_IDLE, qos.LATCHED)
        self._progress_pub = self.create_publisher(ClockMsg, interfaces.PLANT_PROGRESS,
                                                   qos.LOOP)
        self._live = LiveFeed(self, timing, {interfaces.JOINT_STATES: JointState})
        self._tip = TipLoad.from_config(self.plant_cfg)
        arm = cfg['robot'].arm
        self._links_m = (arm.link1_length_m, arm.link2_length_m)
        self._tip_in_force: TipWrench | None = None
        self._tip_pub = self.create_publisher(WrenchStamped, interfaces.PLANT_TIP_WRENCH,
                                              qos.CHANGES)
        self.create_subscription(WrenchStamped, interfaces.TIP_WRENCH, self._on_tip_wrench,
                                 qos.LOOP)
        self._idle_published = False
        self._voltage = [0.0, 0.0]
        self._start = StartGate(self.plant_cfg.autostart, self.plant_cfg.startup_settle_s)
        self._step = LockstepStep()
        self._pacing = RecorderPacing(timing.max_recorder_lag_steps * timing.plant_period_ns,
                                      timing.lockstep_timeout_s)
        self._hold = InputHold(timing.command_timeout_s)
        self._rt_clock: RealtimeClock | None = None
        self._stop_logged = False
        self.create_subscription(ClockMsg, interfaces.RECORDER_PROGRESS, self._on_progress,
                                 qos.LOOP, raw=True)
        # realtime: the zero-order hold wants the newest voltage only; a backlog after a
        # stall is skipped, not replayed as stale commands
        for j, topic in enumerate(interfaces.VOLTAGE):
            self.create_subscription(Float64, topic, lambda m, j=j: self._on_voltage(j, m),
                                     qos.loop_input(timing.mode), raw=True)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_service(Trigger, '~/start', self._on_start_request)
        self._start_timer = self.create_timer(0.02, self._try_start, clock=self._steady)
        self.create_timer(0.01, self._check_watchdog, clock=self._steady)
        self.get_logger().info(
            f'plant ready to start: {timing.mode}, {timing.plant_rate_hz:g} Hz, '
            f'friction {cfg["robot"].friction.model}, q0 = {self.plant_cfg.initial_position_rad}')

    # -- start-up -------------------------------------------------------------------
    def _graph_ready(self) -> bool:
        """Every loop topic has both ends, and this node's writers have matched every
        subscription the graph knows of (so recorders and probes get step 0; /clock is
        no loop topic and may have no reader at all)."""
        for topic in interfaces.LOOP_TOPICS:
            if self.count_publishers(topic) < 1 or self.count_subscribers(topic) < 1:
                return False
        for pub, topic, least in ((self._state_pub, interfaces.JOINT_STATES, 1),
                                  (self._clock_pub, interfaces.CLOCK, 0)):
            if pub.get_subscription_count() < max(least, self.count_subscribers(topic)):
                return False
        return True

    def _on_start_request(self, request: Trigger.Request,
                          response: Trigger.Response) -> Trigger.Response:
        response.success = self._start.request()
        response.message = 'starting' if response.success else 'already running'
        return response

    def _try_start(self) -> None:
        if not self._start.poll(self._start.requested and not self._start.started
                                and self._graph_ready(), time.monotonic()):
            return
        self._start_timer.cancel()
        self.get_logger().info('graph matched: starting the simulation')
        self._publish_state()
        if not self._lockstep:
            raise_process_priority(self, self.timing.realtime_priority)
            self._rt_clock = RealtimeClock(time.monotonic(), self.timing.plant_period_s)
            self.create_timer(self.timing.plant_period_s, self._on_tick, clock=self._steady)

    # -- loop -----------------------------------------------------------------------
    def _publish_state(self) -> None:
        """Publish step k; in lockstep, run ahead to the next control step."""
        while True:
            stamp_ns = self.timing.stamp_ns(self.plant.steps)
            state = self.plant.snapshot()
            self._clock_pub.publish(encode_clock(stamp_ns))
            data = joint_state_bytes(stamp_ns, state.position, state.velocity,
                                     state.motor_torque)
            self._state_pub.publish(data)
            self._live.offer(interfaces.JOINT_STATES, stamp_ns, data)
            if self.plant.steps % interfaces.PLANT_PROGRESS_EVERY_STEPS == 0:
                self._progress_pub.publish(encode_clock(stamp_ns))
            if not self._lockstep:
                return
            control_step = self.timing.is_control_step(self.plant.steps)
            if self._stopped():
                if control_step:
                    self._step.begin(time.monotonic())   # idle once it is answered
                else:
                    self._publish_idle()
                return
            if control_step:
                self._step.begin(time.monotonic())
                return
            self._step_plant()                      # zero-order hold between commands

    def _step_plant(self) -> None:
        """One plant step with the voltages held and the wrench at the tip in force."""
        stamp_ns = self.timing.stamp_ns(self.plant.steps)
        wrench, external = self._tip.torques_at(stamp_ns, self.plant.q1, self.plant.q2,
                                                self._links_m)
        if wrench != self._tip_in_force:
            self._tip_in_force = wrench
            self._publish_tip_wrench(stamp_ns, wrench)
        self.plant.step(*self._voltage, external_nm=external)

    def _publish_tip_wrench(self, stamp_ns: int, wrench: TipWrench) -> None:
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, NS_PER_S)
        msg.header.frame_id = BASE_FRAME
        msg.wrench.force.x, msg.wrench.force.y = wrench.fx_n, wrench.fy_n
        msg.wrench.torque.z = wrench.tz_nm
        self._tip_pub.publish(msg)

    def _on_tip_wrench(self, msg: WrenchStamped) -> None:
        """A push at the tip, in force from its stamp (graph time; 0: the next step)."""
        topic = interfaces.TIP_WRENCH
        f, m = msg.wrench.force, msg.wrench.torque
        try:
            if msg.header.frame_id not in ('', BASE_FRAME):
                raise InputError(f'{topic}.header.frame_id: {msg.header.frame_id!r}: the '
                                 f'wrench is taken in {BASE_FRAME!r}, or empty for it')
            problem = wrench_problem(f.x, f.y, m.z, self.plant_cfg.max_tip_force_n)
            if problem is not None:
                raise InputError(f'{topic}.wrench.{problem[0]}: {problem[1]}')
        except InputError as err:
            self._warn.reject(topic, err)
            return
        if f.z != 0.0 or m.x != 0.0 or m.y != 0.0:
            self._warn.warn('tip_plane', f'{topic}: force.z, torque.x and torque.y are '
                            'carried by the bearings of the planar arm: no effect')
        stamp_ns = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        self._tip.command(stamp_ns, TipWrench(f.x, f.y, m.z))
        self.get_logger().info(f'{topic}: in force from {stamp_ns / NS_PER_S:.3f} s: force '
                               f'({f.x:g}, {f.y:g}) N, torque {m.z:g} N m',
                               throttle_duration_sec=1.0)

    def _on_voltage(self, joint: int, msg: bytes) -> None:
        try:
            value = parse_float64(msg, f'{interfaces.VOLTAGE[joint]}.data', self._v_limit)
        except MessageError as err:
            self._warn.reject(interfaces.VOLTAGE[joint], err)
            return
        self._voltage[joint] = value
        self._hold.received(joint, time.monotonic())
        if self._lockstep and self._step.arrived(joint):
            self._advance()

    def _on_progress(self, msg: bytes) -> None:
        try:
            stamp = parse_clock(msg, interfaces.RECORDER_PROGRESS)
        except MessageError as err:
            self._warn.reject(interfaces.RECORDER_PROGRESS, err)
            return
        if self._pacing.progress(stamp):
            self.get_logger().info('recorder progressing again: pacing on it')
        if self._pacing.held and not self._recorder_behind():
            self._pacing.release()
            self._advance()

    def _recorder_behind(self) -> bool:
        """Whether a recorder that reports progress is too far behind to step on (asked
        of the graph only then: a graph query costs more than a step)."""
        if not self._pacing.behind(self.timing.stamp_ns(self.plant.steps)):
            return False
        if self.count_publishers(interfaces.RECORDER_PROGRESS) == 0:
            self._pacing.gone()                     # the recorder left the graph
            self._warn.warn('recorder', 'the recorder left the graph: stepping on without '
                            'waiting for it')
            return False
        return True

    def _stopped(self) -> bool:
        """Whether ``plant.stop_after_s`` has been reached (the plant then idles)."""
        stop = self.plant_cfg.stop_after_s
        if stop > 0.0 and self.plant.time_s >= stop - 0.5 * self.timing.plant_period_s:
            if not self._stop_logged:
                self._stop_logged = True
                self.get_logger().info(f'reached plant.stop_after_s = {stop:g} s: idle')
            return True
        return False

    def _advance(self) -> None:
        """Take the lockstep step whose voltages are in, unless the recorder holds it."""
        if self._stopped():
            self._step.done()
            self._publish_idle()
            return
        if self._recorder_behind():
            self._pacing.hold(time.monotonic())     # _on_progress resumes
            return
        self._step.done(time.monotonic())
        self._step_plant()
        self._publish_state()

    def _publish_idle(self) -> None:
        """``plant/idle`` (once): the last step is out and answered."""
        if not self._idle_published:
            self._idle_published = True
            self._idle_pub.publish(encode_clock(self.timing.stamp_ns(self.plant.steps)))

    def _on_tick(self) -> None:
        """realtime: take every step that is due by the wall clock."""
        if self._stopped():
            self._publish_idle()
            return
        for _ in range(self._rt_clock.due(self.plant.steps, time.monotonic())):
            self._rt_clock.taken(self.plant.steps + 1, time.monotonic())
            self._step_plant()
            self._publish_state()

    def destroy_node(self) -> None:
        if self._step.steps:
            self.get_logger().info(f'lockstep stats: control_steps={self._step.steps} '
                                   f'longest_wait_ms={1e3 * self._step.longest_wait_s:.1f}')
        if self._rt_clock is not None and self._rt_clock.stats.steps:
            st = self._rt_clock.stats
            self.get_logger().info(
                f'realtime stats: steps={st.steps} late={st.late} dropped={st.dropped} '
                f'max_lateness_ms={1e3 * st.max_lateness_s:.3f}')
        super().destroy_node()

    def _status(self) -> tuple[int, str, dict]:
        """``/diagnostics`` output task: the loop's state and timing."""
        values = {'mode': self.timing.mode, 'steps': self.plant.steps}
        if self._rt_clock is not None:
            st = self._rt_clock.stats
            values.update(late=st.late, dropped=st.dropped,
                          max_lateness_ms=f'{1e3 * st.max_lateness_s:.2f}')
        if self._step.steps:
            values.update(control_steps=self._step.steps,
                          longest_wait_ms=f'{1e3 * self._step.longest_wait_s:.1f}')
        if not self._start.started:
            return OK, 'waiting for ~/start', values
        if self._stopped():
            return OK, 'idle: plant.stop_after_s reached', values
        if self._lockstep and self._step.overdue(time.monotonic(), 1.0):
            return WARN, 'lockstep: waiting for voltages ' + ', '.join(
                interfaces.VOLTAGE[j] for j in self._step.missing()), values
        return OK, 'stepping', values

    def _check_watchdog(self) -> None:
        if not self._start.started:
            return
        now = time.monotonic()
        if not self._lockstep:
            for j in self._hold.expired(now, self._voltage):
                self._voltage[j] = 0.0
                self._warn.warn(f'stale{j}', f'no command on {interfaces.VOLTAGE[j]} for '
                                f'{self.timing.command_timeout_s:g} s: 0 V')
            return
        if self._pacing.held:
            if self._pacing.stalled(now):
                # a killed recorder is seen as gone only after the DDS lease expires
                self._warn.warn('recorder', 'recorder made no progress for '
                                f'{self.timing.lockstep_timeout_s:g} s: stepping on '
                                'without waiting for it')
                self._advance()
            return
        limit = 2.0 * self.timing.lockstep_timeout_s
        if self._step.overdue(now, limit):
            missing = self._step.missing()
            self._warn.warn('lockstep', 'no command on ' + ', '.join(
                interfaces.VOLTAGE[j] for j in missing) + f' for {limit:g} s: stepping '
                'with 0 V', level=ERROR)
            for j in missing:
                self._voltage[j] = 0.0
            self._advance()


def main(args=None) -> int:
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
