"""Cost map for planning: inflated obstacles, an obstacle-distance cost, configurable unknown space.

The planner of Bachrach, He and Roy (§5.4) is CARMEN's dynamic-programming planner
(Montemerlo, Roy, Thrun 2003), which plans on the SLAM occupancy map with obstacles grown
by the robot's size and a cost that rises near obstacles.  This module builds that map:

* ``d(cell)`` is the Euclidean distance (m) from the cell centre to the centre of the
  nearest obstacle cell (:func:`obstacle_distance_m`, exact; 0 on obstacle cells).
* A cell is *lethal* (cost +inf, never entered) when ``d <= vehicle_radius_m`` (the
  vehicle's body would touch the obstacle).
* The *margin* band ``vehicle_radius_m < d <= vehicle_radius_m + margin_m`` is the safety
  margin.  With ``margin_lethal`` it is lethal too (the classic inflation by radius plus
  margin).  Without (the default) it is traversable at a high cost added to the obstacle cost
  below, ``margin_cost`` at the band's outer edge rising linearly to ``2 margin_cost`` at the
  lethal core: the planner keeps the margin wherever it can, but a passage
  narrower than twice the inflation and wider than the vehicle (a 0.9 m door whose map
  shows a phantom occupied cell at the jamb) stays open, and the path crosses it where the
  clearance is largest.  This is the "inscribed radius lethal, inflation costly" cost map
  of ROS's costmap_2d (Marder-Eppstein et al., "The Office Marathon", ICRA 2010).
* Outside the lethal core the cost is ``obstacle_cost_weight * exp(-(d - vehicle_radius_m - margin_m) / cost_decay_m)``
  (plus ``margin_cost`` in the band), so it is ``obstacle_cost_weight`` at the edge of the
  inflated obstacle and decays with distance; the planner pays ``length * (1 + cost)``.
  :attr:`Costmap.inflated` marks the lethal core and the band: goals are chosen outside it.
* Unknown cells (neither free nor occupied, and everything outside the map) follow
  ``CostmapConfig.unknown``: ``"free"`` (like free space), ``"obstacle"`` (obstacles,
  inflated and lethal like walls) or ``"costly"`` (traversable, ``unknown_cost`` added to
  their cost, not inflated).

The map itself enters through :class:`GridView`, a frozen snapshot of a
:class:`hoverfly.mapping.grid.OccupancyGrid`'s dense arrays (or of synthetic arrays in
tests).  Dense arrays: row index grows with world y, column with world x; cell [r, c]
covers x in [ox + c res, ox + (c + 1) res), y in [oy + r res, oy + (r + 1) res).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from hoverfly.mapping.grid import OccupancyGrid, logit
from hoverfly.planning import _kernels
from hoverfly.validation import ConfigError, check_number

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

UNKNOWN_MODES = ("free", "obstacle", "costly")


@dataclass(frozen=True)
class GridView:
    """A read-only snapshot of an occupancy map's dense arrays.

    ``log_odds``, ``occupied``, ``free``, ``unknown``: (ny, nx), row index growing with
    world y; ``origin_xy_m``: world (x, y) m of the lower-left corner of cell [0, 0];
    ``resolution_m``: cell side (m).  ``occupied``, ``free`` and ``unknown`` partition
    the cells.
    """

    log_odds: NDArray[np.float32]
    occupied: BoolArray
    free: BoolArray
    unknown: BoolArray
    origin_xy_m: tuple[float, float]
    resolution_m: float

    def __post_init__(self) -> None:
        shape = self.occupied.shape
        if len(shape) != 2:
            raise ValueError(f"GridView: occupied must be 2-D (ny, nx), got shape {shape}")
        for name in ("log_odds", "free", "unknown"):
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"GridView: {name} has shape {getattr(self, name).shape}, occupied has {shape}; they must match"
                )
        if np.any(self.occupied & self.free) or np.any(self.unknown != ~(self.occupied | self.free)):
            raise ValueError("GridView: occupied, free and unknown must partition the cells")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0.0):
            raise ValueError(f"GridView: resolution_m = {self.resolution_m}: must be a finite number > 0")
        if len(self.origin_xy_m) != 2 or not all(math.isfinite(v) for v in self.origin_xy_m):
            raise ValueError(f"GridView: origin_xy_m must be 2 finite numbers (x m, y m), got {self.origin_xy_m!r}")

    @classmethod
    def from_grid(cls, grid: OccupancyGrid) -> GridView:
        """Snapshot an :class:`~hoverfly.mapping.grid.OccupancyGrid` through its public dense exports."""
        # One dense export; the masks use the grid's own thresholds (as occupied_mask / free_mask do).
        lo = np.asarray(grid.log_odds(), dtype=np.float32)
        occ = np.ascontiguousarray(lo > logit(grid.cfg.occ_threshold), dtype=np.bool_)
        free = np.ascontiguousarray(lo < logit(grid.cfg.free_threshold), dtype=np.bool_)
        x0, y0 = grid.origin_xy_m
        return cls(
            log_odds=lo,
            occupied=occ,
            free=free,
            unknown=~(occ | free),
            origin_xy_m=(float(x0), float(y0)),
            resolution_m=float(grid.resolution_m),
        )

    @classmethod
    def from_masks(
        cls, occupied: ArrayLike, free: ArrayLike, origin_xy_m: tuple[float, float], resolution_m: float
    ) -> GridView:
        """A view from boolean (ny, nx) masks; cells in neither are unknown (log-odds +3 / -3 / 0)."""
        occ = np.ascontiguousarray(occupied, dtype=np.bool_)
        fr = np.ascontiguousarray(free, dtype=np.bool_) & ~occ
        lo = np.where(occ, 3.0, np.where(fr, -3.0, 0.0)).astype(np.float32)
        return cls(lo, occ, fr, ~(occ | fr), (float(origin_xy_m[0]), float(origin_xy_m[1])), float(resolution_m))

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx)."""
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    def window(self, xy_min_m: ArrayLike, xy_max_m: ArrayLike) -> GridView:
        """The cells covering the box [xy_min_m, xy_max_m] (world x, y m), clipped to the map, as a view of its own
        (contiguous copies; origin at its first cell).  Every cell keeps its state; what lies outside is unseen."""
        lo = self.cell_of(np.asarray(xy_min_m, dtype=np.float64))
        hi = self.cell_of(np.asarray(xy_max_m, dtype=np.float64))
        ny, nx = self.shape
        r0, c0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        r1, c1 = min(int(hi[0]) + 1, ny), min(int(hi[1]) + 1, nx)
        if r1 <= r0 or c1 <= c0:
            raise ValueError(f"GridView.window: the box {xy_min_m!r} - {xy_max_m!r} lies outside the map")
        sl = (slice(r0, r1), slice(c0, c1))
        return GridView(
            log_odds=np.ascontiguousarray(self.log_odds[sl]),
            occupied=np.ascontiguousarray(self.occupied[sl]),
            free=np.ascontiguousarray(self.free[sl]),
            unknown=np.ascontiguousarray(self.unknown[sl]),
            origin_xy_m=(self.origin_xy_m[0] + c0 * self.resolution_m, self.origin_xy_m[1] + r0 * self.resolution_m),
            resolution_m=self.resolution_m,
        )

    def cell_of(self, xy_m: ArrayLike) -> IntArray:
        """(row, col) int64 of the cells holding world points: (2,) -> (2,), (K, 2) -> (K, 2); may lie outside."""
        p = np.asarray(xy_m, dtype=np.float64)
        col = np.floor((p[..., 0] - self.origin_xy_m[0]) / self.resolution_m).astype(np.int64)
        row = np.floor((p[..., 1] - self.origin_xy_m[1]) / self.resolution_m).astype(np.int64)
        return np.asarray(np.stack([row, col], axis=-1), dtype=np.int64)

    def centre_of(self, rc: ArrayLike) -> FloatArray:
        """World (x, y) m of cell centres: (2,) -> (2,), (K, 2) -> (K, 2)."""
        a = np.asarray(rc, dtype=np.float64)
        x = self.origin_xy_m[0] + (a[..., 1] + 0.5) * self.resolution_m
        y = self.origin_xy_m[1] + (a[..., 0] + 0.5) * self.resolution_m
        return np.asarray(np.stack([x, y], axis=-1), dtype=np.float64)


