"""Frontiers (paper §5.4): extraction and filtering, candidates, simulated scans, I_UR and I_SU, goals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.planning import _kernels
from hoverfly.planning.costmap import CostmapConfig, GridView, build_costmap
from hoverfly.planning.frontiers import (
    FrontierConfig,
    cast_scans_reference,
    choose_goals,
    extract_frontiers,
    extract_frontiers_reference,
    frontier_mask,
    information_localization,
    information_unexplored,
    max_scan_cells,
    sample_candidates,
    sensor_uncertainty,
    sigma_points,
    simulate_scan,
    visible_counts_reference,
)
from hoverfly.validation import ConfigError

RES = 0.05
COV = np.diag([0.05**2, 0.05**2, 0.02**2])
NO_INFO = 1.0 - math.log(3.0) / math.log(7.0)


def _room_with_opening(gap_cells: int) -> GridView:
    """A 4 x 3 m walled room (inside known free, outside unknown) with ``gap_cells`` unknown cells in its right wall."""
    ny, nx = 80, 100
    occ = np.zeros((ny, nx), dtype=bool)
    free = np.zeros((ny, nx), dtype=bool)
    occ[10, 10:91] = occ[70, 10:91] = True
    occ[10:71, 10] = occ[10:71, 90] = True
    free[11:70, 11:90] = True
    lo = 40 - gap_cells // 2
    occ[lo : lo + gap_cells, 90] = False
    return GridView.from_masks(occ, free, (0.0, 0.0), RES)


def _corridor() -> GridView:
    """A 40 m long, 2 m wide corridor along x, all known."""
    ny, nx = 60, 800
    occ = np.zeros((ny, nx), dtype=bool)
    occ[10, :] = occ[50, :] = True
    free = ~occ
    free[:10] = free[51:] = False
    return GridView.from_masks(occ, free, (0.0, 0.0), RES)


def test_cast_kernel_matches_reference() -> None:
    rng = np.random.default_rng(3)
    occ = rng.random((70, 90)) < 0.02
    unknown = ~occ & (rng.random((70, 90)) < 0.3)
    poses = np.column_stack([rng.uniform(10, 80, 6), rng.uniform(10, 60, 6), rng.uniform(-math.pi, math.pi, 6)])
    angles = np.sort(rng.uniform(-2.3, 2.3, 61))
    got = _kernels.cast_scans(occ, unknown, poses, angles, 30.0)
    ref = cast_scans_reference(occ, unknown, poses, angles, 30.0)
    assert np.allclose(got[0], ref[0], rtol=0.0, atol=1e-9)
    assert np.array_equal(got[1], ref[1])
    assert np.array_equal(got[2], ref[2])
    assert got[1].any() and not got[1].all()


def test_one_opening_gives_one_region() -> None:
    view = _room_with_opening(20)
    regions = extract_frontiers(view, FrontierConfig(min_region_cells=10))
    assert len(regions) == 1
    cells = regions[0].cells_rc
    # The 20-cell gap less its two end cells (next to the wall: closed as wall), plus the diagonal ends.
    assert np.all(cells[:, 1] == 89) and regions[0].size_cells == 20
    assert np.all(view.free[cells[:, 0], cells[:, 1]])
    assert np.all(regions[0].unknown_rc[:, 1] == 90)
    assert regions[0].centroid_xy[0] == pytest.approx(89.5 * RES)


@pytest.mark.parametrize("gap", [1, 2])
def test_small_wall_gaps_are_filtered(gap: int) -> None:
    view = _room_with_opening(gap)
    assert frontier_mask(view).sum() == 0  # closed as wall (wall_gap_cells = 1)
    keep_gaps = FrontierConfig(wall_gap_cells=0, min_region_cells=10)
    assert frontier_mask(view, keep_gaps).sum() == gap + 2
    assert extract_frontiers(view, keep_gaps) == []  # too small a region
    assert len(extract_frontiers(view, FrontierConfig(wall_gap_cells=0, min_region_cells=1))) == 1


def test_small_enclosed_unknown_holes_are_not_frontiers() -> None:
    occ = np.zeros((60, 60), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    free = ~occ
    free[20:25, 30:36] = False  # a 30-cell unknown hole in the middle of free space
    view = GridView.from_masks(occ, free, (0.0, 0.0), RES)
    assert extract_frontiers(view) == []
    regions = extract_frontiers(view, FrontierConfig(min_unknown_cells=0))
    assert len(regions) == 1 and regions[0].size_cells == 7 * 8 - 30


def test_map_border_counts_as_unknown() -> None:
    free = np.ones((30, 30), dtype=bool)
    view = GridView.from_masks(np.zeros((30, 30), dtype=bool), free, (0.0, 0.0), RES)
    regions = extract_frontiers(view)
    assert len(regions) == 1 and regions[0].size_cells == 4 * 29
    assert regions[0].unknown_rc.min() == -1 and regions[0].unknown_rc.max() == 30


def test_candidates_are_free_back_from_the_frontier_and_face_the_unknown() -> None:
    view = _room_with_opening(20)
    cm = build_costmap(view, CostmapConfig(vehicle_radius_m=0.2, margin_m=0.05))
    cfg = FrontierConfig(standoff_min_m=0.5, standoff_max_m=1.2, yaw_spread_rad=0.0)
    region = extract_frontiers(view, cfg)[0]
    cand = sample_candidates(region, view, cm, 30, np.random.default_rng(0), cfg)
    assert cand.shape == (30, 3)
    rc = view.cell_of(cand[:, :2])
    assert np.all(view.free[rc[:, 0], rc[:, 1]]) and np.all(np.isfinite(cm.cost[rc[:, 0], rc[:, 1]]))
    centres = view.centre_of(region.cells_rc)
    d = np.min(np.hypot(cand[:, None, 0] - centres[None, :, 0], cand[:, None, 1] - centres[None, :, 1]), axis=1)
    assert np.all(d >= 0.5 - 1e-9) and np.all(d <= 1.2 + 1e-9)
    assert np.all(cand[:, 0] < 89 * RES)
    assert np.all(np.abs(cand[:, 2]) < math.pi / 2)  # the opening is in the +x wall
    # No room in the band: falls back to nearer cells, then to nothing.
    far = FrontierConfig(standoff_min_m=5.0, standoff_max_m=6.0)
    near = sample_candidates(region, view, cm, 5, np.random.default_rng(0), far)
    assert near.shape == (5, 3) and np.all(near[:, 0] > 89 * RES - 5.0)
    blocked = build_costmap(view, CostmapConfig(vehicle_radius_m=2.0))
    assert sample_candidates(region, view, blocked, 5, np.random.default_rng(0), cfg).shape == (0, 3)


def test_candidates_prefer_goal_clearance() -> None:
    view = _room_with_opening(20)
    cm = build_costmap(view, CostmapConfig(vehicle_radius_m=0.2, margin_m=0.05))
    region = extract_frontiers(view)[0]
    rng = np.random.default_rng(2)
    roomy = sample_candidates(region, view, cm, 40, rng, FrontierConfig(goal_clearance_m=0.6, visibility_samples=0))
    rc = view.cell_of(roomy[:, :2])
    assert roomy.shape[0] == 40 and np.all(cm.distance_m[rc[:, 0], rc[:, 1]] > 0.6)
    tight = sample_candidates(region, view, cm, 40, rng, FrontierConfig(goal_clearance_m=0.0, visibility_samples=0))
    rc = view.cell_of(tight[:, :2])
    assert np.any(cm.distance_m[rc[:, 0], rc[:, 1]] <= 0.6)
    # No cell with that clearance: falls back to every cell outside the inflation.
    far = sample_candidates(region, view, cm, 5, rng, FrontierConfig(goal_clearance_m=50.0))
    assert far.shape == (5, 3)


def test_visible_counts_kernel_matches_reference() -> None:
    rng = np.random.default_rng(3)
    blocked = np.where(rng.random((40, 50)) < 0.08, math.inf, 0.0)
    src = rng.uniform(0.0, 40.0, (25, 2))
    dst = rng.uniform(0.0, 40.0, (30, 2))
    dst[:5] = src[:5] + 0.3  # some short segments
    got = _kernels.visible_counts(blocked, src, dst)
    ref = visible_counts_reference(blocked, src, dst)
    assert np.array_equal(got, ref) and 0 < got.sum() < 25 * 30
    # Across a wall nothing is seen; along an open row everything is.
    wall = np.zeros((20, 20))
    wall[:, 10] = math.inf
    assert _kernels.visible_counts(wall, np.array([[5.5, 5.5]]), np.array([[15.5, 5.5], [8.5, 15.5]]))[0] == 1


def test_free_cells_behind_a_wall_are_no_observable_frontier() -> None:
    # A known room (free inside) whose right wall (2 cells thick) has a free fringe on its far side,
    # then unknown: the fringe is a frontier region that no candidate inside the room can see.
    ny, nx = 80, 110
    occ = np.zeros((ny, nx), dtype=bool)
    free = np.zeros((ny, nx), dtype=bool)
    occ[10, 10:91] = occ[70, 10:91] = True
    occ[10:71, 10] = True
    occ[10:71, 88:90] = True
    free[11:70, 11:88] = True
    free[12:69, 90:92] = True  # the fringe behind the wall
    view = GridView.from_masks(occ, free, (0.0, 0.0), RES)
    cm = build_costmap(view, CostmapConfig(vehicle_radius_m=0.2, margin_m=0.05))
    cfg = FrontierConfig(standoff_min_m=0.3, standoff_max_m=1.5)
    regions = extract_frontiers(view, cfg)
    assert len(regions) == 1 and regions[0].cells_rc[:, 1].min() >= 90
    rng = np.random.default_rng(0)
    assert sample_candidates(regions[0], view, cm, 12, rng, cfg).shape == (0, 3)
    # Without the line-of-sight test the room offers candidates facing the wall.
    blind = FrontierConfig(standoff_min_m=0.3, standoff_max_m=1.5, visibility_samples=0)
    assert sample_candidates(regions[0], view, cm, 12, rng, blind).shape[0] > 0
    # A gap in the wall makes the fringe observable through it.
    occ[38:43, 88:90] = False
    free[38:43, 88:90] = True
    view = GridView.from_masks(occ, free, (0.0, 0.0), RES)
    cm = build_costmap(view, CostmapConfig(vehicle_radius_m=0.05, margin_m=0.0))
    region = extract_frontiers(view, cfg)[0]
    cand = sample_candidates(region, view, cm, 12, rng, cfg)
    assert cand.shape[0] > 0


def test_max_scan_cells_and_i_ur_bounds() -> None:
    cfg = FrontierConfig(max_range_m=3.0, n_beams=91)
    n = max_scan_cells(cfg, RES)
    assert 91 * 3.0 / RES * 0.5 < n < math.pi * (3.0 / RES) ** 2
    # A free pocket in an unknown world: nearly everything the scan covers is unknown.
    occ = np.zeros((200, 200), dtype=bool)
    free = np.zeros((200, 200), dtype=bool)
    free[95:105, 95:105] = True
    view = GridView.from_masks(occ, free, (0.0, 0.0), RES)
    high = information_unexplored(view, (5.0, 5.0, 0.3), cfg)
    assert 0.9 < high <= 1.0
    known = GridView.from_masks(occ, np.ones((200, 200), dtype=bool), (0.0, 0.0), RES)
    assert information_unexplored(known, (5.0, 5.0, 0.3), cfg) == 0.0


def test_i_ur_higher_facing_the_unknown_than_the_wall() -> None:
    view = _room_with_opening(20)
    cfg = FrontierConfig(max_range_m=6.0)
    toward = information_unexplored(view, (4.0, 2.0, 0.0), cfg)
    away = information_unexplored(view, (4.0, 2.0, math.pi), cfg)
    assert toward > away
    scan = simulate_scan(view, (4.0, 2.0, math.pi), cfg)
    assert scan.n_unknown_cells <= max_scan_cells(cfg, RES)
    assert scan.hit.sum() > 0.8 * cfg.n_beams  # the room walls are within range


def test_simulated_scan_ranges_in_a_known_room() -> None:
    view = _room_with_opening(20)
    cfg = FrontierConfig(n_beams=5, fov_rad=math.pi)
    scan = simulate_scan(view, (2.0, 1.0, 0.0), cfg)  # room walls at x 0.55 / 4.5, y 0.55 / 3.5 m (inner faces)
    assert np.allclose(scan.angles_rad, [-math.pi / 2, -math.pi / 4, 0.0, math.pi / 4, math.pi / 2])
    assert scan.hit[[0, 2, 4]].all()
    assert scan.ranges_m[0] == pytest.approx(1.0 - 0.55, abs=1e-9)
    assert scan.ranges_m[2] == pytest.approx(4.5 - 2.0, abs=1e-9)
    assert scan.ranges_m[4] == pytest.approx(3.5 - 1.0, abs=1e-9)


def test_i_su_zero_facing_only_unknown_or_out_of_range_walls() -> None:
    cfg = FrontierConfig(max_range_m=4.0)
    occ = np.zeros((200, 200), dtype=bool)
    free = np.zeros((200, 200), dtype=bool)
    free[90:110, 90:110] = True
    pocket = GridView.from_masks(occ, free, (0.0, 0.0), RES)
    su = sensor_uncertainty(pocket, (5.0, 5.0, 0.0), COV, cfg)
    assert su.i_su == 0.0 and su.n_informative_beams == 0
    assert np.allclose(su.posterior, 1.0 / 7.0)
    big = np.zeros((200, 200), dtype=bool)
    big[0, :] = big[-1, :] = big[:, 0] = big[:, -1] = True  # walls 5 m away, beyond the 4 m range
    hall = GridView.from_masks(big, ~big, (0.0, 0.0), RES)
    assert information_localization(hall, (5.0, 5.0, 0.7), COV, cfg) == 0.0


def test_i_su_high_seeing_a_corner() -> None:
    view = _room_with_opening(20)
    su = sensor_uncertainty(view, (1.5, 1.5, -3 * math.pi / 4), COV)
    assert su.i_su > 0.95
    assert su.posterior[0] > 0.95


def test_i_su_corridor_along_axis_cannot_tell_along_axis_points() -> None:
    view = _corridor()
    along = np.diag([0.5**2, 0.01**2, 0.01**2])
    su = sensor_uncertainty(view, (20.0, 1.5, 0.0), along, FrontierConfig(max_range_m=8.0))
    # Sigma points 1 and 2 of the widest axis (x) are indistinguishable from the centre: I_SU = 1 - log 3 / log 7.
    assert su.sigma_points_xyt[1, 0] == pytest.approx(20.0 + math.sqrt(0.25 + 0.01))
    assert su.posterior[[0, 1, 2]] == pytest.approx([1 / 3] * 3, abs=1e-6)
    assert su.i_su == pytest.approx(NO_INFO, abs=1e-4)
    corner = information_localization(_room_with_opening(20), (1.5, 1.5, -3 * math.pi / 4), along)
    assert corner > su.i_su + 0.4


def test_sigma_points() -> None:
    cfg = FrontierConfig(min_sigma_xy_m=0.0, min_sigma_yaw_rad=0.0, sigma_scale=2.0)
    cov = np.array([[0.04, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.0025]])
    pts = sigma_points((1.0, 2.0, 0.5), cov, cfg)
    assert pts.shape == (7, 3)
    assert np.allclose(pts[0], [1.0, 2.0, 0.5])
    assert np.allclose(pts[1:].mean(axis=0), pts[0])
    spread = (pts[1:] - pts[0]).T @ (pts[1:] - pts[0]) / 2.0
    assert np.allclose(spread, 4.0 * cov)
    with pytest.raises(ValueError, match="not positive semi-definite"):
        sigma_points((0, 0, 0), np.diag([1.0, -1.0, 0.0]), cfg)
    with pytest.raises(ValueError, match=r"finite \(3, 3\) covariance"):
        sigma_points((0, 0, 0), np.eye(2), cfg)
    with pytest.raises(ValueError, match="pose_xyt must be 3 finite numbers"):
        sigma_points((0, 0), cov, cfg)


def test_choose_goals_one_per_region_best_score() -> None:
    view = _room_with_opening(20)
    cm = build_costmap(view, CostmapConfig(vehicle_radius_m=0.2, margin_m=0.05))
    cfg = FrontierConfig(samples_per_region=8)
    goals = choose_goals(view, cm, (2.0, 2.0, 0.0), COV, cfg, np.random.default_rng(1))
    assert len(goals) == 1
    g = goals[0]
    assert g.score == pytest.approx(g.i_ur + g.i_su)
    assert 0.0 < g.i_ur <= 1.0 and 0.0 <= g.i_su <= 1.0
    rc = view.cell_of(g.pose_xyt[:2])
    assert view.free[rc[0], rc[1]] and np.isfinite(cm.cost[rc[0], rc[1]])
    assert g.region_size_cells == 20 and g.distance_m == pytest.approx(np.hypot(*(g.pose_xyt[:2] - [2.0, 2.0])))
    # The winner scores at least as well as every candidate the same rng would have drawn.
    region = extract_frontiers(view, cfg)[0]
    cand = sample_candidates(region, view, cm, 8, np.random.default_rng(1), cfg)
    scores = [information_unexplored(view, c, cfg) + information_localization(view, c, COV, cfg) for c in cand]
    assert g.score == pytest.approx(max(scores))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"min_region_cells": 0}, "min_region_cells = 0: must be an integer in"),
        ({"wall_gap_cells": -1}, "wall_gap_cells = -1: must be an integer in"),
        ({"min_unknown_cells": True}, "min_unknown_cells = True"),
        ({"samples_per_region": 1.5}, "samples_per_region = 1.5"),
        ({"standoff_max_m": 0.2}, "standoff_max_m = 0.2: must be > 0.3"),
        ({"fov_rad": 7.0}, "fov_rad = 7.0: must be <="),
        ({"max_range_m": 0.0}, "max_range_m = 0.0: must be > 0"),
        ({"n_beams": 1}, "n_beams = 1"),
        ({"range_sigma_m": -1.0}, "range_sigma_m = -1.0"),
        ({"sigma_scale": math.nan}, "sigma_scale: expected a finite number"),
        ({"weight_su": -0.5}, "weight_su = -0.5"),
        ({"visibility_samples": -1}, "visibility_samples = -1: must be an integer in"),
        ({"goal_clearance_m": -0.1}, "goal_clearance_m = -0.1: must be >= 0"),
    ],
)
def test_config_errors(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        FrontierConfig(**kwargs)  # type: ignore[arg-type]


def test_simulate_scan_rejects_bad_pose() -> None:
    with pytest.raises(ValueError, match="simulate_scan: pose_xyt must be 3 finite numbers"):
        simulate_scan(_corridor(), (1.0, math.inf, 0.0))


def _random_map(rng: np.random.Generator, shape: tuple[int, int]) -> GridView:
    """Blobs of free space in unknown space, with scattered occupied cells (many regions, holes, edges)."""
    from scipy import ndimage

    seeds = rng.random(shape) < 0.02
    free = ndimage.binary_dilation(seeds, iterations=int(rng.integers(2, 6)))
    occ = free & (rng.random(shape) < 0.05)
    free &= ~occ
    return GridView.from_masks(occ, free, (0.0, 0.0), RES)


@pytest.mark.parametrize("seed", range(6))
def test_frontier_extraction_matches_the_region_by_region_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    view = _random_map(rng, (int(rng.integers(20, 90)), int(rng.integers(20, 90))))
    for cfg in (FrontierConfig(), FrontierConfig(min_region_cells=1, wall_gap_cells=0, min_unknown_cells=0)):
        fast, ref = extract_frontiers(view, cfg), extract_frontiers_reference(view, cfg)
        assert len(fast) == len(ref)
        for a, b in zip(fast, ref, strict=True):
            assert a.region_id == b.region_id
            np.testing.assert_array_equal(a.cells_rc, b.cells_rc)
            np.testing.assert_array_equal(a.unknown_rc, b.unknown_rc)
            np.testing.assert_allclose(a.centroid_xy, b.centroid_xy)
    assert len(extract_frontiers(view, FrontierConfig(min_region_cells=1))) > 0


@pytest.mark.parametrize("k", [0, 1, 2, 4])
def test_square_dilation_kernel_matches_scipy(k: int) -> None:
    from scipy import ndimage

    rng = np.random.default_rng(k)
    for shape in ((1, 1), (5, 3), (30, 41)):
        mask = rng.random(shape) < 0.05
        ref = ndimage.binary_dilation(mask, structure=np.ones((2 * k + 1, 2 * k + 1), dtype=bool)) if k else mask
        assert np.array_equal(_kernels.dilate_square(mask, k), ref)
