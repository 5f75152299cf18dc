"""The first twolink verbs: fk, ik, dynamics, inverse-dynamics (one-line errors, --json)."""
import json
import math

import pytest


def test_fk_degrees_and_radians(cli):
    deg = json.loads(cli('fk', '90', '0', '--json').stdout)
    assert deg['x_m'] == pytest.approx(0.0, abs=1e-12) and deg['y_m'] == pytest.approx(0.49)
    rad = json.loads(cli('fk', str(math.pi / 2), '0', '--rad', '--json').stdout)
    assert rad['y_m'] == pytest.approx(0.49)


def test_ik_round_trips_fk_on_both_branches(cli):
    for elbow in ('up', 'down'):
        q = json.loads(cli('ik', '0.3', '0.2', '--elbow', elbow, '--json').stdout)['q']
        tip = json.loads(cli('fk', str(q[0]), str(q[1]), '--json').stdout)
        assert (tip['x_m'], tip['y_m']) == pytest.approx((0.3, 0.2), abs=1e-9)


def test_dynamics_formulations_agree(cli):
    out = json.loads(cli('dynamics', '--q', '10', '40', '--qd', '30', '-60', '--qdd',
                         '100', '50', '--json').stdout)
    assert out['max_abs_difference_nm'] < 1e-12
    assert len(out['mass_matrix_kg_m2']) == 2


def test_inverse_dynamics_reports_paper_figures(cli, tmp_path):
    res = cli('inverse-dynamics', 'fig6', '--json', '--out', str(tmp_path))
    out = json.loads(res.stdout)
    assert out['initial_torque_nm'][0] == pytest.approx(1.435, abs=5e-3)   # paper: ~1.4
    assert 1.5 < out['peak_abs_torque_nm'][0] < 1.65                      # paper: 1.55-1.6
    assert out['lagrange_newton_euler_max_gap_nm'] < 1e-10
    assert (tmp_path / 'inverse_dynamics_fig6.png').stat().st_size > 10_000


@pytest.mark.parametrize('args,needle', [
    (('fk', 'a', '0'), 'not a number'),
    (('fk', 'nan', '0'), 'must be finite'),
    (('ik', '1', '1'), 'too far'),
    (('ik', '0', '0'), 'too near'),
    (('inverse-dynamics', 'fig9'), 'invalid choice'),
    (('inverse-dynamics', 'fig6', '--duration', '-1'), 'positive'),
    (('dynamics',), 'required'),
    (('nonsense',), 'invalid choice'),
    (('up', '--nodes', 'plant,brain'), 'unknown: brain'),
    (('up', '--nodes', 'plant,plant'), 'at most once'),
    (('up', '--nodes', 'plant', '--hardware', 'sim'), 'no plant node'),
    (('up', '--record', '/'), 'exists'),
])
def test_bad_arguments_give_one_line_and_status_2(cli, args, needle):
    res = cli(*args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert 'Traceback' not in res.stderr
