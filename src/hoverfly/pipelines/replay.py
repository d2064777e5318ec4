"""``hoverfly replay``: particle-filter SLAM (:mod:`hoverfly.mapping.rbpf`) over a recorded log.

The log is any format :func:`hoverfly.io.logs.load_scan_log` reads (CARMEN, GMapping .gfs, a hoverfly
flight log, ROS 1 and ROS 2 bags), detected from its content.

Inputs.  Laser-only (``odometry=False``, the flying case): every pose in the log is ignored;
the motion between scans comes from scan matching.  With odometry: the raw wheel odometry
(a bag's nav_msgs/Odometry, interpolated at the scans and carried to the laser by its tf mounting;
a .gfs log's reading poses; a CARMEN log's odometry, below).
For GMapping's corrected logs (every FLASER pose is the corrected one) the raw odometry is

* from a GMapping JSON export (``gfs_json``: ``intel_gfs.json.gz``, raw odometry pose per scan
  keyed by exact unix time; scans are matched by time, log time + ``time_offset_s``, nearest
  within 0.05 s), which also gives each scan its exact stamp; or
* from the log's ODOM lines: they restart from the corrected pose right after each scan and
  then advance, and the last ODOM line before the next scan is taken at that scan's time, so
  the motion from scan i to scan i+1 is corrected_i^-1 (+) odom_before_(i+1) -- the raw
  odometry increment (checked on Intel against the JSON export: identical).

For an ordinary (uncorrected) log the increments are those of the FLASER odometry fields.
Scans are processed in file order (the order GMapping processed them).

Scoring.  With ``relations`` (Kümmerle et al. 2009 file; its stamps minus ``time_offset_s``
are log times) the error is taken over the relations whose both ends are among the processed
scans (within 1e-4 s with exact stamps, else 5 ms, half the logs' printed precision), using
those poses as estimated: ``trans_error_*``, ``rot_error_*``, ``relations_used``, kind "file".
The relations inside the span, scored by interpolating the trajectory between scans, are
reported as ``interp_*`` (the logs keep about one scan a metre, so the interpolation's own
error dominates).  Without a
relations file the relations are sampled from the log's corrected trajectory (scan pairs
(i, i + k), k in :data:`hoverfly.eval.relations.DEFAULT_OFFSETS`), kind "sampled from the
reference"; ``trans_error_short_mean_m`` / ``rot_error_short_mean_deg`` average the pairs with
k <= 10 (local consistency), ``*_long_*`` those with k >= 20 (global bending).  ``ate_m`` is
the absolute error after SE(2) alignment to the corrected poses.  ``near_*`` score every pair of
processed scans whose corrected positions are at most 1 m apart (:func:`hoverfly.eval.relations.near_pair_errors`,
rows in stamp order): that is how Kümmerle's relations are made, so these compare with published figures
on logs that have no relations file.

Run folder: ``config.yaml`` (first), ``trajectory.tum`` (best particle, laser pose per
processed scan), ``reference.tum``, ``map.pgm`` + ``map.yaml`` (map_server), ``map.png`` (map
with the best trajectory in red), ``slam_state.npz`` (with ``replay.save_state``: the map, the pose
graph and the scans at its nodes, :mod:`hoverfly.io.slam_state`), ``metrics.json``.  Ctrl-C stops
after the current scan and writes everything for the scans done (``ended`` "interrupted").

Reusing a map.  ``run.continue_from`` (a run folder holding a saved state) starts the filter from the
saved nodes and their scans (:meth:`hoverfly.mapping.rbpf.Rbpf.start_from`); the log's scans from
``run.start_scan`` continue it, and the trajectory, map and state written cover the saved nodes and the
new ones (scored together when the saved nodes are scans of this log; ``map_agreement_with_saved``
compares the two maps).  ``run.localize_on`` runs :func:`hoverfly.pipelines.localize.run_localize`
instead: localization on the saved map, no mapping.
"""

from __future__ import annotations

