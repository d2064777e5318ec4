"""True 2D occupancy of a 3D world at one height: the ground truth a map is scored against.

A horizontal slice at height ``z_m`` through the prisms of a :class:`~hoverfly.world.model.World`
is rasterised on a regular grid: a cell is occupied when its centre lies inside the
footprint of any prism whose z range ``[z_min_m, z_max_m]`` contains ``z_m``.  This is
the map a perfect level laser at that height would build, so a desk top at 0.72-0.75 m
shows at 0.74 m and not at 0.5 m or 1.5 m.

Grid convention: ``occupied[row, col]``; ``row`` grows with world y and ``col`` with
world x; cell ``[0, 0]`` has its lower-left corner at ``origin_xy_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hoverfly.world.model import World, WorldError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class OccupancyTruth:
    """A boolean occupancy grid of one horizontal slice of a world.

    ``occupied`` has shape (ny, nx) = (rows, cols); row index grows with world y, column
    index with world x.  ``origin_xy_m`` is the world (x, y) of the lower-left corner of
    cell [0, 0]; cells are squares of side ``resolution_m``; ``z_m`` is the slice height.
    """

    occupied: BoolArray
    origin_xy_m: tuple[float, float]
    resolution_m: float
    z_m: float

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): rows, columns."""
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    def extent_xy_m(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the grid's outer edges, metres."""
        ny, nx = self.shape
        x0, y0 = self.origin_xy_m
        return (x0, y0, x0 + nx * self.resolution_m, y0 + ny * self.resolution_m)

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, col) of the cell holding world point (x_m, y_m); raises WorldError outside the grid."""
        col = math.floor((x_m - self.origin_xy_m[0]) / self.resolution_m)
        row = math.floor((y_m - self.origin_xy_m[1]) / self.resolution_m)
        ny, nx = self.shape
        if not (0 <= row < ny and 0 <= col < nx):
            raise WorldError(
                f"point ({x_m}, {y_m}) m lies outside the occupancy grid; its extent (x_min, y_min, x_max, y_max) "
                f"is {self.extent_xy_m()}"
            )
        return (row, col)

    def is_occupied(self, x_m: float, y_m: float) -> bool:
        """Whether the cell holding world point (x_m, y_m) is occupied."""
        row, col = self.cell_of(x_m, y_m)
        return bool(self.occupied[row, col])

    def cell_centres_xy_m(self) -> tuple[FloatArray, FloatArray]:
        """World x (nx,) and y (ny,) of the cell centres, metres."""
        ny, nx = self.shape
        xs = self.origin_xy_m[0] + (np.arange(nx, dtype=np.float64) + 0.5) * self.resolution_m
        ys = self.origin_xy_m[1] + (np.arange(ny, dtype=np.float64) + 0.5) * self.resolution_m
        return xs, ys


def points_in_polygon(points_xy: FloatArray, polygon_xy: FloatArray) -> BoolArray:
    """Even-odd test of (M, 2) points against a simple (N, 2) polygon; returns (M,) bool.

    A horizontal ray from each point towards +x crosses the polygon's edges; an odd
    number of crossings means inside.  Points exactly on an edge may fall either way.
    """
    pts = np.asarray(points_xy, dtype=np.float64)
    poly = np.asarray(polygon_xy, dtype=np.float64)
    x = pts[:, 0]
    y = pts[:, 1]
    inside = np.zeros(pts.shape[0], dtype=np.bool_)
    n = poly.shape[0]
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if y1 == y2:
            continue  # a horizontal edge is never crossed by a horizontal ray
        straddles = (y1 > y) != (y2 > y)
        x_cross = x1 + (y - y1) * ((x2 - x1) / (y2 - y1))
        inside ^= straddles & (x < x_cross)
    return inside


def true_occupancy(
    world: World,
    z_m: float,
    resolution_m: float = 0.05,
    bounds_xy_m: tuple[float, float, float, float] | None = None,
    margin_m: float = 0.5,
) -> OccupancyTruth:
    """Rasterise the slice of ``world`` at height ``z_m`` (m, world frame).

    ``bounds_xy_m`` = (x_min, y_min, x_max, y_max) in metres sets the grid's extent; by
    default it is the world's bounds grown by ``margin_m`` on every side.  The grid has
    ceil(width / resolution_m) columns and ceil(height / resolution_m) rows, starting at
    (x_min, y_min).  A cell is occupied when its centre is inside the footprint of a prism
    with ``z_min_m <= z_m <= z_max_m``.
    """
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise WorldError(f"true_occupancy: resolution_m ({resolution_m}) must be a finite number > 0")
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise WorldError(f"true_occupancy: margin_m ({margin_m}) must be a finite number >= 0")
    if not (world.floor_z_m <= z_m <= world.ceiling_z_m):
        raise WorldError(
            f"true_occupancy: z_m ({z_m}) must lie between world {world.name!r} floor_z_m ({world.floor_z_m}) "
            f"and ceiling_z_m ({world.ceiling_z_m})"
        )
    if bounds_xy_m is None:
        bx0, by0, bx1, by1 = world.bounds_xy_m()
        bounds = (bx0 - margin_m, by0 - margin_m, bx1 + margin_m, by1 + margin_m)
    else:
        if len(bounds_xy_m) != 4:
            raise WorldError(f"true_occupancy: bounds_xy_m must be (x_min, y_min, x_max, y_max), got {bounds_xy_m!r}")
        bounds = (float(bounds_xy_m[0]), float(bounds_xy_m[1]), float(bounds_xy_m[2]), float(bounds_xy_m[3]))
        if not (bounds[2] > bounds[0] and bounds[3] > bounds[1]):
            raise WorldError(f"true_occupancy: bounds_xy_m {bounds_xy_m!r} must have x_max > x_min and y_max > y_min")
    x0, y0, x1, y1 = bounds
    nx = max(1, math.ceil((x1 - x0) / resolution_m - 1e-9))
    ny = max(1, math.ceil((y1 - y0) / resolution_m - 1e-9))
    occupied = np.zeros((ny, nx), dtype=np.bool_)
    for prism in world.prisms:
        if not (prism.z_min_m <= z_m <= prism.z_max_m):
            continue
        fp = prism.footprint_xy_m
        # Only the cells whose centres fall inside the footprint's bounding box need testing.
        c_lo = max(0, math.ceil((float(fp[:, 0].min()) - x0) / resolution_m - 0.5))
        c_hi = min(nx - 1, math.floor((float(fp[:, 0].max()) - x0) / resolution_m - 0.5))
        r_lo = max(0, math.ceil((float(fp[:, 1].min()) - y0) / resolution_m - 0.5))
        r_hi = min(ny - 1, math.floor((float(fp[:, 1].max()) - y0) / resolution_m - 0.5))
        if c_hi < c_lo or r_hi < r_lo:
            continue
        xs = x0 + (np.arange(c_lo, c_hi + 1) + 0.5) * resolution_m
        ys = y0 + (np.arange(r_lo, r_hi + 1) + 0.5) * resolution_m
        gx, gy = np.meshgrid(xs, ys)
        inside = points_in_polygon(np.column_stack([gx.ravel(), gy.ravel()]), fp).reshape(gx.shape)
        occupied[r_lo : r_hi + 1, c_lo : c_hi + 1] |= inside
    occupied.setflags(write=False)
    return OccupancyTruth(occupied=occupied, origin_xy_m=(x0, y0), resolution_m=float(resolution_m), z_m=float(z_m))
