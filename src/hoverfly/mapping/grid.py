"""Log-odds occupancy grid with capped confidence, growing tile by tile, copy-on-write.

The grid follows the classic inverse-sensor-model occupancy map (Moravec and Elfes 1985;
Thrun, Burgard, Fox, *Probabilistic Robotics*, 2005, ch. 9): each cell holds the
log-odds l = log(p / (1 - p)) of being occupied, a beam adds ``l_occ`` to the cell of its
return and ``l_free`` to every cell it crosses before it.  Following Bachrach, He and Roy
(§5.3), the confidence of a cell is capped: after every update l is clipped to
[``l_min``, ``l_max``], so a cell hit a thousand times by a desk top that vanished when
the vehicle climbed clears after about (l_max - logit(free_threshold)) / |l_free| passes
instead of a thousand.  ``l_max = l_min = ±inf`` gives the uncapped grid.

Update rule (per scan): every cell that a beam of the scan crosses, by exact grid
traversal (Amanatides and Woo 1987), is updated at most once per scan, an occupied
return taking priority over a free pass (many beams of one scan cross the cells near
the sensor; counting each would make one scan worth dozens).  The ray tracing is a numba
kernel (:mod:`hoverfly.mapping._kernels`); :func:`insert_rays_reference` is a
plain-numpy reference that the tests compare it with.

Storage: square tiles of ``chunk_cells`` x ``chunk_cells`` float32 cells, created when a
beam first touches them, so memory grows with the explored area (4 bytes per cell of
touched tiles), not with a fixed big array.  Tiles are never written in place: an
insertion builds the updated tiles and swaps them in, so :meth:`OccupancyGrid.copy` is a
shallow copy of the tile dictionary (O(number of tiles), a few microseconds for a room,
no cell data copied) and copies share every tile until one of them updates it.  That is
what lets a particle filter keep one map per particle (Grisetti et al. 2007) with memory
close to one map plus the tiles the particles changed since they split.

Frames and indices: the map frame is the world's x-y plane.  Cell (row, col) in global
indices covers x in [ox + col res, ox + (col + 1) res), y in [oy + row res, ...), with
(ox, oy) the ``origin_xy_m`` given to the constructor; indices may be negative.  Dense
exports (:meth:`OccupancyGrid.log_odds` etc.) cover the bounding box of the cells
updated so far, row index growing with y, as :class:`hoverfly.world.occupancy.OccupancyTruth`.
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.mapping import _kernels
from hoverfly.messages import LaserScan
from hoverfly.scan_matching.points import scan_points
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def logit(p: float) -> float:
    """log(p / (1 - p)) for p in (0, 1)."""
    return math.log(p / (1.0 - p))


def _num(cls_name: str, name: str, value: float, allow_inf: bool = False) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or math.isnan(value):
        raise ConfigError(f"{cls_name}.{name}: expected a number, got {value!r}")
    if math.isinf(value) and not allow_inf:
        raise ConfigError(f"{cls_name}.{name} = {value}: must be finite")
    return float(value)


@dataclass(frozen=True)
class GridConfig:
    """Occupancy grid parameters (log-odds units are natural log of odds).

    ``l_max`` / ``l_min`` cap the log-odds (paper §5.3); ``math.inf`` / ``-math.inf``
    leave them uncapped.  A cell counts as occupied when its probability exceeds
    ``occ_threshold`` and free when below ``free_threshold`` (ROS map_server semantics).
    Returns farther than ``max_range_m`` only clear free space up to ``max_range_m``;
    a beam with no return clears free space up to ``free_on_no_return_m`` (0 = not used:
    a missing return can be glass or a black surface as well as open space).  Tiles are
    ``chunk_cells`` x ``chunk_cells`` cells.
    """

    resolution_m: float = 0.05
    l_occ: float = 0.85
    l_free: float = -0.4
    l_max: float = 3.5
    l_min: float = -3.5
    occ_threshold: float = 0.65
    free_threshold: float = 0.25
    max_range_m: float = 30.0
    free_on_no_return_m: float = 0.0
    chunk_cells: int = 64

    def __post_init__(self) -> None:
        n = type(self).__name__
        if _num(n, "resolution_m", self.resolution_m) <= 0.0:
            raise ConfigError(f"{n}.resolution_m = {self.resolution_m}: must be > 0")
        if _num(n, "l_occ", self.l_occ) <= 0.0:
            raise ConfigError(f"{n}.l_occ = {self.l_occ}: must be > 0 (a hit raises the log-odds)")
        if _num(n, "l_free", self.l_free) >= 0.0:
            raise ConfigError(f"{n}.l_free = {self.l_free}: must be < 0 (a pass lowers the log-odds)")
        for name, value in (("occ_threshold", self.occ_threshold), ("free_threshold", self.free_threshold)):
            if not 0.0 < _num(n, name, value) < 1.0:
                raise ConfigError(f"{n}.{name} = {value}: must be a probability in (0, 1)")
        if not self.free_threshold <= 0.5 <= self.occ_threshold:
            raise ConfigError(
                f"{n}: need free_threshold ({self.free_threshold}) <= 0.5 <= occ_threshold ({self.occ_threshold})"
            )
        l_max = _num(n, "l_max", self.l_max, allow_inf=True)
        l_min = _num(n, "l_min", self.l_min, allow_inf=True)
        if not l_max > logit(self.occ_threshold):
            raise ConfigError(
                f"{n}.l_max = {l_max}: must be > logit(occ_threshold) = {logit(self.occ_threshold):.3f} "
                "or no cell could ever read occupied (math.inf = uncapped)"
            )
        if not l_min < logit(self.free_threshold):
            raise ConfigError(
                f"{n}.l_min = {l_min}: must be < logit(free_threshold) = {logit(self.free_threshold):.3f} "
                "or no cell could ever read free (-math.inf = uncapped)"
            )
        if _num(n, "max_range_m", self.max_range_m) <= 0.0:
            raise ConfigError(f"{n}.max_range_m = {self.max_range_m}: must be > 0")
        if _num(n, "free_on_no_return_m", self.free_on_no_return_m) < 0.0:
            raise ConfigError(f"{n}.free_on_no_return_m = {self.free_on_no_return_m}: must be >= 0")
        if not isinstance(self.chunk_cells, int) or isinstance(self.chunk_cells, bool) or not 8 <= self.chunk_cells:
            raise ConfigError(f"{n}.chunk_cells = {self.chunk_cells!r}: must be an integer >= 8")
        if self.chunk_cells > 1024:
            raise ConfigError(f"{n}.chunk_cells = {self.chunk_cells}: must be <= 1024")

    @property
    def capped(self) -> bool:
        return math.isfinite(self.l_max) or math.isfinite(self.l_min)


def _pose(pose_xyt: ArrayLike, where: str) -> FloatArray:
    p = np.asarray(pose_xyt, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{where}: pose_xyt must be 3 finite numbers (x m, y m, theta rad), got {pose_xyt!r}")
    return p


def _points(points: ArrayLike | None, where: str, name: str) -> FloatArray:
    if points is None:
        return np.zeros((0, 2), dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{where}: {name} must have shape (N, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{where}: {name} contains NaN or inf")
    return p


def insert_rays_reference(
    window: NDArray[np.float32],
    sx: float,
    sy: float,
    ends: FloatArray,
    hit: BoolArray,
    l_occ: float,
    l_free: float,
    l_min: float,
    l_max: float,
) -> set[tuple[int, int]]:
    """Plain-numpy reference of the kernel's ray insertion; updates ``window`` in place.

    Arguments in window cell units as :func:`hoverfly.mapping._kernels.insert_rays`.
    Instead of traversing, each ray is clipped (Liang-Barsky) against every cell of its
    bounding box and a cell counts as crossed when the clipped part has positive length,
    so the test compares two independent constructions.  Returns the set of (row, col)
    updated.
    """
    h, w = window.shape
    free: set[tuple[int, int]] = set()
    occ: set[tuple[int, int]] = set()
    for i in range(ends.shape[0]):
        ex, ey = float(ends[i, 0]), float(ends[i, 1])
        ce, re = math.floor(ex), math.floor(ey)
        c_lo, c_hi = sorted((math.floor(sx), ce))
        r_lo, r_hi = sorted((math.floor(sy), re))
        mc, mr = np.meshgrid(np.arange(c_lo, c_hi + 1), np.arange(r_lo, r_hi + 1))
        cc = mc.ravel().astype(np.float64)
        rr = mr.ravel().astype(np.float64)
        t0 = np.zeros(cc.shape)
        t1 = np.ones(cc.shape)
        for d, s, lo in ((ex - sx, sx, cc), (ey - sy, sy, rr)):
            if d == 0.0:
                outside = (s < lo) | (s >= lo + 1.0)
                t1[outside] = -1.0
            else:
                ta = (lo - s) / d
                tb = (lo + 1.0 - s) / d
                t0 = np.maximum(t0, np.minimum(ta, tb))
                t1 = np.minimum(t1, np.maximum(ta, tb))
        crossed = (t1 - t0) > 1e-12
        for c, r in zip(cc[crossed].astype(int), rr[crossed].astype(int), strict=True):
            if (r, c) != (re, ce) and 0 <= r < h and 0 <= c < w:
                free.add((int(r), int(c)))
        if 0 <= re < h and 0 <= ce < w:
            (occ if hit[i] else free).add((re, ce))
    free -= occ
    for cells, delta in ((free, l_free), (occ, l_occ)):
        for r, c in cells:
            window[r, c] = np.float32(min(max(float(window[r, c]) + delta, l_min), l_max))
    return free | occ


class OccupancyGrid:
    """A growing log-odds occupancy grid (see the module docstring for frames and storage)."""

    def __init__(self, cfg: GridConfig, origin_xy_m: tuple[float, float] = (0.0, 0.0)) -> None:
        if len(origin_xy_m) != 2 or not all(math.isfinite(float(v)) for v in origin_xy_m):
            raise ValueError(f"OccupancyGrid: origin_xy_m must be 2 finite numbers (x m, y m), got {origin_xy_m!r}")
        self.cfg = cfg
        self._anchor = (float(origin_xy_m[0]), float(origin_xy_m[1]))
        self._tiles: dict[tuple[int, int], NDArray[np.float32]] = {}
        # Bounding box of updated cells, global (row min, row max, col min, col max), or None.
        self._bounds: tuple[int, int, int, int] | None = None
        # Per tile: (the tile it was computed from, its occupied cell centres (K, 2)).
        self._occ_cache: dict[tuple[int, int], tuple[NDArray[np.float32], FloatArray]] = {}
        self.n_scans = 0

    # ------------------------------------------------------------------ geometry

    @property
    def resolution_m(self) -> float:
        return self.cfg.resolution_m

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx) of the dense arrays: the bounding box of the cells updated so far ((0, 0) when empty)."""
        if self._bounds is None:
            return (0, 0)
        r0, r1, c0, c1 = self._bounds
        return (r1 - r0 + 1, c1 - c0 + 1)

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """World (x, y) m of the lower-left corner of cell [0, 0] of the dense arrays (grows with the map)."""
        if self._bounds is None:
            return self._anchor
        r0, _, c0, _ = self._bounds
        res = self.cfg.resolution_m
        return (self._anchor[0] + c0 * res, self._anchor[1] + r0 * res)

    def extent_xy_m(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) m of the dense arrays' outer edges."""
        ny, nx = self.shape
        x0, y0 = self.origin_xy_m
        return (x0, y0, x0 + nx * self.cfg.resolution_m, y0 + ny * self.cfg.resolution_m)

    def cell_indices(self, points_xy_m: ArrayLike) -> NDArray[np.int64]:
        """Global (row, col) (K, 2) of the cells holding world points (K, 2) m."""
        p = _points(points_xy_m, "OccupancyGrid.cell_indices", "points_xy_m")
        res = self.cfg.resolution_m
        col = np.floor((p[:, 0] - self._anchor[0]) / res).astype(np.int64)
        row = np.floor((p[:, 1] - self._anchor[1]) / res).astype(np.int64)
        return np.column_stack([row, col])

    # ------------------------------------------------------------------ insertion

    def insert_scan(
        self, pose_xyt: ArrayLike, points_sensor: ArrayLike, no_return_dirs_sensor: ArrayLike | None = None
    ) -> None:
        """Insert one scan taken from sensor pose ``pose_xyt`` (x m, y m, theta rad) in the map frame.

        ``points_sensor`` (N, 2) m are the returns in the sensor frame (e.g. from
        :func:`hoverfly.scan_matching.points.scan_points`); ``no_return_dirs_sensor``
        (M, 2) are directions (any length > 0) of beams without a return, which clear
        free space up to ``cfg.free_on_no_return_m`` (ignored when that is 0).
        """
        where = "OccupancyGrid.insert_scan"
        pose = _pose(pose_xyt, where)
        pts = _points(points_sensor, where, "points_sensor")
        dirs = _points(no_return_dirs_sensor, where, "no_return_dirs_sensor")
        cfg = self.cfg
        rng = np.hypot(pts[:, 0], pts[:, 1])
        far = rng > cfg.max_range_m
        if np.any(far):
            pts = pts.copy()
            pts[far] *= (cfg.max_range_m / rng[far])[:, None]
        hit = ~far
        if dirs.shape[0] and cfg.free_on_no_return_m > 0.0:
            norm = np.hypot(dirs[:, 0], dirs[:, 1])
            if np.any(norm <= 0.0):
                raise ValueError(f"{where}: no_return_dirs_sensor has a zero-length direction")
            reach = min(cfg.free_on_no_return_m, cfg.max_range_m)
            pts = np.vstack([pts, dirs * (reach / norm)[:, None]])
            hit = np.concatenate([hit, np.zeros(dirs.shape[0], dtype=np.bool_)])
        self._insert_map_rays(pose, pts, hit)

    def insert_ranges(
        self, pose_xyt: ArrayLike, ranges_m: ArrayLike, angles_rad: ArrayLike, range_max_m: float
    ) -> None:
        """Insert a scan given as ranges (N,) m at beam angles (N,) rad in the sensor frame.

        A beam with a finite range in (0, range_max_m) is a return; one at or beyond
        ``range_max_m`` or +inf has no return; NaN, zero or negative ranges are dropped.
        """
        where = "OccupancyGrid.insert_ranges"
        r = np.asarray(ranges_m, dtype=np.float64)
        a = np.asarray(angles_rad, dtype=np.float64)
        if r.ndim != 1 or a.shape != r.shape:
            raise ValueError(f"{where}: ranges_m {r.shape} and angles_rad {a.shape} must be 1-D of the same length")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{where}: angles_rad contains NaN or inf")
        if not range_max_m > 0.0:
            raise ValueError(f"{where}: range_max_m = {range_max_m}: must be > 0")
        with np.errstate(invalid="ignore"):
            ret = np.isfinite(r) & (r > 0.0) & (r < range_max_m)
            none = (r >= range_max_m) & ~np.isnan(r)
        pts = np.column_stack([r[ret] * np.cos(a[ret]), r[ret] * np.sin(a[ret])])
        dirs = np.column_stack([np.cos(a[none]), np.sin(a[none])])
        self.insert_scan(pose_xyt, pts, dirs)

    def insert_laser_scan(
        self, pose_xyt: ArrayLike, scan: LaserScan, roll_rad: float = 0.0, pitch_rad: float = 0.0
    ) -> None:
        """Insert a :class:`LaserScan` taken from sensor pose ``pose_xyt`` (x m, y m, theta rad).

        Returns are its valid planar beams (:func:`hoverfly.scan_matching.points.scan_points`,
        levelled by the sensor's ``roll_rad`` / ``pitch_rad``); planar beams with +inf or a
        reading at the sensor's maximum are no-return beams; mirror-deflected beams are ignored.
        """
        pts = scan_points(scan, roll_rad=roll_rad, pitch_rad=pitch_rad)
        r = scan.ranges_m
        with np.errstate(invalid="ignore"):
            none = ~scan.deflected_mask & ((r == np.inf) | (r >= 0.99 * scan.range_max_m))
        a = scan.angles_rad()[none]
        self.insert_scan(pose_xyt, pts, np.column_stack([np.cos(a), np.sin(a)]))

    def _insert_map_rays(self, pose: FloatArray, pts_sensor: FloatArray, hit: BoolArray) -> None:
        cfg = self.cfg
        res = cfg.resolution_m
        chunk = cfg.chunk_cells
        c, s = math.cos(pose[2]), math.sin(pose[2])
        # Sensor and ray ends in global cell units (x -> col, y -> row).
        sx = (pose[0] - self._anchor[0]) / res
        sy = (pose[1] - self._anchor[1]) / res
        ex = sx + (c * pts_sensor[:, 0] - s * pts_sensor[:, 1]) / res
        ey = sy + (s * pts_sensor[:, 0] + c * pts_sensor[:, 1]) / res
        self.n_scans += 1
        if ex.shape[0] == 0:
            return
        tc0 = math.floor(min(sx, float(ex.min()))) // chunk
        tc1 = math.floor(max(sx, float(ex.max()))) // chunk
        tr0 = math.floor(min(sy, float(ey.min()))) // chunk
        tr1 = math.floor(max(sy, float(ey.max()))) // chunk
        window = self._gather(tr0, tr1, tc0, tc1)
        ox, oy = tc0 * chunk, tr0 * chunk
        ends = np.column_stack([ex - ox, ey - oy])
        info, touched = _kernels.insert_rays(
            window,
            sx - ox,
            sy - oy,
            ends,
            np.ascontiguousarray(hit),
            cfg.l_occ,
            cfg.l_free,
            cfg.l_min,
            cfg.l_max,
            chunk,
        )
        if info[4] == 0:
            return
        for a, b in zip(*np.nonzero(touched), strict=True):
            tile = window[a * chunk : (a + 1) * chunk, b * chunk : (b + 1) * chunk].copy()
            self._tiles[(tr0 + int(a), tc0 + int(b))] = tile
        box = (int(info[0]) + oy, int(info[1]) + oy, int(info[2]) + ox, int(info[3]) + ox)
        if self._bounds is None:
            self._bounds = box
        else:
            b0 = self._bounds
            self._bounds = (min(b0[0], box[0]), max(b0[1], box[1]), min(b0[2], box[2]), max(b0[3], box[3]))

    def _gather(self, tr0: int, tr1: int, tc0: int, tc1: int) -> NDArray[np.float32]:
        """Dense float32 copy of tile rows tr0..tr1, cols tc0..tc1 (absent tiles read 0)."""
        chunk = self.cfg.chunk_cells
        out = np.zeros(((tr1 - tr0 + 1) * chunk, (tc1 - tc0 + 1) * chunk), dtype=np.float32)
        if len(self._tiles) < (tr1 - tr0 + 1) * (tc1 - tc0 + 1):
            keys = [k for k in self._tiles if tr0 <= k[0] <= tr1 and tc0 <= k[1] <= tc1]
        else:
            keys = [(a, b) for a in range(tr0, tr1 + 1) for b in range(tc0, tc1 + 1) if (a, b) in self._tiles]
        for a, b in keys:
            ra, cb = (a - tr0) * chunk, (b - tc0) * chunk
            out[ra : ra + chunk, cb : cb + chunk] = self._tiles[(a, b)]
        return out

    # ------------------------------------------------------------------ saved grids

    @property
    def anchor_xy_m(self) -> tuple[float, float]:
        """World (x, y) m of the lower-left corner of global cell (0, 0), fixed at construction (the
        origin of the global indices, unlike :attr:`origin_xy_m`, which follows the map's extent)."""
        return self._anchor

    @property
    def cell_bounds(self) -> tuple[int, int, int, int] | None:
        """Global (row min, row max, col min, col max) of the cells updated so far, or None when empty."""
        return self._bounds

    @classmethod
    def from_tiles(
        cls,
        cfg: GridConfig,
        anchor_xy_m: tuple[float, float],
        tiles: Mapping[tuple[int, int], NDArray[np.float32]],
        cell_bounds: tuple[int, int, int, int] | None,
        n_scans: int = 0,
    ) -> OccupancyGrid:
        """The grid whose :attr:`anchor_xy_m`, :meth:`tiles`, :attr:`cell_bounds` and ``n_scans`` are these (a
        saved grid read back: the same cells bit for bit).  Each tile must be (chunk_cells, chunk_cells) float32."""
        g = cls(cfg, anchor_xy_m)
        shape = (cfg.chunk_cells, cfg.chunk_cells)
        for key, tile in tiles.items():
            t = np.asarray(tile)
            if t.dtype != np.float32 or t.shape != shape:
                raise ValueError(
                    f"OccupancyGrid.from_tiles: tile {key} must be {shape} float32, got {t.shape} {t.dtype}"
                )
            g._tiles[(int(key[0]), int(key[1]))] = t.copy()
        if cell_bounds is not None:
            r0, r1, c0, c1 = (int(v) for v in cell_bounds)
            if r1 < r0 or c1 < c0:
                raise ValueError(
                    f"from_tiles: cell_bounds {cell_bounds!r} must be (r0, r1, c0, c1) with r0 <= r1, c0 <= c1"
                )
            g._bounds = (r0, r1, c0, c1)
        elif g._tiles:
            raise ValueError("OccupancyGrid.from_tiles: tiles given without cell_bounds")
        g.n_scans = int(n_scans)
        return g

    # ------------------------------------------------------------------ copies and memory

    def copy(self) -> OccupancyGrid:
        """An independent grid sharing every tile with this one until either updates it.

        Cost: O(number of tiles) (a dict copy), no cell data; a later insertion into
        either grid copies only the tiles that insertion touches.
        """
        g = OccupancyGrid.__new__(OccupancyGrid)
        g.cfg = self.cfg
        g._anchor = self._anchor
        g._tiles = dict(self._tiles)
        g._bounds = self._bounds
        g._occ_cache = self._occ_cache
        g.n_scans = self.n_scans
        return g

    def tiles(self) -> Mapping[tuple[int, int], NDArray[np.float32]]:
        """The tiles by (tile row, tile col) (global cell row // chunk_cells, col // chunk_cells), read-only.

        A tile array is never written once it is in the map (an update swaps in a new one), so a
        reader may keep one and compare identities to find the tiles changed since."""
        return types.MappingProxyType(self._tiles)

    @property
    def n_tiles(self) -> int:
        return len(self._tiles)

    def memory_bytes(self) -> int:
        """Bytes of cell data this grid references (tiles shared with copies are counted in each)."""
        return sum(t.nbytes for t in self._tiles.values())

    # ------------------------------------------------------------------ dense views

    def log_odds(self) -> NDArray[np.float32]:
        """(ny, nx) float32 log-odds over :attr:`shape`, row index growing with y; unknown cells 0."""
        if self._bounds is None:
            return np.zeros((0, 0), dtype=np.float32)
        chunk = self.cfg.chunk_cells
        r0, r1, c0, c1 = self._bounds
        tr0, tr1, tc0, tc1 = r0 // chunk, r1 // chunk, c0 // chunk, c1 // chunk
        dense = self._gather(tr0, tr1, tc0, tc1)
        a, b = r0 - tr0 * chunk, c0 - tc0 * chunk
        return dense[a : a + (r1 - r0 + 1), b : b + (c1 - c0 + 1)].copy()

    def probability(self) -> FloatArray:
        """(ny, nx) occupancy probability 1 - 1 / (1 + exp(l)); unknown cells 0.5."""
        lo = self.log_odds().astype(np.float64)
        return np.asarray(1.0 / (1.0 + np.exp(-lo)), dtype=np.float64)

    def occupied_mask(self) -> BoolArray:
        """(ny, nx) probability > occ_threshold."""
        return np.asarray(self.log_odds() > logit(self.cfg.occ_threshold), dtype=np.bool_)

    def free_mask(self) -> BoolArray:
        """(ny, nx) probability < free_threshold."""
        return np.asarray(self.log_odds() < logit(self.cfg.free_threshold), dtype=np.bool_)

    def unknown_mask(self) -> BoolArray:
        """(ny, nx) neither occupied nor free (never observed, or observed without enough evidence)."""
        lo = self.log_odds()
        return np.asarray(
            (lo <= logit(self.cfg.occ_threshold)) & (lo >= logit(self.cfg.free_threshold)), dtype=np.bool_
        )

    def cell_centres_xy_m(self) -> tuple[FloatArray, FloatArray]:
        """World x (nx,) and y (ny,) m of the dense arrays' cell centres."""
        ny, nx = self.shape
        x0, y0 = self.origin_xy_m
        res = self.cfg.resolution_m
        xs = x0 + (np.arange(nx, dtype=np.float64) + 0.5) * res
        ys = y0 + (np.arange(ny, dtype=np.float64) + 0.5) * res
        return np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)

    def occupied_points_xy(self) -> FloatArray:
        """(K, 2) world x, y m of the centres of occupied cells, tile by tile (row-major within a tile).

        Tiles are immutable, so each tile's points are cached with it and shared by
        copies: a call after an insertion recomputes only the tiles it replaced.
        """
        chunk = self.cfg.chunk_cells
        res = self.cfg.resolution_m
        thr = logit(self.cfg.occ_threshold)
        cache: dict[tuple[int, int], tuple[NDArray[np.float32], FloatArray]] = {}
        parts = []
        for key, tile in self._tiles.items():
            hit = self._occ_cache.get(key)
            if hit is None or hit[0] is not tile:
                rows, cols = np.nonzero(tile > thr)
                x = self._anchor[0] + (key[1] * chunk + cols + 0.5) * res
                y = self._anchor[1] + (key[0] * chunk + rows + 0.5) * res
                hit = (tile, np.column_stack([x, y]).astype(np.float64))
            cache[key] = hit
            if hit[1].shape[0]:
                parts.append(hit[1])
        self._occ_cache = cache
        if not parts:
            return np.zeros((0, 2), dtype=np.float64)
        return np.concatenate(parts)

    def log_odds_at(self, points_xy_m: ArrayLike) -> NDArray[np.float32]:
        """(K,) log-odds of the cells holding world points (K, 2) m (0 where never observed)."""
        idx = self.cell_indices(points_xy_m)
        chunk = self.cfg.chunk_cells
        out = np.zeros(idx.shape[0], dtype=np.float32)
        tr = idx[:, 0] // chunk
        tc = idx[:, 1] // chunk
        for k in range(idx.shape[0]):
            tile = self._tiles.get((int(tr[k]), int(tc[k])))
            if tile is not None:
                out[k] = tile[idx[k, 0] - tr[k] * chunk, idx[k, 1] - tc[k] * chunk]
        return out


def shared_memory_bytes(grids: list[OccupancyGrid]) -> int:
    """Bytes of cell data referenced by a set of grids, each shared tile counted once."""
    seen: dict[int, int] = {}
    for g in grids:
        for t in g._tiles.values():
            seen[id(t)] = t.nbytes
    return sum(seen.values())
