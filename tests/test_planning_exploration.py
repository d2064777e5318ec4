"""Exploration (paper §5.4 and Yamauchi 1997) and the reactive scan check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.mapping.grid import GridConfig, OccupancyGrid
from hoverfly.messages import LaserScan
from hoverfly.planning.costmap import CostmapConfig, GridView
from hoverfly.planning.exploration import Explorer, ExplorerConfig, NoGoal
from hoverfly.planning.frontiers import FrontierConfig
from hoverfly.planning.reactive import ReactiveConfig, check_ranges, check_scan
from hoverfly.validation import ConfigError

RES = 0.05
COSTMAP = CostmapConfig(vehicle_radius_m=0.25, margin_m=0.05)
FRONTIER = FrontierConfig(samples_per_region=6, max_range_m=4.0, n_beams=61)
COV = np.diag([0.05**2, 0.05**2, 0.02**2])


def _cfg(**kwargs: object) -> ExplorerConfig:
    base: dict[str, object] = {"costmap": COSTMAP, "frontier": FRONTIER, "replan_period_s": 0.0}
    base.update(kwargs)
    return ExplorerConfig(**base)  # type: ignore[arg-type]


def _room(openings: tuple[str, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """A 6 x 3 m walled room (cells 10..130 x 10..70) inside a 7 x 4 m map; openings 'left'/'right' are 1 m gaps."""
    ny, nx = 80, 140
    occ = np.zeros((ny, nx), dtype=bool)
    free = np.zeros((ny, nx), dtype=bool)
    occ[10, 10:131] = occ[70, 10:131] = True
    occ[10:71, 10] = occ[10:71, 130] = True
    free[11:70, 11:130] = True
    for side in openings:
        col = 10 if side == "left" else 130
        occ[30:50, col] = False
    return occ, free


def _view(occ: np.ndarray, free: np.ndarray) -> GridView:
    return GridView.from_masks(occ, free, (0.0, 0.0), RES)


def test_done_when_everything_is_known_over_the_confirmations() -> None:
    occ, free = _room()
    ex = Explorer(_cfg())
    for i in range(1, 3):
        d = ex.update(_view(occ, free), (3.5, 2.0, 0.0), COV, float(i))
        assert not d.done and d.goal_xyt is None and f"confirming the end ({i}/3)" in d.reason
    d = ex.update(_view(occ, free), (3.5, 2.0, 0.0), COV, 3.0)
    assert d.done and d.goal_xyt is None and d.plan is None
    assert d.no_goal is NoGoal.NO_FRONTIER and "0 frontier regions" in d.reason


def test_a_briefly_closed_door_does_not_end_exploration() -> None:
    occ, free = _room(("right",))
    closed_occ, closed_free = occ.copy(), free.copy()
    closed_occ[30:50, 130] = True  # the map briefly shows the opening closed (phantom returns)
    ex = Explorer(_cfg())
    d = ex.update(_view(closed_occ, closed_free), (2.0, 2.0, 0.0), COV, 0.0)
    assert not d.done and "confirming the end (1/3)" in d.reason
    d = ex.update(_view(occ, free), (2.0, 2.0, 0.0), COV, 1.0)
    assert not d.done and d.goal_xyt is not None and d.plan is not None
    # The count starts again: two more closed maps are not the end either.
    for t in (2.0, 3.0):
        assert not ex.update(_view(closed_occ, closed_free), (2.0, 2.0, 0.0), COV, t).done


@pytest.mark.parametrize("strategy", ["paper", "nearest"])
def test_goal_at_the_opening_with_a_plan(strategy: str) -> None:
    occ, free = _room(("right",))
    d = Explorer(_cfg(strategy=strategy)).update(_view(occ, free), (2.0, 2.0, 0.0), COV, 0.0)
    assert not d.done and d.goal_xyt is not None and d.plan is not None
    assert 5.0 < d.goal_xyt[0] < 6.5 and 1.4 < d.goal_xyt[1] < 2.6
    assert abs(d.goal_xyt[2]) < math.pi / 2  # facing the unknown side (+x)
    assert np.allclose(d.plan.waypoints_xy[-1], d.goal_xyt[:2]) and len(d.goals) == 1
    if strategy == "nearest":
        assert d.goal_xyt[0] == pytest.approx(129.5 * RES)  # a frontier cell itself


def test_nearest_goal_prefers_clearance_from_the_jambs() -> None:
    occ, free = _room(("right",))
    occ[30:50, 130] = False
    free[11:70, 130] = True  # the whole right wall gone: a 3 m wide frontier, corners at the walls
    occ[10:71, 130] = False
    occ[10, 130] = occ[70, 130] = True
    view = _view(occ, free)
    tight = Explorer(_cfg(strategy="nearest", frontier=FrontierConfig(goal_clearance_m=0.0)))
    roomy = Explorer(_cfg(strategy="nearest", frontier=FrontierConfig(goal_clearance_m=0.6)))
    pose = (6.1, 0.9, 0.0)  # next to the lower corner of the opening
    a = tight.update(view, pose, COV, 0.0).goal_xyt
    b = roomy.update(view, pose, COV, 0.0).goal_xyt
    assert a is not None and b is not None
    # The lower wall's cell centres are at y = 0.525 m.
    assert a[1] - 0.525 < 0.6 - 1e-9 and b[1] - 0.525 >= 0.6 - 1e-9 and a[0] == b[0] == pytest.approx(130.5 * RES)


def test_nearest_region_first_and_goal_kept_then_reached() -> None:
    occ, free = _room(("left", "right"))
    view = _view(occ, free)
    ex = Explorer(_cfg(blacklist_radius_m=2.0))
    d = ex.update(view, (2.5, 2.0, 0.0), COV, 0.0)
    assert d.goal_xyt is not None and d.goal_xyt[0] < 3.5  # the left opening is nearer
    # The right region's candidates are all farther than the left goal: never scored.
    assert "2 frontier regions, 1 scored, 1 farther skipped" in d.reason and len(d.goals) == 1
    first = d.goal_xyt.copy()
    # Now nearer the right opening: the goal is kept (no dithering).
    d = ex.update(view, (4.5, 2.0, 0.0), COV, 1.0)
    assert d.goal_xyt is not None and np.allclose(d.goal_xyt, first)
    # At the goal: reached, blacklisted, and the other region becomes the goal.
    d = ex.update(view, (first[0], first[1], 0.0), COV, 2.0)
    assert "goal reached" in d.reason and ex.is_blacklisted(first)
    assert d.goal_xyt is not None and d.goal_xyt[0] > 3.5


def test_goal_dropped_when_its_frontier_vanishes() -> None:
    occ, free = _room(("left", "right"))
    ex = Explorer(_cfg())
    d = ex.update(_view(occ, free), (2.5, 2.0, 0.0), COV, 0.0)
    assert d.goal_xyt is not None and d.goal_xyt[0] < 3.5
    occ2, free2 = _room(("right",))
    d = ex.update(_view(occ2, free2), (2.5, 2.0, 0.0), COV, 1.0)
    assert "vanished" in d.reason and d.goal_xyt is not None and d.goal_xyt[0] > 3.5


def test_unreachable_frontier_ends_exploration_without_blacklisting() -> None:
    occ, free = _room(("right",))
    sealed_occ, sealed_free = occ.copy(), free.copy()
    sealed_occ[11:70, 70] = True  # seal the vehicle into the left half; the opening is on the right
    sealed_free[11:70, 70] = False
    ex = Explorer(_cfg(done_confirmations=2))
    d = ex.update(_view(sealed_occ, sealed_free), (1.5, 2.0, 0.0), COV, 0.0)
    assert not d.done and d.goal_xyt is None and "1 unreachable" in d.reason
    d = ex.update(_view(sealed_occ, sealed_free), (1.5, 2.0, 0.0), COV, 1.0)
    assert d.done and d.no_goal is NoGoal.NO_FRONTIER and "1 unreachable" in d.reason
    # Unreachable on one map is not unreachable for good: nothing was blacklisted.
    assert ex.blacklist == []
    d = Explorer(_cfg()).update(_view(occ, free), (1.5, 2.0, 0.0), COV, 0.0)
    assert d.goal_xyt is not None and not ex.is_blacklisted(d.goal_xyt)


def test_replan_failure_is_counted_and_blacklists() -> None:
    occ, free = _room(("right",))
    ex = Explorer(_cfg(max_plan_failures=1))
    d = ex.update(_view(occ, free), (1.5, 2.0, 0.0), COV, 0.0)
    goal = d.goal_xyt
    assert goal is not None
    occ[11:70, 70] = True  # a wall appears between the vehicle and its goal
    free[11:70, 70] = False
    d = ex.update(_view(occ, free), (1.5, 2.0, 0.0), COV, 1.0)
    assert "plan failed (1/1): goal unreachable" in d.reason and "goal blacklisted" in d.reason
    assert ex.is_blacklisted(goal) and not d.done and "confirming the end (1/3)" in d.reason


def test_plan_kept_while_valid_and_replaced_when_blocked_or_old() -> None:
    occ, free = _room(("right",))
    ex = Explorer(_cfg(plan_keep_s=5.0))
    a = ex.update(_view(occ, free), (1.0, 2.0, 0.0), COV, 0.0)
    assert a.plan is not None and a.goal_xyt is not None
    # The vehicle moved along the plan: the same plan (a new one would start again from rest).
    on_path = a.plan.waypoints_xy[len(a.plan.waypoints_xy) // 3]
    b = ex.update(_view(occ, free), (on_path[0], on_path[1], 0.0), COV, 1.0)
    assert b.plan is a.plan and "plan kept" in b.reason
    # Off the path by more than plan_keep_deviation_m: planned again from where the vehicle is.
    c = ex.update(_view(occ, free), (on_path[0], on_path[1] + 0.8, 0.0), COV, 2.0)
    assert c.plan is not a.plan and c.plan is not None and np.allclose(c.goal_xyt, a.goal_xyt)
    assert np.allclose(c.plan.waypoints_xy[0], (on_path[0], on_path[1] + 0.8))
    # A post appears on the rest of the path: planned again around it.
    ahead = c.plan.waypoints_xy[(2 * len(c.plan.waypoints_xy)) // 3]
    r, col = int(ahead[1] / RES), int(ahead[0] / RES)
    occ2, free2 = occ.copy(), free.copy()
    occ2[r - 1 : r + 2, col - 1 : col + 2] = True
    free2[r - 1 : r + 2, col - 1 : col + 2] = False
    start = c.plan.waypoints_xy[1]
    d = ex.update(_view(occ2, free2), (start[0], start[1], 0.0), COV, 3.0)
    assert d.plan is not None and d.plan is not c.plan and "plan kept" not in d.reason
    # Older than plan_keep_s: planned again.
    e = ex.update(_view(occ2, free2), (start[0], start[1], 0.0), COV, 4.0)
    assert e.plan is d.plan
    f = ex.update(_view(occ2, free2), (start[0], start[1], 0.0), COV, 8.5)
    assert f.plan is not d.plan and f.plan is not None


def test_replan_period_returns_the_previous_decision() -> None:
    occ, free = _room(("right",))
    ex = Explorer(_cfg(replan_period_s=1.0))
    a = ex.update(_view(occ, free), (2.0, 2.0, 0.0), COV, 0.0)
    b = ex.update(_view(occ, free), (2.1, 2.0, 0.0), COV, 0.5)
    c = ex.update(_view(occ, free), (2.1, 2.0, 0.0), COV, 1.2)
    assert b is a and c is not a and c.t_s == 1.2


def test_update_accepts_an_occupancy_grid() -> None:
    grid = OccupancyGrid(GridConfig(), origin_xy_m=(0.0, 0.0))
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 541)
    ranges = np.where(np.abs(angles) < 0.3, 30.0, 2.0)  # a wall at 2 m with a gap straight ahead
    for _ in range(4):
        grid.insert_ranges((0.0, 0.0, 0.0), ranges, angles, 30.0)
    d = Explorer(_cfg()).update(grid, (0.0, 0.0, 0.0), COV, 0.0)
    assert not d.done and d.goal_xyt is not None and d.plan is not None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"strategy": "random"}, "strategy = 'random': must be one of paper, nearest"),
        ({"replan_period_s": -1.0}, "replan_period_s = -1.0"),
        ({"goal_reached_radius_m": 0.0}, "goal_reached_radius_m = 0.0: must be > 0"),
        ({"max_plan_failures": 0}, "max_plan_failures = 0: must be an integer >= 1"),
        ({"done_confirmations": 0}, "done_confirmations = 0: must be an integer >= 1"),
        ({"done_confirmations": 1.5}, "done_confirmations = 1.5: must be an integer >= 1"),
        ({"plan_keep_s": -1.0}, "plan_keep_s = -1.0: must be >= 0"),
        ({"plan_keep_deviation_m": 0.0}, "plan_keep_deviation_m = 0.0: must be > 0"),
        ({"frontier": "x"}, "frontier: expected a FrontierConfig"),
    ],
)
def test_config_errors(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        ExplorerConfig(**kwargs)  # type: ignore[arg-type]


def test_update_rejects_bad_pose() -> None:
    occ, free = _room()
    with pytest.raises(ValueError, match="pose_xyt must be 3 finite numbers"):
        Explorer(_cfg()).update(_view(occ, free), (1.0, 2.0), COV, 0.0)


# ---------------------------------------------------------------------------------- reactive


def _scan(ranges: np.ndarray, deflected: int = 0) -> LaserScan:
    n = ranges.shape[0]
    mask = np.zeros(n, dtype=bool)
    mask[:deflected] = True
    return LaserScan(0.0, -0.75 * math.pi, 1.5 * math.pi / (n - 1), 0.1, 30.0, ranges, mask)


def test_reactive_clear_scan() -> None:
    d = check_scan(_scan(np.full(271, 3.0)))
    assert not d.stop and np.all(d.sidestep_body == 0.0) and d.min_range_m == 3.0 and d.n_threats == 0


def test_reactive_obstacle_ahead_sidesteps_back_and_away() -> None:
    r = np.full(271, 3.0)
    angles = _scan(r).angles_rad()
    near = np.abs(angles - 0.3) < 0.1  # something 0.3 m ahead, a little to the left
    r[near] = 0.3
    d = check_scan(_scan(r))
    assert d.stop and d.n_threats == int(near.sum()) and d.min_range_m == 0.3
    assert np.hypot(*d.sidestep_body) == pytest.approx(1.0)
    assert d.sidestep_body[0] < -0.9 and d.sidestep_body[1] < 0.0  # back, and to the right
    assert abs(d.min_angle_rad - 0.3) < 0.1


def test_reactive_boxed_in_stops_without_sidestep() -> None:
    r = np.full(271, 3.0)
    angles = _scan(r).angles_rad()
    r[np.abs(np.abs(angles) - math.pi / 2) < 0.05] = 0.3  # left and right at the same distance
    d = check_scan(_scan(r))
    assert d.stop and np.all(d.sidestep_body == 0.0)


def test_reactive_ignores_deflected_invalid_and_far_beams() -> None:
    r = np.full(271, np.inf)
    r[:20] = 0.05  # mirror beams hitting the floor, and below range_min
    d = check_scan(_scan(r, deflected=20))
    assert not d.stop and d.min_range_m == math.inf
    d = check_ranges(np.array([0.5, 1.0]), np.array([0.0, 1.0]), ReactiveConfig(safety_radius_m=0.45))
    assert not d.stop and d.min_range_m == 0.5


def test_reactive_errors() -> None:
    with pytest.raises(ConfigError, match=r"safety_radius_m = 0\.0: must be in"):
        ReactiveConfig(safety_radius_m=0.0)
    with pytest.raises(ConfigError, match=r"min_sidestep_norm = 2\.0"):
        ReactiveConfig(min_sidestep_norm=2.0)
    with pytest.raises(ValueError, match="ranges_m has 2 beams but angles_rad has 3"):
        check_ranges(np.ones(2), np.zeros(3))


def test_goal_that_becomes_lethal_is_replaced_without_counting_a_failure() -> None:
    occ, free = _room(("right",))
    ex = Explorer(_cfg())
    d = ex.update(_view(occ, free), (2.0, 2.0, 0.0), COV, 0.0)
    assert d.goal_xyt is not None
    r, c = int(d.goal_xyt[1] / RES), int(d.goal_xyt[0] / RES)
    occ[r, c] = True  # a post appears at the goal
    free[r, c] = False
    d2 = ex.update(_view(occ, free), (2.0, 2.0, 0.0), COV, 1.0)
    assert "goal now in an inflated cell" in d2.reason and "plan failed" not in d2.reason
    assert d2.goal_xyt is not None and d2.plan is not None and not ex.is_blacklisted(d.goal_xyt)
