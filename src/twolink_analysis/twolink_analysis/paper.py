"""The paper's claims beside our numbers: verdicts, plots and the report of
``twolink experiment paper``.

Every verdict is computed from the measured numbers against a stated criterion (the
:data:`CRITERIA`), never written in advance; the report shows the criterion beside it.
"""
from __future__ import annotations

import html
import json
import math
import os

import numpy as np

from twolink_analysis.analysis import STYLE
from twolink_analysis.analysis import embed_png
from twolink_core import interfaces
from twolink_core.model.friction import stribeck
from twolink_core.model.params import PwmFrictionTable

#: What each claim is judged by (in the paper's units where it gives them).
CRITERIA = {
    'pid_error_deg': 0.1,           # "PID leaves an error": above this on some joint
    'tracking_fail_deg': 2.0,       # "does not follow": a maximum error above this
    'initial_tau1_nm': (1.4, 0.1),  # "near 1.4 N·m": within this of 1.4
    'initial_tau2_nm': (-0.225, 0.22),
    'peak_tau1_nm': (1.55, 1.6),
    'table2_percent': 5.0,          # a fitted parameter within this of the plant's
}


def table_curve(table: PwmFrictionTable):
    """Eq. (42) of a Table-2 style table (counts, deg/s) as a function of velocity."""
    curve = table.as_stribeck()
    return lambda v: stribeck(v, curve)


def mode_plot(results: dict, path: str, title: str) -> None:
    """Joint angles of several controllers on one run against the reference."""
    from twolink_analysis.plots import plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j, ax in enumerate(axes):
        first = next(iter(results.values())).signals
        if first.reference_position is not None:
            ax.plot(first.time, np.degrees(first.reference_position[:, j]), 'k--',
                    label='desired')
        for mode, res in results.items():
            ax.plot(res.signals.time, np.degrees(res.signals.position[:, j]), label=mode)
        ax.set_ylabel(f'{interfaces.JOINT_NAMES[j]} [deg]')
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel('t [s]')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _agreement(hits: int, total: int) -> str:
    return 'agrees' if hits == total else 'partly' if hits else 'disagrees'


def _setpoint_claims(sp: dict) -> list[dict]:
    joints = interfaces.JOINT_NAMES
    e_pid = [sp['pid'][j]['steady_state_error_deg'] for j in joints]
    e_fr = [sp['pid_friction'][j]['steady_state_error_deg'] for j in joints]
    e_ff = [sp['pid_friction_feedforward'][j]['steady_state_error_deg'] for j in joints]
    limit = CRITERIA['pid_error_deg']
    better = sum(a < b for a, b in zip(e_fr, e_pid))
    return [{'claim': 'PID alone leaves a steady-state error (Fig. 14-15)',
             'measured': f'PID: {e_pid[0]:.3f} / {e_pid[1]:.3f} deg (joint 1 / 2)',
             'criterion': f'some joint above {limit} deg',
             'verdict': 'agrees' if max(e_pid) > limit else 'disagrees'},
            {'claim': 'The friction compensator reduces the steady-state error',
             'measured': f'PID + friction: {e_fr[0]:.3f} / {e_fr[1]:.3f} deg; '
                         f'+ feedforward: {e_ff[0]:.3f} / {e_ff[1]:.3f} deg',
             'criterion': 'smaller than PID alone on each joint',
             'verdict': _agreement(better, len(joints))}]


def _tracking_claim(tr: dict) -> dict:
    text = '; '.join(f'{m}: RMSE {tr[m]["joint1"]["rmse_deg"]:.2f} deg, max '
                     f'{tr[m]["joint1"]["max_error_deg"]:.2f} deg, PWM saturated '
                     f'{100 * tr[m]["joint1"]["pwm_saturated_share"]:.0f} %' for m in tr)
    limit = CRITERIA['tracking_fail_deg']
    paper_modes = [m for m in ('pid', 'pid_friction') if m in tr]
    fails = [m for m in paper_modes if tr[m]['joint1']['max_error_deg'] > limit]
    verdict = _agreement(len(fails), len(paper_modes))
    verdict += f' for {", ".join(paper_modes)} (max error above {limit:g} deg: ' \
               f'{fails or "none"})'
    if 'pid_friction_feedforward' in tr:
        ff = tr['pid_friction_feedforward']['joint1']
        follows = ff['max_error_deg'] <= limit
        how = 'follows' if follows else 'does not follow either'
        verdict += (f'; with the model feedforward joint 1 {how}: '
                    f'RMSE {ff["rmse_deg"]:.2f} deg, max {ff["max_error_deg"]:.2f} deg')
    return {'claim': 'Joint 1 does not follow the 0.5 Hz trajectory, with or without the '
                     'compensator (Fig. 16, 18)',
            'measured': text, 'criterion': f'joint 1 max error above {limit:g} deg',
            'verdict': verdict}


