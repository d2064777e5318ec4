"""Speed of the planning pieces: DP planner, cost map, scan simulation, frontier goals.

Maps: a 10 x 10 m room (200 x 200 cells at 0.05 m) with random boxes, and the true
occupancy of the built-in ``hallways`` world at 1 m (about 45 x 29 m, 905 x 585 cells),
all cells known, from the world's start to the farthest reachable cell.  The cost map
inflates by 0.3 + 0.1 m (the default 0.35 + 0.15 m closes hallways' 0.9 m doors).
Prints per map the median milliseconds (after compile and warm-up) of

* ``build_costmap``;
* ``plan`` between far-apart free points (the DP stops when the start is settled);
* ``cost_to_goal`` over the whole map (one full DP pass, as the explorer does), with the
  median of the heapq reference :func:`cost_to_goal_reference` and their ratio, and
  whether the two agree (same reachable set, max relative difference <= 1e-12);
* one ``simulate_scan`` (181 beams, 8 m) against :func:`cast_scans_reference`;
* ``choose_goals`` on the room with its top half unknown.

With ``--explore`` it also runs a kinematic exploration of ``hallways`` per strategy
(no dynamics, no estimation: the vehicle sits at perfect poses, takes 4 scans of 1081
beams per step from the true occupancy at 1 m, asks the :class:`Explorer` for a plan and
moves 2 s along it) and prints the steps, simulated time, distance, the explored
fraction of the free cells within 0.4 m of the reachable area, and ms per update.  It
checks the explorer's logic and speed, not the mission (runtime/mission.py does that).

Run:  .venv/bin/python benchmarks/planning.py [--explore]   (single-threaded; the kernels are serial)
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from hoverfly.planning import _kernels
from hoverfly.planning.costmap import Costmap, CostmapConfig, GridView, build_costmap
from hoverfly.planning.dp import cost_to_goal, cost_to_goal_reference, plan
from hoverfly.planning.frontiers import FrontierConfig, cast_scans_reference, choose_goals, simulate_scan

ROUNDS = 15
COSTMAP = CostmapConfig(vehicle_radius_m=0.3, margin_m=0.1)
REFERENCE_ROUNDS = 2


def _median_ms(fn: Callable[[], Any], rounds: int) -> float:
    out = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return 1e3 * statistics.median(out)


def _room(rng: np.random.Generator) -> GridView:
    n = 200
    occ = np.zeros((n, n), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for _ in range(12):
        r, c = rng.integers(20, n - 30, 2)
        h, w = rng.integers(4, 20, 2)
        occ[r : r + h, c : c + w] = True
    return GridView.from_masks(occ, ~occ, (0.0, 0.0), 0.05)


def _hallways() -> tuple[GridView, str, np.ndarray | None]:
    try:
        from hoverfly.world.builtin import builtin_world
        from hoverfly.world.occupancy import true_occupancy
    except ImportError:
        occ = np.zeros((600, 800), dtype=bool)
        occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
        occ[100:500, 100:700] = True
        return GridView.from_masks(occ, ~occ, (0.0, 0.0), 0.05), "ring 40 x 30 m (stand-in)", np.array([50.0, 50.0])
    truth = true_occupancy(builtin_world("hallways"), 1.0, 0.05)
    view = GridView.from_masks(truth.occupied, ~truth.occupied, truth.origin_xy_m, 0.05)
    return view, "hallways", np.array([6.0, 14.0])  # the world's declared start


def _far_pair(cm: Costmap, rng: np.random.Generator, start: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Start = ``start`` or a random non-lethal cell; goal = the reachable cell farthest from it by path cost."""
    if start is None:
        free = np.argwhere(~cm.lethal)
        start = cm.cell_to_world(free[rng.integers(free.shape[0])])
    d = cost_to_goal(cm, start)
    d = np.where(np.isfinite(d), d, -1.0)
    goal_rc = np.unravel_index(int(np.argmax(d)), d.shape)
    return start, cm.cell_to_world(np.array(goal_rc))


