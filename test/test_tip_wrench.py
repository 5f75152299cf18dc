"""A push at the tip of the simulated arm through the graph: the scripted push of the
parameter file and tip_wrench messages (geometry_msgs/WrenchStamped) act as joint
torques J^T F from their stamps, the run equals the offline loop given the same pushes
bit for bit, the wrench in force is published on plant/tip_wrench, and bad wrenches
are refused with the field named while the run goes on; the controller's momentum
observer publishes what the offline one estimates."""
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rclpy.duration import Duration
from sensor_msgs.msg import JointState

from graph_helpers import joint_state_arrays
from graph_helpers import wait_for_log
from twolink_core import interfaces
from twolink_core.model.tip_load import TipWrench
from twolink_core.parameter_file import build_scenario
from twolink_core.sim.simulation import LoopStep
from twolink_ros.messages import stamp_to_ns

pytestmark = pytest.mark.ros

#: scripted: 1 N along +x from 0.3 s for 0.2 s; by message: 1.5 N up and 0.05 N m from
#: 0.6 s, nothing from 0.9 s (the second message sent first)
SCRIPTED = ('plant.push_force_n:=[1.0, 0.0]', 'plant.push_start_s:=0.3',
            'plant.push_duration_s:=0.2', 'controller.observer_gain_per_s:=50.0')
MESSAGES = ((0.9, TipWrench()), (0.6, TipWrench(0.0, 1.5, 0.05)))
END_S = 1.2


def wrench(t_s, w, frame='base_link'):
    msg = WrenchStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t_s), int(round(t_s % 1.0 * 1e9))
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.torque.z = w.fx_n, w.fy_n, w.tz_nm
    return msg


def offline(n_steps):
    """The offline loop's positions, and its observer's (stamp, estimate) per sample."""
    scenario = build_scenario(None, list(SCRIPTED), END_S)
    loop = LoopStep(scenario)
    for t_s, w in MESSAGES:
        loop.tip_load.command(round(t_s * 1e9), w)
    out = np.zeros((n_steps, 2))
    estimates = []
    observer = loop.controller.observer
    for k in range(n_steps):
        out[k] = loop.plant.position
        loop.advance()
        if observer.ready:
            estimates.append(((k - observer.delay_samples) * 1_000_000, *observer.estimate))
    return out, np.array(estimates)


def test_scripted_and_message_pushes_equal_the_offline_loop(make_session):
    session = make_session(overrides=list(SCRIPTED))
    states = session.record(interfaces.JOINT_STATES, JointState)
    applied = session.record(interfaces.PLANT_TIP_WRENCH, WrenchStamped)
    observed = session.record(interfaces.EXTERNAL_TORQUE_ESTIMATE, JointState)
    pub = session.publisher(interfaces.TIP_WRENCH, WrenchStamped)
    session.start(start_simulation=False)
    session.spin_until(lambda: pub.get_subscription_count() >= 1, 30, 'the plant')
    logs = lambda: ''.join(open(p.log_path).read() for p in session.graph.nodes)  # noqa: E731
    for bad, needle in ((wrench(0.7, TipWrench(float('nan'), 0.0)), 'wrench.force.x'),
                        (wrench(0.7, TipWrench(25.0, 0.0)), 'max_tip_force_n'),
                        (wrench(0.7, TipWrench(1.0, 0.0), frame='world'), 'frame_id')):
        pub.publish(bad)
        wait_for_log(session, logs, needle)
    for t_s, w in MESSAGES:
        pub.publish(wrench(t_s, w))
    # both in the plant's reader before it starts (acknowledged), the first taken
    assert pub.wait_for_all_acked(Duration(seconds=30))
    wait_for_log(session, logs, 'tip_wrench: in force from')
    session.start_simulation()
    session.run_until_sim_time(END_S, timeout_s=120)
    session.settle_last_step()
    session.close()
    stamps, pos, _ = joint_state_arrays(states.messages)
    n = len(stamps)
    assert n >= 1000
    want_pos, want_est = offline(n)
    assert np.array_equal(pos, want_pos)
    # the controller's observer (controller.observer_gain_per_s) is the offline one's
    got_est = np.array([(stamp_to_ns(m.header.stamp), *m.effort) for m in observed.messages])
    m = min(len(got_est), len(want_est))
    assert m > 900 and np.array_equal(got_est[:m], want_est[:m])
    # the wrench in force, when it changed: none, the script's, none, the message's, none
    got = [(stamp_to_ns(m.header.stamp), m.wrench.force.x, m.wrench.force.y,
            m.wrench.torque.z) for m in applied.messages]
    assert got == [(0, 0.0, 0.0, 0.0), (300_000_000, 1.0, 0.0, 0.0),
                   (500_000_000, 0.0, 0.0, 0.0), (600_000_000, 0.0, 1.5, 0.05),
                   (900_000_000, 0.0, 0.0, 0.0)]


