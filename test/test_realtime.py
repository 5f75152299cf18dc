"""Realtime through the graph: the experiments run and report as in lockstep, and the
loop holds the set point (the figures against the aims are benchmarks/graph_speed.py's;
the bound here only catches a loop that no longer holds at all)."""
import json

import pytest

pytestmark = pytest.mark.ros


def test_setpoint_experiment_in_realtime_reports_like_lockstep(cli, tmp_path, domain_id):
    import os
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    res = cli('experiment', 'setpoint', '--set', 'timing.mode:=realtime', '--out',
              str(tmp_path), '--json', env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert (tmp_path / 'report.html').exists()
    modes = summary['setpoint']['modes']
    assert set(modes) == {'pid', 'pid_friction', 'pid_friction_feedforward'}
    for mode, joints in modes.items():
        errors = [joints[j]['steady_state_error_deg'] for j in ('joint1', 'joint2')]
        print(f'FIGURE realtime_setpoint_{mode}_deg={errors[0]:.3f}/{errors[1]:.3f}')
        assert max(errors) < 1.0, (mode, errors)          # diverging runs gave 30-280 deg
    logs = (tmp_path / 'setpoint_pid_friction' / 'logs')
    text = ''.join(p.read_text() for p in logs.iterdir())
    assert 'realtime stats' in text and 'Traceback' not in text
