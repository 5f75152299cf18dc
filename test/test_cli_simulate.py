"""`twolink simulate`: sweeps and Monte Carlo to a table, plots and report; clean refusals."""
import csv
import json
import os

import pytest


def test_sweep_and_monte_carlo_write_a_complete_study(cli, tmp_path):
    out = tmp_path / 'study'
    res = cli('simulate', '--duration', '0.5', '--sweep', 'controller.joint1.p=10:40:3',
              '--sweep', 'plant_friction_error_pct=-20,20', '--monte-carlo', '4',
              '--set', 'trajectory.kind:=sinusoid', '--out', str(out), '--json')
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert info['arms'] == 3 * 2 * 4 and info['compiled_arms'] == 24
    assert info['arm_seconds_per_s'] > 0
    assert info['settings']['set'] == ['trajectory.kind:=sinusoid']
    with open(out / 'results.csv') as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 24
    assert {'controller.joint1.p', 'plant_friction_error_pct', 'mc_mass_factor',
            'rmse_deg_j1', 'final_error_deg_j2', 'saturation_fraction_j1'} <= set(rows[0])
    for name in ('summary.json', 'report.html', 'traces.png', 'grid.png', 'monte_carlo.png',
                 'sweep_controller.joint1.p.png', 'sweep_plant_friction_error_pct.png'):
        assert (out / name).is_file(), name
    assert 'arms (100 %)' in res.stderr


def test_single_arm_default_run(cli, tmp_path):
    res = cli('simulate', '--duration', '0.3', '--out', str(tmp_path / 'one'), '--no-plots')
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith('1 arms x 0.3 s')
    assert sorted(os.listdir(tmp_path / 'one')) == ['results.csv', 'summary.json']


def test_bad_input_is_one_line_status_2_and_leaves_nothing(cli, tmp_path):
    out = tmp_path / 'bad'
    for args, needle in ((['--sweep', 'controller.joint1.q=1:2:2'], 'unknown parameter'),
                         (['--sweep', 'controller.joint1.p=-1,2'], 'controller.joint1.p'),
                         (['--sweep', 'controller.joint1.p'], '--sweep'),
                         (['--set', 'controller.nope:=1'], 'controller.nope'),
                         (['--set', 'controller.mode:=fast'], 'controller.mode'),
                         (['--monte-carlo', '3', '--mass-sd', '90'], 'mass_sd_pct'),
                         (['--duration', '0'], '--duration'),
                         (['--cluster', 'local:0'], '--cluster'),
                         (['--cluster', 'somewhere'], '--cluster'),
                         (['--params', str(tmp_path / 'missing.yaml')], 'missing.yaml')):
        res = cli('simulate', '--out', str(out), *args)
        assert res.returncode == 2, (args, res.stderr)
        assert needle in res.stderr, (args, res.stderr)
        assert 'Traceback' not in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert not out.exists() and not (tmp_path / 'bad.partial').exists()


def test_list_parameters_names_the_mismatch_knobs(cli):
    res = cli('simulate', '--list-parameters')
    assert res.returncode == 0
    assert 'controller.joint1.p = ' in res.stdout
    assert 'plant_friction_error_pct:' in res.stdout


@pytest.mark.multicore                      # a local Dask cluster of 2 workers
def test_cluster_run_writes_the_local_table(cli, tmp_path):
    """--cluster local:2: the same results.csv as the run here, progress per chunk."""
    study = ['--duration', '0.4', '--sweep', 'controller.joint2.p=10:30:3', '--monte-carlo',
             '6', '--no-plots', '--chunk-arms', '3']
    here = cli('simulate', *study, '--out', str(tmp_path / 'here'))
    there = cli('simulate', *study, '--out', str(tmp_path / 'there'), '--cluster', 'local:2')
    assert here.returncode == 0 and there.returncode == 0, there.stderr
    assert (tmp_path / 'here' / 'results.csv').read_bytes() == \
        (tmp_path / 'there' / 'results.csv').read_bytes()
    assert 'cluster tcp://127.0.0.1:' in there.stderr and '6 chunks' in there.stdout
    assert there.stderr.count('arms (') >= 1
