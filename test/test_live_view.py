"""`twolink up --foxglove`: the run served over the Foxglove WebSocket protocol, checked
with a plain WebSocket client (websockets): channels, frames against the core's forward
kinematics, message rate; a port in use is one line and exit 2."""
import json
import math
import os
from pathlib import Path
import signal
import struct
import subprocess
import time

import numpy as np
import pytest
from websockets.sync.client import connect

from twolink_core.model.kinematics import forward
from twolink_core.model.params import ArmParams

pytestmark = pytest.mark.ros
LAYOUT = (Path(__file__).parents[1] / 'src' / 'twolink_bringup' / 'config'
          / 'foxglove_layout.json')
SUBPROTOCOL = 'foxglove.sdk.v1'
EXPECTED = {'/tf': 'foxglove.FrameTransforms', '/scene': 'foxglove.SceneUpdate',
            '/robot_description': 'std_msgs/String', '/log': 'foxglove.Log',
            '/twolink/joint_states': 'twolink.JointState',
            '/twolink/reference': 'twolink.JointState',
            '/twolink/joint1/pwm': 'twolink.Float64'}


def start_up(port, domain_id, tmp_path, *extra):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    return subprocess.Popen(['twolink', 'up', '--foxglove', str(port), '--duration', '60',
                             '--log-dir', str(tmp_path / 'logs'), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)


def compose(transforms):
    """Tip position in base_link from the base->link1->link2->tip chain (planar, z)."""
    x = y = angle = 0.0
    for tf in transforms:
        t, r = tf['translation'], tf['rotation']
        x += math.cos(angle) * t['x'] - math.sin(angle) * t['y']
        y += math.sin(angle) * t['x'] + math.cos(angle) * t['y']
        angle += 2.0 * math.atan2(r['z'], r['w'])
    return x, y


@pytest.mark.wallclock                      # the server drops for a slow client
@pytest.mark.timeout(120)
def test_channels_frames_and_rate_over_a_plain_websocket(domain_id, tmp_path):
    port = 20000 + 10 * domain_id
    proc = start_up(port, domain_id, tmp_path)
    try:
        for _ in range(150):
            try:
                ws = connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL])
                break
            except OSError:
                time.sleep(0.2)
        else:
            raise AssertionError('no live view')
        # the layout in the repo plots only topics the live view serves: wait for those
        # too (the server may advertise its channels over several messages)
        layout = json.loads(LAYOUT.read_text())
        layout_topics = {path['value'].split('.')[0] for panel in layout['configById'].values()
                         for path in panel.get('paths', [])}
        channels = {}
        end = time.monotonic() + 30
        while not set(EXPECTED) | layout_topics <= {c['topic'] for c in channels.values()}:
            assert time.monotonic() < end, channels
            msg = ws.recv(timeout=10)
            if isinstance(msg, str) and json.loads(msg)['op'] == 'advertise':
                channels.update({c['id']: c for c in json.loads(msg)['channels']})
        by_topic = {c['topic']: c for c in channels.values()}
        for topic, schema in EXPECTED.items():
            assert by_topic[topic]['schemaName'] == schema, topic
        wanted = ['/tf', '/twolink/joint_states', '/scene']
        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': i, 'channelId': by_topic[t]['id']} for i, t in enumerate(wanted)]}))
        got = {t: [] for t in wanted}
        # until the run has moved 2 s of graph time (a slow machine takes seconds to start
        # it; the rate below is over graph time), 30 s at most
        end = time.monotonic() + 30.0
        while time.monotonic() < end and len(got['/tf']) < 100:
            msg = ws.recv(timeout=5)
            if isinstance(msg, bytes) and msg[0] == 1:
                sub, log_ns = struct.unpack_from('<IQ', msg, 1)
                got[wanted[sub]].append((log_ns, json.loads(msg[13:])))
        ws.close()
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(30)
    arm = ArmParams()
    states = {m['stamp_ns']: m['position'] for _, m in got['/twolink/joint_states']}
    checked = 0
    for log_ns, tf in got['/tf']:
        assert [t['child_frame_id'] for t in tf['transforms']] == ['link1', 'link2', 'tip']
        q = states.get(log_ns)
        if q is None:
            continue
        x, y = forward(q[0], q[1], arm.link1_length_m, arm.link2_length_m)
        tip = compose(tf['transforms'])
        assert tip == pytest.approx((float(x), float(y)), abs=1e-12)
        checked += 1
    assert checked > 20, ({t: len(v) for t, v in got.items()},
                          [ns for ns, _ in got["/tf"][:3]], sorted(states)[:3])
    stamps = np.array([t for t, _ in got['/tf']])
    rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)
    print(f'FIGURE live_view_tf_hz_graph_time={rate:.1f} messages={len(stamps)}')
    # decimated at its source to 50 Hz of graph time (--foxglove-rate): the first sample
    # of each 20 ms slot, never two in one; most of them reach this client (how many is
    # the machine's business: the server drops for a slow client, so the rate is a
    # figure, not a check)
    slots = np.diff(stamps // 20_000_000)
    assert np.all(slots >= 1), 'two samples in one 20 ms slot'
    assert np.median(slots) == 1, 'slots skipped: decimated below 50 Hz?'
    assert got['/scene'] and {e['frame_id'] for e in got['/scene'][-1][1]['entities']} == \
        {'link1', 'link2'}


def test_a_port_in_use_is_one_line_and_exit_2(domain_id, tmp_path):
    import socket
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        sock.listen()
        port = sock.getsockname()[1]
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
        res = subprocess.run(['twolink', 'up', '--foxglove', str(port), '--duration', '1'],
                             capture_output=True, text=True, timeout=60, env=env)
    assert res.returncode == 2, res.stderr
    errors = [ln for ln in res.stderr.splitlines() if 'error' in ln]
    assert len(errors) == 1 and f'127.0.0.1:{port}' in errors[0], res.stderr
    assert 'Traceback' not in res.stderr


class _FakePublisher:
    def __init__(self, topic):
        self.topic, self.sent = topic, []

    def publish(self, data):
        self.sent.append(data)


class _FakeNode:
    def __init__(self):
        self.publishers = {}

    def create_publisher(self, msg_type, topic, qos_profile):
        return self.publishers.setdefault(topic, _FakePublisher(topic))


def test_the_feed_copies_the_first_sample_of_each_period_and_nothing_when_off():
    """LiveFeed: at 50 Hz of graph time, 1 kHz samples -> one in 20, the same bytes, on
    live/<topic>; a restart (time back) starts a new period; rate 0: no publisher."""
    from std_msgs.msg import Float64

    from twolink_core import interfaces
    from twolink_core.timing.rates import LoopTiming
    from twolink_ros.node_support import LiveFeed
    node = _FakeNode()
    feed = LiveFeed(node, LoopTiming(live_feed_hz=50.0), {interfaces.PWM[0]: Float64})
    for k in (*range(100), 0, 1):                          # 0.1 s, then a restart at 0
        feed.offer(interfaces.PWM[0], k * 1_000_000, bytes([k]))
    sent = node.publishers[interfaces.live_topic(interfaces.PWM[0])].sent
    assert sent == [bytes([k]) for k in (0, 20, 40, 60, 80, 0)]
    off = _FakeNode()
    LiveFeed(off, LoopTiming(), {interfaces.PWM[0]: Float64}).offer(interfaces.PWM[0], 0, b'x')
    assert off.publishers == {}


def test_a_recorder_leaves_the_feed_out_unless_it_is_named():
    from twolink_core import interfaces
    from twolink_core.wire.recording import RecorderConfig
    from twolink_core.wire.recording import selects
    live = '/twolink/' + interfaces.live_topic(interfaces.JOINT_STATES)
    assert not selects(RecorderConfig(), live, '/twolink')
    assert selects(RecorderConfig(), '/twolink/joint_states', '/twolink')
    assert selects(RecorderConfig(topics=(interfaces.live_topic('joint_states'),)), live,
                   '/twolink')


def test_a_push_is_an_arrow_whose_head_is_at_the_tip():
    """The live view's push arrow (twolink_runner.live.tip_wrench_arrow): along the
    force, its head at the tip, 5 cm per newton; no force deletes it."""
    from twolink_runner.live import ARROW_M_PER_N
    from twolink_runner.live import tip_wrench_arrow
    arm = ArmParams()
    q = (-1.2, 0.6)
    tip = forward(*q, arm.link1_length_m, arm.link2_length_m)
    scene = tip_wrench_arrow(arm, 5, *q, 0.6, -0.8)
    arrow = scene['entities'][0]['arrows'][0]
    length = arrow['shaft_length'] + arrow['head_length']
    assert length == pytest.approx(ARROW_M_PER_N * 1.0)
    o = arrow['pose']['orientation']
    angle = 2.0 * math.atan2(o['z'], o['w'])
    assert angle == pytest.approx(math.atan2(-0.8, 0.6))
    p = arrow['pose']['position']
    head = (p['x'] + length * math.cos(angle), p['y'] + length * math.sin(angle))
    assert head == pytest.approx((float(tip[0]), float(tip[1])), abs=1e-12)
    gone = tip_wrench_arrow(arm, 6, *q, 0.0, 0.0)
    assert gone['entities'] == [] and gone['deletions'][0]['id'] == 'tip_wrench'
