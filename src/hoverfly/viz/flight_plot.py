"""Figures of a simulated flight: top view with scans, states against time, one scan."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from hoverfly.messages import LaserScan
from hoverfly.transform import rot_from_rpy
from hoverfly.viz.world_plot import plot_world
from hoverfly.world.model import World

FloatArray = NDArray[np.float64]


def scan_points_world(
    scan: LaserScan, pose_xyz_rpy: FloatArray, offset_body_m: tuple[float, float, float]
) -> FloatArray:
    """World (M, 3) end points of a scan's valid planar beams, from the 3D pose at the sweep start."""
    R = rot_from_rpy(*pose_xyz_rpy[3:6])
    a = scan.angles_rad()
    m = scan.valid_mask()
    d_body = np.column_stack([np.cos(a[m]), np.sin(a[m]), np.zeros(int(m.sum()))])
    p_body = d_body * scan.ranges_m[m][:, None] + np.asarray(offset_body_m)
    return np.asarray(pose_xyz_rpy[:3] + p_body @ R.T)


def plot_flight_top(
    world: World,
    positions_m: FloatArray,
    scans: list[tuple[LaserScan, FloatArray]],
    offset_body_m: tuple[float, float, float],
    path: str | Path,
    waypoints_m: FloatArray | None = None,
    collision_xy_m: FloatArray | None = None,
) -> None:
    """World from above, the true path, scan end points (every snapshot) and waypoints."""
    fig = plot_world(world)
    ax = fig.axes[0]
    for scan, pose in scans:
        pts = scan_points_world(scan, pose, offset_body_m)
        ax.plot(pts[:, 0], pts[:, 1], ".", ms=0.8, color="tab:red", alpha=0.5)
    ax.plot(positions_m[:, 0], positions_m[:, 1], "-", color="black", lw=1.2, label="true path")
    if waypoints_m is not None and len(waypoints_m):
        ax.plot(waypoints_m[:, 0], waypoints_m[:, 1], "o", mfc="none", color="tab:blue", label="waypoints")
    if collision_xy_m is not None:
        ax.plot(collision_xy_m[0], collision_xy_m[1], "x", color="red", ms=12, mew=3, label="collision")
    ax.plot([], [], ".", color="tab:red", label="laser returns (every 2 s)")
    ax.legend(loc="upper right", fontsize=7)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_flight_states(
    stamps_s: FloatArray, positions_m: FloatArray, velocities_mps: FloatArray, rpy_rad: FloatArray, path: str | Path
) -> None:
    """Position, velocity and attitude against time."""
    fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, lab in enumerate("xyz"):
        axs[0].plot(stamps_s, positions_m[:, i], label=lab)
        axs[1].plot(stamps_s, velocities_mps[:, i], label=f"v{lab}")
    axs[2].plot(stamps_s, np.degrees(rpy_rad[:, 0]), label="roll")
    axs[2].plot(stamps_s, np.degrees(rpy_rad[:, 1]), label="pitch")
    axs[0].set_ylabel("position (m)")
    axs[1].set_ylabel("velocity (m/s)")
    axs[2].set_ylabel("attitude (deg)")
    axs[2].set_xlabel("time (s)")
    for a in axs:
        a.grid(alpha=0.3)
        a.legend(loc="upper right", fontsize=7, ncol=3)
    fig.suptitle("Simulated flight: truth")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_scan(scan: LaserScan, path: str | Path, title: str = "") -> None:
    """One scan in the sensor frame; deflected beams listed with their ranges."""
    fig, ax = plt.subplots(figsize=(6, 6))
    a = scan.angles_rad()
    m = scan.valid_mask()
    ax.plot(scan.ranges_m[m] * np.cos(a[m]), scan.ranges_m[m] * np.sin(a[m]), ".", ms=1.5, color="tab:red")
    ax.plot([0], [0], "^", color="black", ms=8)
    nd = int(scan.deflected_mask.sum())
    nr = int((~np.isfinite(scan.ranges_m) & ~scan.deflected_mask).sum())
    dr = scan.ranges_m[scan.deflected_mask]
    dtxt = f"{np.nanmedian(np.where(np.isfinite(dr), dr, np.nan)):.3f} m" if nd and np.isfinite(dr).any() else "none"
    ax.set_title(title or f"scan at t = {scan.stamp_s:.2f} s", fontsize=10)
    ax.text(
        0.02,
        0.02,
        f"{scan.n_beams} beams, {nr} without return\n{nd} deflected to the floor: median {dtxt}",
        transform=ax.transAxes,
        fontsize=8,
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x sensor (m)")
    ax.set_ylabel("y sensor (m)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
