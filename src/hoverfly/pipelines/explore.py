"""``hoverfly explore`` (autonomous exploration) and ``hoverfly fly --goals`` (operator goals, §6.1).

Every level flies (:mod:`hoverfly.runtime.mission`): the simulator, the real-time loop on
onboard sensors, SLAM with late corrections, the planner and the explorer.  The run folder:
``config.yaml``, ``flight.log`` (read by ``hoverfly replay``), ``estimate.tum`` and
``truth.tum``, ``map.pgm`` + ``map.yaml`` (map_server) and ``map.png``, ``exploration.png``
(the paper's Figure 7: map, estimated path in red, goals in blue), ``metrics.json``.  A crash
or Ctrl-C still writes every file it can and ``metrics.json`` with ``ended``.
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

from hoverfly.config import HoverflyConfig, dump_config
from hoverfly.control.model import LinearModel
from hoverfly.eval.coverage import explored_fraction, explored_fraction_of, reachable_free
from hoverfly.eval.maps import score_grid
from hoverfly.io.mapfiles import write_map_png, write_map_server
from hoverfly.io.tum import Trajectory, write_tum
from hoverfly.pipelines.fly import FlyResult, default_model, flight_metrics
from hoverfly.pipelines.simulate import progress_callback, sim_progress
from hoverfly.rundir import write_metrics
from hoverfly.runtime.mission import Mission, MissionConfig, run_mission
from hoverfly.runtime.scheduler import LatencyConfig
from hoverfly.world.model import World
from hoverfly.world.occupancy import true_occupancy


def parse_goals(text: str) -> np.ndarray:
    """``"x,y;x,y;..."`` (m) to (K, 2); a clear error naming the bad entry."""
    out = []
    for i, part in enumerate(p for p in text.split(";") if p.strip()):
        vals = part.split(",")
        try:
            xy = [float(v) for v in vals]
        except ValueError:
            raise ValueError(f"--goals entry {i + 1} ({part.strip()!r}): expected 'x,y' in metres") from None
        if len(xy) != 2 or not all(math.isfinite(v) for v in xy):
            raise ValueError(f"--goals entry {i + 1} ({part.strip()!r}): expected 'x,y' in metres")
        out.append(xy)
    if not out:
        raise ValueError("--goals: no goal given (expected 'x,y;x,y;...')")
    return np.array(out)


def start_pose(world: World, start: str | None, height_m: float) -> tuple[float, float, float, float]:
    """``--start x,y[,yaw]``, else the world's declared start, else the free cell nearest the map origin."""
    if start:
        try:
            v = [float(s) for s in start.split(",")]
        except ValueError:
            raise ValueError(f"--start {start!r}: expected 'x,y' or 'x,y,yaw' (m, m, rad)") from None
        if len(v) not in (2, 3) or not all(math.isfinite(a) for a in v):
            raise ValueError(f"--start {start!r}: expected 'x,y' or 'x,y,yaw' (m, m, rad)")
        return (v[0], v[1], height_m, v[2] if len(v) == 3 else 0.0)
    if world.start_xyz_yaw is not None:
        sx, sy, _, syaw = world.start_xyz_yaw
        return (sx, sy, height_m, syaw)
    truth = true_occupancy(world, height_m)
    from scipy import ndimage

    clear = ndimage.distance_transform_edt(~truth.occupied) * truth.resolution_m > 0.8
    rows, cols = np.nonzero(clear)
    if rows.size == 0:
        raise ValueError(f"world {world.name!r}: no free cell 0.8 m clear of obstacles at {height_m} m to start from")
    x = truth.origin_xy_m[0] + (cols + 0.5) * truth.resolution_m
    y = truth.origin_xy_m[1] + (rows + 0.5) * truth.resolution_m
    k = int(np.argmin(x * x + y * y))
    return (float(x[k]), float(y[k]), height_m, 0.0)


