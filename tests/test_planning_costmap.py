"""Cost map: inflation, obstacle-distance cost, unknown-space modes, GridView from an OccupancyGrid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.mapping.grid import GridConfig, OccupancyGrid
from hoverfly.planning.costmap import (
    CostmapConfig,
    GridView,
    as_view,
    build_costmap,
    cell_costs_reference,
    obstacle_distance_m,
    obstacle_distance_reference,
)
from hoverfly.validation import ConfigError


def _room(n: int = 60) -> GridView:
    """A walled n x n room, all known, origin (-1, -1) m, 0.05 m cells."""
    occ = np.zeros((n, n), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return GridView.from_masks(occ, ~occ, (-1.0, -1.0), 0.05)


def test_lethal_inside_inflation_and_cost_decays_outside() -> None:
    view = _room()
    cfg = CostmapConfig(
        vehicle_radius_m=0.3, margin_m=0.1, cost_decay_m=0.5, obstacle_cost_weight=2.0, margin_lethal=True
    )
    cm = build_costmap(view, cfg)
    d = cm.distance_m
    assert np.all(cm.lethal == (d <= 0.4 + 1e-9))
    assert np.array_equal(cm.inflated, cm.lethal)
    ok = ~cm.lethal
    expected = 2.0 * np.exp(-(d[ok] - 0.4) / 0.5)
    assert np.allclose(cm.cost[ok], expected)
    # Along a row from the wall to the centre the cost never rises.
    row = cm.cost[30, :30]
    fin = row[np.isfinite(row)]
    assert fin.size > 5 and np.all(np.diff(fin) <= 1e-12)
    assert cm.distance_m[30, 30] == pytest.approx(29 * 0.05)


def test_soft_margin_band_is_costly_and_rises_towards_the_lethal_core() -> None:
    view = _room()
    cfg = CostmapConfig(vehicle_radius_m=0.3, margin_m=0.1, cost_decay_m=0.5, obstacle_cost_weight=2.0)
    cm = build_costmap(view, cfg)
    d = cm.distance_m
    assert not cfg.margin_lethal and cfg.lethal_m == 0.3 and cfg.inflation_m == pytest.approx(0.4)
    assert np.all(cm.lethal == (d <= 0.3 + 1e-9))
    band = (d > 0.3 + 1e-9) & (d <= 0.4 + 1e-9)
    assert band.any() and np.all(np.isfinite(cm.cost[band]))
    assert np.array_equal(cm.inflated, cm.lethal | band)
    expected = 2.0 * np.exp(-(d[band] - 0.4) / 0.5) + cfg.margin_cost * (1.0 + (0.4 - d[band]) / 0.1)
    assert np.allclose(cm.cost[band], expected)
    assert np.all(cm.cost[band] >= cfg.margin_cost)
    outside = np.isfinite(cm.cost) & ~band
    assert np.allclose(cm.cost[outside], 2.0 * np.exp(-(d[outside] - 0.4) / 0.5))
    # Along a row from the wall to the centre the cost never rises, band included.
    row = cm.cost[30, :30]
    fin = row[np.isfinite(row)]
    assert np.all(np.diff(fin) <= 1e-12) and fin[0] > cfg.margin_cost


def test_soft_margin_keeps_a_narrowed_door_open() -> None:
    # A wall across a 4 x 3 m room with a door whose map shows 0.75 m between the jambs' cell centres
    # (a 0.9 m door with phantom cells): the 0.4 m inflation closes it, the 0.3 m lethal core does not.
    occ = np.zeros((60, 80), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 40] = True
    occ[25:40, 40] = False  # cells 25..39 open: jamb centres at rows 24 and 40, 0.8 m apart
    occ[39, 40] = True  # a phantom cell: 0.75 m
    view = GridView.from_masks(occ, ~occ, (0.0, 0.0), 0.05)
    hard = build_costmap(view, CostmapConfig(vehicle_radius_m=0.3, margin_m=0.1, margin_lethal=True))
    soft = build_costmap(view, CostmapConfig(vehicle_radius_m=0.3, margin_m=0.1))
    door = (slice(25, 39), 40)
    assert np.all(hard.lethal[door])
    assert not np.all(soft.lethal[door]) and np.all(soft.inflated[door])


@pytest.mark.parametrize("mode", ["free", "obstacle", "costly"])
def test_unknown_modes(mode: str) -> None:
    occ = np.zeros((40, 40), dtype=bool)
    free = np.ones((40, 40), dtype=bool)
    free[:, 30:] = False  # right quarter unknown
    view = GridView.from_masks(occ, free, (0.0, 0.0), 0.05)
    cm = build_costmap(view, CostmapConfig(unknown=mode, unknown_cost=7.0))  # type: ignore[arg-type]
    if mode == "free":
        assert np.all(cm.cost == 0.0)
    elif mode == "obstacle":
        assert np.all(cm.lethal[:, 30:])
        assert np.all(cm.inflated[:, 21:30])  # within 0.5 m of the unknown cells: inflated
        assert np.all(cm.lethal[:, 23:30]) and not np.any(cm.lethal[:, :23])  # lethal within 0.35 m
        assert np.all(np.isfinite(cm.cost[:, :20]))
    else:
        assert np.all(cm.cost[:, 30:] == 7.0)
        assert np.all(cm.cost[:, :30] == 0.0)
    assert np.array_equal(cm.unknown, view.unknown)


def test_world_cell_round_trip_and_cost_at() -> None:
    cm = build_costmap(_room())
    rng = np.random.default_rng(0)
    rc = rng.integers(0, 60, (50, 2))
    assert np.array_equal(cm.world_to_cell(cm.cell_to_world(rc)), rc)
    assert np.all(cm.in_bounds(rc))
    assert not bool(cm.in_bounds(np.array([-1, 3])))
    xy = cm.cell_to_world(rc)
    assert np.array_equal(cm.cost_at(xy), cm.cost[rc[:, 0], rc[:, 1]])
    assert cm.cost_at(np.array([[100.0, 100.0]]))[0] == math.inf


def test_view_from_occupancy_grid() -> None:
    grid = OccupancyGrid(GridConfig(), origin_xy_m=(0.0, 0.0))
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    for _ in range(5):
        grid.insert_ranges((1.0, 2.0, 0.0), np.full(720, 1.5), angles, 30.0)
    view = as_view(grid)
    assert view.shape == grid.shape
    assert view.origin_xy_m == grid.origin_xy_m
    assert np.array_equal(view.occupied, grid.occupied_mask())
    assert np.array_equal(view.free, grid.free_mask())
    assert np.array_equal(view.unknown, grid.unknown_mask())
    rc = view.cell_of(np.array([1.0, 2.0]))
    assert bool(view.free[rc[0], rc[1]])
    assert as_view(view) is view
    cm = build_costmap(view)
    assert not cm.lethal[rc[0], rc[1]]  # 1.5 m from the ring of returns


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"vehicle_radius_m": 0.0}, "vehicle_radius_m = 0.0: must be > 0"),
        ({"margin_m": -0.1}, "margin_m = -0.1: must be >= 0"),
        ({"cost_decay_m": math.nan}, "cost_decay_m: expected a finite number"),
        ({"obstacle_cost_weight": -1.0}, "obstacle_cost_weight = -1.0"),
        ({"unknown": "maybe"}, "unknown = 'maybe': must be one of free, obstacle, costly"),
        ({"unknown_cost": "x"}, "unknown_cost: expected a finite number"),
        ({"margin_lethal": 1}, "margin_lethal = 1: must be true or false"),
        ({"margin_cost": -1.0}, "margin_cost = -1.0: must be >= 0"),
    ],
)
def test_config_errors(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        CostmapConfig(**kwargs)  # type: ignore[arg-type]


def test_view_errors() -> None:
    occ = np.zeros((4, 5), dtype=bool)
    free = np.ones((4, 5), dtype=bool)
    lo = np.zeros((4, 5), dtype=np.float32)
    with pytest.raises(ValueError, match="free has shape"):
        GridView(lo, occ, free[:3], ~free[:3], (0.0, 0.0), 0.05)
    with pytest.raises(ValueError, match="partition"):
        GridView(lo, ~occ, free, np.zeros((4, 5), dtype=bool), (0.0, 0.0), 0.05)
    with pytest.raises(ValueError, match=r"resolution_m = 0\.0"):
        GridView(lo, occ, free, ~free, (0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="origin_xy_m must be 2 finite numbers"):
        GridView(lo, occ, free, ~free, (0.0, math.inf), 0.05)
    with pytest.raises(ValueError, match="must be 2-D"):
        GridView(lo[0], occ[0], free[0], ~free[0], (0.0, 0.0), 0.05)


def _random_obstacles(rng: np.random.Generator, shape: tuple[int, int], p: float) -> np.ndarray:
    return rng.random(shape) < p


@pytest.mark.parametrize("shape, p", [((1, 1), 0.5), ((7, 1), 0.3), ((1, 9), 0.3), ((40, 55), 0.02), ((61, 37), 0.2)])
def test_obstacle_distance_kernel_matches_scipy(shape: tuple[int, int], p: float) -> None:
    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    for _ in range(5):
        obstacle = _random_obstacles(rng, shape, p)
        fast = obstacle_distance_m(obstacle, 0.05)
        ref = obstacle_distance_reference(obstacle, 0.05)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-12)
    assert np.all(np.isinf(obstacle_distance_m(np.zeros((4, 5), dtype=bool), 0.1)))
    with pytest.raises(ValueError, match="2-D"):
        obstacle_distance_m(np.zeros(4, dtype=bool), 0.1)
    with pytest.raises(ValueError, match="resolution_m"):
        obstacle_distance_m(np.zeros((4, 4), dtype=bool), 0.0)


@pytest.mark.parametrize("unknown", ["free", "obstacle", "costly"])
@pytest.mark.parametrize("margin_lethal", [False, True])
def test_cell_cost_kernel_matches_the_numpy_definition(unknown: str, margin_lethal: bool) -> None:
    rng = np.random.default_rng(3)
    occ = rng.random((50, 60)) < 0.005
    unk = np.zeros((50, 60), dtype=bool)
    unk[:, 45:] = True  # a block of unknown space (scattered unknown cells would make "obstacle" all lethal)
    occ &= ~unk
    view = GridView(
        np.where(occ, 2.0, np.where(unk, 0.0, -2.0)).astype(np.float32), occ, ~occ & ~unk, unk, (0.0, 0.0), 0.05
    )
    cfg = CostmapConfig(unknown=unknown, margin_lethal=margin_lethal)  # type: ignore[arg-type]
    cm = build_costmap(view, cfg)
    ref = cell_costs_reference(cm.distance_m, view.unknown, cfg)
    assert np.array_equal(np.isinf(cm.cost), np.isinf(ref))
    finite = np.isfinite(ref)
    np.testing.assert_allclose(cm.cost[finite], ref[finite], rtol=1e-12, atol=0)
    assert np.isinf(cm.cost).any() and finite.any()
