"""Exploration that does not give up on reachable space (issue 23): squeezing through a door that phantom
cells narrowed, lifting blacklisted goals once before the end, goals in clutter, a blocked goal, a turn
in place at the end of a path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.control.reference import PathReference, PathReferenceConfig
from hoverfly.planning.costmap import CostmapConfig, GridView
from hoverfly.planning.exploration import Explorer, ExplorerConfig, NoGoal
from hoverfly.planning.frontiers import FrontierConfig
from hoverfly.validation import ConfigError

RES = 0.05
COSTMAP = CostmapConfig(vehicle_radius_m=0.3, margin_m=0.1)
FRONTIER = FrontierConfig(samples_per_region=6, max_range_m=4.0, n_beams=61)
COV = np.diag([0.05**2, 0.05**2, 0.02**2])


def _cfg(**kwargs: object) -> ExplorerConfig:
    base: dict[str, object] = {"costmap": COSTMAP, "frontier": FRONTIER, "replan_period_s": 0.0}
    base.update(kwargs)
    return ExplorerConfig(**base)  # type: ignore[arg-type]


def _two_rooms(door_cells: int) -> GridView:
    """Two 3 x 3 m rooms side by side (x 0.5-3.5 and 3.55-6.5 m), a door of ``door_cells`` cells between
    them at y 2 m; the right room's far half is unknown (its frontier)."""
    ny, nx = 80, 140
    occ = np.zeros((ny, nx), dtype=bool)
    free = np.zeros((ny, nx), dtype=bool)
    occ[10, 10:131] = occ[70, 10:131] = True
    occ[10:71, 10] = occ[10:71, 130] = True
    occ[10:71, 70] = True
    lo = 40 - door_cells // 2
    occ[lo : lo + door_cells, 70] = False
    free[11:70, 11:70] = True
    free[11:70, 71:100] = True  # the right room's first half seen through the door
    free[lo : lo + door_cells, 70] = True
    return GridView.from_masks(occ, free, (0.0, 0.0), RES)


def test_a_door_narrowed_below_the_clearance_is_squeezed_through_and_a_closed_one_is_not() -> None:
    # 11 cells: 0.55 m between the jambs' cell centres, below the 0.6 m the 0.3 m lethal radius needs.
    view = _two_rooms(11)
    d = Explorer(_cfg(done_confirmations=1)).update(view, (2.0, 2.0, 0.0), COV, 0.0)
    assert d.done and "1 unreachable" in d.reason  # without the squeeze: the end, with a frontier left
    ex = Explorer(_cfg(done_confirmations=1, squeeze_radius_m=0.25))
    d = ex.update(view, (2.0, 2.0, 0.0), COV, 0.0)
    assert not d.done and d.goal_xyt is not None and d.goal_xyt[0] > 3.6 and d.plan is not None
    assert "squeezing" in d.reason and ex.goal is not None and ex.goal.squeeze
    # The path crosses the door where it is widest (its middle row), on the squeeze cost map.
    at_door = d.plan.waypoints_xy[np.argmin(np.abs(d.plan.waypoints_xy[:, 0] - 3.525))]
    assert at_door[1] == pytest.approx(2.025, abs=0.06)
    assert d.costmap is not None and d.costmap.cfg.vehicle_radius_m == 0.25
    # The kept plan is checked on the squeeze cost map too: kept, not failed.
    d2 = ex.update(view, (2.2, 2.0, 0.0), COV, 1.0)
    assert "plan kept" in d2.reason and d2.plan is d.plan
    # Closed for good (no gap at all): no squeeze either.
    d = Explorer(_cfg(done_confirmations=1, squeeze_radius_m=0.25)).update(_two_rooms(0), (2.0, 2.0, 0.0), COV, 0.0)
    assert d.done and d.no_goal is NoGoal.NO_FRONTIER


def test_a_blocked_goal_is_blacklisted_after_its_failures() -> None:
    view = _two_rooms(20)
    ex = Explorer(_cfg(max_plan_failures=2))
    d = ex.update(view, (2.0, 2.0, 0.0), COV, 0.0)
    assert d.goal_xyt is not None
    goal = d.goal_xyt.copy()
    assert ex.report_blocked() == "blocked (1/2)" and ex.goal is not None and ex.goal.plan is None
    assert ex.report_blocked() == "blocked (2/2): goal blacklisted" and ex.goal is None
    assert ex.is_blacklisted(goal)


