"""Files of a finished study (``twolink simulate``): table, summary, plots, HTML report.

Written into a temporary folder and moved into place when complete (as :func:`analyze`),
so an interrupted study never leaves a partial folder that looks finished.
"""
from __future__ import annotations

import csv
import html
import json
import math
import os
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twolink_analysis.analysis import STYLE  # noqa: E402
from twolink_analysis.analysis import embed_png  # noqa: E402
from twolink_analysis.analysis import staged_dir  # noqa: E402
from twolink_core import interfaces  # noqa: E402
from twolink_core.studies.study import StudyResult  # noqa: E402

MAX_TRACES = 20


def summary(result: StudyResult, settings: dict[str, Any]) -> dict[str, Any]:
    """Figures of the study: timing, and per metric the min / median / max over arms."""
    stats = {}
    for name, values in result.columns().items():
        if name == 'arm' or name in result.input_names:
            continue
        finite = values[np.isfinite(values)]
        if finite.size:
            stats[name] = {'min': float(finite.min()), 'median': float(np.median(finite)),
                           'max': float(finite.max()),
                           'worst_arm': int(np.argmax(np.where(np.isfinite(values), values,
                                                               -np.inf)))}
    return {'settings': settings, 'arms': result.n_arms,
            'compiled_arms': result.compiled_arms, 'scalar_arms': result.scalar_arms,
            'threads': result.threads, 'runner': result.runner, 'chunks': result.chunks,
            'duration_s': result.duration_s,
            'wall_s': result.wall_s, 'compile_or_cache_load_s': result.compile_s,
            'arm_seconds_per_s': result.arm_seconds_per_s,
            'inputs': result.input_names, 'metrics': stats}


def write_table(result: StudyResult, path: str) -> None:
    """results.csv: one row per arm, inputs then metrics (degrees; fractions for saturation)."""
    cols = result.columns()
    names = list(cols)
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(names)
        for i in range(result.n_arms):
            writer.writerow([repr(float(cols[n][i])) if n != 'arm' else int(cols[n][i])
                             for n in names])


