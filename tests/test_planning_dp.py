"""DP planner: Dijkstra kernel against references (heapq and scipy), exact descent, shortcuts, timing."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra as csgraph_dijkstra

from hoverfly.planning import _kernels
from hoverfly.planning.costmap import Costmap, CostmapConfig, GridView, build_costmap
from hoverfly.planning.dp import (
    PlanFailure,
    PlannerConfig,
    cost_to_goal,
    cost_to_goal_reference,
    descend_reference,
    nearest_reachable,
    plan,
    segment_max_cost_reference,
    shortcut_reference,
    try_plan,
)
from hoverfly.validation import ConfigError

RES = 0.05


def _random_costmap(seed: int, shape: tuple[int, int] = (24, 31)) -> Costmap:
    rng = np.random.default_rng(seed)
    occ = rng.random(shape) < 0.12
    unknown = rng.random(shape) < 0.1
    view = GridView.from_masks(occ, ~occ & ~unknown, (0.3, -0.7), RES)
    return build_costmap(view, CostmapConfig(vehicle_radius_m=0.03, margin_m=0.0, cost_decay_m=0.1))


def _graph_reference(cost: np.ndarray, src: tuple[int, int]) -> np.ndarray:
    """Independent check: the same graph as a sparse matrix, solved by scipy's Dijkstra."""
    ny, nx = cost.shape
    rows, cols, w = [], [], []
    for r in range(ny):
        for c in range(nx):
            if not math.isfinite(cost[r, c]):
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    vr, vc = r + dr, c + dc
                    if (dr, dc) == (0, 0) or not (0 <= vr < ny and 0 <= vc < nx) or not math.isfinite(cost[vr, vc]):
                        continue
                    if dr and dc and not (math.isfinite(cost[r, vc]) and math.isfinite(cost[vr, c])):
                        continue
                    length = RES * (math.sqrt(2.0) if dr and dc else 1.0)
                    rows.append(r * nx + c)
                    cols.append(vr * nx + vc)
                    w.append(length * (1.0 + 0.5 * (cost[r, c] + cost[vr, vc])))
    g = coo_matrix((w, (rows, cols)), shape=(ny * nx, ny * nx)).tocsr()
    return np.asarray(csgraph_dijkstra(g, indices=src[0] * nx + src[1])).reshape(ny, nx)


def _free_cells(cm: Costmap) -> np.ndarray:
    return np.argwhere(np.isfinite(cm.cost))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_kernel_equals_references(seed: int) -> None:
    cm = _random_costmap(seed)
    free = _free_cells(cm)
    src = tuple(int(v) for v in free[np.random.default_rng(seed).integers(free.shape[0])])
    got = _kernels.dijkstra(cm.cost, src[0], src[1], -1, -1, RES)
    ref = cost_to_goal_reference(cm.cost, src, RES)
    graph = _graph_reference(cm.cost, src)
    fin = np.isfinite(ref)
    assert np.array_equal(fin, np.isfinite(got))
    assert np.array_equal(fin, np.isfinite(graph))
    assert np.allclose(got[fin], ref[fin], rtol=1e-12, atol=0.0)
    assert np.allclose(got[fin], graph[fin], rtol=1e-12, atol=0.0)
    assert got[src] == 0.0


def test_values_satisfy_bellman_optimality() -> None:
    cm = _random_costmap(5, (30, 30))
    free = _free_cells(cm)
    src = tuple(int(v) for v in free[0])
    d = cost_to_goal(cm, cm.cell_to_world(np.array(src)))
    ny, nx = d.shape
    for r, c in free:
        if (r, c) == src or not math.isfinite(d[r, c]):
            continue
        best = math.inf
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                vr, vc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= vr < ny and 0 <= vc < nx) or not math.isfinite(cm.cost[vr, vc]):
                    continue
                if dr and dc and not (math.isfinite(cm.cost[r, vc]) and math.isfinite(cm.cost[vr, c])):
                    continue
                step = RES * (math.sqrt(2.0) if dr and dc else 1.0) * (1 + 0.5 * (cm.cost[r, c] + cm.cost[vr, vc]))
                best = min(best, d[vr, vc] + step)
        assert d[r, c] == pytest.approx(best, rel=1e-12)