class CoverageRecorder:
    """Explored fraction of the reachable free area (eval/coverage.py) and distance flown (the onboard
    estimate's path) every ``every_s`` simulated seconds: an observer of the mission, for evaluation."""

    def __init__(
        self, world: World, start: tuple[float, float, float, float], radius_m: float, every_s: float = 5.0
    ) -> None:
        self.truth = true_occupancy(world, start[2])
        self.reach = reachable_free(self.truth, start[:2], radius_m)
        self.every_s = every_s
        self.t_s: list[float] = []
        self.explored: list[float] = []
        self.distance_m: list[float] = []
        self._next = 0.0

    def __call__(self, t: float, m: Mission) -> None:
        if t + 1e-9 < self._next:
            return
        self._next = t + self.every_s
        p = np.array(m.stack.log.position_m).reshape(-1, 3)
        d = float(np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))) if len(p) > 1 else 0.0
        self.t_s.append(t)
        self.explored.append(explored_fraction_of(m.map.grid, self.truth, self.reach))
        self.distance_m.append(d)

    def metrics(self, m: Mission) -> dict[str, float]:
        self(math.inf, m)  # the final state
        self.t_s[-1] = m.t_s
        e = np.array(self.explored)
        out: dict[str, float] = {}
        for level in (0.9, 0.95):
            k = np.flatnonzero(e >= level)
            tag = f"{round(level * 100)}"
            out[f"time_to_{tag}pct_s"] = float(self.t_s[k[0]]) if k.size else math.nan
            out[f"distance_to_{tag}pct_m"] = float(self.distance_m[k[0]]) if k.size else math.nan
        return out

    def write_csv(self, path: Path) -> None:
        with path.open("w") as f:
            f.write("t_s,explored_fraction,distance_m\n")
            for t, e, d in zip(self.t_s, self.explored, self.distance_m, strict=True):
                f.write(f"{t:.2f},{e:.4f},{d:.3f}\n")


def mission_metrics(world: World, m: Mission, res: Any, start: tuple[float, float, float, float]) -> dict[str, Any]:
    """The mission's metrics (flat, units in the names)."""
    fm = flight_metrics(FlyResult(res, m.stack, np.zeros((0, 3)), m.stack.reference))
    truth = true_occupancy(world, start[2])
    out: dict[str, Any] = {
        "ended": m.ended,
        "ended_reason": m.reason,
        "duration_s": fm["duration_s"],
        "distance_m": fm["distance_m"],
        "collisions": fm["collisions"],
        "collision_what": fm["collision_what"],
        "pos_error_mean_m": fm.get("pos_error_mean_m", math.nan),
        "pos_error_max_m": fm.get("pos_error_max_m", math.nan),
        "horizontal_pos_error_mean_m": fm.get("horizontal_pos_error_mean_m", math.nan),
        "vel_error_mean_mps": fm.get("vel_error_mean_mps", math.nan),
        "nees_fraction_in_bounds": fm.get("nees_fraction_in_bounds", math.nan),
    }
    grid = m.map.grid
    if grid.shape != (0, 0):
        sc = score_grid(grid, truth)
        out.update(
            {
                "explored_fraction": explored_fraction(grid, truth, start[:2], m.cfg.sim.vehicle.radius_m),
                "map_precision": sc.precision,
                "map_recall": sc.recall,
                "explored_area_m2": sc.explored_area_m2,
            }
        )
    else:
        out.update({"explored_fraction": 0.0, "map_precision": math.nan, "map_recall": math.nan})
    slam = m.slam
    out.update(
        {
            "goals": len(m.log.goals_xyt),
            "plans": len(m.log.plans),
            "reactive_stops": m.log.reactive_stops,
            "goals_skipped": len(m.log.skipped_goals),
            "slam_scans": len(slam.compute_s) if slam else 0,
            "slam_compute_mean_s": float(np.mean(slam.compute_s)) if slam and slam.compute_s else math.nan,
            "slam_latency_mean_s": float(np.mean(slam.latency_s)) if slam and slam.latency_s else math.nan,
            "slam_wait_s": slam.wait_s if slam else 0.0,
            "slam_corrections_applied": len(m.log.corrections),
            "slam_corrections_skipped": m.log.corrections_skipped,
            "slam_disagreement_mean_m": float(np.mean(m.log.slam_disagreement_m))
            if m.log.slam_disagreement_m
            else math.nan,
            "map_rebuilds": m.map.rebuilds,
            "planning_compute_mean_s": float(np.mean(m.log.planning_compute_s))
            if m.log.planning_compute_s
            else math.nan,
            "scan_matches_failed": fm["scan_matches_failed"],
            "wall_s": fm["wall_s"],
            "realtime_factor": fm["realtime_factor"],
        }
    )
    return out


