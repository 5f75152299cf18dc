"""``twolink identify``: the arm's model from its own motion, through the node graph (the
simulated plant, a virtual MCU, QEMU or a real port), into one parameter file.

* friction and gravity: the identification program of :mod:`twolink_core.ident.program`
  (breakaway probes and constant-velocity runs; eq. 42 per joint and side, the gravity
  moments of eq. 23-24), :func:`twolink_runner.experiments.identify_friction`;
* inertia: the periodic excitation of :mod:`twolink_core.ident.inertia` tracked in the
  controller's place, and the least squares of the six base parameters, with the
  friction just identified (or, without it, the parameter file's) taken off the motor
  torque.

``identified.yaml`` is the user's parameter file with a ``/**/controller`` section that
gives the controller what was found (compensator curves, arm masses for gravity,
``controller.model_base_parameters`` for the feedforward); what could not be resolved is
a comment at its top. ``report.html`` shows the parameters with their uncertainty, the
fits and the excitation; ``summary.json`` holds the same numbers.
"""
from __future__ import annotations

import html
import json
import math
import os

import numpy as np

from twolink_core.ident import WHAT
from twolink_runner import experiments
from twolink_runner.processes import eprint


def identify_model(ctx: experiments.Context, what: set[str], periods: int = 3) -> dict:
    """Identify ``what`` (a subset of :data:`WHAT`) through the graph; write
    ``identified.yaml``, ``report.html`` and ``summary.json`` under ``ctx.out``."""
    from twolink_core.ident import fit as ident_fit
    from twolink_core.ident import inertia
    from twolink_core.ident.program import Record
    os.makedirs(ctx.out, exist_ok=True)
    scenario = ctx.scenario()
    nominal = scenario.believed_robot
    summary: dict = {'what': [w for w in WHAT if w in what]}
    sections, comments = [], []
    believed = nominal
    if what & {'friction', 'gravity'}:
        result, _, out = experiments.identify_friction(ctx)
        believed = ident_fit.identified_robot(nominal, result)
        sections.append(ident_fit.controller_section(believed, friction='friction' in what,
                                                     gravity='gravity' in what))
        comments += [u.text() for u in result.unresolved_vs]
        summary['friction'] = out
    if 'inertia' in what:
        excitation = inertia.design_excitation(nominal)
        program = inertia.ExcitationProgram(excitation, nominal,
                                            scenario.timing.control_period_s, periods=periods)
        loop: dict = {}
        if ctx.hardware is None:           # the simulated plant: the program in the loop
            record = experiments.run_program(ctx, program, 'excitation')
            rec = Record(np.array(record['time']), np.array(record['position']),
                         np.array(record['voltage']))
            loop['tracked_by'] = 'the program in the controller\'s place'
        else:                              # a device: its own loop tracks the excitation
            device = experiments.run_excitation_on_device(ctx, program, 'excitation')
            loop.update({'tracked_by': 'the device\'s loop (controller.location device)',
                         'underrun_ticks': device.underrun_ticks,
                         'unpaired_samples': device.unpaired_samples})
            if device.underrun_ticks:      # the fit leaves out where a joint stood still
                eprint(
                    f'[excitation] the device held its last point for '
                    f'{device.underrun_ticks} ticks (the host sent the points later than '
                    'trajectory.lead_s): those stretches excite less')
            rec = Record(device.time, device.position, device.voltage)
        np.savez(os.path.join(ctx.out, 'excitation', 'record.npz'), time=rec.time,
                 position=rec.position, voltage=rec.voltage)
        fit = inertia.fit_base_parameters(rec, believed, program)
        sections.append(fit.controller_section())
        true = inertia.base_parameters(scenario.robot)
        plot = os.path.join(ctx.out, 'excitation.png')
        reference = np.array([program.reference(t)[0] for t in rec.time])
        excitation_plot(rec.time, rec.position, reference, plot)
        summary['inertia'] = {
            **fit.to_dict(), **loop, 'plot': plot, 'periods': periods,
            'seconds': float(rec.time[-1]) if len(rec.time) else 0.0,
            'excitation': {'period_s': excitation.period_s,
                           'condition': inertia.condition(
                               excitation, inertia.base_parameters(nominal))},
            'friction_from': 'identified' if what & {'friction', 'gravity'} else
                             'the parameter file',
            # against the simulated plant's truth (a real arm's is unknown)
            'errors_percent': dict(zip(inertia.BASE_FIELDS,
                                       (100.0 * (fit.theta - true) / true).tolist()))}
    summary['params_file'] = experiments.write_identified(ctx, sections, comments)
    with open(os.path.join(ctx.out, 'summary.json'), 'w') as stream:
        json.dump(summary, stream, indent=2, default=float)
    summary['report'] = write_report(ctx.out, summary)
    return summary


def excitation_plot(t, q, reference, path: str) -> None:
    """The excitation: tracked angles against the reference, per joint."""
    from twolink_analysis import plots
    plt = plots.plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, np.degrees(reference[:, j]), label='excitation')
        ax.plot(t, np.degrees(q[:, j]), ':', label='encoder')
        ax.set_ylabel(f'joint{j + 1} [deg]')
        ax.grid(alpha=0.3)
    axes[0].legend(loc='best')
    axes[-1].set_xlabel('t [s]')
    fig.suptitle('Inertia identification: the excitation tracked')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _row(*cells) -> str:
    return '<tr>' + ''.join(f'<td>{html.escape(str(c))}</td>' for c in cells) + '</tr>'