def test_the_admittance_experiment_equals_the_offline_loop_and_reports_each_aim(
        cli, tmp_path, domain_id):
    """`twolink experiment admittance`, shortened (2.5 s, the push from 0.8 s for 0.5 s;
    the full run's figures are the offline loop's, test_admittance): the controller in
    mode admittance yields to the push it estimates (the tip leaves its nominal point
    by centimetres) exactly as the offline loop's does; the response in the summary,
    the four aims with a verdict each in the report, and the plot."""
    import json

    from twolink_analysis.bagread import read_bag
    from twolink_core.model.kinematics import forward
    from twolink_runner.experiments import admittance_defaults
    shorter = ['plant.push_start_s:=0.8', 'plant.push_duration_s:=0.5']
    res = cli('experiment', 'admittance', '--seconds', '2.5',
              *[arg for item in shorter for arg in ('--set', item)], '--out',
              str(tmp_path), '--domain-id', str(domain_id), '--json', timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    states = read_bag(str(tmp_path / 'admittance' / 'bag')).find(interfaces.JOINT_STATES)
    pos = states.fields['position']
    scenario = build_scenario(None, [*admittance_defaults(), *shorter], 2.5)
    loop = LoopStep(scenario)
    want = np.zeros_like(pos)
    for k in range(len(pos)):
        want[k] = loop.plant.position
        loop.advance()
    assert len(pos) == 2501 and np.array_equal(pos, want)
    arm = scenario.robot.arm
    tip = np.stack(forward(pos[:, 0], pos[:, 1], arm.link1_length_m, arm.link2_length_m))
    nominal = np.array(forward(-np.pi / 2, np.pi / 2, arm.link1_length_m,
                               arm.link2_length_m))[:, None]
    assert np.hypot(*(tip - nominal))[800:1300].max() > 0.02     # it yielded: 2 cm
    summary = json.loads(res.stdout)
    response = summary['admittance']['response']
    assert response['force_n'] == [0.0, -3.0]
    assert response['expected_offset_m'] == pytest.approx([0.0, -0.05])
    assert abs(response['estimate_n'][1] + 3.0) < 1.0
    # the plot's force the virtual system took and its admitted reference, every sample
    assert summary['admittance']['samples_taken'] >= 2000
    assert summary['admittance']['samples_admitted'] >= 2000
    claims = [c for c in summary['claims'] if c['claim'].startswith('admittance')]
    assert len(claims) == 4
    assert claims[-1]['verdict'].startswith('not measured')     # the run ended at 2.5 s
    report = (tmp_path / 'report.html').read_text()
    assert '<h2>admittance</h2>' in report and 'back at the target' in report
    assert (tmp_path / 'admittance.png').is_file()


def test_admittance_publishes_what_it_admitted_and_took_as_the_offline_loop(make_session):
    """Mode admittance, a scripted 3 N push down from 0.8 s for 0.5 s: at every control
    sample ``admittance/reference`` carries the admitted reference (position, velocity)
    with the joint torques the virtual system took (effort), and ``admittance/wrench``
    the tip force it took, each the offline loop's bit for bit; both readers match
    before the first sample (the controller makes its writers at start-up)."""
    from twolink_core.sim.simulation import simulate
    from twolink_runner.experiments import admittance_defaults
    shorter = ['plant.push_start_s:=0.8', 'plant.push_duration_s:=0.5']
    end_s = 1.6
    session = make_session(overrides=[*admittance_defaults(), *shorter])
    states = session.record(interfaces.JOINT_STATES, JointState)
    admitted = session.record(interfaces.ADMITTANCE_REFERENCE, JointState)
    taken = session.record(interfaces.ADMITTANCE_WRENCH, WrenchStamped)
    session.start(start_simulation=False)
    session.spin_until(lambda: admitted.subscription.get_publisher_count() >= 1 and
                       taken.subscription.get_publisher_count() >= 1, 30, 'the controller')
    session.start_simulation()
    session.run_until_sim_time(end_s, timeout_s=120)
    session.settle_last_step()
    session.close()
    # the plant runs on while the probe catches up (beside a busy core 565 steps past
    # end_s, seen): the offline loop as long as the longest record
    steps = max(len(states.messages), len(admitted.messages), len(taken.messages))
    offline_run = simulate(build_scenario(None, [*admittance_defaults(), *shorter],
                                          (steps + 1) / 1000.0))
    want = offline_run.parts
    plant_pos = joint_state_arrays(states.messages)[1]
    assert np.array_equal(plant_pos, offline_run.position[:len(plant_pos)])
    stamps, pos, vel = joint_state_arrays(admitted.messages)
    n = len(stamps)
    assert n >= 1500 and np.array_equal(stamps, np.arange(n) * 1_000_000)
    effort = np.array([m.effort for m in admitted.messages])
    assert np.array_equal(pos, want['admittance_position'][:n])
    assert np.array_equal(vel, want['admittance_velocity'][:n])
    assert np.array_equal(effort, want['admittance_torque'][:n])
    got = np.array([(stamp_to_ns(m.header.stamp), m.wrench.force.x, m.wrench.force.y)
                    for m in taken.messages])
    m = len(got)
    assert m >= 1500 and np.array_equal(got[:, 0], np.arange(m) * 1_000_000)
    assert np.array_equal(got[:, 1:], want['admittance_force'][:m])
    assert np.abs(got[800:1300, 2]).max() > 2.0          # it took the push (3 N down)
