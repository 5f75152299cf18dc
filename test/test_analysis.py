"""twolink analyze and twolink experiment: outputs, other storages, bad input."""
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from twolink_analysis.bagread import read_bag
from twolink_bag.bagio import TYPESTORE
from twolink_bag.bagio import BagWriter
from twolink_bag.bagio import make_qos

JS = 'sensor_msgs/msg/JointState'


def joint_state_cdr(k, q, names=('joint1', 'joint2')):
    from rosbags.typesys.stores.ros2_jazzy import builtin_interfaces__msg__Time as Time
    from rosbags.typesys.stores.ros2_jazzy import sensor_msgs__msg__JointState as JointState
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__Header as Header
    msg = JointState(header=Header(stamp=Time(sec=k // 1000, nanosec=(k % 1000) * 10 ** 6),
                                   frame_id=''),
                     name=list(names), position=np.array(q, float),
                     velocity=np.array([0.1 * k, -0.2 * k], float),
                     effort=np.array([], float))
    return TYPESTORE.serialize_cdr(msg, JS)


def write_bag(path, n=300, storage='mcap'):
    """A small synthetic run: the plant's joint_states and a reference step."""
    if storage == 'mcap':
        writer = BagWriter(str(path))
        writer.add_topic('/twolink/joint_states', JS, [make_qos(True)])
        writer.add_topic('/twolink/reference', JS, [make_qos(True)])
        for k in range(n):
            q = [-1.0 + 0.5 * (1 - math.exp(-k / 50)), 0.8 * (1 - math.exp(-k / 30))]
            writer.write('/twolink/joint_states', k * 10 ** 6, joint_state_cdr(k, q))
            writer.write('/twolink/reference', k * 10 ** 6, joint_state_cdr(k, [-0.5, 0.8]))
        writer.close()
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer
        with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
            conn = writer.add_connection('/arm/joint_states', JS, typestore=TYPESTORE)
            ref = writer.add_connection('/arm/reference', JS, typestore=TYPESTORE)
            for k in range(n):
                writer.write(conn, k * 10 ** 6, joint_state_cdr(k, [0.001 * k, 0.0]))
                writer.write(ref, k * 10 ** 6, joint_state_cdr(k, [0.5, 0.0]))


def test_fast_reader_equals_the_rosbags_deserializer(tmp_path):
    write_bag(tmp_path / 'bag')
    data = read_bag(str(tmp_path / 'bag'))
    js = data.find('joint_states')
    from rosbags.highlevel import AnyReader
    with AnyReader([tmp_path / 'bag']) as reader:
        conns = [c for c in reader.connections if c.topic == '/twolink/joint_states']
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in
                reader.messages(connections=conns)]
    assert np.array_equal(js.fields['position'], np.array([m.position for m in msgs]))
    assert np.array_equal(js.fields['velocity'], np.array([m.velocity for m in msgs]))
    assert np.array_equal(js.stamp, [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
                                     for m in msgs])
    assert js.joint_names == ('joint1', 'joint2')


def test_analyze_writes_metrics_csv_plots_and_report(tmp_path, cli):
    write_bag(tmp_path / 'bag')
    res = cli('analyze', str(tmp_path / 'bag'), '--out', str(tmp_path / 'an'), '--json')
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    j1 = out['metrics']['joint1']
    assert j1['kind'] == 'step'
    # the synthetic joint 1 approaches -0.5 rad as -1 + 0.5 (1 - exp(-k / 50)): the error
    # is the mean of 0.5 exp(-k / 50) over the last 10 % of the 300 samples
    expected = math.degrees(0.5 * np.mean(np.exp(-np.arange(270, 300) / 50)))
    assert j1['steady_state_error_deg'] == pytest.approx(expected, rel=1e-9)
    assert out['metrics']['joint2']['steady_state_error_deg'] == pytest.approx(
        math.degrees(0.8 * np.mean(np.exp(-np.arange(270, 300) / 30))), rel=1e-9)
    for name in ('metrics.json', 'signals.csv', 'tracking.png', 'torque.png', 'report.html'):
        assert (tmp_path / 'an' / name).stat().st_size > 100, name
    assert 'data:image/png;base64' in (tmp_path / 'an' / 'report.html').read_text()


def test_analyze_reads_sqlite3_bags_in_any_namespace(tmp_path, cli):
    write_bag(tmp_path / 'sq', storage='sqlite3')
    res = cli('analyze', str(tmp_path / 'sq'), '--out', str(tmp_path / 'an'), '--json')
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)['metrics']['joint1']['kind'] == 'step'