def main() -> None:
    rng = np.random.default_rng(7)
    cfg = FrontierConfig()
    maps = [(_room(rng), "room 10 x 10 m", None), _hallways()]
    rows = []
    for view, name, start0 in maps:
        # 0.4 m inflation: the default 0.5 m closes hallways' 0.9 m doors and leaves only the corridor.
        cm = build_costmap(view, COSTMAP)
        start, goal = _far_pair(cm, rng, start0)
        p = plan(cm, start, goal)
        assert p is not None, f"{name}: no plan"
        build_ms = _median_ms(lambda v=view: build_costmap(v, COSTMAP), ROUNDS)
        plan_ms = _median_ms(lambda c=cm, s=start, g=goal: plan(c, s, g), ROUNDS)
        dp_ms = _median_ms(lambda c=cm, s=start: cost_to_goal(c, s), ROUNDS)
        s_rc = tuple(int(v) for v in cm.world_to_cell(start))
        ref_ms = _median_ms(lambda c=cm, s=s_rc: cost_to_goal_reference(c.cost, s, c.resolution_m), REFERENCE_ROUNDS)
        got = cost_to_goal(cm, start)
        ref = cost_to_goal_reference(cm.cost, s_rc, cm.resolution_m)
        fin = np.isfinite(ref)
        agree = bool(np.array_equal(fin, np.isfinite(got))) and bool(
            np.all(np.abs(got[fin] - ref[fin]) <= 1e-12 * np.maximum(ref[fin], 1.0))
        )
        pose = np.array([start[0], start[1], 0.3])
        scan_ms = _median_ms(lambda v=view, q=pose: simulate_scan(v, q, cfg), ROUNDS)
        res = view.resolution_m
        local = np.array([[(pose[0] - view.origin_xy_m[0]) / res, (pose[1] - view.origin_xy_m[1]) / res, pose[2]]])
        args = (view.occupied, view.unknown, local, cfg.beam_angles_rad(), cfg.max_range_m / res)
        _kernels.cast_scans(*args)
        kern_ms = _median_ms(lambda a=args: _kernels.cast_scans(*a), ROUNDS)
        sref_ms = _median_ms(lambda a=args: cast_scans_reference(*a), REFERENCE_ROUNDS)
        rows.append((name, view.shape, build_ms, plan_ms, p.length_m, dp_ms, ref_ms, agree, scan_ms, kern_ms, sref_ms))
    print("| map | cells (ny, nx) | costmap ms | plan ms | path m | full DP ms | heapq ref ms | ratio | agree |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r[0]} | {r[1][0]} x {r[1][1]} | {r[2]:.1f} | {r[3]:.1f} | {r[4]:.1f} | {r[5]:.1f} | {r[6]:.0f} | "
            f"{r[6] / r[5]:.0f}x | {r[7]} |"
        )
    print()
    print("| map | simulate_scan ms | cast kernel ms | numpy ref ms | ratio |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | {r[8]:.2f} | {r[9]:.2f} | {r[10]:.1f} | {r[10] / r[9]:.0f}x |")
    # Frontier goals: the room with its top half unknown.
    view = maps[0][0]
    occ = view.occupied.copy()
    free = view.free.copy()
    occ[100:] = False
    free[100:] = False
    half = GridView.from_masks(occ, free, view.origin_xy_m, view.resolution_m)
    cm = build_costmap(half, COSTMAP)
    cov = np.diag([0.05**2, 0.05**2, 0.02**2])
    goals = choose_goals(half, cm, (5.0, 2.0, 0.0), cov, cfg, np.random.default_rng(0))
    goals_ms = _median_ms(
        lambda: choose_goals(half, cm, (5.0, 2.0, 0.0), cov, cfg, np.random.default_rng(0)), REFERENCE_ROUNDS + 3
    )
    print()
    print(
        f"choose_goals, room with its top half unknown: {len(goals)} regions, {goals_ms:.1f} ms "
        f"({cfg.samples_per_region} candidates per region, 7 scans each)"
    )