def _torque_claims(inv: dict) -> list[dict]:
    tau1_ref, tau1_tol = CRITERIA['initial_tau1_nm']
    tau2_signs = np.sign(CRITERIA['initial_tau2_nm'])
    init = ', '.join(f'{m}: {v["initial_torque_nm"][0]:.3f} / {v["initial_torque_nm"][1]:.3f}'
                     for m, v in inv.items())
    near = [m for m, v in inv.items() if abs(v['initial_torque_nm'][0] - tau1_ref) <= tau1_tol]
    sign_ok = [m for m, v in inv.items()
               if np.sign(round(v['initial_torque_nm'][1], 6)) in tau2_signs]
    lo, hi = CRITERIA['peak_tau1_nm']
    peak = ', '.join(f'{m}: {v["peak_torque_nm"][0]:.3f}' for m, v in inv.items())
    in_band = [m for m, v in inv.items() if lo - 0.05 <= v['peak_torque_nm'][0] <= hi + 0.05]
    above = [m for m, v in inv.items() if v['peak_torque_nm'][0] > v['motor_limit_nm']]
    limit = next(iter(inv.values()))['motor_limit_nm']
    return [{'claim': 'Initial torque near 1.4 N·m at joint 1 and about -0.225 / 0.22 N·m at '
                      'joint 2 (Fig. 6-8)',
             'measured': f'initial tau1 / tau2 [N·m]: {init}',
             'criterion': f'tau1 within {tau1_tol} N·m of {tau1_ref}; tau2 of the paper\'s '
                          'sign',
             'verdict': f'{_agreement(len(near), len(inv))} for joint 1 '
                        f'(near 1.4: {near or "none"}); '
                        f'{_agreement(len(sign_ok), len(inv))} for joint 2\'s sign '
                        f'(matching: {sign_ok or "none"})'},
            {'claim': 'Peak torque about 1.55-1.6 N·m, motor 1.5 N·m "suitable"',
             'measured': f'peak tau1 [N·m] with 1 s quintics: {peak}',
             'criterion': f'peaks within 0.05 of {lo}-{hi} N·m; "suitable" if no peak exceeds '
                          f'the {limit:g} N·m stall torque',
             'verdict': f'{_agreement(len(in_band), len(inv))} on the numbers; the motor is '
                        + ('suitable' if not above else
                           f'not suitable: {", ".join(above)} exceed the stall torque, '
                           'which is why joint 1 saturates')}]


def _table2_claim(fid: dict) -> dict:
    rows = fid['parameters']
    text = ', '.join(f'{k} {v["fitted"]:.4g} (plant {v["plant"]:.4g}, '
                     f'{v["error_percent"]:+.1f} %)' if v['error_percent'] is not None
                     else f'{k} n/a' for k, v in rows.items())
    limit = CRITERIA['table2_percent']
    within = [k for k, v in rows.items()
              if v['error_percent'] is not None and abs(v['error_percent']) <= limit]
    return {'claim': 'Table 2 friction parameters from the PWM-velocity curve',
            'measured': text, 'criterion': f'within {limit:g} % of the plant\'s value',
            'verdict': f'{_agreement(len(within), len(rows))}: {len(within)} of {len(rows)} '
                       'within: ' + ', '.join(sorted(within))}


def _admittance_claims(adm: dict) -> list[dict]:
    """Beyond the paper (its future work): admittance with a sensorless force estimate,
    against the issue's aims."""
    r, aims = adm['response'], adm['aims']
    expected_m = math.hypot(*r['expected_offset_m'])
    force = ', '.join(f'{v:g}' for v in r['force_n'])

    def row(claim, measured, criterion, value, limit):
        verdict = ('not measured (the run ended too soon)' if not math.isfinite(value)
                   else 'met' if value <= limit else 'not met')
        return {'claim': f'admittance: {claim}', 'measured': measured,
                'criterion': criterion, 'verdict': verdict}
    mm = [round(1e3 * v, 1) for v in r['steady_offset_m']]
    estimate = ', '.join(f'{v:.3g}' for v in r['estimate_n'])
    return [
        row(f'the tip force estimate 100 ms after a ({force}) N push',
            f'({estimate}) N, {r["estimate_error_percent"]:.1f} % off',
            f'within {aims["estimate_error_percent"]:g} %', r['estimate_error_percent'],
            aims['estimate_error_percent']),
        row('the tip displaced by F / K while the push holds',
            f'{mm} mm against {1e3 * expected_m:.1f} mm, {r["steady_error_percent"]:.1f} % off',
            f'within {aims["steady_error_percent"]:g} % of F / K', r['steady_error_percent'],
            aims['steady_error_percent']),
        row('no limit cycle while the push holds',
            f'peak to peak {1e3 * r["steady_peak_to_peak_m"]:.2f} mm over its last 0.5 s',
            f'within {100 * aims["steady_peak_to_peak_share"]:g} % of F / K',
            r['steady_peak_to_peak_m'] / expected_m, aims['steady_peak_to_peak_share']),
        row('back at the target after the release',
            f'within {1e3 * r["returned_within_m"]:.2f} mm from 2 s after it',
            f'within {1e3 * aims["returned_within_m"]:g} mm', r['returned_within_m'],
            aims['returned_within_m'])]


