"""Correlative search (hoverfly.scan_matching.search): exhaustive vs numpy reference vs branch and bound."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hoverfly.scan_matching.config import MatchConfig
from hoverfly.scan_matching.likelihood import QMAX, build_likelihood_table
from hoverfly.scan_matching.points import scan_points, thin_points
from hoverfly.scan_matching.search import (
    SearchWindow,
    candidate_key,
    point_cells,
    point_cells_reference,
    refine_pose,
    refine_pose_reference,
    refine_subgrid,
    score_offsets,
    score_offsets_reference,
    search_exhaustive,
    search_exhaustive_reference,
    search_multires,
)
from hoverfly.sim.config import LaserConfig, VehicleConfig
from hoverfly.sim.sensors import Laser
from hoverfly.sim.vehicle import VehicleState
from hoverfly.transform import se2_compose
from hoverfly.world.builtin import builtin_world
from hoverfly.world.raycast import RaycastIndex

CFG = MatchConfig()


def sim_pair(world_name: str, seed: int, max_off_m: float = 0.15, max_off_deg: float = 3.0) -> tuple:
    """Reference points, thinned query points and the true offset of a random simulated UTM-30LX pair."""
    world = builtin_world(world_name)
    laser = Laser(LaserConfig(), RaycastIndex.build(world), np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    s = world.start_xyz_yaw
    assert s is not None
    base = np.array([s[0] + rng.uniform(-0.5, 0.5), s[1] + rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi)])
    off = np.array(
        [rng.uniform(-max_off_m, max_off_m), rng.uniform(-max_off_m, max_off_m), math.radians(rng.uniform(-1, 1))]
    )
    off[2] *= max_off_deg
    scans = [
        laser.scan(VehicleState.hovering(VehicleConfig(), np.array([p[0], p[1], 1.0]), float(p[2])))
        for p in (base, se2_compose(base, off))
    ]
    return scan_points(scans[0]), thin_points(scan_points(scans[1]), CFG.point_min_spacing_m), off


def test_exhaustive_kernel_matches_the_numpy_reference() -> None:
    ref, q, _ = sim_pair("room", 0)
    for cells_per_step in (1, 2):
        cfg = dataclasses.replace(CFG, step_xy_m=CFG.table_resolution_m * cells_per_step)
        table = build_likelihood_table(ref, cfg)
        # Far-away points exercise the partly-inside path; the window is small enough for the reference.
        qq = np.vstack([q[::3], [[40.0, 0.0], [0.0, -3.95], [3.9, 2.9]]])
        win = SearchWindow(np.array([0.02, -0.01, 0.01]), 3, 4, cfg.step_xy_m, cfg.step_theta_rad)
        best = search_exhaustive(table, qq, win)
        ref_best, scores = search_exhaustive_reference(table, qq, win)
        assert best.offset_steps == ref_best.offset_steps and best.score == ref_best.score
        ht, hx = win.half_steps_theta, win.half_steps_xy
        grid = score_offsets(table, qq, win, np.arange(-ht, ht + 1), np.arange(-hx, hx + 1), np.arange(-hx, hx + 1))
        np.testing.assert_array_equal(grid, scores)
        np.testing.assert_array_equal(
            grid,
            score_offsets_reference(
                table, qq, win, np.arange(-ht, ht + 1), np.arange(-hx, hx + 1), np.arange(-hx, hx + 1)
            ),
        )


def test_point_cells_kernel_matches_the_numpy_reference() -> None:
    ref, q, _ = sim_pair("lab", 1)
    table = build_likelihood_table(ref, CFG)
    theta = np.linspace(-0.3, 0.3, 17)
    for shift in (0, 40):
        a = point_cells(table, q, theta, [0.1, -0.2], shift)
        b = point_cells_reference(table, q, theta, [0.1, -0.2], shift)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize(("world_name", "seed"), [("room", 2), ("room", 3), ("lab", 4), ("lab", 5), ("hallways", 6)])
def test_multires_returns_the_exhaustive_best_on_simulated_scans(world_name: str, seed: int) -> None:
    ref, q, _ = sim_pair(world_name, seed)
    table = build_likelihood_table(ref, CFG)
    rng = np.random.default_rng(seed)
    centre = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-0.02, 0.02)])
    win = SearchWindow.from_config(centre, dataclasses.replace(CFG, window_xy_m=0.2, window_theta_rad=0.07))
    a = search_exhaustive(table, q, win)
    b = search_multires(table, q, win)
    assert (a.offset_steps, a.score) == (b.offset_steps, b.score)
    np.testing.assert_array_equal(a.pose_xyt, b.pose_xyt)
    assert b.coarse_nodes + b.leaves < win.n_candidates / 20


@pytest.mark.parametrize("seed", [7, 8, 9])
def test_multires_returns_the_exhaustive_best_on_random_points(seed: int) -> None:
    # Unstructured references and queries, 2 cells per step, many points outside the table: exactness only.
    rng = np.random.default_rng(seed)
    cfg = dataclasses.replace(CFG, table_resolution_m=0.01, step_xy_m=0.02, step_theta_rad=0.01)
    ref = np.cumsum(rng.normal(0.0, 0.05, (400, 2)), axis=0)
    q = np.vstack([ref[::4] + rng.normal(0.0, 0.02, (100, 2)), rng.uniform(-20.0, 20.0, (30, 2))])
    table = build_likelihood_table(ref, cfg)
    win = SearchWindow(np.array([0.1, -0.1, 0.05]), 20, 10, cfg.step_xy_m, cfg.step_theta_rad)
    a = search_exhaustive(table, q, win)
    b = search_multires(table, q, win)
    assert (a.offset_steps, a.score) == (b.offset_steps, b.score)


def test_ties_go_to_the_candidate_nearest_the_centre_in_both_searches() -> None:
    # A long straight wall seen along its length: every shift along it scores the same.
    wall = np.column_stack([np.linspace(-5.0, 5.0, 2001), np.ones(2001)])
    q = np.column_stack([np.linspace(-1.0, 1.0, 201), np.ones(201)])
    table = build_likelihood_table(wall, CFG)
    win = SearchWindow(np.zeros(3), 20, 5, CFG.step_xy_m, CFG.step_theta_rad)
    _, scores = search_exhaustive_reference(table, q, win)
    assert np.sum(scores == scores.max()) > 10  # many exact ties
    for search in (search_exhaustive, search_multires):
        assert search(table, q, win).offset_steps == (0, 0, 0)
    assert candidate_key((0, 3, 0), win) < candidate_key((1, 0, 0), win)
    assert candidate_key((0, 1, 1), win) < candidate_key((0, 2, 0), win)
    assert candidate_key((-1, 0, 0), win) < candidate_key((1, 0, 0), win)


def test_min_score_prunes_a_search_that_cannot_succeed() -> None:
    ref, q, _ = sim_pair("room", 10)
    table = build_likelihood_table(ref, CFG)
    win = SearchWindow.from_config(np.zeros(3), CFG)
    best = search_multires(table, q, win)
    assert search_multires(table, q, win, best.score).offset_steps == best.offset_steps
    assert search_multires(table, q, win, best.score + 1).score == -1
    none = search_multires(table, q, win, int(0.95 * QMAX * len(q)))
    assert none.score == -1 and none.coarse_nodes + none.leaves < best.coarse_nodes + best.leaves


def test_refinement_matches_its_reference_and_removes_the_grid_error() -> None:
    ref, q, off = sim_pair("lab", 11)
    table = build_likelihood_table(ref, CFG)
    best = search_multires(table, q, SearchWindow.from_config(np.zeros(3), CFG))
    fine, n_in = refine_pose(table, q, best.pose_xyt)
    fine_ref, n_in_ref = refine_pose_reference(table, q, best.pose_xyt)
    np.testing.assert_allclose(fine, fine_ref, atol=1e-9)
    assert n_in == n_in_ref > 0.8 * len(q)
    assert np.hypot(*(fine - off)[:2]) < 0.01 and abs(fine[2] - off[2]) < math.radians(0.1)


def test_subgrid_fit_finds_the_peak_of_a_quadratic() -> None:
    g = np.array(np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], indexing="ij"))
    peak = np.array([0.3, -0.2, 0.45])
    d = g - peak[:, None, None, None]
    f = -(2.0 * d[0] ** 2 + d[1] ** 2 + 3.0 * d[2] ** 2 + 0.5 * d[0] * d[1])
    np.testing.assert_allclose(refine_subgrid(f), peak, atol=1e-9)
    flat = np.zeros((3, 3, 3))
    np.testing.assert_array_equal(refine_subgrid(flat), np.zeros(3))


def test_bad_search_inputs_say_what_is_wrong() -> None:
    table = build_likelihood_table(np.column_stack([np.linspace(0, 1, 50), np.zeros(50)]), CFG)
    win = SearchWindow.from_config(np.zeros(3), CFG)
    with pytest.raises(ValueError, match="center_xyt must be 3 finite numbers"):
        SearchWindow(np.array([0.0, np.nan, 0.0]), 1, 1, 0.01, 0.01)
    with pytest.raises(ValueError, match="half_steps_xy = -1"):
        SearchWindow(np.zeros(3), -1, 1, 0.01, 0.01)
    with pytest.raises(ValueError, match="step_theta_rad = 0"):
        SearchWindow(np.zeros(3), 1, 1, 0.01, 0)
    with pytest.raises(ValueError, match="whole multiple of the table resolution"):
        search_exhaustive(table, np.zeros((3, 2)), SearchWindow(np.zeros(3), 1, 1, 0.01, 0.01))
    with pytest.raises(ValueError, match="max-tables were built for 1 cells per step"):
        search_multires(table, np.zeros((3, 2)), SearchWindow(np.zeros(3), 1, 1, 2 * CFG.step_xy_m, 0.01))
    with pytest.raises(ValueError, match="no max-tables"):
        search_multires(build_likelihood_table(np.zeros((3, 2)), CFG, coarse_levels=0), np.zeros((3, 2)), win)
    with pytest.raises(ValueError, match="no points to match"):
        search_exhaustive(table, np.zeros((0, 2)), win)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 2\)"):
        search_multires(table, np.zeros((3,)), win)
    with pytest.raises(ValueError, match="points contain NaN or inf"):
        search_multires(table, np.array([[np.inf, 0.0]]), win)
    with pytest.raises(ValueError, match="min_score = -1"):
        search_multires(table, np.zeros((3, 2)), win, -1)
    with pytest.raises(ValueError, match=r"expected finite scores of shape \(3, 3, 3\)"):
        refine_subgrid(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="pose_xyt must be 3 finite numbers"):
        refine_pose(table, np.zeros((3, 2)), [0.0, 0.0])
