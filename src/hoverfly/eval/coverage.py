"""Exploration coverage: the fraction of a world's reachable free area that a map has explored.

The reachable free area is the truth's free cells at the flight height (the world's
:func:`~hoverfly.world.occupancy.true_occupancy`) that a vehicle of radius ``radius_m`` can
reach from the start: free cells farther than ``radius_m`` from every occupied cell, 8-connected
to the start's cell.  A reachable cell counts as explored when the map calls the map cell
holding its centre free or occupied (a cell seen from a metre away is explored even if it was
never flown through).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from hoverfly.mapping.grid import OccupancyGrid
from hoverfly.world.occupancy import OccupancyTruth

BoolArray = NDArray[np.bool_]


def reachable_free(truth: OccupancyTruth, start_xy_m: tuple[float, float], radius_m: float) -> BoolArray:
    """(ny, nx) truth cells a disc of ``radius_m`` can reach from ``start_xy_m`` (see the module docstring)."""
    free = ~truth.occupied
    clear = ndimage.distance_transform_edt(free) * truth.resolution_m > radius_m
    labels, _ = ndimage.label(clear, structure=np.ones((3, 3), dtype=bool))
    r, c = truth.cell_of(*start_xy_m)
    lab = labels[r, c]
    if lab == 0:
        # The start itself is too close to an obstacle for the disc: take the nearest clear component.
        idx = ndimage.distance_transform_edt(labels == 0, return_distances=False, return_indices=True)
        lab = labels[idx[0][r, c], idx[1][r, c]]
    reach = labels == lab
    # The disc's centre reaches the clear cells; the vehicle's body sweeps radius_m around them.
    k = max(1, math.ceil(radius_m / truth.resolution_m))
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    disc = (yy * yy + xx * xx) * truth.resolution_m**2 <= radius_m**2
    return np.asarray(ndimage.binary_dilation(reach, structure=disc) & free, dtype=np.bool_)


def explored_fraction(
    grid: OccupancyGrid, truth: OccupancyTruth, start_xy_m: tuple[float, float], radius_m: float
) -> float:
    """Fraction in [0, 1] of the reachable free truth cells whose map cell is known (free or occupied)."""
    return explored_fraction_of(grid, truth, reachable_free(truth, start_xy_m, radius_m))


def explored_fraction_of(grid: OccupancyGrid, truth: OccupancyTruth, reach: BoolArray) -> float:
    """:func:`explored_fraction` with the reachable cells (ny, nx) of ``truth`` already computed."""
    n = int(reach.sum())
    if n == 0:
        return math.nan
    if grid.shape == (0, 0):
        return 0.0
    known = grid.free_mask() | grid.occupied_mask()
    rows, cols = np.nonzero(reach)
    x = truth.origin_xy_m[0] + (cols + 0.5) * truth.resolution_m
    y = truth.origin_xy_m[1] + (rows + 0.5) * truth.resolution_m
    gx0, gy0 = grid.origin_xy_m
    res = grid.resolution_m
    gc = np.floor((x - gx0) / res).astype(np.int64)
    gr = np.floor((y - gy0) / res).astype(np.int64)
    ny, nx = known.shape
    inside = (gr >= 0) & (gr < ny) & (gc >= 0) & (gc < nx)
    hit = np.zeros(n, dtype=bool)
    hit[inside] = known[gr[inside], gc[inside]]
    return float(hit.mean())