import dataclasses
import math
import resource
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly import signals
from hoverfly.config import HoverflyConfig, dump_config, with_run
from hoverfly.eval.maps import grid_agreement
from hoverfly.eval.relations import DEFAULT_OFFSETS, Relations, near_pair_errors, read_relations, relation_errors
from hoverfly.eval.trajectory import ate_se2, path_length_m, relative_errors
from hoverfly.io.carmen_log import odom_before_scans, odometry_increments
from hoverfly.io.logs import ScanLog, load_scan_log
from hoverfly.io.slam_state import STATE_FILE, read_slam_state, write_slam_state
from hoverfly.io.tum import write_tum_xyt
from hoverfly.mapping.grid import OccupancyGrid
from hoverfly.mapping.posegraph import PoseGraphConfig, PoseGraphResult, refine_trajectory
from hoverfly.mapping.rbpf import Rbpf
from hoverfly.mapping.state import SlamState
from hoverfly.progress import Progress
from hoverfly.rundir import write_metrics
from hoverfly.transform import se2_compose, se2_relative

FloatArray = NDArray[np.float64]

__all__ = ["dense_log", "odom_before_scans", "odometry_increments", "run_replay", "slam_state_of"]


def _match_json(
    log_stamps_s: FloatArray, json_stamps_s: FloatArray, where: str, tolerance_s: float
) -> NDArray[np.int64]:
    hi = np.clip(np.searchsorted(json_stamps_s, log_stamps_s), 0, json_stamps_s.size - 1)
    lo = np.clip(hi - 1, 0, json_stamps_s.size - 1)
    j = np.where(np.abs(json_stamps_s[lo] - log_stamps_s) <= np.abs(json_stamps_s[hi] - log_stamps_s), lo, hi)
    gap = np.abs(json_stamps_s[j] - log_stamps_s)
    if np.any(gap > tolerance_s):
        k = int(np.argmax(gap))
        raise ValueError(
            f"{where}: scan {k} (log time + offset {log_stamps_s[k]:.3f} s) has no JSON entry within "
            f"{tolerance_s} s (nearest {gap[k]:.3f} s away); check --time-offset"
        )
    return j.astype(np.int64)