def claims(summary: dict) -> list[dict]:
    """The paper's claims beside our numbers, each with its criterion and verdict."""
    out = []
    if summary.get('admittance'):
        out += _admittance_claims(summary['admittance'])
    if summary.get('setpoint', {}).get('modes'):
        out += _setpoint_claims(summary['setpoint']['modes'])
    if summary.get('tracking', {}).get('modes'):
        out.append(_tracking_claim(summary['tracking']['modes']))
    if summary.get('inverse-dynamics'):
        out += _torque_claims(summary['inverse-dynamics'])
    if summary.get('friction-id'):
        fid = summary['friction-id']
        if 'identification' in fid:
            out.append(_identification_claim(fid))
        out.append(_table2_claim(fid.get('bench', fid)))
    return out


def _identification_claim(fid: dict) -> dict:
    """Beyond the paper: both joints with gravity on, against the plant's truth."""
    errors = fid['errors_percent']
    # a side whose Stribeck dip the runs do not resolve has no identified vs (reported)
    unresolved = {f'joint{u["joint"] + 1}.vs_{u["side"]}'
                  for u in fid['identification'].get('unresolved_vs', [])}
    groups = {}
    for key, value in errors.items():
        if key in unresolved:
            continue
        name = 'gravity' if key.startswith('gravity') else key.split('.')[-1][:2]
        groups[name] = max(groups.get(name, 0.0), abs(value))
    text = ', '.join(f'{k} within {v:.1f} %' for k, v in groups.items())
    if unresolved:
        text += ('; vs not identifiable (a dip below what the runs resolve): '
                 + ', '.join(sorted(unresolved)))
    met = [k for k, v in groups.items() if v <= (2.0 if k == 'gravity' else 5.0)]
    return {'claim': 'Beyond the paper: eq. (42) for both joints and the gravity '
                     'parameters, identified with gravity on',
            'measured': text + f' (largest errors; parameter file {fid["params_file"]})',
            'criterion': 'friction within 5 %, gravity within 2 % of the plant',
            'verdict': f'{len(met)} of {len(groups)} groups met: ' + ', '.join(met)}


#: frames per second of graph time in the report's arm animations
ANIMATION_HZ = 50.0


def arm_animation(signals, case: str, rate_hz: float = ANIMATION_HZ) -> dict:
    """A run's recorded joint angles at ``rate_hz`` (exact samples of the plant's
    joint_states, no interpolation) for the report's animated arm."""
    from twolink_core.model.params import ArmParams
    t = np.asarray(signals.time)
    if not len(t):
        return {}
    step = max(1, int(round(1.0 / (rate_hz * float(np.median(np.diff(t)))))))
    q = np.asarray(signals.position)[::step]
    arm = ArmParams()
    return {'case': case, 'time': t[::step].tolist(), 'q1': q[:, 0].tolist(),
            'q2': q[:, 1].tolist(), 'l1': arm.link1_length_m, 'l2': arm.link2_length_m}


ANIMATION_JS = """
for (const data of document.querySelectorAll('script.arm-data')) {
  const a = JSON.parse(data.textContent), id = data.dataset.id;
  const el = n => document.getElementById(id + '-' + n);
  const slider = el('slider'), play = el('play');
  function pose(k) {
    const q1 = a.q1[k], q2 = a.q2[k];
    const x1 = a.l1 * Math.cos(q1), y1 = a.l1 * Math.sin(q1);
    const x2 = x1 + a.l2 * Math.cos(q1 + q2), y2 = y1 + a.l2 * Math.sin(q1 + q2);
    el('link1').setAttribute('x2', x1); el('link1').setAttribute('y2', y1);
    el('link2').setAttribute('x1', x1); el('link2').setAttribute('y1', y1);
    el('link2').setAttribute('x2', x2); el('link2').setAttribute('y2', y2);
    el('tip').setAttribute('cx', x2); el('tip').setAttribute('cy', y2);
    el('time').dataset.time = a.time[k];
    el('time').textContent = 't = ' + a.time[k].toFixed(2) + ' s';
  }
  slider.addEventListener('input', () => pose(Number(slider.value)));
  let timer = null;
  play.addEventListener('click', () => {
    if (timer) { clearInterval(timer); timer = null; play.textContent = 'play'; return; }
    play.textContent = 'pause';
    timer = setInterval(() => {
      const k = (Number(slider.value) + 1) % a.q1.length;
      slider.value = k; pose(k);
    }, 1000 / 50);
  });
  pose(0);
}
"""


