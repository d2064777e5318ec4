"""SLAM in the simulated stack (issue 5): a fixed route flown on onboard sensors, the RBPF running
asynchronously on the scan matcher's motion with its results 1 s late, and the maps it makes.

Routes: ``hallways`` -- once around the 96 m ring corridor from the world's start and back
(a loop); ``lab`` -- the default route through the clutter at 1 m.  Per world and seed:

* the onboard estimate's horizontal position error against truth (mean, max, at the end);
* the SLAM best particle's laser pose against the true laser pose at each processed scan (mean,
  max, at the end: the loop's closing error in ``hallways``), and against the onboard estimate
  (the disagreement that decides whether a correction is applied, runtime/mission.py);
* the corrections applied and skipped;
* map precision and recall of occupied cells against the world's true occupancy at the flight
  height (eval/maps.py), for the planner's map at the onboard estimate's poses and for the
  SLAM map (the processed scans at the best particle's poses);
* SLAM compute per processed scan and the whole run's real-time factor.

Run: ``.venv/bin/python benchmarks/slam_sim.py [--worlds hallways lab] [--seeds 1 2 3]``
(about a minute per hallways run on this machine).  Writes docs/img/slam_sim_<world>.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from hoverfly.config import preset_config
from hoverfly.eval.estimation import interpolate_truth
from hoverfly.eval.maps import score_grid
from hoverfly.eval.mission import slam_metrics, true_laser_xy
from hoverfly.harness import run_mission
from hoverfly.mapping.grid import OccupancyGrid
from hoverfly.pipelines.fly import default_model, default_pattern
from hoverfly.transform import wrap_angle
from hoverfly.world.builtin import HALLWAYS_CORRIDOR_CENTRELINE_XY_M, builtin_world
from hoverfly.world.occupancy import true_occupancy

HEIGHT_M = 1.0


def route(world_name: str, laps: int = 1) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    world = builtin_world(world_name)
    assert world.start_xyz_yaw is not None
    sx, sy, _, syaw = world.start_xyz_yaw
    if world_name == "hallways":
        c = np.asarray(HALLWAYS_CORRIDOR_CENTRELINE_XY_M, dtype=float)  # SW, SE, NE, NW, SW
        xy = np.array([[sx, sy], *([c[3], c[2], c[1], c[0]] * laps), [sx, sy]])
        wp = np.column_stack([xy, np.full(len(xy), HEIGHT_M)])
    else:
        wp = default_pattern(world, (sx, sy), HEIGHT_M, 90.0, 0.5, 0.8)
    return wp, (float(wp[0, 0]), float(wp[0, 1]), HEIGHT_M, syaw)


def run(
    world_name: str, seed: int, preset: str = "flight", laps: int = 1, corrections: bool = True, plot: bool = True
) -> dict[str, float]:
    world = builtin_world(world_name)
    cfg = preset_config(preset)
    cfg = dataclasses.replace(cfg, slam=dataclasses.replace(cfg.slam, apply_corrections=corrections))
    wp, start = route(world_name, laps)
    t0 = time.perf_counter()
    m, res = run_mission(world, cfg, default_model(), start, seed, 400.0 * laps, route_xyz=wp)
    wall = time.perf_counter() - t0
    log = m.stack.log
    t = np.array(log.t_s)
    est = np.array(log.position_m)
    true = interpolate_truth(res.stamps_s, res.positions_m, t)
    e = np.linalg.norm((est - true)[:, :2], axis=1)
    assert m.slam is not None
    stamps = np.array([s.stamp_s for s, _, _ in m.slam.scans])
    traj = m.slam.best_trajectory()
    traj = np.asarray(traj)[: len(stamps)]
    # The true laser pose at each processed scan: the body pose moved by the mount offset.
    yaw = np.interp(stamps, res.stamps_s, np.unwrap(res.rpy_rad[:, 2]))
    lxy = true_laser_xy(res, cfg.sim.laser.offset_body_m, stamps)
    es = np.hypot(*(traj[:, :2] - lxy).T)
    eyaw = np.abs(wrap_angle(traj[:, 2] - yaw))
    truth = true_occupancy(world, HEIGHT_M)
    est_map = score_grid(m.map.grid, truth)
    slam_grid = OccupancyGrid(m.map.cfg, m.map.origin)
    for (scan, roll, pitch), pose in zip(m.slam.scans, traj, strict=True):
        slam_grid.insert_laser_scan(pose, scan, roll, pitch)
    slam_map = score_grid(slam_grid, truth)
    if plot and world_name in ("hallways", "lab"):
        from hoverfly.viz.exploration_plot import plot_exploration

        Path("docs/img").mkdir(parents=True, exist_ok=True)
        if seed == 1:
            plot_exploration(
                slam_grid,
                traj[:, :2],
                res.positions_m[:, :2],
                np.zeros((0, 3)),
                Path(f"docs/img/slam_sim_{world_name}.png"),
                f"{world_name}, seed {seed}: the SLAM map (best particle, red) against the true path (green)",
            )
    print(f"{world_name} seed {seed}: ended {m.ended!r}: {m.reason}", flush=True)
    return {
        "distance_m": res.distance_m,
        "duration_s": res.duration_s,
        "ended_complete": float(m.ended == "complete"),
        "est_err_mean_m": float(e.mean()),
        "est_err_max_m": float(e.max()),
        "est_err_end_m": float(e[-1]),
        "slam_err_mean_m": float(es.mean()),
        "slam_err_max_m": float(es.max()),
        "slam_err_end_m": float(es[-1]),
        "slam_yaw_err_mean_deg": math.degrees(float(eyaw.mean())),
        "slam_vs_estimate_mean_m": float(np.mean(m.log.slam_disagreement_m)),
        "corrections_applied": float(len(m.log.corrections)),
        "corrections_skipped": float(m.log.corrections_skipped),
        **{k: float(v) for k, v in slam_metrics(m, res).items()},
        "map_precision_estimate": est_map.precision,
        "map_recall_estimate": est_map.recall,
        "map_precision_slam": slam_map.precision,
        "map_recall_slam": slam_map.recall,
        "slam_ms_per_scan": 1e3 * float(np.mean(m.slam.compute_s)),
        "slam_scans": float(len(stamps)),
        "realtime_factor": res.duration_s / wall,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--worlds", nargs="+", default=["hallways", "lab"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--preset", default="flight", help="flight (the ideal simulator) or realistic")
    ap.add_argument("--laps", type=int, default=1, help="hallways: times round the ring (3: about 300 m)")
    ap.add_argument("--no-corrections", action="store_true", help="SLAM runs, no correction is applied")
    a = ap.parse_args()
    for w in a.worlds:
        rows = []
        for s in a.seeds:
            r = run(w, s, a.preset, a.laps, not a.no_corrections, plot=a.preset == "flight" and a.laps == 1)
            rows.append(r)
            print(f"{w} seed {s}: " + ", ".join(f"{k} {v:.3f}" for k, v in r.items()), flush=True)
        print(f"\n{w}: {len(rows)} seeds (mean, worst)")
        for k in rows[0]:
            vals = [r[k] for r in rows]
            worst = min(vals) if k.startswith(("map_", "realtime", "ended")) else max(vals)
            print(f"  {k:28s} {statistics.mean(vals):10.4f} {worst:10.4f}")
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
