"""Estimate against truth, in the style of the paper's Figure 5 (position and velocity)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def plot_estimate_vs_truth(
    t_s: FloatArray,
    est_pos_m: FloatArray,
    true_pos_m: FloatArray,
    est_vel_mps: FloatArray,
    true_vel_mps: FloatArray,
    path: str | Path,
    title: str = "",
) -> None:
    """Two columns (position, velocity) by three rows (x, y, z): estimate in red, truth in blue,
    with the error on a twin axis, as in Figure 5 of Bachrach, He, Roy."""
    fig = Figure(figsize=(11, 7.5))
    axs = fig.subplots(3, 2, sharex=True)
    for i, lab in enumerate("xyz"):
        for j, (est, tru, unit, name) in enumerate(
            ((est_pos_m, true_pos_m, "m", "position"), (est_vel_mps, true_vel_mps, "m/s", "velocity"))
        ):
            ax = axs[i, j]
            ax.plot(t_s, tru[:, i], color="tab:blue", lw=1.6, label="truth (motion capture)")
            ax.plot(t_s, est[:, i], color="tab:red", lw=0.9, label="onboard estimate")
            ax.set_ylabel(f"{lab} {name} ({unit})")
            ax.grid(alpha=0.3)
            err = np.abs(est[:, i] - tru[:, i])
            ax.text(
                0.01,
                0.03,
                f"|error| mean {err.mean() * (100 if j == 0 else 1):.2f} {'cm' if j == 0 else 'm/s'}",
                transform=ax.transAxes,
                fontsize=8,
            )
    axs[0, 0].legend(loc="upper right", fontsize=7)
    axs[2, 0].set_xlabel("time (s)")
    axs[2, 1].set_xlabel("time (s)")
    fig.suptitle(title or "Onboard estimate against truth")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
