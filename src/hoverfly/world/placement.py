"""Whether a point the user asks for (a waypoint, a goal, a start) lies inside the world and clear of obstacles."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from hoverfly.world.model import World
from hoverfly.world.occupancy import true_occupancy


class Clearance:
    """Distance (m) from any point of one horizontal slice of ``world`` at height ``z_m`` to the nearest obstacle."""

    def __init__(self, world: World, z_m: float, resolution_m: float = 0.05) -> None:
        self.world = world
        self.truth = true_occupancy(world, z_m, resolution_m)
        self.distance_m = ndimage.distance_transform_edt(~self.truth.occupied) * resolution_m
        self.bounds = world.bounds_xy_m()

    def problem(self, x_m: float, y_m: float, radius_m: float) -> str | None:
        """Why (x, y) cannot hold a vehicle of ``radius_m``, or None when it can."""
        x0, y0, x1, y1 = self.bounds
        if not (math.isfinite(x_m) and math.isfinite(y_m)) or not (x0 <= x_m <= x1 and y0 <= y_m <= y1):
            return f"({x_m:g}, {y_m:g}) is outside the world (x {x0:g} to {x1:g}, y {y0:g} to {y1:g} m)"
        t = self.truth
        c = int((x_m - t.origin_xy_m[0]) / t.resolution_m)
        r = int((y_m - t.origin_xy_m[1]) / t.resolution_m)
        d = float(self.distance_m[np.clip(r, 0, t.occupied.shape[0] - 1), np.clip(c, 0, t.occupied.shape[1] - 1)])
        if d == 0.0:
            return f"({x_m:g}, {y_m:g}) is inside an obstacle at {t.z_m:g} m"
        if d < radius_m:
            return f"({x_m:g}, {y_m:g}) is {d:.2f} m from an obstacle, closer than the vehicle's {radius_m:g} m radius"
        return None

    def nearest_free_m(self, x_m: float, y_m: float, radius_m: float) -> float:
        """Distance (m) from (x, y) to the nearest point that can hold a vehicle of ``radius_m`` (inf if none)."""
        t = self.truth
        ok = self.distance_m >= radius_m
        if not ok.any():
            return math.inf
        rows, cols = np.nonzero(ok)
        xs = t.origin_xy_m[0] + (cols + 0.5) * t.resolution_m
        ys = t.origin_xy_m[1] + (rows + 0.5) * t.resolution_m
        return float(np.min(np.hypot(xs - x_m, ys - y_m)))
