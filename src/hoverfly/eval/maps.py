"""Map quality against a simulated world's true occupancy: precision, recall, explored area.

The truth is a :class:`hoverfly.world.occupancy.OccupancyTruth` slice at the flight
height.  It is resampled onto the estimated map's cells (:func:`resample_truth`): a map
cell is truly occupied when the centre of an occupied truth cell falls inside it, or
when its own centre falls inside an occupied truth cell (so neither a finer nor a
coarser truth loses thin walls).

Scores, with a tolerance of ``tolerance_cells`` cells (Chebyshev distance, default 1:
a wall drawn one cell off still counts, as in the usual map-matching scores):

* **precision**: of the cells the map calls occupied, the fraction with a truly occupied
  cell within the tolerance.
* **recall**: a laser sees only the surfaces of obstacles and only where it has been,
  so recall is over the *observable surface*: truly occupied cells with a truly free
  4-neighbour (the surface), that lie within ``tolerance_cells + 1`` cells of a cell the
  map calls free (explored).  Recall is the fraction of those with a map-occupied cell
  within the tolerance.  ``recall_all_surfaces`` is the same over every surface cell in
  the map's extent (it also punishes what was never explored).
* **explored area**: (free + occupied cells) x resolution², m².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from hoverfly.mapping.grid import OccupancyGrid
from hoverfly.world.occupancy import OccupancyTruth

BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class MapScore:
    """Precision and recall of occupied cells (fractions in [0, 1]; NaN when undefined) and explored area."""

    precision: float
    recall: float
    recall_all_surfaces: float
    n_map_occupied: int
    n_observable_surface: int
    n_surface: int
    explored_area_m2: float
    tolerance_cells: int

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2.0 * p * r / (p + r) if p + r > 0 else math.nan


def resample_truth(
    truth: OccupancyTruth, origin_xy_m: tuple[float, float], resolution_m: float, shape: tuple[int, int]
) -> BoolArray:
    """True occupancy (ny, nx) on the cells of a grid with lower-left corner ``origin_xy_m`` (m), row ~ y."""
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resample_truth: resolution_m = {resolution_m}: must be a finite number > 0")
    ny, nx = shape
    out = np.zeros((ny, nx), dtype=np.bool_)
    if ny == 0 or nx == 0:
        return out
    x0, y0 = origin_xy_m
    # Occupied truth centres into map cells.
    rows, cols = np.nonzero(truth.occupied)
    tx = truth.origin_xy_m[0] + (cols + 0.5) * truth.resolution_m
    ty = truth.origin_xy_m[1] + (rows + 0.5) * truth.resolution_m
    c = np.floor((tx - x0) / resolution_m).astype(np.int64)
    r = np.floor((ty - y0) / resolution_m).astype(np.int64)
    ok = (r >= 0) & (r < ny) & (c >= 0) & (c < nx)
    out[r[ok], c[ok]] = True
    # Map centres into truth cells.
    xs = x0 + (np.arange(nx) + 0.5) * resolution_m
    ys = y0 + (np.arange(ny) + 0.5) * resolution_m
    tc = np.floor((xs - truth.origin_xy_m[0]) / truth.resolution_m).astype(np.int64)
    tr = np.floor((ys - truth.origin_xy_m[1]) / truth.resolution_m).astype(np.int64)
    tny, tnx = truth.shape
    okc = (tc >= 0) & (tc < tnx)
    okr = (tr >= 0) & (tr < tny)
    sub = truth.occupied[np.ix_(tr[okr], tc[okc])]
    out[np.ix_(np.flatnonzero(okr), np.flatnonzero(okc))] |= sub
    return out


def _dilate(mask: BoolArray, k: int) -> BoolArray:
    if k == 0 or not mask.any():
        return mask.copy()
    return np.asarray(ndimage.binary_dilation(mask, structure=np.ones((2 * k + 1, 2 * k + 1), dtype=bool)))


def score_masks(
    occupied: ArrayLike,
    free: ArrayLike,
    origin_xy_m: tuple[float, float],
    resolution_m: float,
    truth: OccupancyTruth,
    tolerance_cells: int = 1,
) -> MapScore:
    """Score a map given as occupied / free masks (ny, nx), row ~ y, against ``truth`` (see the module docstring)."""
    occ = np.asarray(occupied, dtype=np.bool_)
    fr = np.asarray(free, dtype=np.bool_)
    if occ.ndim != 2 or occ.shape != fr.shape:
        raise ValueError(f"score_masks: occupied {occ.shape} and free {fr.shape} must be 2-D of the same shape")
    if not isinstance(tolerance_cells, int) or isinstance(tolerance_cells, bool) or tolerance_cells < 0:
        raise ValueError(f"score_masks: tolerance_cells = {tolerance_cells!r}: must be an integer >= 0")
    k = tolerance_cells
    true_occ = resample_truth(truth, origin_xy_m, resolution_m, (int(occ.shape[0]), int(occ.shape[1])))
    n_occ = int(occ.sum())
    precision = float((occ & _dilate(true_occ, k)).sum() / n_occ) if n_occ else math.nan
    # Surface: occupied with a free 4-neighbour (cells beyond the array count as occupied: never seen).
    padded = np.pad(true_occ, 1, constant_values=True)
    interior = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
    surface = true_occ & ~interior
    observable = surface & _dilate(fr, k + 1)
    near_map = _dilate(occ, k)
    n_obs = int(observable.sum())
    n_surf = int(surface.sum())
    recall = float((observable & near_map).sum() / n_obs) if n_obs else math.nan
    recall_all = float((surface & near_map).sum() / n_surf) if n_surf else math.nan
    return MapScore(
        precision=precision,
        recall=recall,
        recall_all_surfaces=recall_all,
        n_map_occupied=n_occ,
        n_observable_surface=n_obs,
        n_surface=n_surf,
        explored_area_m2=float((occ | fr).sum()) * resolution_m * resolution_m,
        tolerance_cells=k,
    )


def score_grid(grid: OccupancyGrid, truth: OccupancyTruth, tolerance_cells: int = 1) -> MapScore:
    """Score an :class:`OccupancyGrid` (its occupied / free masks) against ``truth``."""
    return score_masks(
        grid.occupied_mask(), grid.free_mask(), grid.origin_xy_m, grid.resolution_m, truth, tolerance_cells
    )


def explored_area_m2(grid: OccupancyGrid) -> float:
    """Area (m²) of the cells the grid calls free or occupied."""
    return float((grid.occupied_mask() | grid.free_mask()).sum()) * grid.resolution_m**2


def _classes_in(grid: OccupancyGrid, box: tuple[int, int, int, int]) -> NDArray[np.int8]:
    """Per cell of the global box (r0, r1, c0, c1): 1 occupied, -1 free, 0 unknown or outside the grid."""
    r0, r1, c0, c1 = box
    out = np.zeros((r1 - r0 + 1, c1 - c0 + 1), dtype=np.int8)
    b = grid.cell_bounds
    if b is None:
        return out
    cls = np.where(grid.occupied_mask(), 1, np.where(grid.free_mask(), -1, 0)).astype(np.int8)
    lo_r, hi_r = max(r0, b[0]), min(r1, b[1])
    lo_c, hi_c = max(c0, b[2]), min(c1, b[3])
    if lo_r <= hi_r and lo_c <= hi_c:
        out[lo_r - r0 : hi_r - r0 + 1, lo_c - c0 : hi_c - c0 + 1] = cls[
            lo_r - b[0] : hi_r - b[0] + 1, lo_c - b[2] : hi_c - b[2] + 1
        ]
    return out


def grid_agreement(a: OccupancyGrid, b: OccupancyGrid) -> tuple[int, float, float]:
    """How two maps of one place in one frame agree (a saved map and the map continued from it): the cells that
    both call occupied or free, the fraction of those on which they agree, and the fraction of ``a``'s occupied
    cells among them with an occupied cell of ``b`` within one cell (NaN when there are none).  The grids must
    share their resolution and cell anchor (:attr:`~hoverfly.mapping.grid.OccupancyGrid.anchor_xy_m`)."""
    if a.resolution_m != b.resolution_m or a.anchor_xy_m != b.anchor_xy_m:
        raise ValueError(
            f"grid_agreement: the grids must share resolution and anchor, got {a.resolution_m} m at {a.anchor_xy_m} "
            f"and {b.resolution_m} m at {b.anchor_xy_m}"
        )
    ba, bb = a.cell_bounds, b.cell_bounds
    if ba is None or bb is None:
        return 0, math.nan, math.nan
    box = (min(ba[0], bb[0]), max(ba[1], bb[1]), min(ba[2], bb[2]), max(ba[3], bb[3]))
    ca, cb = _classes_in(a, box), _classes_in(b, box)
    both = (ca != 0) & (cb != 0)
    n = int(np.count_nonzero(both))
    if n == 0:
        return 0, math.nan, math.nan
    agree = float(np.count_nonzero(both & (ca == cb))) / n
    occ_a = both & (ca == 1)
    near = _dilate(cb == 1, 1)
    occ = float(np.count_nonzero(occ_a & near)) / int(np.count_nonzero(occ_a)) if occ_a.any() else math.nan
    return n, agree, occ
