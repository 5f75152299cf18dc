"""The identification program through the node graph: what it sees and sends equals the
offline run (twolink_core.ident.program.run_offline) bit for bit, and its bad input is
refused before anything runs."""
import numpy as np
import pytest

from twolink_core import interfaces
from twolink_core.ident import program as ident_program
from twolink_core.parameter_file import build_scenario
from twolink_runner.experiments import _program_driver

pytestmark = pytest.mark.ros


def test_the_program_through_the_graph_equals_the_offline_run(make_session):
    scenario = build_scenario(None, [])
    plan = ident_program.IdentificationPlan()
    program = ident_program.IdentificationProgram(plan, scenario.believed_robot,
                                          scenario.timing.control_period_s)
    record = {'time': [], 'position': [], 'voltage': []}
    session = make_session(skip_nodes=(interfaces.CONTROLLER_NODE,))
    _program_driver(program, record)(session)
    session.start()
    n = 4000                              # a hold, the first breakaway ramp and the next
    session.spin_until(lambda: len(record['time']) >= n, 120, 'program samples')
    session.close()
    offline = ident_program.run_offline(ident_program.IdentificationProgram(
        plan, scenario.believed_robot, scenario.timing.control_period_s), scenario,
        max_s=n / 1000.0 + 0.5)
    assert np.array_equal(np.array(record['time'][:n]), offline.time[:n])
    assert np.array_equal(np.array(record['position'][:n]), offline.position[:n])
    assert np.array_equal(np.array(record['voltage'][:n]), offline.voltage[:n])
    assert program.segments[1].kind == 'ramp' and program.segments[1].broke


@pytest.mark.parametrize('plan,needle', [('max_speed_rad_s:=[4.0,1.5]', 'unreachable'),
                                         ('speeds:=6', 'speeds'),
                                         ('poses:=3', 'poses')])
def test_a_bad_plan_is_refused_in_one_line_before_the_graph_starts(cli, tmp_path, plan,
                                                                   needle):
    out = tmp_path / 'id'
    res = cli('experiment', 'friction-id', '--plan', plan, '--out', str(out))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert not out.exists()


@pytest.mark.parametrize('args,needle', [(('friction-id', '--seconds', '2'), 'applies to'),
                                         (('setpoint', '--seconds', '0'), 'positive'),
                                         (('tracking', '--seconds', 'nan'), 'positive')])
def test_a_bad_run_length_is_refused_in_one_line_before_the_graph_starts(cli, tmp_path, args,
                                                                          needle):
    out = tmp_path / 'exp'
    res = cli('experiment', *args, '--out', str(out))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert not out.exists()
