"""Top views of 3D worlds: every prism footprint filled by the height of its top.

Uses matplotlib's object API (``Figure`` and the Agg canvas) rather than pyplot, so that
plotting never touches a global backend or opens a window.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from hoverfly.world.model import World


def plot_world(world: World, ax: Any = None) -> Figure:
    """Draw ``world`` seen from above on ``ax`` (a new figure if None) and return the figure.

    Each footprint is filled with a viridis colour for its top height (z_max_m clipped to
    the ceiling, metres), with a colourbar "top height (m)"; axes are world x and y in
    metres at equal aspect; the start pose, if declared, is a red dot with a yaw arrow.
    """
    if ax is None:
        bx0, by0, bx1, by1 = world.bounds_xy_m()
        w = max(bx1 - bx0, 1.0)
        h = max(by1 - by0, 1.0)
        width_in = 9.0
        fig = Figure(figsize=(width_in, max(3.0, min(12.0, width_in * h / w * 0.9 + 1.0))), dpi=110)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
    else:
        fig = ax.figure
    span = world.ceiling_z_m - world.floor_z_m
    norm = Normalize(vmin=0.0, vmax=span)
    cmap = colormaps["viridis"]
    # Low things first, so a desk top is drawn over the chair tucked beneath it.
    order = sorted(world.prisms, key=lambda p: p.z_max_m)
    tops = np.array([min(p.z_max_m, world.ceiling_z_m) - world.floor_z_m for p in order], dtype=np.float64)
    coll = PolyCollection(
        [p.footprint_xy_m for p in order], array=tops, cmap=cmap, norm=norm, edgecolors="0.2", linewidths=0.3
    )
    ax.add_collection(coll)
    cbar = fig.colorbar(coll, ax=ax, shrink=0.8, pad=0.02)
    cbar.set_label("top height (m)")
    if world.start_xyz_yaw is not None:
        x, y, _z, yaw = world.start_xyz_yaw
        bx0, by0, bx1, by1 = world.bounds_xy_m()
        arrow_m = 0.06 * max(bx1 - bx0, by1 - by0, 1.0)
        ax.plot([x], [y], "o", color="red", markersize=6, label="start", zorder=5)
        ax.annotate(
            "",
            xy=(x + arrow_m * math.cos(yaw), y + arrow_m * math.sin(yaw)),
            xytext=(x, y),
            arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5},
            zorder=5,
        )
        ax.legend(loc="upper right", fontsize=8)
    bx0, by0, bx1, by1 = world.bounds_xy_m()
    pad = 0.03 * max(bx1 - bx0, by1 - by0, 1.0)
    ax.set_xlim(bx0 - pad, bx1 + pad)
    ax.set_ylim(by0 - pad, by1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{world.name}: {bx1 - bx0:.1f} x {by1 - by0:.1f} m, {len(world.prisms)} prisms, "
        f"ceiling {world.ceiling_z_m - world.floor_z_m:.1f} m"
    )
    ax.grid(True, linewidth=0.3, alpha=0.5)
    return fig


def save_world_png(world: World, path: str | Path) -> Path:
    """Render ``world`` with :func:`plot_world` and write it as a PNG at ``path``; returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plot_world(world)
    fig.savefig(out, format="png", bbox_inches="tight")
    return out