def plot_traces(result: StudyResult, path: str) -> None:
    """Reference and up to MAX_TRACES arms' angles, per joint."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    show = np.unique(np.linspace(0, result.n_arms - 1, min(MAX_TRACES, result.n_arms))
                     .astype(int))
    for j in (0, 1):
        ax = axes[j]
        for i in show:
            ax.plot(result.time, np.degrees(result.position[i, :, j]), lw=0.8, alpha=0.7)
        ax.plot(result.time, np.degrees(result.reference[show[0], :, j]), 'k--', lw=1.2,
                label='reference')
        ax.set_ylabel(f'{interfaces.JOINT_NAMES[j]} [deg]')
        ax.grid(alpha=0.3)
        ax.legend(loc='best')
    for i in show:
        axes[2].plot(result.time, result.voltage[i, :, 0], lw=0.6, alpha=0.6)
    axes[2].set_ylabel('joint 1 command [V]')
    axes[2].set_xlabel('t [s]')
    axes[2].grid(alpha=0.3)
    fig.suptitle(f'{len(show)} of {result.n_arms} arms')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_sweep(result: StudyResult, name: str, path: str) -> None:
    """Metrics against one swept input (median and range over the other inputs)."""
    x_all = result.inputs[:, result.input_names.index(name)]
    xs = np.unique(x_all)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, metric in zip(axes, ('rmse_deg', 'final_error_deg')):
        for j in (0, 1):
            vals = result.metrics[metric][:, j]
            med = [np.median(vals[x_all == x]) for x in xs]
            lo = [np.min(vals[x_all == x]) for x in xs]
            hi = [np.max(vals[x_all == x]) for x in xs]
            ax.plot(xs, med, 'o-', label=interfaces.JOINT_NAMES[j])
            if result.n_arms > len(xs):
                ax.fill_between(xs, lo, hi, alpha=0.2)
        ax.set_xlabel(name)
        ax.set_ylabel(metric.replace('_deg', ' [deg]'))
        ax.set_yscale('log' if np.all(result.metrics[metric] > 0) else 'linear')
        ax.grid(alpha=0.3, which='both')
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_grid(result: StudyResult, names: list[str], path: str) -> None:
    """Joint-1 RMSE over the first two swept inputs (median over any others)."""
    xi, yi = (result.input_names.index(n) for n in names[:2])
    xs, ys = np.unique(result.inputs[:, xi]), np.unique(result.inputs[:, yi])
    grid = np.full((len(ys), len(xs)), math.nan)
    vals = result.metrics['rmse_deg'][:, 0]
    for a, x in enumerate(xs):
        for b, y in enumerate(ys):
            sel = (result.inputs[:, xi] == x) & (result.inputs[:, yi] == y)
            if sel.any():
                grid[b, a] = np.median(vals[sel])
    fig, ax = plt.subplots(figsize=(7, 5))
    mesh = ax.pcolormesh(xs, ys, grid, shading='nearest')
    fig.colorbar(mesh, ax=ax, label='joint 1 RMSE [deg]')
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_histograms(result: StudyResult, path: str) -> None:
    """Distribution of RMSE and final error over the arms (Monte Carlo)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, metric in zip(axes, ('rmse_deg', 'final_error_deg')):
        for j in (0, 1):
            ax.hist(result.metrics[metric][:, j], bins=min(50, max(5, result.n_arms // 10)),
                    alpha=0.6, label=interfaces.JOINT_NAMES[j])
        ax.set_xlabel(metric.replace('_deg', ' [deg]'))
        ax.set_ylabel('arms')
        ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_study(result: StudyResult, out_dir: str, settings: dict[str, Any],
                plots: bool = True) -> dict[str, str]:
    """Write results.csv, summary.json, plots and report.html into ``out_dir``."""
    files = {'table': 'results.csv', 'summary': 'summary.json'}
    with staged_dir(out_dir) as tmp:
        write_table(result, os.path.join(tmp, files['table']))
        info = summary(result, settings)
        with open(os.path.join(tmp, files['summary']), 'w') as stream:
            json.dump(info, stream, indent=2)
        if plots:
            files['traces_plot'] = 'traces.png'
            plot_traces(result, os.path.join(tmp, files['traces_plot']))
            swept = [n for n in result.input_names if not n.startswith('mc_')]
            for name in swept:
                key = f'sweep_plot_{name}'
                files[key] = f'sweep_{name}.png'
                plot_sweep(result, name, os.path.join(tmp, files[key]))
            if len(swept) >= 2:
                files['grid_plot'] = 'grid.png'
                plot_grid(result, swept, os.path.join(tmp, files['grid_plot']))
            if 'mc_draw' in result.input_names:
                files['monte_carlo_plot'] = 'monte_carlo.png'
                plot_histograms(result, os.path.join(tmp, files['monte_carlo_plot']))
            rows = ''.join(
                f'<tr><td>{html.escape(k)}</td><td>{v["min"]:.4g}</td><td>{v["median"]:.4g}'
                f'</td><td>{v["max"]:.4g}</td><td>{v["worst_arm"]}</td></tr>'
                for k, v in info['metrics'].items())
            body = [f'<h1>twolink simulate: {result.n_arms} arms</h1>',
                    f'<p>{result.duration_s:g} s each, {result.wall_s:.2f} s wall, '
                    f'{result.arm_seconds_per_s:,.0f} arm-s/s on {result.threads} threads; '
                    f'inputs: {html.escape(", ".join(result.input_names) or "none")}</p>',
                    '<table><tr><th>metric</th><th>min</th><th>median</th><th>max</th>'
                    f'<th>worst arm</th></tr>{rows}</table>']
            body += [embed_png(os.path.join(tmp, v)) for k, v in files.items()
                     if k.endswith('_plot')]
            files['report'] = 'report.html'
            with open(os.path.join(tmp, files['report']), 'w') as stream:
                stream.write('<!doctype html><html><head><meta charset="utf-8"><title>'
                             f'twolink simulate</title>{STYLE}</head><body>'
                             + '\n'.join(body) + '</body></html>')
    return {k: os.path.join(out_dir, v) for k, v in files.items()}
