"""``hoverfly replay LOG --localize-on RUN``: localization on a saved map, no mapping.

The map is the saved state of an earlier run (``RUN/slam_state.npz``, :mod:`hoverfly.io.slam_state`); each
scan of the log is localized on it by :class:`hoverfly.mapping.localization.MapLocalizer` (``cfg.slam.
localization``), from ``run.start_in_map`` ("x,y,yaw_deg" in the map's frame; default the map's first
node).  The motion between scans is the log's wheel odometry with ``replay.odometry``, else laser odometry
(:meth:`hoverfly.mapping.rbpf.Rbpf.laser_motion`, the SLAM's own: each scan matched against the previous one,
with its constant-velocity prior; a dense flight log with ``replay.dense_laser_odometry``), whose covariance
the localizer fuses with the map match.

Scoring: ``localization_lost_fraction`` (scans reported lost over scans), ``converged_after_scans`` /
``converged_after_s`` (the first scan of the first ``converge_scans`` good scans in a row, counted from 1,
and its time after the first scan), time per scan (the odometry and the localization), and the error
against two references where they exist: the saved run's own trajectory (``map_trajectory_*``: the scans
that are nodes of the saved map, matched by scan index when the log is the saved run's log file, else by
stamp; position and heading differences after convergence, in the map frame, no alignment) and the log's
(``trans_error_*`` against a relations file as ``replay`` scores, ``ate_m`` after SE(2) alignment to the
log's corrected poses).

Run folder: ``config.yaml``, ``trajectory.tum`` (laser pose per scan, map frame), ``localization.csv`` (per
scan: index, stamp, pose, status ok / weak / lost, score per point, inlier fraction, whether it searched,
ms), ``localization.png`` (the saved map, the trajectory in red, lost scans in orange, the start in
green), ``metrics.json``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from hoverfly import signals
from hoverfly.config import HoverflyConfig, dump_config, parse_start_in_map, with_run
from hoverfly.eval.relations import relation_errors
from hoverfly.eval.trajectory import ate_se2
from hoverfly.io.atomic import atomic_path
from hoverfly.io.slam_state import read_slam_state, state_path
from hoverfly.io.tum import write_tum_xyt
from hoverfly.mapping.localization import MapLocalizer
from hoverfly.mapping.rbpf import Rbpf
from hoverfly.progress import Progress
from hoverfly.rundir import write_metrics
from hoverfly.transform import wrap_angle

__all__ = ["run_localize"]


def run_localize(
    log_path: str | Path, out: Path, config: HoverflyConfig, quiet: bool = False, **run: Any
) -> dict[str, Any]:
    """Localize every scan of ``log_path`` on the saved map of ``run.localize_on`` into run folder ``out``;
    returns the metrics written to ``out/metrics.json`` (module docstring)."""
    from hoverfly.io.mapfiles import write_map_png
    from hoverfly.pipelines.replay import dense_log, load_replay_inputs

    root = with_run(config, command="replay", log=str(log_path), **run)
    r = root.run
    if r.localize_on is None:
        raise ValueError("run_localize: run.localize_on names no saved map")
    out.mkdir(parents=True, exist_ok=True)
    dump_config(root, out / "config.yaml")
    metrics: dict[str, Any] = {
        "log": str(log_path),
        "ended": "crashed",
        "mode": "localization, " + ("odometry" if root.replay.odometry else "laser-only"),
        "localize_on": str(r.localize_on),
    }
    try:
        state = read_slam_state(state_path(r.localize_on))
        log, rels, stamps_all, increments, exact = load_replay_inputs(root, log_path)
        start = (
            np.asarray(parse_start_in_map(r.start_in_map), dtype=np.float64)
            if r.start_in_map is not None
            else state.node_poses_xyt[0].copy()
        )
        loc = MapLocalizer.from_grid(state.grid, root.slam.localization, start)
    except BaseException as e:
        metrics["ended"] = signals.ended() if isinstance(e, KeyboardInterrupt) else "crashed"
        write_metrics(out, metrics)
        raise
    n = len(log.scans) if r.max_scans is None else min(len(log.scans), r.start_scan + r.max_scans)
    rp = root.replay
    lo_cfg = dataclasses.replace(root.slam.rbpf, particles=1, threads=1)
    if dense_log(log.raw_stamps_s if log.stamps_from_log else None, rp.dense_period_s):
        lo_cfg = dataclasses.replace(lo_cfg, laser_odometry=rp.dense_laser_odometry)
    odo = Rbpf(lo_cfg)  # its laser odometry only: the SLAM's (motion prior, second centre, corridors)
    metrics.update(
        {
            "log_format": log.log_format,
            "scans_in_log": len(log.scans),
            "map_nodes": state.n_nodes,
            "map_cells": int(state.grid.shape[0] * state.grid.shape[1]),
            "map_occupied_points": int(loc.table.n_points),
            "start_x_m": float(start[0]),
            "start_y_m": float(start[1]),
            "start_yaw_deg": math.degrees(float(start[2])),
            "recovery_radius_m": root.slam.localization.recovery_radius_m,
            "recovery_theta_deg": math.degrees(root.slam.localization.recovery_theta_rad),
        }
    )
    if not quiet:
        print(
            f"hoverfly: localization on {r.localize_on} ({state.n_nodes} nodes) over {n - r.start_scan} scans of "
            f"{log.path} -> {out}",
            file=sys.stderr,
        )
    bar = Progress(n - r.start_scan, "scans", quiet)
    rows: list[tuple[int, float, float, float, float, str, float, float, bool, float]] = []
    converged_at: int | None = None
    ended = "complete"
    try:
        for i in range(r.start_scan, n):
            signals.checkpoint()
            scan = log.scans[i]
            t0 = time.perf_counter()
            if increments is not None:
                s = loc.step(scan, increments[i] if i > r.start_scan else np.zeros(3))
            else:
                d, cov, ok = odo.laser_motion(scan)
                s = loc.step(scan, d, cov, measured=ok)
            ms = 1e3 * (time.perf_counter() - t0)
            if converged_at is None and s.converged:
                # This scan is number len(rows) + 1; the run of good scans began converge_scans - 1 before it.
                converged_at = len(rows) + 2 - root.slam.localization.converge_scans
            p = s.pose_xyt
            rows.append(
                (
                    i,
                    float(stamps_all[i]),
                    p[0],
                    p[1],
                    p[2],
                    s.status,
                    s.score_per_point,
                    s.inlier_fraction,
                    s.searched,
                    ms,
                )
            )
            bar.update(len(rows), f"{s.status:4s} score {s.score_per_point:.2f}")
    except KeyboardInterrupt:
        ended = signals.ended()
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        metrics["scans"] = len(rows)
        write_metrics(out, metrics)
        raise
    bar.close(f"{sum(row[5] == 'lost' for row in rows)} lost of {len(rows)}")
    k = len(rows)
    idx = np.array([row[0] for row in rows], dtype=np.int64)
    stamps = np.array([row[1] for row in rows], dtype=np.float64)
    est_xyt = np.array([row[2:5] for row in rows], dtype=np.float64).reshape(-1, 3)
    status = np.array([row[5] for row in rows])
    ms_all = np.array([row[9] for row in rows], dtype=np.float64)
    lost = status == "lost"
    metrics.update(
        {
            "ended": ended,
            "scans": k,
            "localization_lost_fraction": float(np.mean(lost)) if k else math.nan,
            "localization_lost_scans": int(np.count_nonzero(lost)),
            "localization_weak_scans": int(np.count_nonzero(status == "weak")),
            "localization_ok_scans": int(np.count_nonzero(status == "ok")),
            "localization_searches": loc.searches,
            "converged": converged_at is not None,
            "converged_after_scans": converged_at,
            "converged_after_s": None if converged_at is None else float(stamps[converged_at - 1] - stamps[0]),
            "time_per_scan_ms_mean": float(np.mean(ms_all)) if k else math.nan,
            "time_per_scan_ms_median": float(np.median(ms_all)) if k else math.nan,
            "time_per_scan_ms_p95": float(np.percentile(ms_all, 95)) if k else math.nan,
            "time_per_scan_ms_max": float(np.max(ms_all)) if k else math.nan,
            "stamps": "exact (JSON)" if exact else ("log" if log.stamps_from_log else "index"),
        }
    )
    if log.stamps_from_log and k > 1:
        metrics["realtime_factor"] = float(stamps.max() - stamps.min()) / max(float(ms_all.sum()) / 1e3, 1e-9)
    after = np.arange(k) >= (converged_at - 1 if converged_at is not None else k)
    # The saved run's own trajectory, where a localized scan is one of its nodes: the same scan of the same log
    # file, else the same stamp.
    same_file = bool(state.source_log) and Path(state.source_log).resolve() == Path(log_path).resolve()
    if same_file:
        node_of = np.full(len(log.scans), -1, dtype=np.int64)
        ok_idx = (state.node_scan_index >= 0) & (state.node_scan_index < len(log.scans))
        node_of[state.node_scan_index[ok_idx]] = np.flatnonzero(ok_idx)
        j = node_of[idx] if k else np.zeros(0, dtype=np.int64)
        hit = j >= 0
        j = np.maximum(j, 0)
    else:
        order = np.argsort(state.node_stamps_s, kind="stable")
        ns = state.node_stamps_s[order]
        jj = np.clip(np.searchsorted(ns, stamps), 0, ns.size - 1)
        j_lo = np.clip(jj - 1, 0, ns.size - 1)
        jj = np.where(np.abs(ns[j_lo] - stamps) < np.abs(ns[jj] - stamps), j_lo, jj)
        hit = np.abs(ns[jj] - stamps) <= 1e-6
        j = order[jj]
    metrics["map_trajectory_matched_by"] = "scan index (the same log)" if same_file else "stamp"
    if k and state.n_nodes:
        node = state.node_poses_xyt[j]
        d_xy = np.hypot(est_xyt[:, 0] - node[:, 0], est_xyt[:, 1] - node[:, 1])
        d_t = np.degrees(np.abs(wrap_angle(est_xyt[:, 2] - node[:, 2])))
        sel = hit & after
        metrics["map_trajectory_scans"] = int(np.count_nonzero(sel))
        if sel.any():
            metrics.update(
                {
                    "map_trajectory_error_mean_m": float(np.mean(d_xy[sel])),
                    "map_trajectory_error_median_m": float(np.median(d_xy[sel])),
                    "map_trajectory_error_p95_m": float(np.percentile(d_xy[sel], 95)),
                    "map_trajectory_error_max_m": float(np.max(d_xy[sel])),
                    "map_trajectory_rot_error_mean_deg": float(np.mean(d_t[sel])),
                    "map_trajectory_error_final_m": float(d_xy[sel][-1]),
                }
            )
        if hit.any():
            first = int(np.flatnonzero(hit)[0])
            metrics["start_error_m"] = float(np.hypot(*(start[:2] - node[first, :2])))
            metrics["start_error_deg"] = math.degrees(abs(float(wrap_angle(start[2] - node[first, 2]))))
        if converged_at is not None and hit[converged_at - 1]:
            metrics["converged_error_m"] = float(d_xy[converged_at - 1])
            metrics["converged_error_deg"] = float(d_t[converged_at - 1])
    sc = np.flatnonzero(after)
    if rels is not None and sc.size > 1:
        scored = relation_errors(stamps[sc], est_xyt[sc], rels, match_tolerance_s=1e-4 if exact else 0.005).summary()
        metrics.update(scored)
    has_ref = log.reference_xyt is not None and log.reference_kind in ("corrected", "truth")
    if has_ref and log.reference_xyt is not None and sc.size > 2:
        metrics["ate_m"] = ate_se2(est_xyt[sc], log.reference_xyt[idx[sc]])[0]
    if k:
        write_tum_xyt(out / "trajectory.tum", stamps, est_xyt, sort=True)
        with atomic_path(out / "localization.csv") as tmp:
            with open(tmp, "w") as fh:
                fh.write("scan,stamp_s,x_m,y_m,yaw_deg,status,score_per_point,inlier_fraction,searched,ms\n")
                for row in rows:
                    fh.write(
                        f"{row[0]},{row[1]:.6f},{row[2]:.4f},{row[3]:.4f},{math.degrees(row[4]):.3f},{row[5]},"
                        f"{row[6]:.4f},{row[7]:.4f},{int(row[8])},{row[9]:.3f}\n"
                    )
        g = state.grid
        write_map_png(
            out / "localization.png",
            g,
            est_xyt[:, :2],
            scale=2 if max(g.shape) < 2000 else 1,
            marks_xy_m=((est_xyt[lost, :2], (255, 150, 0)), (start[None, :2], (0, 170, 0))),
        )
    write_metrics(out, metrics)
    return metrics
