"""Realtime through the graph: the experiments run and report as in lockstep (how well the
loop holds the set point is a printed figure; the figures against the aims, beside a bare
loop's jitter, are benchmarks/graph_speed.py's)."""
import json

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.wallclock]


def readable_by_rosbags(bag, ros1_bag):
    """Every message of every topic deserializes with rosbags' Jazzy typestore, and
    ``rosbags-convert`` turns the bag into a ROS 1 bag with the same messages per topic
    (both refuse a CDR message with more than 3 bytes after its last field)."""
    from collections import Counter
    import subprocess

    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Reader as Ros1Reader
    counts = Counter()
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)              # raises on a bad message
            counts[conn.topic] += 1
    assert counts and min(counts.values()) > 0
    done = subprocess.run(['rosbags-convert', '--src', str(bag), '--dst', str(ros1_bag)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    with Ros1Reader(ros1_bag) as reader:
        converted = Counter(conn.topic for conn, _, _ in reader.messages())
    assert converted == counts, (converted, counts)


def test_setpoint_experiment_in_realtime_reports_like_lockstep(cli, tmp_path, domain_id):
    import os
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    # 2 s runs: every mode settles within 1.2 s (measured in realtime); the error, taken
    # at the end, is a figure, and each realtime second keeps both cores busy
    res = cli('experiment', 'setpoint', '--seconds', '2', '--set', 'timing.mode:=realtime',
              '--out', str(tmp_path), '--json', env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert (tmp_path / 'report.html').exists()
    modes = summary['setpoint']['modes']
    assert set(modes) == {'pid', 'pid_friction', 'pid_friction_feedforward'}
    for mode, joints in modes.items():
        errors = [joints[j]['steady_state_error_deg'] for j in ('joint1', 'joint2')]
        print(f'FIGURE realtime_setpoint_{mode}_deg={errors[0]:.3f}/{errors[1]:.3f}')
        # how close a realtime loop holds is a figure, not a pass mark: it depends on how
        # much of its 1 kHz the machine delivers (on this 2-core VM, one realtime graph
        # alone keeps both cores busy; measured idle in 3 s runs, 1,441-2,717 of 3,000 samples
        # reached the controller and the compensated modes held within 0.03-0.7 deg, and
        # beside another test 3.7 deg). benchmarks/graph_speed.py prints it beside a bare
        # loop's jitter; the control itself is checked bit for bit in lockstep
        assert all(np.isfinite(errors)), (mode, errors)
    logs = (tmp_path / 'setpoint_pid_friction' / 'logs')
    text = ''.join(p.read_text() for p in logs.iterdir())
    assert 'realtime stats' in text and 'Traceback' not in text
    # one mode's bag: the three record the same topics through the same writers
    readable_by_rosbags(tmp_path / 'setpoint_pid_friction' / 'bag', tmp_path / 'ros1.bag')
    # the report as a user sees it: headless Chromium, no console errors, every plot
    # drawn, and the animated arm at the recorded pose of the time its slider shows
    from report_browser import check_report

    from twolink_analysis.bagread import read_bag
    from twolink_core.model.params import ArmParams
    arm = ArmParams()
    states = read_bag(str(tmp_path / 'setpoint_pid_friction' / 'bag')).find('joint_states')

    def recorded(t):
        k = int(np.argmin(np.abs(states.stamp - round(t * 1e9))))
        assert abs(states.stamp[k] - t * 1e9) < 1e3          # a recorded sample's time
        q = states.fields['position'][k]
        return q[0], q[1], arm.link1_length_m, arm.link2_length_m
    errors, images, checked, moved = check_report(tmp_path / 'report.html',
                                                  {'setpoint_pid_friction': recorded})
    assert not errors, errors
    assert images and all(done and width > 0 for done, width in images), images
    assert len(checked) == 3 and max(max(dx, dy) for _, _, dx, dy in checked) < 1e-9, checked
    assert float(moved) > 0.0
