"""Matplotlib figures (Agg backend, PNG files); no plotting in the core."""
from __future__ import annotations

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402


def torque_profile(profile, title: str, path: str) -> None:
    """Fig. 6-8 style: joint angles and required torques against time, with the limit."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for j in (0, 1):
        axes[0, j].plot(profile.time, profile.position[:, j] * 57.29577951308232)
        axes[0, j].set_ylabel(f'q{j + 1} [deg]')
        axes[1, j].plot(profile.time, profile.torque_lagrange[:, j], label='Lagrange')
        axes[1, j].plot(profile.time, profile.torque_newton_euler[:, j], '--',
                        label='Newton-Euler')
        for sign in (1, -1):
            axes[1, j].axhline(sign * profile.motor_limit_nm, color='r', lw=0.8)
        axes[1, j].set_ylabel(f'tau{j + 1} [N*m]')
        axes[1, j].set_xlabel('t [s]')
        axes[0, j].set_title(f'Joint {j + 1}')
    axes[1, 0].legend()
    fig.suptitle(f'Inverse dynamics, move {title}')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
