"""The map figure of a laser-odometry run: every scan projected by the estimate and by the reference.

Uses matplotlib's object API (``Figure`` and the Agg canvas), never pyplot's global state.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from hoverfly.messages import LaserScan
from hoverfly.transform import se2_compose, se2_relative

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def scan_points_xy(scans: list[LaserScan], poses_xyt: FloatArray, range_max_m: float = 30.0) -> FloatArray:
    """End points (M, 2) of every valid beam (range <= ``range_max_m``) of ``scans``, each
    projected from its laser pose in ``poses_xyt`` (N, 3) into that pose's frame (m)."""
    if len(scans) != poses_xyt.shape[0]:
        raise ValueError(f"scan_points_xy: {len(scans)} scans but {poses_xyt.shape[0]} poses")
    out: list[FloatArray] = []
    for scan, pose in zip(scans, poses_xyt, strict=True):
        m = scan.valid_mask() & (scan.ranges_m <= range_max_m)
        r = scan.ranges_m[m]
        a = scan.angles_rad()[m] + pose[2]
        out.append(np.column_stack([pose[0] + r * np.cos(a), pose[1] + r * np.sin(a)]))
    return np.concatenate(out) if out else np.zeros((0, 2))


def _panel(
    ax: Axes,
    pts: FloatArray,
    traj: FloatArray,
    colour: str,
    label: str,
    failed: BoolArray | None,
    max_points: int,
) -> None:
    if pts.shape[0] > max_points:
        pts = pts[:: int(np.ceil(pts.shape[0] / max_points))]
    ax.plot(pts[:, 0], pts[:, 1], ",", color="0.15", alpha=0.6, rasterized=True)
    ax.plot(traj[:, 0], traj[:, 1], "-", color=colour, lw=1.0, label=label)
    ax.plot(traj[0, 0], traj[0, 1], "o", color=colour, ms=5)
    if failed is not None and failed.any():
        ax.plot(traj[failed, 0], traj[failed, 1], "x", color="tab:red", ms=4, mew=1.0, label=f"failed ({failed.sum()})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.25)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_scanmatch_map(
    scans: list[LaserScan],
    est_xyt: FloatArray,
    path: str | Path,
    ref_xyt: FloatArray | None = None,
    failed: BoolArray | None = None,
    title: str = "",
    ref_label: str = "reference",
    range_max_m: float = 30.0,
    max_points: int = 400_000,
) -> None:
    """Write a PNG: left, all scan points projected by the estimated laser poses ``est_xyt``
    (N, 3) in the odometry frame, with the estimated path and failed scans (``failed`` (N,));
    right (when ``ref_xyt`` (N, 3) is given), the same scans projected by the reference,
    the reference path, and the estimated path aligned to the reference at the first scan."""
    ncol = 2 if ref_xyt is not None else 1
    fig = Figure(figsize=(7.0 * ncol, 7.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, ncol, 1)
    _panel(ax, scan_points_xy(scans, est_xyt, range_max_m), est_xyt, "tab:blue", "laser odometry", failed, max_points)
    ax.set_title("scans placed by laser odometry (no odometry, no log poses)", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    if ref_xyt is not None:
        ax2 = fig.add_subplot(1, ncol, 2)
        _panel(ax2, scan_points_xy(scans, ref_xyt, range_max_m), ref_xyt, "black", ref_label, None, max_points)
        # The estimate in the reference frame, anchored at the first scan.
        T = se2_compose(ref_xyt[0], se2_relative(est_xyt[0], np.zeros(3)))
        est_in_ref = se2_compose(T, est_xyt)
        ax2.plot(est_in_ref[:, 0], est_in_ref[:, 1], "--", color="tab:blue", lw=0.9, label="laser odometry")
        ax2.set_title(f"scans placed by the {ref_label}", fontsize=9)
        ax2.legend(loc="upper right", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