def explore(strategy: str, max_steps: int = 600, step_s: float = 2.0) -> tuple[int, float, float, float, float, str]:
    """(steps, simulated s, distance m, explored fraction, ms per update, final reason) of a kinematic run."""
    from scipy import ndimage

    from hoverfly.mapping.grid import GridConfig, OccupancyGrid
    from hoverfly.planning.exploration import Explorer, ExplorerConfig
    from hoverfly.world.builtin import builtin_world
    from hoverfly.world.occupancy import true_occupancy

    world = builtin_world("hallways")
    truth = true_occupancy(world, 1.0, 0.05)
    res = truth.resolution_m
    assert world.start_xyz_yaw is not None
    x0, y0, _, yaw0 = world.start_xyz_yaw
    pose = np.array([x0, y0, yaw0])
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
    grid = OccupancyGrid(GridConfig(max_range_m=30.0))
    ex = Explorer(ExplorerConfig(strategy=strategy, costmap=COSTMAP, replan_period_s=0.0), seed=0)  # type: ignore[arg-type]
    cov = np.diag([0.05**2, 0.05**2, 0.02**2])
    no_unknown = np.zeros_like(truth.occupied)
    dist_m, wall, reason, k = 0.0, 0.0, "", 0
    for k in range(max_steps):
        local = np.array([[(pose[0] - truth.origin_xy_m[0]) / res, (pose[1] - truth.origin_xy_m[1]) / res, pose[2]]])
        r, hit, _ = _kernels.cast_scans(truth.occupied, no_unknown, local, angles, 30.0 / res)
        ranges = np.where(hit[0], r[0] * res, np.inf)
        for _ in range(4):
            grid.insert_ranges(pose, ranges, angles, 30.0)
        t = time.perf_counter()
        d = ex.update(grid, pose, cov, k * step_s)
        wall += time.perf_counter() - t
        reason = d.reason
        if d.done:
            break
        if d.plan is None or d.goal_xyt is None:
            continue
        p, v = d.plan.sample(step_s)
        dist_m += float(np.hypot(*(p - pose[:2])))
        near = float(np.hypot(*(p - d.goal_xyt[:2]))) < 0.5
        yaw = d.goal_xyt[2] if near else (math.atan2(v[1], v[0]) if np.hypot(*v) > 1e-3 else pose[2])
        pose = np.array([p[0], p[1], yaw])
    view = GridView.from_grid(grid)
    cm = build_costmap(GridView.from_masks(truth.occupied, ~truth.occupied, truth.origin_xy_m, res), COSTMAP)
    reach = np.isfinite(cost_to_goal(cm, (x0, y0)))
    area = ndimage.binary_dilation(reach, iterations=8) & ~truth.occupied
    oy = round((view.origin_xy_m[1] - truth.origin_xy_m[1]) / res)
    ox = round((view.origin_xy_m[0] - truth.origin_xy_m[0]) / res)
    known = np.zeros(truth.shape, dtype=bool)
    h, w = view.shape
    known[oy : oy + h, ox : ox + w] = view.free
    frac = float((known & area).sum() / area.sum())
    return k + 1, (k + 1) * step_s, dist_m, frac, 1e3 * wall / (k + 1), reason


if __name__ == "__main__":
    main()
    if "--explore" in sys.argv[1:]:
        print()
        print("| strategy | steps | sim s | distance m | explored | ms / update | ended |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for strategy in ("paper", "nearest"):
            n, sim_s, dist_m, frac, ms, why = explore(strategy)
            print(f"| {strategy} | {n} | {sim_s:.0f} | {dist_m:.1f} | {frac:.3f} | {ms:.0f} | {why[:60]} |")
