"""``twolink analyze``: a bag in, metrics JSON, aligned CSV, plots and an HTML report out."""
from __future__ import annotations

import base64
from collections.abc import Iterator
from contextlib import contextmanager
import csv
from dataclasses import dataclass
import html
import json
import os
import shutil

import numpy as np

from twolink_analysis.bagread import BagData
from twolink_analysis.bagread import read_bag
from twolink_analysis.metrics import Signals
from twolink_analysis.metrics import align
from twolink_analysis.metrics import compute_metrics
from twolink_analysis.metrics import metrics_dict
from twolink_core.model.params import RobotParams


@dataclass
class AnalysisResult:
    """What :func:`analyze` produced."""

    bag: BagData
    signals: Signals
    metrics: dict
    files: dict[str, str]


def write_csv(sig: Signals, path: str) -> None:
    """The aligned signals, one row per plant step."""
    cols = sig.columns()
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(cols)
        writer.writerows(np.column_stack(list(cols.values())).tolist())


@contextmanager
def staged_dir(out_dir: str) -> Iterator[str]:
    """A temporary folder beside ``out_dir`` that replaces it only if the block succeeds.

    So a failed or interrupted run never leaves a partial result looking complete.
    """
    tmp = out_dir.rstrip('/') + '.partial'
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    try:
        yield tmp
        if os.path.exists(out_dir):
            shutil.rmtree(out_dir)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def embed_png(path: str) -> str:
    """An <img> tag with the PNG inlined (the report is one self-contained file)."""
    with open(path, 'rb') as stream:
        data = base64.b64encode(stream.read()).decode()
    return f'<img alt="{html.escape(os.path.basename(path))}" src="data:image/png;base64,{data}">'


def metrics_table(metrics: dict) -> str:
    """HTML table: one row per metric, one column per joint."""
    joints = list(metrics)
    keys = [k for k in metrics[joints[0]] if any(metrics[j][k] is not None for j in joints)]
    rows = ''.join(
        '<tr><th>{}</th>{}</tr>'.format(html.escape(k), ''.join(
            '<td>{}</td>'.format('' if metrics[j][k] is None else
                                 (f'{metrics[j][k]:.4g}' if isinstance(metrics[j][k], float)
                                  else html.escape(str(metrics[j][k])))) for j in joints))
        for k in keys)
    head = ''.join(f'<th>{html.escape(j)}</th>' for j in joints)
    return f'<table><tr><th>metric</th>{head}</tr>{rows}</table>'


STYLE = ('<style>body{font-family:sans-serif;max-width:1000px;margin:auto}'
         'table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;'
         'padding:3px 8px;text-align:right}th{background:#eee}img{max-width:100%}</style>')


def analyze(bag_path: str, out_dir: str, title: str | None = None,
            robot: RobotParams | None = None) -> AnalysisResult:
    """Read, align, measure, plot and report one bag into ``out_dir``.

    Files are written to a temporary folder and moved into place only when all are done,
    so a failed analysis never leaves a partial result looking complete.
    """
    robot = robot or RobotParams()
    bag = read_bag(bag_path)
    sig = align(bag)
    metrics = metrics_dict(compute_metrics(sig, robot))
    # matplotlib only for a bag that read: a refused one costs its process 0.6 s less
    from twolink_analysis import plots
    title = title or os.path.basename(os.path.normpath(bag_path))
    with staged_dir(out_dir) as tmp:
        files = {'metrics': 'metrics.json', 'signals': 'signals.csv',
                 'tracking_plot': 'tracking.png', 'command_plot': 'command.png',
                 'torque_plot': 'torque.png', 'report': 'report.html'}
        with open(os.path.join(tmp, files['metrics']), 'w') as stream:
            json.dump({'bag': bag_path, 'storage': bag.storage, 'message_counts': bag.counts,
                       'duration_s': float(sig.time[-1] - sig.time[0]),
                       'joints': metrics}, stream, indent=2)
        write_csv(sig, os.path.join(tmp, files['signals']))
        plots.tracking(sig, os.path.join(tmp, files['tracking_plot']), f'{title}: angles')
        has_terms = bool(sig.terms)
        if has_terms:
            plots.command(sig, os.path.join(tmp, files['command_plot']), f'{title}: command')
        else:
            del files['command_plot']
        plots.torque(sig, os.path.join(tmp, files['torque_plot']), f'{title}: torque',
                     robot.motor.stall_torque_nm)
        body = [f'<h1>{html.escape(title)}</h1>',
                f'<p>bag <code>{html.escape(bag_path)}</code> ({bag.storage}), '
                f'{len(sig.time)} plant steps, {sig.time[-1] - sig.time[0]:.3f} s</p>',
                metrics_table(metrics)]
        for key in ('tracking_plot', 'command_plot', 'torque_plot'):
            if key in files:
                body.append(embed_png(os.path.join(tmp, files[key])))
        with open(os.path.join(tmp, files['report']), 'w') as stream:
            stream.write(f'<!doctype html><html><head><meta charset="utf-8"><title>'
                         f'{html.escape(title)}</title>{STYLE}</head><body>'
                         + '\n'.join(body) + '</body></html>')
    return AnalysisResult(bag, sig, metrics, {k: os.path.join(out_dir, v)
                                              for k, v in files.items()})
