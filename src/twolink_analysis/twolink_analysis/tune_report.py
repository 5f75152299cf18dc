"""Files of a finished ``twolink tune``: parameter file, summary, trade-off plots, report."""
from __future__ import annotations

import html
import json
import os

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twolink_analysis.analysis import STYLE  # noqa: E402
from twolink_analysis.analysis import embed_png  # noqa: E402
from twolink_core.studies.tuning import TuneResult  # noqa: E402


def evaluation_dict(e) -> dict:
    return {'gains': {f'joint{j + 1}': dict(zip(('p', 'i', 'd'), map(float, e.gains[j])))
                      for j in (0, 1)},
            'score': e.score, 'feasible': e.feasible, 'violation': e.violation,
            'tracking_rmse_deg': e.tracking_rmse_deg.tolist(),
            'setpoint_error_deg': e.setpoint_error_deg.tolist(),
            'overshoot_deg': e.overshoot_deg.tolist(), 'saturation': e.saturation.tolist(),
            'generation': e.generation}


def _plots(result: TuneResult, out: str) -> dict:
    files = {}
    gens = sorted({e.generation for e in result.evaluations})
    best = [min(e.score for e in result.evaluations if e.generation <= g and e.feasible)
            if any(e.feasible for e in result.evaluations if e.generation <= g) else np.nan
            for g in gens]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(gens, best, 'o-', label='best feasible so far')
    ax.axhline(result.table3.score, ls='--', color='k', label='Table 3 (same plants)')
    ax.set_xlabel('generation')
    ax.set_ylabel('score [deg]')
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    files['convergence'] = os.path.join(out, 'convergence.png')
    fig.savefig(files['convergence'], dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 5))
    for feasible, style, label in ((True, 'o', 'feasible'), (False, 'x', 'over a limit')):
        sel = [e for e in result.evaluations if e.feasible == feasible]
        ax.plot([e.tracking_rmse_deg.sum() for e in sel],
                [e.setpoint_error_deg.sum() for e in sel], style, alpha=0.5, label=label)
    for e, marker, label in ((result.table3, 's', 'Table 3'), (result.best, '*', 'tuned')):
        ax.plot(e.tracking_rmse_deg.sum(), e.setpoint_error_deg.sum(), marker, ms=14,
                label=label)
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('0.5 Hz tracking RMSE, both joints [deg]')
    ax.set_ylabel('set-point error, both joints [deg]')
    ax.grid(alpha=0.3, which='both')
    ax.legend()
    fig.tight_layout()
    files['tradeoff'] = os.path.join(out, 'tradeoff.png')
    fig.savefig(files['tradeoff'], dpi=90)
    plt.close(fig)
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.5))
    for ax, (name, unit) in zip(axes, (('tracking_rmse_deg', 'deg'),
                                       ('setpoint_error_deg', 'deg'),
                                       ('overshoot_deg', 'deg (worst plant)'),
                                       ('saturation', 'share (worst plant)'))):
        x = np.arange(2)
        ax.bar(x - 0.2, getattr(result.table3, name), 0.4, label='Table 3')
        ax.bar(x + 0.2, getattr(result.best, name), 0.4, label='tuned')
        ax.set_xticks(x, ['joint 1', 'joint 2'])
        ax.set_title(name.replace('_', ' '))
        ax.set_ylabel(unit)
    axes[0].legend()
    fig.tight_layout()
    files['comparison'] = os.path.join(out, 'comparison.png')
    fig.savefig(files['comparison'], dpi=90)
    plt.close(fig)
    return files


def write_tune(result: TuneResult, out: str, params_text: str, settings: dict,
               verification: list | None = None) -> dict:
    """tuned.yaml, tune.json, the plots and report.html in ``out``; returns the paths."""
    os.makedirs(out, exist_ok=True)
    files = {'params': os.path.join(out, 'tuned.yaml'),
             'summary': os.path.join(out, 'tune.json'),
             'report': os.path.join(out, 'report.html')}
    with open(files['params'], 'w') as stream:
        stream.write(params_text)
    summary = {'settings': settings, 'best': evaluation_dict(result.best),
               'table3': evaluation_dict(result.table3),
               'evaluations': len(result.evaluations), 'wall_s': result.wall_s,
               'evaluations_per_s': result.evaluations_per_s,
               'simulated_arm_s': result.simulated_arm_s,
               'arm_seconds_per_s': result.simulated_arm_s / max(result.wall_s, 1e-9),
               'verification': [{k: (np.asarray(v).tolist() if k in ('graph', 'simulator')
                                     else v) for k, v in row.items()}
                                for row in verification or []]}
    with open(files['summary'], 'w') as stream:
        json.dump(summary, stream, indent=2, default=float)
    files.update(_plots(result, out))
    rows = ''.join(
        f'<tr><td>{label}</td>' + ''.join(
            f'<td>{v:.3g}</td>' for name in ('tracking_rmse_deg', 'setpoint_error_deg',
                                             'overshoot_deg', 'saturation')
            for v in getattr(e, name)) + f'<td>{e.score:.3f}</td></tr>'
        for label, e in (('Table 3', result.table3), ('tuned', result.best)))
    head = ''.join(f'<th>{n} j{j}</th>' for n in ('tracking RMSE', 'set-point error',
                                                    'overshoot', 'saturation')
                   for j in (1, 2))
    verify = ''
    if verification:
        verify = ('<h2>Through the node graph (lockstep)</h2><table><tr><th>gains</th>'
                  '<th>plant</th><th>run</th><th>figure</th><th>graph</th><th>simulator</th>'
                  '<th>difference</th></tr>' + ''.join(
                      f'<tr><td>{html.escape(v["gains"])}</td><td>{v["plant"]}</td>'
                      f'<td>{v["kind"]}</td><td>{v["figure"]}</td>'
                      f'<td>{np.round(v["graph"], 4).tolist()}</td>'
                      f'<td>{np.round(v["simulator"], 4).tolist()}</td>'
                      f'<td>{v["difference"]:.1e}</td></tr>'
                      for v in verification) + '</table>')
    gains = html.escape(json.dumps(summary['best']['gains']))
    body = (f'<h1>twolink tune</h1><p>{len(result.evaluations)} candidates on '
            f'{len(result.plants)} plants in {result.wall_s:.1f} s '
            f'({result.evaluations_per_s:.1f} candidates/s). Tuned gains: {gains}</p>'
            f'<table><tr><th></th>{head}<th>score</th></tr>{rows}</table>'
            + ''.join(embed_png(files[k]) for k in ('convergence', 'tradeoff', 'comparison'))
            + verify)
    with open(files['report'], 'w') as stream:
        stream.write('<!doctype html><html><head><meta charset="utf-8"><title>twolink tune'
                     f'</title>{STYLE}</head><body>{body}</body></html>')
    return files
