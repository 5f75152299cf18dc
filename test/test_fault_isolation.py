"""Bad input at the graph's edges and isolation between graphs: parameter-service and
parameter-file fuzzing refused with reasons, and graphs in other domains and namespaces
invisible to each other and kept on loopback.

Each test bounds its time and ends every process it started; figures are printed as
``FIGURE name=value`` lines for the README's reliability table (``pytest -s``). The kills,
restarts and topic fuzzing are test_fault_suite.py.
"""
import math
import subprocess
import sys

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from graph_helpers import figure
from graph_helpers import get_parameters
from graph_helpers import joint_state_arrays
from graph_helpers import offline
from graph_helpers import set_parameters
from twolink_core import interfaces
from twolink_runner.processes import graph_env

pytestmark = pytest.mark.ros


PARAM_CASES = {
    interfaces.CONTROLLER_NODE: [
        {'controller.joint1.p': 'ten'}, {'controller.joint1.p': math.nan},
        {'controller.joint1.p': math.inf}, {'controller.joint1.p': -1.0},
        {'controller.joint1.i': -0.5}, {'controller.joint2.d': -1e-3},
        {'controller.joint1.p': True}, {'controller.joint1.p': [1.0, 2.0]},
        {'controller.joint1.u_clamp_min': 20.0},
        {'controller.joint1.antiwindup_strategy': 'magic'},
        {'controller.mode': 'fast'}, {'controller.mode': 3},
        {'controller.feedforward_gain': 5.0},
        {'controller.compensator.dead_zone_rad_s': -1.0},
        {'controller.compensator.joint1.fs_pos': 0.0},
        {'controller.compensator.velocity_source': ''},
        {'timing.control_rate_hz': 500.0}, {'timing.mode': 'realtime'},
        {'robot.arm.link1_length_m': 0.3}, {'controller.joint1.pp': 1.0},
    ],
    interfaces.TRAJECTORY_NODE: [
        {'trajectory.kind': 'spiral'}, {'trajectory.duration_s': 0.0},
        {'trajectory.joint1.frequency_hz': -1.0}, {'trajectory.joint1.target_rad': math.nan},
        {'trajectory.start_time_s': 'soon'}, {'timing.trajectory_rate_hz': 7.0},
        {'trajectory.lead_s': 2.0},         # 2,000 points at 1 kHz: the device holds 250
    ],
    interfaces.PLANT_NODE: [
        {'plant.substeps': 0}, {'plant.substeps': 2.5}, {'robot.arm.gravity_m_s2': -9.8},
        {'timing.plant_rate_hz': 1e9}, {'robot.friction.model': 'glue'},
    ],
    interfaces.BRIDGE_NODE: [
        {'robot.encoder.counts_per_rev': 0}, {'robot.driver.supply_voltage_v': math.inf},
        {'timing.command_timeout_s': -1.0},
    ],
}


def test_parameter_service_fuzz_is_refused_with_reasons_and_changes_nothing(make_session):
    """Wrong types, NaN, inf, negative gains, out-of-range and read-only values, unknown
    names, on every node: each refused with a reason, no value changes, the run is the
    undisturbed one."""
    session = make_session()
    states = session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(0.2, timeout_s=60)
    tried = 0
    for node, cases in PARAM_CASES.items():
        names = sorted({k for case in cases for k in case if not k.endswith('.pp')})
        before = get_parameters(session, node, names)
        for case in cases:
            results = set_parameters(session, node, case)
            tried += 1
            assert len(results) == 1 and not results[0].successful, (node, case)
            assert results[0].reason, (node, case)
        assert get_parameters(session, node, names) == before, node
    session.run_until_sim_time(1.0, timeout_s=60)
    assert not session.graph.dead()
    session.close()
    # each recorded sample against the offline one of its step: the plant runs on while
    # the fuzz waits for replies (7,000 samples a second in lockstep), and a probe that
    # falls 10,000 behind loses the oldest (its KEEP_LAST depth), which shifted an
    # index-by-index comparison (1 run in 10 beside a busy core)
    stamps, pos, _ = joint_state_arrays(states.messages)
    steps = np.asarray(stamps) // 1_000_000
    assert len(steps) >= 1000 and np.array_equal(steps * 1_000_000, stamps)
    ref = offline((steps.max() + 1) / 1000.0).position
    assert np.max(np.abs(pos - ref[steps])) <= 1e-9
    figure('parameter_service_cases', tried)


YAML_CASES = {
    'unknown key': ('/**:\n  ros__parameters:\n    controller:\n      joint1:\n        pp: 1.0\n',
                    'controller.joint1.pp'),
    'wrong type': ('/**:\n  ros__parameters:\n    controller:\n      joint1:\n        p: fast\n',
                   'controller.joint1.p'),
    'list for a number': ('/**:\n  ros__parameters:\n    robot:\n      arm:\n'
                          '        link1_length_m: [1, 2]\n', 'robot.arm.link1_length_m'),
    'out of range': ('/**:\n  ros__parameters:\n    timing:\n      plant_rate_hz: -5.0\n',
                     'timing.plant_rate_hz'),
    'no ros__parameters': ('/**:\n  controller:\n    mode: pid\n', 'ros__parameters'),
    'not a mapping': ('- 1\n- 2\n', 'mapping'),
    'broken yaml': ('/**: {ros__parameters: [\n', 'YAML'),
    'bad choice': ('/**:\n  ros__parameters:\n    controller:\n      mode: turbo\n',
                   'controller.mode'),
}


