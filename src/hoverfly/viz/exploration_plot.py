"""Exploration figures in the style of the paper's Figure 7: the map, the estimated path in red, the goals in blue."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from hoverfly.mapping.grid import OccupancyGrid

FloatArray = NDArray[np.float64]


def plot_exploration(
    grid: OccupancyGrid,
    est_xy: FloatArray,
    true_xy: FloatArray | None,
    goals_xyt: FloatArray,
    path: Path,
    title: str,
) -> Path:
    """Map (white free, black occupied, grey unknown), estimated path (red), true path (dotted green), goals (blue)."""
    fig, ax = plt.subplots(figsize=(9, 7))
    if grid.shape != (0, 0):
        occ, free = grid.occupied_mask(), grid.free_mask()
        img = np.full(occ.shape, 0.75)
        img[free] = 1.0
        img[occ] = 0.0
        x0, y0, x1, y1 = grid.extent_xy_m()
        ax.imshow(img, cmap="gray", vmin=0.0, vmax=1.0, origin="lower", extent=(x0, x1, y0, y1), interpolation="none")
    if true_xy is not None and len(true_xy):
        ax.plot(true_xy[:, 0], true_xy[:, 1], ":", color="tab:green", lw=1.0, label="true path")
    if len(est_xy):
        ax.plot(est_xy[:, 0], est_xy[:, 1], "-", color="red", lw=1.3, label="estimated path")
        ax.plot(est_xy[0, 0], est_xy[0, 1], "o", color="red", ms=6)
    g = np.asarray(goals_xyt, dtype=np.float64).reshape(-1, 3)
    if len(g):
        ax.plot(g[:, 0], g[:, 1], "o", color="tab:blue", ms=5, label="goals")
        ok = np.isfinite(g[:, 2])
        ax.quiver(g[ok, 0], g[ok, 1], np.cos(g[ok, 2]), np.sin(g[ok, 2]), color="tab:blue", scale=25, width=0.004)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