def run_explore(
    world: World,
    out: Path,
    cfg: HoverflyConfig,
    seed: int = 0,
    strategy: str = "paper",
    start: str | None = None,
    max_duration_s: float = 600.0,
    goals_text: str | None = None,
    height_m: float = 1.0,
    latency: str = "fixed",
    model: LinearModel | None = None,
    mission_cfg: MissionConfig | None = None,
    quiet: bool = False,
    write_log: bool = True,
) -> dict[str, Any]:
    """Explore ``world`` (or fly to ``goals_text``) and write the run folder; return the metrics."""
    if strategy not in ("paper", "nearest"):
        raise ValueError(f"--strategy {strategy!r}: must be 'paper' or 'nearest'")
    if latency not in ("fixed", "measured"):
        raise ValueError(f"--latency {latency!r}: must be 'fixed' or 'measured'")
    goals = parse_goals(goals_text) if goals_text else None
    s0 = start_pose(world, start, height_m)
    base = mission_cfg or MissionConfig(height_m=height_m)
    mcfg = dataclasses.replace(
        base,
        explorer=dataclasses.replace(base.explorer, strategy=strategy),  # type: ignore[arg-type]
    )
    if latency == "measured":
        mcfg = dataclasses.replace(
            mcfg,
            slam=dataclasses.replace(mcfg.slam, latency=LatencyConfig("measured", 0.0), run_in="inline"),
            planning_latency=LatencyConfig("measured", 0.0),
        )
    what = f"flying to {len(goals)} goals" if goals is not None else f"exploring ({strategy})"
    metrics: dict[str, Any] = {"world": world.name, "seed": seed, "strategy": strategy, "ended": "crashed"}
    if not quiet:
        print(
            f"hoverfly: {what} in {world.name!r} from ({s0[0]:.2f}, {s0[1]:.2f}), "
            f"up to {max_duration_s:.0f} s, seed {seed} -> {out}",
            file=sys.stderr,
        )
    dump_config(cfg, out / "config.yaml")
    coverage = CoverageRecorder(world, s0, cfg.sim.vehicle.radius_m)
    t0 = time.perf_counter()
    bar = None if quiet else sim_progress(max_duration_s)
    try:
        m, res = run_mission(
            world,
            cfg,
            model or default_model(),
            s0,
            mcfg,
            seed,
            max_duration_s,
            goals,
            log_path=out / "flight.log" if write_log else None,
            progress=None if bar is None else progress_callback(bar),
            observer=coverage,
        )
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        metrics["wall_s"] = time.perf_counter() - t0
        write_metrics(out, metrics)
        raise
    if bar is not None:
        bar.close()
    with (out / "config.yaml").open("a") as f:
        f.write(f"# mission: {mcfg!r}\n")
    log = m.stack.log
    t = np.array(log.t_s)
    est_p = np.array(log.position_m).reshape(-1, 3)
    n = len(t)
    write_tum(out / "truth.tum", Trajectory(res.stamps_s, res.positions_m, res.rpy_rad))
    write_tum(
        out / "estimate.tum", Trajectory(t, est_p, np.column_stack([np.zeros(n), np.zeros(n), np.array(log.yaw_rad)]))
    )
    metrics.update(mission_metrics(world, m, res, s0))
    metrics.update(coverage.metrics(m))
    write_metrics(out, metrics)
    coverage.write_csv(out / "coverage.csv")
    grid = m.map.grid
    if grid.shape != (0, 0):
        write_map_server(out / "map", grid)
        write_map_png(out / "map.png", grid, est_p[:, :2] if n else None, scale=2)
    from hoverfly.viz.exploration_plot import plot_exploration

    goals_xyt = np.array(m.log.goals_xyt).reshape(-1, 3)
    plot_exploration(
        grid,
        est_p[:, :2],
        res.positions_m[:, :2],
        goals_xyt,
        out / "exploration.png",
        f"{world.name}, {what}, seed {seed}: {metrics['ended']} after {metrics['duration_s']:.0f} s, "
        f"{metrics['distance_m']:.1f} m, explored {metrics.get('explored_fraction', math.nan):.0%}",
    )
    return metrics
