"""``hoverfly export RUN --mcap``: a run folder as an MCAP file for Foxglove (:mod:`hoverfly.io.mcap_export`).

What each run folder gives (whatever it has of these):

* flights (``simulate``, ``fly``, ``explore``, ``demo``): scans of ``flight.log.bz2`` (or an older .gz or plain log),
  ``estimate.tum`` as the vehicle's pose (``map`` -> ``base_link``; the truth's when there is no estimate),
  ``truth.tum`` as the reference, the laser's mounting from ``config.yaml`` (``sim.laser.offset_body_m``),
  ``map.yaml`` (the final map and its frontier cells), ``plans.csv`` and ``goals.csv``;
* log runs (``scanmatch``, ``replay``): the scans of the log named in ``config.yaml`` (``run.log``, read with
  the run's topics and field of view) that ``trajectory.tum`` has a pose for, that trajectory as the laser's
  pose, ``reference.tum`` (or ``odometry.tum``) as the reference, ``map.yaml`` where SLAM built one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hoverfly.config import read_yaml_file
from hoverfly.io.mcap_export import RunRecording, frontier_cells, write_run_mcap
from hoverfly.io.tum import Trajectory, read_tum

__all__ = ["export_mcap"]

FLIGHTS = ("simulate", "fly", "explore", "demo")


def _tum(path: Path) -> Trajectory | None:
    return read_tum(path) if path.is_file() else None


def _csv(path: Path, columns: int) -> np.ndarray:
    if not path.is_file():
        return np.zeros((0, columns))
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2).reshape(-1, columns)


def export_mcap(run: str | Path, out: str | Path | None = None) -> tuple[Path, dict[str, int]]:
    """Write run folder ``run`` as an MCAP file (default ``RUN/run.mcap``); returns its path and the message
    count per topic.  Raises FileNotFoundError / ValueError in one line for a folder that is no run."""
    from hoverfly.io.flightlog import FLIGHT_LOG_NAMES, read_flight_log
    from hoverfly.io.mapfiles import read_map_server

    d = Path(run)
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: no such run folder")
    if not (d / "config.yaml").is_file():
        raise ValueError(f"{d}: no config.yaml: not a hoverfly run folder")
    cfg: dict[str, Any] = read_yaml_file(d / "config.yaml")
    r = cfg.get("run", {}) or {}
    command = str(r.get("command", ""))
    rec = RunRecording()
    if command in FLIGHTS:
        log_path = next((d / n for n in FLIGHT_LOG_NAMES if (d / n).is_file()), None)
        if log_path is not None:
            rec.scans = read_flight_log(log_path).scans
        est, truth = _tum(d / "estimate.tum"), _tum(d / "truth.tum")
        pose = est if est is not None else truth
        if pose is not None:
            rec.pose_stamps_s, rec.positions_m, rec.rpy_rad = pose.stamps_s, pose.positions_m, pose.rpy_rad
        if est is not None and truth is not None:
            rec.reference_stamps_s, rec.reference_positions_m = truth.stamps_s, truth.positions_m
            rec.reference_rpy_rad = truth.rpy_rad
        off = ((cfg.get("sim") or {}).get("laser") or {}).get("offset_body_m", [0.0, 0.0, 0.0])
        rec.T_base_laser = (float(off[0]), float(off[1]), float(off[2]), 0.0)
        plans = _csv(d / "plans.csv", 4)
        for k in np.unique(plans[:, 0]).astype(int) if plans.size else []:
            rows = plans[plans[:, 0] == k]
            rec.plans.append((float(rows[0, 1]), rows[:, 2:4].copy()))
        goals = _csv(d / "goals.csv", 4)
        rec.goals_txy = goals[:, :3].copy()
    elif command in ("scanmatch", "replay"):
        traj = _tum(d / "trajectory.tum")
        if traj is None:
            raise ValueError(f"{d}: no trajectory.tum: the {command} run wrote no pose")
        rec.pose_frame = "laser"
        rec.pose_stamps_s, rec.positions_m, rec.rpy_rad = traj.stamps_s, traj.positions_m, traj.rpy_rad
        ref = _tum(d / "reference.tum") or _tum(d / "odometry.tum")
        if ref is not None:
            rec.reference_stamps_s, rec.reference_positions_m, rec.reference_rpy_rad = (
                ref.stamps_s,
                ref.positions_m,
                ref.rpy_rad,
            )
        log = r.get("log")
        if log and Path(log).exists():
            from hoverfly.io.logs import load_scan_log

            scans = load_scan_log(
                log, r.get("fov_deg"), r.get("scan_topic"), r.get("imu_topic"), r.get("odom_topic")
            ).scans
            # The trajectory's stamps are printed to the microsecond: keep the scans it has a pose for.
            want = np.round(traj.stamps_s, 6)
            rec.scans = [s for s in scans if np.any(np.abs(want - round(s.stamp_s, 6)) < 5e-7)]
    else:
        raise ValueError(f"{d}: config.yaml names command {command!r}: nothing to export")
    if (d / "map.yaml").is_file():
        m = read_map_server(d / "map.yaml")
        rec.occupancy = m.occupancy
        rec.map_origin_xy_m = m.origin_xy_m
        rec.map_resolution_m = m.resolution_m
        if command in FLIGHTS:
            rc = frontier_cells(m.occupancy)
            res = m.resolution_m
            rec.frontiers_xy = np.column_stack(
                [m.origin_xy_m[0] + (rc[:, 1] + 0.5) * res, m.origin_xy_m[1] + (rc[:, 0] + 0.5) * res]
            )
    dest = Path(out) if out is not None else d / "run.mcap"
    counts = write_run_mcap(dest, rec)
    if not counts:
        raise ValueError(f"{d}: nothing to export")
    return dest, counts