def test_blacklisted_goals_are_lifted_once_before_the_end() -> None:
    view = _two_rooms(20)
    for forgive in (False, True):
        ex = Explorer(_cfg(done_confirmations=1, forgive_blacklist=forgive, blacklist_radius_m=3.0))
        d = ex.update(view, (2.0, 2.0, 0.0), COV, 0.0)
        assert d.goal_xyt is not None
        ex._blacklist(d.goal_xyt)  # e.g. reached, with its frontier still there
        ex.goal = None
        d = ex.update(view, (2.0, 2.0, 0.0), COV, 1.0)
        if not forgive:
            assert d.done and "1 blacklisted" in d.reason
            continue
        assert not d.done and d.goal_xyt is not None and "lifted 1 blacklist discs once" in d.reason
        # Blacklisted again where it was lifted: it stays, and the end comes.
        ex._blacklist(d.goal_xyt)
        ex.goal = None
        d = ex.update(view, (2.0, 2.0, 0.0), COV, 2.0)
        assert d.done and ex.forgiven == 1


def test_a_frontier_in_clutter_takes_a_goal_in_the_margin_band() -> None:
    # A 0.75 m aisle (cells 0.30-0.40 m from both sides: nothing clears the 0.4 m inflation) to unknown space.
    ny, nx = 60, 120
    occ = np.zeros((ny, nx), dtype=bool)
    free = np.zeros((ny, nx), dtype=bool)
    occ[10, 10:111] = occ[50, 10:111] = True
    occ[10:51, 10] = True
    free[11:50, 11:60] = True
    occ[11:27, 60:111] = True  # clutter on both sides of the aisle, rows 27..41 free (0.75 m)
    occ[42:50, 60:111] = True
    free[27:42, 60:90] = True  # the aisle seen to x = 4.5 m, unknown beyond
    view = GridView.from_masks(occ, free, (0.0, 0.0), RES)
    frontier = FrontierConfig(samples_per_region=6, max_range_m=4.0, n_beams=61, standoff_max_m=1.0)
    base = {"done_confirmations": 1}
    d = Explorer(_cfg(**base, frontier=frontier)).update(view, (1.5, 1.5, 0.0), COV, 0.0)
    assert d.done and "without a free, observable candidate" in d.reason
    fallback = FrontierConfig(samples_per_region=6, max_range_m=4.0, n_beams=61, standoff_max_m=1.0)
    fallback = FrontierConfig(**{**fallback.__dict__, "goal_min_clearance_m": 0.32})
    ex = Explorer(_cfg(**base, frontier=fallback))
    d = ex.update(view, (1.5, 1.5, 0.0), COV, 0.0)
    assert not d.done and d.goal_xyt is not None and d.goal_xyt[0] > 3.5 and d.plan is not None
    # The goal keeps its own clearance: not dropped as "in an inflated cell" on the next update.
    d = ex.update(view, (1.6, 1.5, 0.0), COV, 1.0)
    assert "inflated" not in d.reason and d.goal_xyt is not None


def test_squeeze_radius_must_not_exceed_the_vehicle_radius() -> None:
    with pytest.raises(ConfigError, match=r"squeeze_radius_m = 0.5: must be"):
        _cfg(squeeze_radius_m=0.5)


def test_a_spin_at_the_end_of_the_path_turns_the_heading_once_round() -> None:
    ref = PathReference(
        np.array([[1.0, 2.0, 1.0]]), PathReferenceConfig(yaw_rate_max_radps=1.0), 0.3, 0.0, None, 2 * math.pi
    )
    yaws = []
    for k in range(800):
        sp = ref.update(0.01 * k, np.array([1.0, 2.0, 1.0]))
        yaws.append(sp.yaw_rad)
        if ref.done:
            break
    assert ref.done and 6.2 < 0.01 * len(yaws) < 6.4
    assert float(np.sum(np.abs(np.diff(np.unwrap(yaws))))) == pytest.approx(2 * math.pi, abs=0.02)
    np.testing.assert_allclose(sp.position_m, [1.0, 2.0, 1.0])
