"""`twolink tune`: gains from the batch simulator over Monte Carlo plants, checked through
the node graph; bad input refused."""
import json

import pytest

pytestmark = pytest.mark.ros


@pytest.mark.timeout(300)
def test_tune_beats_table3_and_the_graph_reproduces_the_simulator(cli, tmp_path, domain_id):
    out = tmp_path / 'tune'
    res = cli('tune', '--plants', '3', '--candidates', '10', '--generations', '3',
              '--duration', '3', '--verify', '1', '--domain-id', str(domain_id),
              '--out', str(out))
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / 'tune.json').read_text())
    best, table3 = summary['best'], summary['table3']
    print(f'FIGURE tune_score tuned={best["score"]:.3f} table3={table3["score"]:.3f} '
          f'candidates_per_s={summary["evaluations_per_s"]:.1f}')
    assert best['feasible'] and best['score'] < table3['score']
    assert 'generation 3/3' in res.stderr
    # the tuned and Table 3 gains through the lockstep graph on plant 0, both runs: the
    # graph's figures are the simulator's (the stated band: 1e-9 deg)
    rows = summary['verification']
    assert len(rows) == 4 and {r['gains'] for r in rows} == {'tuned', 'Table 3'}
    assert max(r['difference'] for r in rows) <= 1e-9
    text = (out / 'tuned.yaml').read_text()
    assert 'ros__parameters' in text and str(round(best['gains']['joint1']['p'], 6))[:6] in text
    for name in ('report.html', 'convergence.png', 'tradeoff.png', 'comparison.png'):
        assert (out / name).is_file()


@pytest.mark.parametrize('args,needle', [
    (['--plants', '0'], '--plants'),
    (['--max-overshoot', '-1'], 'max_overshoot_deg'),
    (['--duration', '0.1'], 'duration_s'),
    (['--max-overshoot', '0', '--max-saturation', '0', '--generations', '1',
      '--candidates', '4', '--plants', '1', '--duration', '1', '--verify', '0'],
     'no candidate met the limits'),
])
def test_bad_tune_input_is_one_line_exit_2_and_no_file(cli, tmp_path, args, needle):
    out = tmp_path / 'tune'
    res = cli('tune', '--out', str(out), *args)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if not ln.startswith('twolink tune: gen')]
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert not (out / 'tuned.yaml').exists()