def test_parameter_file_fuzz_is_refused_naming_the_parameter(tmp_path, cli, domain_id):
    """Bad parameter files: the simulator refuses each (exit 2, one line naming it);
    a node started with one stops naming it; a file with keys missing uses defaults."""
    for label, (text, needle) in YAML_CASES.items():
        path = tmp_path / (label.replace(' ', '_') + '.yaml')
        path.write_text(text)
        res = cli('simulate', '--params', str(path), '--duration', '0.1',
                  '--out', str(tmp_path / 'out'), '--no-plots')
        assert res.returncode == 2, (label, res.stderr)
        assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1, \
            (label, res.stderr)
        assert not (tmp_path / 'out').exists()
    missing = tmp_path / 'partial.yaml'
    missing.write_text('/**:\n  ros__parameters:\n    controller:\n      mode: pid\n')
    res = cli('simulate', '--params', str(missing), '--duration', '0.1', '--out',
              str(tmp_path / 'ok'), '--no-plots', '--json')
    assert res.returncode == 0, res.stderr
    from twolink_runner.processes import executable_path
    for label in ('unknown key', 'wrong type', 'out of range'):
        path = tmp_path / (label.replace(' ', '_') + '.yaml')
        cmd = [executable_path('twolink_control', 'controller'), '--ros-args',
               '--params-file', str(path)]
        if label == 'out of range':
            cmd = [executable_path('twolink_plant', 'plant'), '--ros-args', '--params-file',
                   str(path)]
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=60,
                             env=graph_env(domain_id))
        out = run.stdout + run.stderr
        assert run.returncode != 0 and YAML_CASES[label][1] in out, (label, out)
        assert 'Traceback' not in out, out
    figure('parameter_file_cases', len(YAML_CASES) + 1 + 3)


# -- isolation ----------------------------------------------------------------------------

def _tx_packets():
    total = 0
    with open('/proc/net/dev') as stream:
        for line in stream.read().splitlines()[2:]:
            name, data = line.split(':', 1)
            if name.strip() != 'lo':
                total += int(data.split()[9])
    return total


def _talk(domain_id, localhost):
    """A short-lived publisher in the graph's environment, on this host only or
    (``localhost=False``, ``--network``'s) the subnet; packets sent off-loopback."""
    env = graph_env(domain_id, localhost=localhost)
    code = ('import rclpy; from std_msgs.msg import Float64; rclpy.init(); '
            'n = rclpy.create_node("talker"); p = n.create_publisher(Float64, "t", 10)\n'
            'for _ in range(200):\n    p.publish(Float64(data=1.0)); '
            'rclpy.spin_once(n, timeout_sec=0.01)\n')
    before = _tx_packets()
    subprocess.run([sys.executable, '-c', code], env=env, timeout=60, check=True)
    return _tx_packets() - before


def test_graphs_in_other_domains_and_namespaces_are_invisible_and_stay_on_loopback(
        make_session, domain_id):
    """Two graphs, different domains and namespaces: neither probe sees the other's
    nodes, each run equals its own offline run; no packet leaves the loopback interface
    while they run (a SUBNET talker, as a control, shows the count would see DDS)."""
    from twolink_core.control.controller import ControllerConfig
    other = domain_id + 100                   # test domains are 1..100
    tx0 = _tx_packets()
    a = make_session(namespace='/arm_a', overrides=['controller.mode:=pid'])
    b = make_session(namespace='/arm_b', domain_id=other)
    rec_a = a.record(interfaces.JOINT_STATES, JointState)
    rec_b = b.record(interfaces.JOINT_STATES, JointState)
    # each loop's first 0.8 s recorded while its own probe spins (a probe left unspun
    # while its loop runs on loses samples); a's graph keeps running during b's
    a.start()
    a.run_until_sim_time(0.8, timeout_s=120)
    b.start()
    b.run_until_sim_time(0.8, timeout_s=120)
    names_a = {ns for _, ns in a.probe.get_node_names_and_namespaces()}
    names_b = {ns for _, ns in b.probe.get_node_names_and_namespaces()}
    a.close()
    b.close()
    sent_off_loopback = _tx_packets() - tx0
    assert '/arm_b' not in names_a and '/arm_a' not in names_b, (names_a, names_b)
    assert '/arm_a' in names_a and '/arm_b' in names_b
    for rec, ref_changes in ((rec_a, {'controller': ControllerConfig(mode='pid')}),
                             (rec_b, {})):
        stamps, pos, _ = joint_state_arrays(rec.messages)
        steps = stamps // 1_000_000
        seen = steps <= 800                                  # steps 0 .. 0.8 s
        # two lockstep graphs at full speed on two cores: the probe, which nothing
        # paces, misses samples under that load (seen: runs of up to 280 while the other
        # graph started); every sample it did get equals the offline run at that step
        assert steps[-1] >= 800 and seen.sum() >= 400, (rec.topic, seen.sum())
        reference = offline(0.801, **ref_changes).position
        assert np.max(np.abs(pos[seen] - reference[steps[seen]])) <= 1e-9
    figure('packets_off_loopback_during_two_graphs', sent_off_loopback)
    control = _talk(201 + domain_id % 30, localhost=False)
    figure('packets_off_loopback_subnet_control', control)
    if control == 0:
        pytest.skip('no packet leaves this machine even with SUBNET: cannot tell')
    assert sent_off_loopback <= 2, sent_off_loopback        # 2: unrelated stray traffic
