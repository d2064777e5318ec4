"""``hoverfly explore`` (autonomous exploration) and ``hoverfly fly --goals`` (operator goals, §6.1).

Every level flies (:mod:`hoverfly.runtime.mission`): the simulator, the real-time loop on
onboard sensors, SLAM with late corrections, the planner and the explorer.  The run folder:
``config.yaml``, ``flight.log.bz2`` (read by ``hoverfly replay``; ``--no-flight-log`` skips it), ``estimate.tum`` and
``truth.tum``, ``map.pgm`` + ``map.yaml`` (map_server) and ``map.png``, ``exploration.png``
(the paper's Figure 7: map, estimated path in red, goals in blue), ``plans.csv``, ``goals.csv``,
``failsafe_events.csv`` (runtime/mission.py's failsafes), ``metrics.json``.  A crash
or Ctrl-C still writes every file it can and ``metrics.json`` with ``ended``.
"""

from __future__ import annotations

import math
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from hoverfly.config import HoverflyConfig, dump_config, with_run
from hoverfly.control.model import LinearModel
from hoverfly.eval.mission import CoverageRecorder, mission_metrics, write_failsafe_events
from hoverfly.harness import run_mission
from hoverfly.io.flightlog import FLIGHT_LOG_NAME
from hoverfly.io.mapfiles import write_map_png, write_map_server
from hoverfly.pipelines.fly import default_model, write_estimate_and_truth
from hoverfly.pipelines.simulate import progress_callback, sim_progress
from hoverfly.rundir import write_metrics
from hoverfly.runtime.mission import Mission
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


def check_goals(world: World, goals_xy: np.ndarray, height_m: float, radius_m: float, snap_m: float) -> None:
    """Refuse, with the reason, a goal outside the world or farther than ``snap_m`` from any point the vehicle
    fits (a goal just inside an obstacle is flown to the nearest free point, as the mission snaps it)."""
    from hoverfly.world.placement import Clearance

    c = Clearance(world, height_m)
    for i, (x, y) in enumerate(goals_xy):
        why = c.problem(float(x), float(y), radius_m)
        if why is None:
            continue
        if "outside the world" in why:
            raise ValueError(f"--goals: goal {i + 1} {why}")
        if c.nearest_free_m(float(x), float(y), radius_m) > snap_m:
            raise ValueError(f"--goals: goal {i + 1} {why}, and no free point lies within {snap_m:g} m")


def start_pose(world: World, start: str | None, height_m: float) -> tuple[float, float, float, float]:
    """``--start x,y[,yaw]``, else the world's declared start, else the free cell nearest the map origin."""
    if start:
        try:
            v = [float(s) for s in start.split(",")]
        except ValueError:
            raise ValueError(f"--start {start!r}: expected 'x,y' or 'x,y,yaw' (m, m, rad)") from None
        if len(v) not in (2, 3) or not all(math.isfinite(a) for a in v):
            raise ValueError(f"--start {start!r}: expected 'x,y' or 'x,y,yaw' (m, m, rad)")
        from hoverfly.world.placement import Clearance

        why = Clearance(world, height_m).problem(v[0], v[1], 0.3)
        if why is not None:
            raise ValueError(f"--start {start!r}: {why}")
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


def write_plans_and_goals(out: Path, m: Mission) -> None:
    """``plans.csv`` (plan, t_s, x_m, y_m: each plan's waypoints, at the time it was made) and ``goals.csv``
    (t_s, x_m, y_m, yaw_rad: each goal chosen, a frontier or an operator goal), for ``hoverfly export``."""
    with (out / "plans.csv").open("w") as f:
        f.write("plan,t_s,x_m,y_m\n")
        for k, (t, p) in enumerate(zip(m.log.plan_t_s, m.log.plans, strict=True)):
            for x, y in p.waypoints_xy:
                f.write(f"{k},{t:.3f},{x:.3f},{y:.3f}\n")
    with (out / "goals.csv").open("w") as f:
        f.write("t_s,x_m,y_m,yaw_rad\n")
        for t, g in zip(m.log.goal_t_s, m.log.goals_xyt, strict=True):
            f.write(f"{t:.3f},{g[0]:.3f},{g[1]:.3f},{g[2]:.4f}\n")


def run_explore(
    world: World,
    out: Path,
    cfg: HoverflyConfig,
    model: LinearModel | None = None,
    quiet: bool = False,
    route_xyz: np.ndarray | None = None,
    **run: Any,
) -> dict[str, Any]:
    """Explore ``world`` (or fly to ``run.goals``, or along ``route_xyz``) and write the run folder; return
    the metrics.

    ``run.duration_s`` bounds the flight (default 600 s), ``run.start`` "x,y[,yaw]" (default the
    world's; a route starts at its first point); the strategy is ``cfg.exploration.strategy``, the height
    ``cfg.mission.height_m``.  ``route_xyz`` (K, 3): a fixed route, no planning (SLAM, the map, the
    reactive check and the failsafes still run).  ``run`` fields given as keywords override ``cfg.run``."""
    given_command = run.pop("command", None)
    command = given_command or ("explore" if not (run.get("goals") or cfg.run.goals) and route_xyz is None else "fly")
    cfg = with_run(cfg, command=command, **run)
    r = cfg.run
    seed, strategy = r.seed, cfg.exploration.strategy
    max_duration_s = r.duration_s or 600.0
    goals = parse_goals(r.goals) if r.goals else None
    if route_xyz is not None:
        s0 = (float(route_xyz[0, 0]), float(route_xyz[0, 1]), cfg.mission.height_m, 0.0)
        if world.start_xyz_yaw is not None:
            s0 = (*s0[:3], world.start_xyz_yaw[3])
    else:
        s0 = start_pose(world, r.start, cfg.mission.height_m)
    if goals is not None:
        check_goals(world, goals, cfg.mission.height_m, cfg.sim.vehicle.radius_m, cfg.mission.goal_snap_m)
    what = f"flying to {len(goals)} goals" if goals is not None else f"exploring ({strategy})"
    if route_xyz is not None:
        what = f"flying a route of {len(route_xyz)} waypoints"
    metrics: dict[str, Any] = {"world": world.name, "seed": seed, "strategy": strategy, "ended": "crashed"}
    if not quiet:
        print(
            f"hoverfly: {what} in {world.name!r} from ({s0[0]:.2f}, {s0[1]:.2f}), "
            f"up to {max_duration_s:.0f} s, seed {seed} -> {out}",
            file=sys.stderr,
        )
    out.mkdir(parents=True, exist_ok=True)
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
            seed,
            max_duration_s,
            goals,
            log_path=out / FLIGHT_LOG_NAME if r.write_log else None,
            progress=None if bar is None else progress_callback(bar),
            observer=coverage,
            route_xyz=route_xyz,
        )
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        metrics["wall_s"] = time.perf_counter() - t0
        write_metrics(out, metrics)
        raise
    if bar is not None:
        bar.close()
    log = m.stack.log
    t = np.array(log.t_s)
    est_p = np.array(log.position_m).reshape(-1, 3)
    n = len(t)
    write_estimate_and_truth(out, res, log)
    metrics.update(mission_metrics(world, m, res, s0))
    metrics.update(coverage.metrics(m))
    write_metrics(out, metrics)
    coverage.write_csv(out / "coverage.csv")
    write_failsafe_events(out / "failsafe_events.csv", m)
    write_plans_and_goals(out, m)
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