MapLike = GridView | OccupancyGrid


def as_view(map_: MapLike) -> GridView:
    """``map_`` itself if it is a :class:`GridView`, else :meth:`GridView.from_grid` of it."""
    if isinstance(map_, GridView):
        return map_
    return GridView.from_grid(map_)


@dataclass(frozen=True)
class CostmapConfig:
    """Cost map parameters (module docstring has the formulas).

    ``unknown`` is one of "free", "obstacle", "costly"; ``unknown_cost`` is the extra
    cost of an unknown cell in "costly" mode.  ``margin_lethal``: the margin band is lethal
    (else it costs ``margin_cost`` extra).
    """

    vehicle_radius_m: float = 0.35
    margin_m: float = 0.15
    cost_decay_m: float = 0.6
    obstacle_cost_weight: float = 4.0
    unknown: Literal["free", "obstacle", "costly"] = "costly"
    unknown_cost: float = 3.0
    margin_lethal: bool = False
    margin_cost: float = 20.0

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_number(n, "vehicle_radius_m", self.vehicle_radius_m, 0.0, lo_open=True)
        check_number(n, "margin_m", self.margin_m, 0.0)
        check_number(n, "cost_decay_m", self.cost_decay_m, 0.0, lo_open=True)
        check_number(n, "obstacle_cost_weight", self.obstacle_cost_weight, 0.0)
        if self.unknown not in UNKNOWN_MODES:
            raise ConfigError(f"{n}.unknown = {self.unknown!r}: must be one of {', '.join(UNKNOWN_MODES)}")
        check_number(n, "unknown_cost", self.unknown_cost, 0.0)
        if not isinstance(self.margin_lethal, bool):
            raise ConfigError(f"{n}.margin_lethal = {self.margin_lethal!r}: must be true or false")
        check_number(n, "margin_cost", self.margin_cost, 0.0)

    @property
    def inflation_m(self) -> float:
        """Distance (m) from an obstacle cell centre within which cells are inflated (lethal or margin)."""
        return self.vehicle_radius_m + self.margin_m

    @property
    def lethal_m(self) -> float:
        """Distance (m) from an obstacle cell centre within which cells are lethal."""
        return self.inflation_m if self.margin_lethal else self.vehicle_radius_m