def animation_html(anim: dict) -> str:
    """An SVG of the arm at a recorded instant, a time slider and a play button; the
    drawing is in metres (y up), so the tip's cx, cy are the forward kinematics."""
    if not anim:
        return ''
    ident = f'anim-{anim["case"]}'
    reach = anim['l1'] + anim['l2']
    box = 1.1 * reach
    return (f'<div class="arm"><svg width="360" height="360" viewBox="{-box} {-box} '
            f'{2 * box} {2 * box}"><g transform="scale(1,-1)">'
            f'<circle cx="0" cy="0" r="{reach}" fill="none" stroke="#ddd" '
            f'stroke-width="{reach / 200}"/>'
            f'<line id="{ident}-link1" x1="0" y1="0" x2="0" y2="0" stroke="#3380e6" '
            f'stroke-width="{reach / 20}" stroke-linecap="round"/>'
            f'<line id="{ident}-link2" x1="0" y1="0" x2="0" y2="0" stroke="#e68033" '
            f'stroke-width="{reach / 25}" stroke-linecap="round"/>'
            f'<circle id="{ident}-tip" cx="0" cy="0" r="{reach / 40}" fill="#222"/>'
            f'</g></svg><div><button id="{ident}-play">play</button> '
            f'<input type="range" id="{ident}-slider" min="0" max="{len(anim["q1"]) - 1}" '
            f'value="0" style="width:280px"> <span id="{ident}-time" data-time="0">'
            f'</span></div><script type="application/json" class="arm-data" '
            f'data-id="{ident}">{json.dumps(anim)}</script></div>')


def inverse_dynamics_html(moves: dict) -> str:
    """Fig. 6-8 as pictures: per move its torque plot and the figures beside the paper's."""
    rows = ''.join(
        f'<tr><td>{html.escape(m)}</td><td>{d["duration_s"]:g} s</td>'
        f'<td>{np.round(d["initial_torque_nm"], 3).tolist()}</td>'
        f'<td>{np.round(d["peak_torque_nm"], 3).tolist()}</td>'
        f'<td>{np.round(d["peak_torque_with_rotor_nm"], 3).tolist()}</td>'
        f'<td>{np.round(d["graph_peak_motor_torque_nm"], 3).tolist()}</td>'
        f'<td>{d["motor_limit_nm"]:g}</td></tr>' for m, d in moves.items())
    table = ('<table><tr><th>move</th><th>duration</th><th>initial torque [N m]</th>'
             '<th>peak</th><th>peak with rotors</th><th>peak through the graph</th>'
             f'<th>motor limit</th></tr>{rows}</table>')
    images = ''.join(embed_png(d['torque_plot']) for d in moves.values()
                     if os.path.exists(d.get('torque_plot', '')))
    return table + images


def write_report(out_dir: str, summary: dict) -> str:
    """One self-contained HTML report: the claims table and each experiment's figures."""
    rows = ''.join(f'<tr><td style="text-align:left">{html.escape(c["claim"])}</td>'
                   f'<td style="text-align:left">{html.escape(c["measured"])}</td>'
                   f'<td style="text-align:left">{html.escape(c["criterion"])}</td>'
                   f'<td style="text-align:left">{html.escape(c["verdict"])}</td></tr>'
                   for c in claims(summary))
    body = ['<h1>twolink: the paper\'s experiments on the simulated arm</h1>',
            '<table><tr><th>paper</th><th>measured here</th><th>criterion</th>'
            f'<th>verdict</th></tr>{rows}</table>']
    for name in ('setpoint', 'tracking', 'friction-id', 'admittance'):
        if name in summary and os.path.exists(summary[name].get('plot', '')):
            body.append(f'<h2>{name}</h2>' + embed_png(summary[name]['plot'])
                        + animation_html(summary[name].get('animation', {})))
    if 'inverse-dynamics' in summary:
        body.append('<h2>inverse-dynamics (Fig. 6-8)</h2>'
                    + inverse_dynamics_html(summary['inverse-dynamics']))
    path = os.path.join(out_dir, 'report.html')
    with open(path, 'w') as stream:
        stream.write('<!doctype html><html><head><meta charset="utf-8"><title>twolink '
                     f'paper report</title>{STYLE}</head><body>' + '\n'.join(body)
                     + f'<script>{ANIMATION_JS}</script></body></html>')
    return path