def run_replay(
    log_path: str | Path,
    out: Path,
    config: HoverflyConfig,
    quiet: bool = False,
    **run: Any,
) -> dict[str, Any]:
    """Run SLAM over ``log_path`` into run folder ``out``; returns the metrics written to ``out/metrics.json``.

    The RBPF is ``cfg.slam.rbpf`` (its seed the run's), its map ``cfg.slam.grid``; ``cfg.replay`` says
    whether to use the log's odometry and to refine by the pose graph (``cfg.slam.pose_graph``).  See the
    module docstring for ``run.relations``, ``run.time_offset_s`` and ``run.gfs_json``.  ``ended`` is
    "complete", "interrupted" or "crashed".  With the pose graph the metrics, the map and ``trajectory.tum``
    are the refined trajectory's, ``trajectory_filter.tum`` the filter's, and ``wall_s`` (and the real-time
    factor) counts both stages.  ``run`` fields given as keywords override ``cfg.run``.
    """
    from hoverfly.io.mapfiles import write_map_png, write_map_server

    root = with_run(config, command="replay", log=str(log_path), **run)
    r = root.run
    if r.localize_on is not None:
        from hoverfly.pipelines.localize import run_localize

        return run_localize(log_path, out, root, quiet)
    root = dataclasses.replace(
        root, slam=dataclasses.replace(root.slam, rbpf=dataclasses.replace(root.slam.rbpf, seed=r.seed))
    )
    cfg = root.slam.rbpf
    grid_cfg = root.slam.grid
    odometry = root.replay.odometry
    pose_graph = root.slam.pose_graph if root.replay.pose_graph else None
    time_offset_s, max_scans = r.time_offset_s, r.max_scans
    start_scan = r.start_scan
    out.mkdir(parents=True, exist_ok=True)
    dump_config(root, out / "config.yaml")
    metrics: dict[str, Any] = {
        "log": str(log_path),
        "ended": "crashed",
        "mode": "odometry" if odometry else "laser-only",
    }
    try:
        prior = read_slam_state(r.continue_from) if r.continue_from is not None else None
        log, rels, stamps_all, increments, exact = load_replay_inputs(root, log_path)
    except BaseException as e:
        metrics["ended"] = signals.ended() if isinstance(e, KeyboardInterrupt) else "crashed"
        write_metrics(out, metrics)
        raise
    n = len(log.scans) if max_scans is None else min(len(log.scans), start_scan + max_scans)
    rp = root.replay
    if dense_log(log.raw_stamps_s if log.stamps_from_log else None, rp.dense_period_s) and cfg.linear_update_m == 0.0:
        # A flight log (tens of scans a second, centimetres apart): SLAM as the RBPF runs in flight.
        cfg = dataclasses.replace(
            cfg,
            linear_update_m=rp.dense_linear_update_m,
            angular_update_rad=rp.dense_angular_update_rad,
            laser_odometry=rp.dense_laser_odometry,
        )
        root = dataclasses.replace(root, slam=dataclasses.replace(root.slam, rbpf=cfg))
        dump_config(root, out / "config.yaml")
    metrics.update(
        {
            "log_format": log.log_format,
            "reference_kind": log.reference_kind,
            **{f"{k}_topic": v for k, v in log.topics.items()},
            "scans_in_log": len(log.scans),
            "beams": log.scans[0].n_beams,
            "particles": cfg.particles,
        }
    )
    if not quiet:
        mode = "with odometry" if odometry else "laser-only"
        print(
            f"hoverfly: SLAM ({mode}, {cfg.particles} particles) over {n} scans of {log.path} -> {out}", file=sys.stderr
        )
    f = Rbpf(cfg)
    k0 = 0
    if prior is not None:
        # Continue the saved map: every particle starts with the saved nodes and their scans.
        f.start_from(
            prior.keyframes, prior.node_poses_xyt, prior.keyframe_roll_pitch_rad, prior.keyframe_twist_xyt_per_s
        )
        k0 = prior.n_nodes
        grid_cfg = prior.grid.cfg
        metrics.update({"continued_from": str(r.continue_from), "continued_nodes": k0})
    bar = Progress(n - start_scan, "scans", quiet)
    processed: list[int] = []
    no_returns = 0
    ended = "complete"
    t_wall = time.perf_counter()
    try:
        for i in range(start_scan, n):
            signals.checkpoint()
            d = increments[i] if (increments is not None and i > 0) else None
            if int(np.count_nonzero(np.isfinite(log.scans[i].ranges_m))) < cfg.proposal.min_points:
                # A scan with (almost) no returns carries no information; matched, it would move the trajectory.
                no_returns += 1
                if d is not None and increments is not None and i + 1 < n:
                    increments[i + 1] = se2_compose(d, increments[i + 1])  # carry its motion to the next scan
                continue
            if f.process(log.scans[i], d):
                processed.append(i)
            bar.update(i + 1 - start_scan, f"N_eff {f.neff:5.1f}  resampled {f.resamples}")
    except KeyboardInterrupt:
        ended = signals.ended()
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        metrics["scans"] = f.n_processed
        write_metrics(out, metrics)
        raise
    filter_s = time.perf_counter() - t_wall
    bar.close(f"N_eff {f.neff:5.1f}  resampled {f.resamples}  ({len(processed)} processed)")

    idx = np.array(processed, dtype=np.int64)
    _, est = f.best_trajectory()
    est = est[: k0 + idx.size]
    stamps = stamps_all[idx]
    if prior is not None:
        # The saved nodes come first; they are scored with the new ones when they are scans of this same log.
        same_log = bool(
            prior.node_scan_index.size
            and int(prior.node_scan_index.max()) < len(log.scans)
            and np.allclose(stamps_all[prior.node_scan_index], prior.node_stamps_s, rtol=0.0, atol=1e-6)
        )
        metrics["continued_same_log"] = same_log
        stamps = np.concatenate([prior.node_stamps_s, stamps])
        idx = np.concatenate([prior.node_scan_index if same_log else np.full(k0, -1, dtype=np.int64), idx])
    k = int(idx.size)
    est_filter = est
    pg_result: PoseGraphResult | None = None
    if pose_graph is not None and k > 1 and ended == "complete":
        # After Ctrl-C the run stops with the filter's trajectory (here too: the folder stays consistent).
        if not quiet:
            print(f"hoverfly: pose graph over {k} poses", file=sys.stderr)
        try:
            pg = refine_trajectory(est, f.reference_scans()[:k], pose_graph)
        except KeyboardInterrupt:
            ended = signals.ended()
        else:
            est = pg.poses_xyt
            pg_result = pg
            if not quiet:
                rounds = ", ".join(str(v) for v in pg.loops_per_round)
                print(
                    f"hoverfly: pose graph: {pg.local_edges} of {k - 1} steps matched, loop edges per round {rounds},"
                    f" {pg.wall_s:.1f} s",
                    file=sys.stderr,
                )
            metrics.update(
                {
                    "pose_graph_wall_s": pg.wall_s,
                    "pose_graph_loop_edges": int(pg.loop_pairs.shape[0]),
                    "pose_graph_local_edges": pg.local_edges,
                    "pose_graph_cost": pg.cost,
                }
            )
    wall_s = time.perf_counter() - t_wall
    metrics.update(
        {
            "ended": ended,
            "scans": k,
            "scans_seen": f.scans_seen,
            "resamples": f.resamples,
            "scans_skipped_no_returns": no_returns,
            "failed_matches": f.failed_matches,
            "matches": f.matches,
            "final_neff": f.neff,
            "wall_s": wall_s,
            "filter_wall_s": filter_s,
            "ms_per_scan": 1e3 * wall_s / max(k, 1),
            "stamps": "exact (JSON)" if exact else ("log" if log.stamps_from_log else "index"),
            "filter_state_mb": f.memory_bytes() / 2**20,
        }
    )
    if log.stamps_from_log and k > 1:
        span = stamps_all[start_scan : int(np.max(processed, initial=start_scan)) + 1]
        dur = float(np.max(span) - np.min(span))
        metrics["log_duration_s"] = dur
        metrics["realtime_factor"] = dur / wall_s if wall_s > 0 else math.nan
    if k > 0:
        write_tum_xyt(out / "trajectory.tum", stamps, est, sort=True)
        if pose_graph is not None:
            write_tum_xyt(out / "trajectory_filter.tum", stamps, est_filter, sort=True)
    est_all, stamps_all_nodes, idx_nodes = est, stamps, idx
    if prior is not None and metrics.get("continued_same_log") is False:
        # The saved nodes are scans of another log: score the new ones alone.
        est, stamps, idx, k = est[k0:], stamps[k0:], idx[k0:], k - k0
    has_ref = log.reference_xyt is not None and log.reference_kind in ("corrected", "truth")
    ref = log.reference_xyt[idx] if has_ref and log.reference_xyt is not None else None
    if ref is not None and k > 0:
        write_tum_xyt(out / "reference.tum", stamps, ref, sort=True)
    if k > 1:
        if rels is not None:
            tol = 1e-4 if exact else 0.005
            scored = relation_errors(stamps, est, rels, match_tolerance_s=tol).summary()
            metrics.update(scored)
            if scored["relations_used"] == 0:
                # No relation joins two processed scans: an error over nothing would be meaningless.
                t_lo, t_hi = float(np.min(stamps)), float(np.max(stamps))
                r_lo, r_hi = float(np.min(rels.t1_s)), float(np.max(rels.t2_s))
                metrics["scoring_problem"] = (
                    f"none of the {len(rels.t1_s)} relations joins two processed scans (scan stamps {t_lo:.3f}-"
                    f"{t_hi:.3f} s, relation stamps {r_lo:.3f}-{r_hi:.3f} s after --time-offset {time_offset_s:g} s)"
                )
                if not quiet:
                    print(f"hoverfly: warning: {metrics['scoring_problem']}; check --time-offset", file=sys.stderr)
            interp = relation_errors(stamps, est, rels).summary()
            for key in ("trans_error_mean_m", "trans_error_std_m", "rot_error_mean_deg", "rot_error_std_deg"):
                metrics["interp_" + key] = interp[key]
            metrics["interp_relations_used"] = interp["relations_used"]
            if ref is not None:
                metrics["reference_trans_error_mean_m"] = relation_errors(
                    stamps, ref, rels, match_tolerance_s=tol
                ).summary()["trans_error_mean_m"]
        elif ref is not None:
            pairs = np.array([(a, a + o) for o in DEFAULT_OFFSETS for a in range(k - o)], dtype=np.int64).reshape(-1, 2)
            if pairs.shape[0]:
                t_err, r_err = relative_errors(est, ref, pairs)
                r_deg = np.degrees(r_err)
                metrics.update(
                    {
                        "trans_error_mean_m": float(np.mean(t_err)),
                        "trans_error_std_m": float(np.std(t_err)),
                        "rot_error_mean_deg": float(np.mean(r_deg)),
                        "rot_error_std_deg": float(np.std(r_deg)),
                        "relations_used": int(t_err.size),
                        "relations_kind": "sampled from the reference",
                    }
                )
                # Short pairs (k <= 10 scans, local consistency) apart from long ones (k >= 20, global bending).
                gap = pairs[:, 1] - pairs[:, 0]
                for name, sel in (("short", gap <= 10), ("long", gap >= 20)):
                    if sel.any():
                        metrics[f"trans_error_{name}_mean_m"] = float(np.mean(t_err[sel]))
                        metrics[f"rot_error_{name}_mean_deg"] = float(np.mean(r_deg[sel]))
        if ref is not None:
            metrics["ate_m"] = ate_se2(est, ref)[0]
            metrics["path_length_m"] = path_length_m(ref)
            order = np.argsort(stamps, kind="stable")  # the rows of trajectory.tum and reference.tum
            metrics.update(near_pair_errors(est[order], ref[order]))
    est, stamps = est_all, stamps_all_nodes
    if est.shape[0] > 0:
        grid = f.map_along(est, grid_cfg)
        if grid.shape != (0, 0):
            write_map_server(out / "map.yaml", grid)
            write_map_png(out / "map.png", grid, est[:, :2], scale=2 if max(grid.shape) < 2000 else 1)
            metrics["map_cells"] = int(grid.shape[0] * grid.shape[1])
            metrics["map_memory_mb"] = grid.memory_bytes() / 2**20
            if prior is not None:
                both, agree, occ = grid_agreement(prior.grid, grid)
                metrics["map_cells_known_in_both"] = both
                metrics["map_agreement_with_saved"] = agree
                metrics["map_occupied_kept_within_1_cell"] = occ
            if root.replay.save_state:
                state = slam_state_of(f, est, stamps, idx_nodes, grid, pg_result, root.slam.pose_graph)
                state = dataclasses.replace(state, source_log=str(log_path), mode=str(metrics["mode"]))
                path = write_slam_state(out / STATE_FILE, state, {"command": "replay", "seed": r.seed})
                metrics["slam_state_mb"] = path.stat().st_size / 2**20
    metrics["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    write_metrics(out, metrics)
    return metrics


def load_replay_inputs(
    root: HoverflyConfig, log_path: str | Path
) -> tuple[ScanLog, Relations | None, FloatArray, FloatArray | None, bool]:
    """The log, the relations (shifted to log time), each scan's stamp (s; the JSON's exact ones with
    ``run.gfs_json``, else the log's, else its index), the odometry increments (K, 3) with
    ``replay.odometry`` (else None) and whether the stamps are exact; ValueError for a bad input."""
    from hoverfly.io.gfs import read_gfs_json

    r = root.run
    log = load_scan_log(log_path, r.fov_deg, r.scan_topic, r.imu_topic, r.odom_topic)
    if r.start_scan >= len(log.scans):
        raise ValueError(f"--start-scan {r.start_scan}: the log has {len(log.scans)} scans")
    rels = read_relations(r.relations).shifted(r.time_offset_s) if r.relations is not None else None
    exact = False
    stamps_all = log.raw_stamps_s.copy() if log.stamps_from_log else np.arange(len(log.scans), dtype=np.float64)
    increments = None
    if r.gfs_json is not None:
        js = read_gfs_json(r.gfs_json)
        j = _match_json(log.raw_stamps_s + r.time_offset_s, js.stamps_s, str(r.gfs_json), root.replay.json_match_s)
        stamps_all = js.stamps_s[j] - r.time_offset_s
        exact = True
        if root.replay.odometry:
            increments = np.zeros((len(log.scans), 3))
            increments[1:] = se2_relative(js.pose_xyt[j[:-1]], js.pose_xyt[j[1:]])
    if root.replay.odometry and increments is None:
        if log.odometry_increments_xyt is None:
            raise ValueError(f"--odometry: {log.odometry_note or f'{log.path}: no odometry in this log'}")
        increments = log.odometry_increments_xyt
    return log, rels, stamps_all, increments, exact


def slam_state_of(
    f: Rbpf,
    poses_xyt: FloatArray,
    stamps_s: FloatArray,
    scan_index: NDArray[np.int64],
    grid: OccupancyGrid,
    pose_graph: PoseGraphResult | None,
    pg_cfg: PoseGraphConfig,
) -> SlamState:
    """The state to save of a filter ``f`` whose nodes are ``poses_xyt`` (K, 3) (the refined trajectory, or the
    filter's), at ``stamps_s`` (K,), scans ``scan_index`` (K,) of the log, and whose map is ``grid``.  The edges
    are the pose graph's (chain and loops), or without one the trajectory's own steps at the chain's std."""
    scans, rp = f.keyframes()
    k = int(poses_xyt.shape[0])
    if pose_graph is not None and pose_graph.chain_relative_xyt.shape[0] == k - 1:
        chain, chain_sd = pose_graph.chain_relative_xyt, pose_graph.chain_std_xyt
        loops, loop_rel = pose_graph.loop_pairs, pose_graph.loop_relative_xyt
    else:
        chain = np.asarray(se2_relative(poses_xyt[:-1], poses_xyt[1:])).reshape(-1, 3)
        chain_sd = np.tile([pg_cfg.chain_std_xy_m, pg_cfg.chain_std_xy_m, pg_cfg.chain_std_theta_rad], (k - 1, 1))
        loops, loop_rel = np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3))
    loop_sd = np.tile([pg_cfg.loop_std_xy_m, pg_cfg.loop_std_xy_m, pg_cfg.loop_std_theta_rad], (loops.shape[0], 1))
    steps = np.column_stack([np.arange(k - 1), np.arange(1, k)]).astype(np.int64)
    return SlamState(
        grid=grid,
        node_poses_xyt=np.asarray(poses_xyt, dtype=np.float64).copy(),
        node_stamps_s=np.asarray(stamps_s, dtype=np.float64).copy(),
        node_scan_index=np.asarray(scan_index, dtype=np.int64).copy(),
        keyframes=scans[:k],
        keyframe_roll_pitch_rad=rp[:k],
        keyframe_twist_xyt_per_s=f.keyframe_twists()[:k],
        edge_pairs=np.vstack([steps, loops]).astype(np.int64),
        edge_relative_xyt=np.vstack([chain, loop_rel]),
        edge_std_xyt=np.vstack([chain_sd, loop_sd]),
        edge_loop=np.concatenate([np.zeros(k - 1, dtype=bool), np.ones(loops.shape[0], dtype=bool)]),
    )


def dense_log(stamps_s: FloatArray | None, period_s: float = 0.2) -> bool:
    """Whether a log's median scan period is under ``period_s`` (a flight log, not a SLAM-corrected one)."""
    if stamps_s is None or len(stamps_s) < 10:
        return False
    dt = np.diff(np.sort(np.asarray(stamps_s, dtype=np.float64)))
    return bool(np.median(dt) < period_s)