@dataclass(frozen=True)
class Costmap:
    """Per-cell traversal cost over a :class:`GridView`'s cells.

    ``cost`` (ny, nx) float64 >= 0, +inf = lethal; ``distance_m`` (ny, nx) distance from
    the cell centre to the nearest obstacle cell centre (+inf when the map has none);
    ``unknown`` (ny, nx) the view's unknown mask; frames as :class:`GridView`.
    """

    cost: FloatArray
    distance_m: FloatArray
    unknown: BoolArray
    origin_xy_m: tuple[float, float]
    resolution_m: float
    cfg: CostmapConfig

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.cost.shape[0]), int(self.cost.shape[1]))

    @property
    def lethal(self) -> BoolArray:
        """(ny, nx) cells the vehicle must not enter."""
        return np.asarray(~np.isfinite(self.cost), dtype=np.bool_)

    @property
    def inflated(self) -> BoolArray:
        """(ny, nx) lethal cells and cells of the margin band (within the full inflation of an obstacle)."""
        return np.asarray(~np.isfinite(self.cost) | (self.distance_m <= self.cfg.inflation_m + 1e-9), dtype=np.bool_)

    def world_to_cell(self, xy_m: ArrayLike) -> IntArray:
        """(row, col) int64 of world points: (2,) -> (2,), (K, 2) -> (K, 2); may lie outside the map."""
        p = np.asarray(xy_m, dtype=np.float64)
        col = np.floor((p[..., 0] - self.origin_xy_m[0]) / self.resolution_m).astype(np.int64)
        row = np.floor((p[..., 1] - self.origin_xy_m[1]) / self.resolution_m).astype(np.int64)
        return np.asarray(np.stack([row, col], axis=-1), dtype=np.int64)

    def cell_to_world(self, rc: ArrayLike) -> FloatArray:
        """World (x, y) m of cell centres: (2,) -> (2,), (K, 2) -> (K, 2)."""
        a = np.asarray(rc, dtype=np.float64)
        x = self.origin_xy_m[0] + (a[..., 1] + 0.5) * self.resolution_m
        y = self.origin_xy_m[1] + (a[..., 0] + 0.5) * self.resolution_m
        return np.asarray(np.stack([x, y], axis=-1), dtype=np.float64)

    def in_bounds(self, rc: ArrayLike) -> BoolArray:
        """Whether (row, col) lie inside the map: (2,) -> (), (K, 2) -> (K,)."""
        a = np.asarray(rc)
        ny, nx = self.shape
        return np.asarray((a[..., 0] >= 0) & (a[..., 0] < ny) & (a[..., 1] >= 0) & (a[..., 1] < nx), dtype=np.bool_)

    def cost_at(self, xy_m: ArrayLike) -> FloatArray:
        """Cost of the cells holding world points (K, 2) -> (K,); +inf outside the map."""
        rc = np.atleast_2d(self.world_to_cell(xy_m))
        out = np.full(rc.shape[0], math.inf)
        ok = self.in_bounds(rc)
        out[ok] = self.cost[rc[ok, 0], rc[ok, 1]]
        return out


