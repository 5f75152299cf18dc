"""Figures a reader of the paper expects (PNG, Agg backend)."""
from __future__ import annotations

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twolink_core import interfaces  # noqa: E402


def tracking(sig, path: str, title: str) -> None:
    """Desired against actual angle per joint over time (Fig. 14-19)."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j, ax in enumerate(axes):
        if sig.reference_position is not None:
            ax.plot(sig.time, np.degrees(sig.reference_position[:, j]), label='desired')
        ax.plot(sig.time, np.degrees(sig.position[:, j]), label='actual')
        if sig.encoder_position is not None:
            ax.plot(sig.time, np.degrees(sig.encoder_position[:, j]), ':', label='encoder')
        ax.set_ylabel(f'{interfaces.JOINT_NAMES[j]} [deg]')
        ax.grid(alpha=0.3)
    axes[0].legend(loc='best')
    axes[-1].set_xlabel('t [s]')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def command(sig, path: str, title: str) -> None:
    """The command and its parts (P, I, D, friction, feedforward) in volts."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j, ax in enumerate(axes):
        for name in ('p', 'i', 'd', 'friction', 'feedforward', 'voltage'):
            if name in sig.terms and np.any(np.nan_to_num(sig.terms[name][:, j])):
                ax.plot(sig.time, sig.terms[name][:, j], label=name,
                        lw=1.5 if name == 'voltage' else 0.9)
        ax.set_ylabel(f'{interfaces.JOINT_NAMES[j]} [V]')
        ax.grid(alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('t [s]')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def torque(sig, path: str, title: str, limit_nm: float) -> None:
    """Motor torque at each joint against the stall torque (Fig. 6-8 style)."""
    fig, ax = plt.subplots(figsize=(9, 4))
    for j in (0, 1):
        ax.plot(sig.time, sig.effort[:, j], label=f'{interfaces.JOINT_NAMES[j]} motor torque')
    for sign in (1, -1):
        ax.axhline(sign * limit_nm, color='r', lw=0.8)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('torque [N*m]')
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def friction_curve(v_deg_s, pwm, fitted, true_curve, paper_curve, path: str) -> None:
    """PWM against velocity with the fitted, true and Table 2 curves (Fig. 10-11)."""
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(v_deg_s, pwm, '.', ms=2, alpha=0.3, label='samples')
    grid = np.linspace(np.nanmin(v_deg_s), np.nanmax(v_deg_s), 400)
    grid = grid[grid != 0]
    for curve, style, label in ((fitted, '-', 'fit of eq. (42)'),
                                (true_curve, '--', 'plant (true)'),
                                (paper_curve, ':', 'Table 2')):
        if curve is not None:
            ax.plot(grid, curve(grid), style, label=label)
    ax.set_xlabel('velocity [deg/s]')
    ax.set_ylabel('PWM [counts]')
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def identified_friction(runs, fitted, truth, path: str) -> None:
    """Friction magnitude against speed per joint and side (log speed): the runs' window
    averages (in the fit: dots; left out, stick-slip or below the fit's range: crosses),
    the fitted eq. (42) curve and, when known, the plant's."""
    from twolink_core.model.friction import stribeck_curve_magnitude
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for j in (0, 1):
        for col, (side, direction) in enumerate((('pos', 1.0), ('neg', -1.0))):
            ax = axes[j, col]
            mine = [r for r in runs if r['joint'] == j and r['direction'] == direction]
            for used, style in ((True, 'o'), (False, 'x')):
                sel = [r for r in mine if bool(r.get('used', r['sliding'])) == used]
                ax.plot([r['speed_rad_s'] for r in sel], [r['friction_nm'] for r in sel],
                        style, label='runs in the fit' if used else 'left out')
            if mine:
                grid = np.geomspace(min(r['commanded_rad_s'] for r in mine),
                                    max(r['commanded_rad_s'] for r in mine), 200)
                for params, ls, label in ((fitted[j], '-', 'fit'), (truth[j], '--', 'plant')):
                    if params is not None:
                        ax.plot(grid, [stribeck_curve_magnitude(direction * v, params)
                                       + getattr(params, 'fv_' + side) * v for v in grid],
                                ls, label=label)
            ax.set_xscale('log')
            ax.set_title(f'joint {j + 1}, v {"> 0" if direction > 0 else "< 0"}')
            ax.set_ylabel('friction [N m]')
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel('speed [rad/s]')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def torque_profiles(profile, with_rotor, limit_nm: float, path: str, title: str) -> None:
    """Fig. 6-8: tau1 and tau2 against time, Lagrange and Newton-Euler (and with the
    rotors' inertia), with the motor's stall torque as +-limit lines."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(profile.time, profile.torque_lagrange[:, j], '-', label='Lagrange')
        ax.plot(profile.time, profile.torque_newton_euler[:, j], '--',
                label='Newton-Euler')
        ax.plot(with_rotor.time, with_rotor.torque_lagrange[:, j], ':',
                label='with rotor inertia')
        for sign in (1.0, -1.0):
            ax.axhline(sign * limit_nm, color='r', lw=0.8,
                       label=f'motor {limit_nm:g} N m' if sign > 0 else None)
        ax.set_title(f'tau{j + 1}')
        ax.set_xlabel('time [s]')
        ax.set_ylabel('torque [N m]')
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def admittance(time, applied, estimate, offset, expected, path: str, taken=None,
               admitted=None) -> None:
    """Mode admittance under a push: the applied tip force, its estimate and the force the
    virtual system took (``taken``: its standstill rule), and the tip's offset from its
    nominal point beside the admitted reference's (``admitted``) and F / K, per
    base-frame axis."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, (axis, color) in enumerate((('x', 'tab:blue'), ('y', 'tab:orange'))):
        axes[0].plot(time, applied[:, i], '--', color=color, label=f'applied {axis}')
        axes[0].plot(time, estimate[:, i], '-', color=color, lw=0.8, alpha=0.8,
                     label=f'estimate {axis}')
        if taken is not None:
            axes[0].plot(time, taken[:, i], '-.', color=color, lw=1.6,
                         label=f'taken {axis}')
        axes[1].plot(time, 1e3 * offset[:, i], '-', color=color, label=f'tip offset {axis}')
        if admitted is not None:
            axes[1].plot(time, 1e3 * admitted[:, i], '--', color=color, lw=1.2,
                         label=f'admitted {axis}')
        if np.isfinite(expected[i]) and expected[i] != 0.0:
            axes[1].axhline(1e3 * expected[i], ls=':', color=color, label=f'F / K {axis}')
    axes[0].set_ylabel('tip force [N]')
    axes[1].set_ylabel('tip offset [mm]')
    axes[1].set_xlabel('time [s]')
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