def corrupt_cases(tmp_path):
    write_bag(tmp_path / 'good')
    mcap = next((tmp_path / 'good').glob('*.mcap'))
    cases = {'missing': tmp_path / 'nope'}
    empty = tmp_path / 'empty'
    empty.mkdir()
    cases['empty folder'] = empty
    trunc = tmp_path / 'trunc'
    trunc.mkdir()
    (trunc / 'metadata.yaml').write_text((tmp_path / 'good' / 'metadata.yaml').read_text())
    (trunc / mcap.name).write_bytes(mcap.read_bytes()[:len(mcap.read_bytes()) // 2])
    cases['truncated'] = trunc
    junk = tmp_path / 'junk'
    junk.mkdir()
    (junk / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1, 2')
    cases['bad metadata'] = junk
    other = tmp_path / 'other'
    writer = BagWriter(str(other))
    writer.add_topic('/chatter', 'std_msgs/msg/String', [make_qos(True)])
    writer.write('/chatter', 1, TYPESTORE.serialize_cdr(
        TYPESTORE.types['std_msgs/msg/String'](data='hi'), 'std_msgs/msg/String'))
    writer.close()
    cases['no joint_states'] = other
    return cases


def test_bad_bags_give_one_line_status_2_and_no_output(tmp_path, cli):
    for label, path in corrupt_cases(tmp_path).items():
        out = tmp_path / f'out_{label.replace(" ", "_")}'
        res = cli('analyze', str(path), '--out', str(out))
        assert res.returncode == 2, (label, res.stdout, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and 'Traceback' not in res.stderr, (label, res.stderr)
        assert not out.exists() and not Path(str(out) + '.partial').exists(), label


@pytest.mark.ros
# a hang detector as long as the command's own timeout: 17 s alone, but 10,000 lockstep
# round trips through the command's probe beside a realtime test at SCHED_FIFO took
# 76-101 s (the suite's default 120 s was too near)
@pytest.mark.timeout(400)
def test_friction_bench_experiment_recovers_table2(tmp_path, cli, domain_id):
    """Through the graph: Fs, Fc, Fv within 5 % of the plant (Table 2); vs flagged as not
    identifiable from an open-loop sweep."""
    res = cli('experiment', 'friction-bench', '--out', str(tmp_path), '--domain-id',
              str(domain_id), '--json', timeout=400)
    assert res.returncode == 0, res.stderr[-2000:]
    params = json.loads(res.stdout)['friction-id']['parameters']
    for name in ('fs_pos', 'fc_pos', 'fv_pos', 'fs_neg', 'fc_neg', 'fv_neg'):
        assert abs(params[name]['error_percent']) <= 5.0, (name, params[name])
    assert not params['vs_pos']['identifiable']
    assert os.path.exists(tmp_path / 'friction_id' / 'bag' / 'metadata.yaml')
    assert (tmp_path / 'report.html').exists()


def test_the_bench_through_a_device_fits_the_pwm_the_device_applied():
    """Against a device the bench's fit takes the PWM the device reports it applied at
    each sample (device/terms, by stamp), NaN where a sample has none: a realtime bag's
    PWM messages carry no stamp (placed by receive time they lagged by up to 0.5 s)."""
    import types

    from twolink_core.device.loop_setup import pack_applied
    from twolink_core.model.motor import duty_to_voltage
    from twolink_core.sim.simulation import Scenario
    from twolink_runner.experiments import _applied_pwm
    driver = Scenario().robot.driver
    rows = [pack_applied(k * 1_000_000, (duty_to_voltage(k - 2, driver), 0.0))
            for k in range(5) if k != 3]
    terms = types.SimpleNamespace(fields={'data': rows})
    bag = types.SimpleNamespace(find=lambda name: terms if name == 'device/terms' else None)
    pwm = _applied_pwm(bag, np.arange(5) * 0.001, driver)
    assert pwm[[0, 1, 2, 4]].tolist() == pytest.approx([-2.0, -1.0, 0.0, 2.0], abs=1e-9)
    assert math.isnan(pwm[3])


def test_a_sparse_reference_reads_as_its_trajectory_not_a_staircase():
    """A reference at 100 Hz (what the device loop may be sent) under joint_states at
    1 kHz: between its points the analysis follows the quintic through them, as the
    device does, within 1e-8 rad of the 0.5 Hz sinusoid they sample (holding each point
    was up to 15 mrad off); at its points their own values; without accelerations, held."""
    from twolink_analysis.bagread import BagData
    from twolink_analysis.bagread import TopicData
    from twolink_analysis.metrics import align
    w, amp = math.pi, 0.5                                # 0.5 Hz
    t_states = np.arange(2000) * 10 ** 6
    t_ref = np.arange(0, 2000, 10) * 10 ** 6
    s = t_ref * 1e-9

    def topic(name, stamps, **fields):
        return TopicData(name, JS, stamps, stamps, {k: np.asarray(v) for k, v in
                                                    fields.items()}, ('joint1', 'joint2'))
    zeros = np.zeros((len(t_states), 2))
    states = topic('/twolink/joint_states', t_states, position=zeros, velocity=zeros,
                   effort=zeros)
    wave = np.column_stack([amp * np.sin(w * s), -amp * np.cos(w * s)])
    rate = np.column_stack([amp * w * np.cos(w * s), amp * w * np.sin(w * s)])
    ref = topic('/twolink/reference', t_ref, position=wave, velocity=rate, effort=-w * w * wave)
    sig = align(BagData('synthetic', {'/twolink/joint_states': states,
                                      '/twolink/reference': ref}, {}, 'mcap'))
    t = t_states * 1e-9
    truth = np.column_stack([amp * np.sin(w * t), -amp * np.cos(w * t)])
    within = t_states <= t_ref[-1]                       # after the last point: held
    assert np.max(np.abs(sig.reference_position - truth)[within]) < 1e-8
    assert np.array_equal(sig.reference_position[~within], np.repeat(wave[-1:], 9, axis=0))
    assert np.array_equal(sig.reference_position[::10], wave)
    held = topic('/twolink/reference', t_ref, position=wave, velocity=rate,
                 effort=np.zeros((len(t_ref), 0)))
    sig = align(BagData('synthetic', {'/twolink/joint_states': states,
                                      '/twolink/reference': held}, {}, 'mcap'))
    assert np.array_equal(sig.reference_position, np.repeat(wave, 10, axis=0))