def test_cost_is_symmetric() -> None:
    cm = _random_costmap(7)
    free = _free_cells(cm)
    a, b = free[3], free[-4]
    da = cost_to_goal(cm, cm.cell_to_world(a))
    db = cost_to_goal(cm, cm.cell_to_world(b))
    assert da[tuple(b)] == pytest.approx(db[tuple(a)], rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_descent_is_exact_and_matches_reference(seed: int) -> None:
    cm = _random_costmap(seed)
    free = _free_cells(cm)
    rng = np.random.default_rng(seed + 10)
    goal = tuple(int(v) for v in free[rng.integers(free.shape[0])])
    d = _kernels.dijkstra(cm.cost, goal[0], goal[1], -1, -1, RES)
    reach = np.argwhere(np.isfinite(d))
    start = tuple(int(v) for v in reach[rng.integers(reach.shape[0])])
    path = _kernels.descend(d, cm.cost, start[0], start[1], RES)
    assert np.array_equal(path, descend_reference(d, cm.cost, start, RES))
    assert tuple(path[0]) == start and tuple(path[-1]) == goal
    steps = np.abs(np.diff(path, axis=0))
    assert np.all(steps.max(axis=1) == 1)
    total = sum(
        RES
        * (math.sqrt(2.0) if (a[0] != b[0] and a[1] != b[1]) else 1.0)
        * (1 + 0.5 * (cm.cost[tuple(a)] + cm.cost[tuple(b)]))
        for a, b in itertools.pairwise(path)
    )
    assert total == pytest.approx(d[start], rel=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_segment_and_shortcut_match_reference(seed: int) -> None:
    cm = _random_costmap(seed, (30, 30))
    rng = np.random.default_rng(seed)
    for k in range(300):
        if k % 2:  # between cell centres: many pass exactly through cell corners
            a = rng.integers(0, 30, 2) + 0.5
            b = (a + rng.integers(-8, 9, 2)).clip(0.5, 29.5)
        else:
            a = rng.uniform(0.001, 29.999, 2)
            b = (a + rng.uniform(-8, 8, 2)).clip(0.001, 29.999)
        got = _kernels.segment_max_cost(cm.cost, a[0], a[1], b[0], b[1])
        assert got == segment_max_cost_reference(cm.cost, (a[0], a[1]), (b[0], b[1]))
    free = _free_cells(cm)
    d = _kernels.dijkstra(cm.cost, free[0][0], free[0][1], -1, -1, RES)
    reach = np.argwhere(np.isfinite(d))
    far = reach[int(np.argmax(d[reach[:, 0], reach[:, 1]]))]
    path = _kernels.descend(d, cm.cost, far[0], far[1], RES)
    keep = _kernels.shortcut(path, cm.cost)
    assert np.array_equal(keep, shortcut_reference(path, cm.cost))
    assert keep[0] == 0 and keep[-1] == path.shape[0] - 1
    # Every kept segment touches no cell costlier than the stretch of path it replaces.
    for i, j in itertools.pairwise(keep):
        limit = max(cm.cost[tuple(p)] for p in path[i : j + 1])
        seg = segment_max_cost_reference(
            cm.cost, (path[i][1] + 0.5, path[i][0] + 0.5), (path[j][1] + 0.5, path[j][0] + 0.5)
        )
        assert j == i + 1 or seg <= limit + 1e-12


def _corridor_world() -> Costmap:
    """A 6 x 4 m room with an inner wall leaving a 1.2 m gap: the path must bend around it."""
    occ = np.zeros((80, 120), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:56, 60] = True
    return build_costmap(GridView.from_masks(occ, ~occ, (0.0, 0.0), RES), CostmapConfig())


def test_plan_is_safe_and_within_limits() -> None:
    cm = _corridor_world()
    cfg = PlannerConfig(max_speed_mps=0.6, max_accel_mps2=0.4)
    start, goal = np.array([1.5, 1.0]), np.array([4.5, 1.0])
    p = plan(cm, start, goal, cfg)
    assert p is not None
    assert np.allclose(p.waypoints_xy[0], start) and np.allclose(p.waypoints_xy[-1], goal)
    assert np.all(np.isfinite(cm.cost_at(p.waypoints_xy)))
    # The polyline itself never crosses a lethal cell (checked densely).
    for a, b in zip(p.waypoints_xy[:-1], p.waypoints_xy[1:], strict=True):
        pts = a + np.linspace(0, 1, 20)[:, None] * (b - a)
        assert np.all(np.isfinite(cm.cost_at(pts)))
    assert np.max(p.waypoints_xy[:, 1]) > 2.8 - 0.05  # went round the end of the wall (y = 2.8 m)
    assert p.length_m >= 2 * math.hypot(1.5, 1.8) - 1e-6
    assert np.all(np.diff(p.times_s) > 0.0) and p.times_s[0] == 0.0
    assert np.all(p.speeds_mps <= cfg.max_speed_mps + 1e-12)
    assert p.speeds_mps[0] == 0.0 and p.speeds_mps[-1] == 0.0
    ds = np.hypot(*np.diff(p.waypoints_xy, axis=0).T)
    acc = np.abs(np.diff(p.speeds_mps**2)) / (2 * ds)
    assert np.all(acc <= cfg.max_accel_mps2 + 1e-9)
    assert p.duration_s >= p.length_m / cfg.max_speed_mps
    pos, vel = p.sample(0.0)
    assert np.allclose(pos, start) and np.allclose(vel, 0.0)
    pos, vel = p.sample(p.duration_s + 1.0)
    assert np.allclose(pos, goal) and np.allclose(vel, 0.0)
    pos, vel = p.sample(0.5 * p.duration_s)
    assert np.isfinite(cm.cost_at(pos[None, :])[0]) and 0.0 < np.hypot(*vel) <= cfg.max_speed_mps + 1e-9


def test_plan_cost_equals_cost_to_goal() -> None:
    cm = _corridor_world()
    start, goal = np.array([1.5, 1.0]), np.array([4.5, 1.0])
    p = plan(cm, start, goal)
    assert p is not None
    d = cost_to_goal(cm, start)
    rc = cm.world_to_cell(goal)
    assert p.cost == pytest.approx(d[rc[0], rc[1]], rel=1e-9)


def test_start_in_lethal_cell_escapes() -> None:
    cm = _corridor_world()
    start = np.array([1.0, 0.3])  # 0.3 m from the bottom wall: inside the 0.5 m inflation
    assert not np.isfinite(cm.cost_at(start[None, :])[0])
    p, why = try_plan(cm, start, np.array([2.0, 2.0]), PlannerConfig(escape_radius_m=0.6))
    assert p is not None, why
    assert np.allclose(p.waypoints_xy[0], start)
    assert np.all(np.isfinite(cm.cost_at(p.waypoints_xy[2:])))
    p, why = try_plan(cm, start, np.array([2.0, 2.0]), PlannerConfig(escape_radius_m=0.1))
    assert p is None and why is not None and why.kind is PlanFailure.START_TRAPPED and "start is lethal" in str(why)


def test_plan_refusals() -> None:
    occ = np.zeros((60, 60), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 30] = True  # two sealed halves
    cm = build_costmap(GridView.from_masks(occ, ~occ, (0.0, 0.0), RES), CostmapConfig())
    for start, goal, kind, text in (
        ((0.75, 1.5), (2.25, 1.5), PlanFailure.UNREACHABLE, "goal unreachable from the start on the cost map"),
        ((0.75, 1.5), (1.5, 1.5), PlanFailure.GOAL_LETHAL, "goal (1.500, 1.500) m is in a lethal cell"),
        ((0.75, 1.5), (9.0, 1.5), PlanFailure.GOAL_OUTSIDE_MAP, "goal (9.000, 1.500) m is outside the map"),
        ((-4.0, 1.5), (0.75, 1.2), PlanFailure.START_OUTSIDE_MAP, "start (-4.000, 1.500) m is outside the map"),
    ):
        p, why = try_plan(cm, start, goal)
        assert p is None and why is not None and why.kind is kind and str(why) == text
    assert plan(cm, (0.75, 1.5), (2.25, 1.5)) is None
    with pytest.raises(ValueError, match="plan: start_xy must be finite"):
        plan(cm, (math.nan, 1.0), (0.75, 1.5))
    full = cost_to_goal(cm, (0.75, 1.5))
    assert np.all(np.isinf(full[:, 31:])) and np.isfinite(full[30, 15])
    assert np.all(np.isinf(cost_to_goal(cm, (1.5, 1.5))))  # lethal goal, no escape


def test_plan_to_own_cell() -> None:
    cm = _corridor_world()
    p = plan(cm, (1.5, 1.0), (1.51, 1.01))
    assert p is not None and p.length_m < 0.05 and p.waypoints_xy.shape[1] == 2


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_speed_mps": 0.0}, "max_speed_mps = 0.0: must be > 0"),
        ({"max_accel_mps2": math.inf}, "max_accel_mps2: expected a finite number"),
        ({"waypoint_spacing_m": -1.0}, "waypoint_spacing_m = -1.0"),
        ({"smoothing_weight": 0.7}, "smoothing_weight = 0.7: must be <= 0.5"),
        ({"smoothing_passes": 2.5}, "smoothing_passes = 2.5: must be an integer"),
        ({"smoothing_passes": 500}, "smoothing_passes = 500: must be an integer in"),
        ({"escape_radius_m": -0.1}, "escape_radius_m = -0.1"),
    ],
)
def test_config_errors(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        PlannerConfig(**kwargs)  # type: ignore[arg-type]


def test_nearest_reachable_moves_a_goal_out_of_an_obstacle_to_the_vehicles_side() -> None:
    # A 6 x 4 m room split by a wall at x = 3 m; a sealed pocket (a closed box) right of the wall.
    ny, nx = 80, 120
    occ = np.zeros((ny, nx), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 60] = True  # the wall, x in [3.00, 3.05)
    occ[30, 62:75] = occ[50, 62:75] = occ[30:51, 75] = True  # the pocket's box against the wall
    cm = build_costmap(
        GridView.from_masks(occ, ~occ, (0.0, 0.0), 0.05), CostmapConfig(vehicle_radius_m=0.2, margin_m=0.05)
    )
    goal = np.array([3.02, 2.0])  # inside the wall
    p = nearest_reachable(cm, (1.0, 2.0), goal, 1.0)
    assert p is not None and p[0] < 3.0  # on the vehicle's side, not inside the pocket
    assert math.isfinite(cm.cost_at(p)[0]) and float(np.hypot(*(p - goal))) <= 1.0
    assert plan(cm, (1.0, 2.0), p) is not None
    # No reachable cell within 0.1 m of the goal; a free goal is itself; a goal outside the map has none.
    assert nearest_reachable(cm, (1.0, 2.0), goal, 0.1) is None
    free_goal = np.array([1.5, 1.5])
    np.testing.assert_array_equal(nearest_reachable(cm, (1.0, 2.0), free_goal, 1.0), free_goal)
    assert nearest_reachable(cm, (1.0, 2.0), (99.0, 2.0), 1.0) is None