def write_report(out_dir: str, summary: dict) -> str:
    """``report.html``: the parameters with their uncertainty, what was not resolved, and
    the figures."""
    from twolink_analysis.analysis import STYLE
    from twolink_analysis.analysis import embed_png
    body = ['<h1>twolink identify</h1>',
            f'<p>Parameter file: {html.escape(summary["params_file"])}</p>']
    fric = summary.get('friction')
    if fric:
        ident = fric['identification']
        rows = []
        for j, params in enumerate(ident['friction']):
            for name, value in (params or {}).items():
                err = fric['errors_percent'].get(f'joint{j + 1}.{name}')
                rows.append(_row(f'joint{j + 1}', name, f'{value:.5g}',
                                 'N m s/rad' if name.startswith('fv') else
                                 'rad/s' if name.startswith('vs') else 'N m',
                                 '' if err is None else f'{err:+.2f} %'))
        for i, value in enumerate(ident['gravity_nm']):
            err = fric['errors_percent'].get(f'gravity_theta{i + 1}')
            rows.append(_row('gravity', f'theta{i + 1}', f'{value:.5g}', 'N m',
                             '' if err is None else f'{err:+.2f} %'))
        body += [f'<h2>Friction (eq. 42) and gravity: {fric["seconds"]:.0f} s of motion</h2>',
                 '<table><tr><th>joint</th><th>parameter</th><th>value</th><th>unit</th>'
                 '<th>against the simulated plant</th></tr>' + ''.join(rows) + '</table>']
        noted = [p for p in fric['problems'] if 'not used' not in p]
        if noted:
            body.append('<ul>' + ''.join(f'<li>{html.escape(p)}</li>' for p in noted)
                        + '</ul>')
        if os.path.exists(fric.get('plot', '')):
            body.append(embed_png(fric['plot']))
    inert = summary.get('inertia')
    if inert:
        rows = [_row(name, f'{inert["theta"][name]:.5g}', f'{inert["std"][name]:.2g}',
                     'N m' if name.startswith('g') else 'kg m^2',
                     f'{inert["errors_percent"][name]:+.2f} %')
                for name in inert['theta']]
        body += [f'<h2>Inertial base parameters: {inert["periods"]} periods of '
                 f'{inert["excitation"]["period_s"]:g} s</h2>',
                 f'<p>Torque residual {inert["residual_rms_nm"]:.3g} N m RMS over '
                 f'{inert["rows"]} samples; regressor condition {inert["condition"]:.0f} '
                 f'(scaled); b g / (l1 g2) = {inert["b_over_g2_ratio"]:.3f} (1 for this '
                 f'model); friction taken off the torque: {inert["friction_from"]}.</p>',
                 f'<p>Excitation tracked by {html.escape(inert["tracked_by"])}; left out '
                 'as stuck (one encoder count held 20 ms or longer, and a filter window '
                 'around): ' + ', '.join(f'joint {j + 1} {held:.1f} s' for j, held in
                                         enumerate(inert['stuck_s']))
                 + (f'; encoder samples lost on the way: {inert["unpaired_samples"]}'
                    if 'unpaired_samples' in inert else '') + '. The standard deviations '
                 'add the residual\'s share and how far the fit moves with the filter '
                 'window.</p>',
                 '<table><tr><th>parameter</th><th>value</th><th>standard deviation</th>'
                 '<th>unit</th><th>against the simulated plant</th></tr>' + ''.join(rows)
                 + '</table>']
        if os.path.exists(inert.get('plot', '')):
            body.append(embed_png(inert['plot']))
    path = os.path.join(out_dir, 'report.html')
    with open(path, 'w') as stream:
        stream.write('<!doctype html><html><head><meta charset="utf-8"><title>twolink '
                     f'identify</title>{STYLE}</head><body>' + '\n'.join(body)
                     + '</body></html>')
    return path


def summary_lines(summary: dict) -> list[str]:
    """What the verb prints: one line per identified group."""
    lines = []
    fric = summary.get('friction')
    if fric:
        worst = {}
        for key, value in fric['errors_percent'].items():
            group = 'gravity' if key.startswith('gravity') else key.split('.')[-1][:2]
            if math.isfinite(value):
                worst[group] = max(worst.get(group, 0.0), abs(value))
        lines.append(f'friction and gravity ({fric["seconds"]:.0f} s of motion): largest '
                     'differences from the simulated plant ' + ', '.join(
                         f'{k} {v:.1f} %' for k, v in worst.items()))
    inert = summary.get('inertia')
    if inert:
        lines.append(f'inertia ({inert["seconds"]:.0f} s of motion): ' + ', '.join(
            f'{k} {inert["theta"][k]:.4g} +- {inert["std"][k]:.2g} '
            f'({inert["errors_percent"][k]:+.1f} %)' for k in inert['theta']))
    lines.append(f'parameter file: {summary["params_file"]}')
    lines.append(f'report: {summary["report"]}')
    return lines
