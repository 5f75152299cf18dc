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
    refused_in_one_line(cli('experiment', 'friction-id', '--plan', plan, '--out', str(out)),
                        needle, out)


@pytest.mark.parametrize('args,needle', [(('friction-id', '--seconds', '2'), 'applies to'),
                                         (('setpoint', '--seconds', '0'), 'positive'),
                                         (('tracking', '--seconds', 'nan'), 'positive')])
def test_a_bad_run_length_is_refused_in_one_line_before_the_graph_starts(cli, tmp_path, args,
                                                                          needle):
    out = tmp_path / 'exp'
    refused_in_one_line(cli('experiment', *args, '--out', str(out)), needle, out)


def test_identify_inertia_through_the_graph_writes_a_file_the_controller_takes(cli, tmp_path,
                                                                              domain_id):
    """`twolink identify --what inertia`: the excitation tracked through the graph (one
    period: the suite's budget; the verb's default is three), the base parameters fitted
    and written as controller.model_base_parameters, which a run then takes."""
    import json
    import os

    from twolink_core.ident import inertia
    out = tmp_path / 'identify'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    res = cli('identify', '--what', 'inertia', '--periods', '1', '--out', str(out), '--json',
              env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads(res.stdout)
    errors = summary['inertia']['errors_percent']
    print('FIGURE identify_inertia_one_period_error_pct=' + ','.join(
        f'{k}:{v:.2f}' for k, v in errors.items()))
    assert all(abs(errors[k]) < 1.0 for k in ('g1', 'g2')), errors
    assert all(abs(errors[k]) < 10.0 for k in ('a', 'b', 'd', 'd22')), errors
    scenario = build_scenario(str(out / 'identified.yaml'), [])
    theta = scenario.controller.model_base_parameters
    assert len(theta) == 6 and theta[0] == summary['inertia']['theta']['a']
    assert np.allclose(theta, inertia.base_parameters(scenario.robot), rtol=0.1)
    assert (out / 'report.html').exists() and (out / 'excitation.png').exists()


@pytest.mark.wallclock
def test_identify_inertia_through_a_virtual_mcu_fits_the_plant(cli, tmp_path, domain_id):
    """`twolink identify --what inertia --hardware sim`: the device's own loop tracks the
    excitation (the host streams 100 points a second 2 s ahead; the device interpolates)
    and the fit takes the voltage the device reports it put out, so a busy host thins the
    record but does not move the arm.
    Driven from the runner's process instead, the inertias came out up to 128 % off
    beside a busy core and once the whole fit was lost; measured with this path, quiet
    and beside one and two busy cores: every parameter within 3.5 %. Wallclock all the
    same: the virtual MCU is a realtime device, and run beside the QEMU set-point test
    (QEMU at SCHED_FIFO 61) it was late for 49 % of its ticks and the fit was refused
    (18 usable rows), once 39 % off, while the host streamed a point a tick 0.25 s ahead.
    With 2 s of points: within 3.5 % beside two busy cores and with the host stopped for
    1.5 s in the middle, no hold."""
    import json
    import os
    out = tmp_path / 'identify'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    res = cli('identify', '--what', 'inertia', '--periods', '1', '--hardware', 'sim',
              '--out', str(out), '--json', env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    inert = json.loads(res.stdout)['inertia']
    errors = inert['errors_percent']
    print('FIGURE identify_inertia_virtual_mcu_error_pct=' + ','.join(
        f'{k}:{v:.2f}' for k, v in errors.items()) + f' rows={inert["rows"]} '
        f'lost={inert["unpaired_samples"]} held_ticks={inert["underrun_ticks"]}')
    assert 'device' in inert['tracked_by']
    assert all(abs(errors[k]) < 1.0 for k in ('g1', 'g2')), errors
    assert all(abs(errors[k]) < 10.0 for k in ('a', 'b', 'd', 'd22')), errors
    assert (out / 'identified.yaml').exists()


@pytest.mark.parametrize('args,needle', [(('--what', 'mass'), '--what'),
                                         (('--periods', '0'), '--periods')])
def test_identify_refuses_bad_input_in_one_line(cli, tmp_path, args, needle):
    out = tmp_path / 'identify'
    refused_in_one_line(cli('identify', *args, '--out', str(out)), needle, out)


def refused_in_one_line(res, needle, out):
    """Exit status 2, one line on stderr naming ``needle``, no results folder."""
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert not out.exists()
