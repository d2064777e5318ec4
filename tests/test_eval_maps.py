"""Map precision / recall / explored area on synthetic grids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.eval.maps import explored_area_m2, resample_truth, score_grid, score_masks
from hoverfly.mapping.grid import GridConfig, OccupancyGrid
from hoverfly.world.occupancy import OccupancyTruth


def _room_truth(res: float = 0.1, n: int = 40, wall: int = 3) -> OccupancyTruth:
    """A square room: walls ``wall`` cells thick around an n x n grid from (0, 0)."""
    occ = np.zeros((n, n), dtype=bool)
    occ[:wall] = occ[-wall:] = True
    occ[:, :wall] = occ[:, -wall:] = True
    return OccupancyTruth(occupied=occ, origin_xy_m=(0.0, 0.0), resolution_m=res, z_m=1.0)


def _perfect_map(truth: OccupancyTruth) -> tuple[np.ndarray, np.ndarray]:
    """What a laser inside the room sees: the inner surface of the walls, the inside free."""
    n = truth.shape[0]
    occ = np.zeros((n, n), dtype=bool)
    occ[2, 2:-2] = occ[-3, 2:-2] = True
    occ[2:-2, 2] = occ[2:-2, -3] = True
    free = np.zeros((n, n), dtype=bool)
    free[3:-3, 3:-3] = True
    return occ, free


def test_perfect_map_scores_one() -> None:
    truth = _room_truth()
    occ, free = _perfect_map(truth)
    s = score_masks(occ, free, truth.origin_xy_m, truth.resolution_m, truth, tolerance_cells=0)
    assert s.precision == 1.0 and s.recall == 1.0 and s.f1 == 1.0
    assert s.n_observable_surface == 4 * 34  # the inner face of the walls only (no corners), not the outer
    assert s.n_surface == s.n_observable_surface  # beyond the array counts as solid
    assert s.explored_area_m2 == pytest.approx((34 * 34 + 4 * 35) * 0.01)


def test_shift_within_tolerance_and_spurious_cells() -> None:
    truth = _room_truth()
    occ, free = _perfect_map(truth)
    shifted = np.roll(occ, 1, axis=1)  # a map one cell off in x
    s0 = score_masks(shifted, free, (0.0, 0.0), 0.1, truth, tolerance_cells=0)
    s1 = score_masks(shifted, free, (0.0, 0.0), 0.1, truth, tolerance_cells=1)
    assert s1.precision == 1.0 and s1.recall == 1.0
    assert s0.precision < 1.0 and s0.recall < 1.0
    spurious = occ.copy()
    spurious[15:19, 15:20] = True  # 20 cells of clutter in the free middle
    s = score_masks(spurious, free, (0.0, 0.0), 0.1, truth)
    assert s.precision == pytest.approx(occ.sum() / (occ.sum() + 20))
    assert s.recall == 1.0


def test_half_explored_room() -> None:
    truth = _room_truth()
    occ, free = _perfect_map(truth)
    occ[:, 20:] = False
    free[:, 20:] = False
    s = score_masks(occ, free, (0.0, 0.0), 0.1, truth)
    assert s.precision == 1.0
    assert s.recall > 0.95  # the unexplored half is not observable (only its first cells are)
    assert 0.4 < s.recall_all_surfaces < 0.6
    empty = score_masks(np.zeros_like(occ), np.zeros_like(free), (0.0, 0.0), 0.1, truth)
    assert math.isnan(empty.precision) and math.isnan(empty.recall) and empty.explored_area_m2 == 0.0


def test_resample_finer_truth_keeps_thin_walls() -> None:
    occ = np.zeros((8, 8), dtype=bool)
    occ[:, 5] = True  # a one-cell (2.5 cm) wall at x in [0.125, 0.15)
    truth = OccupancyTruth(occupied=occ, origin_xy_m=(0.0, 0.0), resolution_m=0.025, z_m=1.0)
    coarse = resample_truth(truth, (0.0, 0.0), 0.05, (4, 4))
    assert coarse[:, 2].all() and coarse.sum() == 4
    shifted = resample_truth(truth, (-0.05, 0.0), 0.05, (4, 5))  # map extends past the truth
    assert shifted[:, 3].all() and shifted.sum() == 4
    coarser_truth = OccupancyTruth(occupied=np.eye(2, dtype=bool), origin_xy_m=(0.0, 0.0), resolution_m=0.2, z_m=1.0)
    fine = resample_truth(coarser_truth, (0.0, 0.0), 0.05, (8, 8))
    assert fine[:4, :4].all() and fine[4:, 4:].all() and fine.sum() == 32
    assert resample_truth(truth, (0.0, 0.0), 0.05, (0, 0)).shape == (0, 0)


def test_score_grid_from_scans() -> None:
    truth = _room_truth(res=0.05, n=80, wall=2)  # a 4 m room, inner faces at 0.1 m and 3.9 m
    g = OccupancyGrid(GridConfig(resolution_m=0.05, chunk_cells=16))
    a = np.linspace(-math.pi, math.pi, 1440, endpoint=False)
    for px, py in ((2.0, 2.0), (1.0, 1.2), (3.0, 2.8)):
        # Ranges to the inner faces of the square walls from (px, py).
        c, s = np.cos(a), np.sin(a)
        with np.errstate(divide="ignore"):
            tx = np.where(c > 0, (3.9 - px) / c, np.where(c < 0, (0.1 - px) / c, np.inf))
            ty = np.where(s > 0, (3.9 - py) / s, np.where(s < 0, (0.1 - py) / s, np.inf))
        r = np.minimum(tx, ty) + 0.01
        for _ in range(2):
            g.insert_ranges([px, py, 0.0], r, a, 30.0)
    s = score_grid(g, truth)
    assert s.precision > 0.97 and s.recall > 0.97
    assert s.explored_area_m2 == pytest.approx(explored_area_m2(g))
    assert 3.8**2 < s.explored_area_m2 < 4.0**2


def test_errors() -> None:
    truth = _room_truth()
    with pytest.raises(ValueError, match="same shape"):
        score_masks(np.zeros((3, 3)), np.zeros((3, 4)), (0.0, 0.0), 0.1, truth)
    with pytest.raises(ValueError, match="tolerance_cells"):
        score_masks(np.zeros((3, 3)), np.zeros((3, 3)), (0.0, 0.0), 0.1, truth, tolerance_cells=-1)
    with pytest.raises(ValueError, match="resolution_m"):
        resample_truth(truth, (0.0, 0.0), 0.0, (3, 3))