def obstacle_distance_m(obstacle: ArrayLike, resolution_m: float) -> FloatArray:
    """(ny, nx) Euclidean distance (m) from each cell's centre to the nearest ``obstacle`` (ny, nx) bool cell's
    centre: 0 on obstacle cells, +inf everywhere when there is none.  Exact (a numba kernel, Felzenszwalb
    and Huttenlocher 2012); :func:`obstacle_distance_reference` is scipy's transform."""
    a = np.ascontiguousarray(obstacle, dtype=np.bool_)
    if a.ndim != 2:
        raise ValueError(f"obstacle_distance_m: obstacle must be 2-D (ny, nx), got shape {a.shape}")
    if not (math.isfinite(resolution_m) and resolution_m > 0.0):
        raise ValueError(f"obstacle_distance_m: resolution_m = {resolution_m}: must be a finite number > 0")
    return np.asarray(np.sqrt(_kernels.distance_sq(a)) * resolution_m, dtype=np.float64)


def obstacle_distance_reference(obstacle: ArrayLike, resolution_m: float) -> FloatArray:
    """The same as :func:`obstacle_distance_m` by ``scipy.ndimage.distance_transform_edt``."""
    a = np.asarray(obstacle, dtype=np.bool_)
    if not a.any():
        return np.full(a.shape, math.inf)
    return np.asarray(ndimage.distance_transform_edt(~a), dtype=np.float64) * resolution_m


def cell_costs_reference(distance_m: FloatArray, unknown: BoolArray, cfg: CostmapConfig) -> FloatArray:
    """(ny, nx) the cell costs of a cost map from the obstacle distance (m) and the unknown mask (numpy; the
    numba kernel :func:`build_costmap` uses is compared with it by a test): ``obstacle_cost_weight`` exp(-(d -
    inflation) / cost_decay_m), plus ``unknown_cost`` on unknown cells when ``unknown`` is "costly", plus
    ``margin_cost`` (1 + depth into the margin band / margin_m, capped at 2) inside the inflation, +inf within
    the lethal distance."""
    distance = distance_m
    inflation = cfg.inflation_m
    with np.errstate(over="ignore"):
        cost = cfg.obstacle_cost_weight * np.exp(-(distance - inflation) / cfg.cost_decay_m)
    if cfg.unknown == "costly":
        cost = cost + np.where(unknown, cfg.unknown_cost, 0.0)
    # A tiny tolerance so a cell exactly at the inflation distance is inflated despite rounding.
    # The margin band costs margin_cost at its outer edge rising to twice that at the lethal core: a path
    # forced into it (a narrow door) crosses where the clearance is largest.
    band = distance <= inflation + 1e-9
    depth = (inflation - distance[band]) / cfg.margin_m if cfg.margin_m > 0.0 else 0.0
    cost[band] += cfg.margin_cost * (1.0 + np.clip(depth, 0.0, 1.0))
    cost[distance <= cfg.lethal_m + 1e-9] = math.inf
    return np.asarray(cost, dtype=np.float64)


def build_costmap(view: GridView, cfg: CostmapConfig | None = None) -> Costmap:
    """The :class:`Costmap` of ``view`` under ``cfg`` (default :class:`CostmapConfig`)."""
    cfg = cfg or CostmapConfig()
    obstacle = view.occupied | view.unknown if cfg.unknown == "obstacle" else view.occupied
    res = view.resolution_m
    distance = obstacle_distance_m(obstacle, res)
    unknown_cost = cfg.unknown_cost if cfg.unknown == "costly" else 0.0
    cost = _kernels.cell_costs(
        distance,
        np.ascontiguousarray(view.unknown, dtype=np.bool_),
        cfg.obstacle_cost_weight,
        cfg.inflation_m,
        cfg.cost_decay_m,
        unknown_cost,
        cfg.margin_m,
        cfg.margin_cost,
        cfg.lethal_m,
    )
    return Costmap(
        cost=np.ascontiguousarray(cost, dtype=np.float64),
        distance_m=distance,
        unknown=view.unknown.copy(),
        origin_xy_m=view.origin_xy_m,
        resolution_m=res,
        cfg=cfg,
    )
