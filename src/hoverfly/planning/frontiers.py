"""Frontier regions and localizability-aware frontier goals (Bachrach, He, Roy §5.4).

*Frontiers* (Yamauchi, "A frontier-based approach for autonomous exploration", CIRA
1997): free cells 8-adjacent to an unknown cell (everything outside the map counts as
unknown), grouped into 8-connected regions (``scipy.ndimage.label``).  Spurious
frontiers are filtered (paper §5.4) three ways: unknown cells within ``wall_gap_cells``
of an occupied cell count as wall (the small gaps occupancy maps leave in walls), small
enclosed unknown components (fewer than ``min_unknown_cells``, not reaching the map's
edge: the holes left between diverging beams far from the laser) count as known, and
regions of fewer than ``min_region_cells`` cells are dropped.

*Candidates*: in each region, ``samples_per_region`` poses are drawn uniformly among the
free cells outside the inflated obstacles (lethal core and margin band,
:attr:`~hoverfly.planning.costmap.Costmap.inflated`) whose distance to the region is in
[standoff_min_m, standoff_max_m] (back from the frontier into free space), keeping those
with a line of sight to at least one of ``visibility_samples`` of the region's cells; the
yaw points at the region's unknown side (the mean of the unit vectors to the unknown cells
next to the region) plus a Gaussian spread ``yaw_spread_rad``.  Cells farther than
``goal_clearance_m`` from every obstacle are preferred when the band has any: a goal at the
edge of a door jamb's inflation makes the vehicle turn tightly around the jamb.

*Simulated scans* (:func:`simulate_scan`): ``n_beams`` beams over ``fov_rad`` centred on
the yaw, cast on the current map by exact grid traversal (numba kernel
:func:`hoverfly.planning._kernels.cast_scans`, reference :func:`cast_scans_reference`): a
beam stops at the first occupied cell and at ``max_range_m`` (a planning range, shorter
than the laser's 30 m); it passes through unknown cells.

*I_UR* (:func:`information_unexplored`): the number of distinct unknown cells the
simulated beams enter before they stop, divided by the number of distinct cells the same
beams enter in a map that is all unknown (the most cells a scan can cover), so in [0, 1].

*I_SU* (:func:`sensor_uncertainty`, eq. 3-5 of the paper; Takeda and Latombe's sensor
uncertainty field, and Julier and Uhlmann's sigma points): with the pose covariance
Sigma (3, 3) (x m, y m, yaw rad) widened to Sigma + diag(s_xy^2, s_xy^2, s_yaw^2) (so a
very confident estimate still probes a useful neighbourhood) and its eigen-decomposition
Sigma = sum_k lambda_k e_k e_k^T, the 2n + 1 = 7 sigma points are x_0 = x and
x_{+-k} = x +- sigma_scale sqrt(lambda_k) e_k.  The scan z_0 is simulated at x_0 and z_j
at every sigma point.  Only the beams of z_0 that end on a known obstacle within range
are used (beams that end in unknown space or at max range carry no information about
the pose).  The likelihood of the centre scan at sigma point j is the Gaussian range model

    log p(z_0 | x_j) = -1/2 sum_b ((z_j,b - z_0,b) / range_sigma_m)^2

(a beam of z_j that ends at max range counts with the max range).  With the constant prior
of eq. 5 (uniform over the sigma points, H_prior = log 7), the posterior over the sigma
points is p_j = p(z_0 | x_j) / sum_i p(z_0 | x_i), its entropy H_post = -sum_j p_j log p_j,
and I_SU = 1 - H_post / H_prior in [0, 1]: 0 when no sigma point can be told from the
centre (no known structure in view), 1 when every sigma point can; a long featureless
corridor seen along its axis leaves the two along-axis points indistinguishable
(I_SU ~ 1 - log 3 / log 7 = 0.44).

*Goals* (:func:`choose_goals`): each region's goal is its candidate with the largest
``weight_ur I_UR + weight_su I_SU`` (the paper's I = I_UR + I_SU with unit weights).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from hoverfly.planning import _kernels
from hoverfly.planning.costmap import Costmap, GridView, obstacle_distance_m
from hoverfly.transform import wrap_angle
from hoverfly.validation import check_int, check_number

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class FrontierConfig:
    """Frontier extraction, candidate sampling and information scoring (module docstring)."""

    min_region_cells: int = 10
    wall_gap_cells: int = 1
    min_unknown_cells: int = 50
    samples_per_region: int = 12
    standoff_min_m: float = 0.3
    standoff_max_m: float = 1.5
    yaw_spread_rad: float = 0.4
    fov_rad: float = 1.5 * math.pi
    max_range_m: float = 8.0
    n_beams: int = 181
    range_sigma_m: float = 0.1
    sigma_scale: float = 1.0
    min_sigma_xy_m: float = 0.1
    min_sigma_yaw_rad: float = 0.05
    weight_ur: float = 1.0
    weight_su: float = 1.0
    visibility_samples: int = 16
    goal_clearance_m: float = 0.6
    goal_min_clearance_m: float = 0.0

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_int(n, "min_region_cells", self.min_region_cells, 1, 100_000)
        check_int(n, "wall_gap_cells", self.wall_gap_cells, 0, 10)
        check_int(n, "min_unknown_cells", self.min_unknown_cells, 0, 1_000_000)
        check_int(n, "samples_per_region", self.samples_per_region, 1, 10_000)
        check_number(n, "standoff_min_m", self.standoff_min_m, 0.0)
        check_number(n, "standoff_max_m", self.standoff_max_m, self.standoff_min_m, lo_open=True)
        check_number(n, "yaw_spread_rad", self.yaw_spread_rad, 0.0, math.pi)
        check_number(n, "fov_rad", self.fov_rad, 0.0, 2 * math.pi, lo_open=True)
        check_number(n, "max_range_m", self.max_range_m, 0.0, 100.0, lo_open=True)
        check_int(n, "n_beams", self.n_beams, 2, 10_000)
        check_number(n, "range_sigma_m", self.range_sigma_m, 0.0, lo_open=True)
        check_number(n, "sigma_scale", self.sigma_scale, 0.0, lo_open=True)
        check_number(n, "min_sigma_xy_m", self.min_sigma_xy_m, 0.0)
        check_number(n, "min_sigma_yaw_rad", self.min_sigma_yaw_rad, 0.0)
        check_number(n, "weight_ur", self.weight_ur, 0.0)
        check_number(n, "weight_su", self.weight_su, 0.0)
        check_int(n, "visibility_samples", self.visibility_samples, 0, 10_000)
        check_number(n, "goal_clearance_m", self.goal_clearance_m, 0.0)
        check_number(n, "goal_min_clearance_m", self.goal_min_clearance_m, 0.0)

    def beam_angles_rad(self) -> FloatArray:
        """(n_beams,) beam angles relative to the yaw, evenly over [-fov/2, fov/2]."""
        return np.linspace(-0.5 * self.fov_rad, 0.5 * self.fov_rad, self.n_beams)


@dataclass(frozen=True)
class FrontierRegion:
    """One frontier region: ``cells_rc`` (K, 2) its free cells, ``unknown_rc`` (M, 2) the unknown
    cells 8-adjacent to them (may lie just outside the map), ``centroid_xy`` (2,) m."""

    region_id: int
    cells_rc: IntArray
    unknown_rc: IntArray
    centroid_xy: FloatArray

    @property
    def size_cells(self) -> int:
        return int(self.cells_rc.shape[0])


@dataclass(frozen=True)
class SimulatedScan:
    """A scan simulated on the map: ``ranges_m`` (N,) (max range where no hit), ``hit`` (N,) ended on an
    occupied cell, ``angles_rad`` (N,) relative to the pose's yaw, ``n_unknown_cells`` distinct unknown
    cells entered."""

    ranges_m: FloatArray
    hit: BoolArray
    angles_rad: FloatArray
    n_unknown_cells: int


@dataclass(frozen=True)
class SensorUncertainty:
    """I_SU and what it was computed from: ``sigma_points_xyt`` (7, 3), ``posterior`` (7,) over them
    (index 0 = the pose), ``n_informative_beams`` beams of the centre scan on known obstacles."""

    i_su: float
    sigma_points_xyt: FloatArray
    posterior: FloatArray
    n_informative_beams: int


@dataclass(frozen=True)
class FrontierGoal:
    """A region's best candidate: ``pose_xyt`` (3,) (x m, y m, yaw rad, map frame), its I_UR, I_SU and
    score, the region's id, size (cells) and centroid (2,) m, straight-line ``distance_m`` from the vehicle."""

    pose_xyt: FloatArray
    region_id: int
    i_ur: float
    i_su: float
    score: float
    region_size_cells: int
    region_centroid_xy: FloatArray
    distance_m: float


# ---------------------------------------------------------------------------------- frontiers


def _dilate(mask: BoolArray, k: int) -> BoolArray:
    """Cells within Chebyshev distance k of a True cell (numba, :func:`_dilate_reference` is scipy's)."""
    return np.asarray(_kernels.dilate_square(np.ascontiguousarray(mask, dtype=np.bool_), k), dtype=np.bool_)


def _dilate_reference(mask: BoolArray, k: int) -> BoolArray:
    size = 2 * k + 1
    return np.asarray(ndimage.binary_dilation(mask, structure=np.ones((size, size), dtype=bool)), dtype=np.bool_)


def _open_unknown(view: GridView, cfg: FrontierConfig, dilate: Callable[[BoolArray, int], BoolArray]) -> BoolArray:
    unk = view.unknown
    if cfg.wall_gap_cells > 0 and view.occupied.any():
        unk = unk & ~dilate(view.occupied, cfg.wall_gap_cells)
    pad = np.pad(unk, 1, constant_values=True)
    if cfg.min_unknown_cells > 1:
        labels, n = ndimage.label(pad, structure=_EIGHT)
        flat = labels.ravel()
        sizes = np.bincount(flat[flat > 0], minlength=n + 1)  # (bincount is slow on the many zeros)
        small = sizes < cfg.min_unknown_cells
        small[0] = False
        small[labels[0, 0]] = False  # the component of the padding: reaches the edge
        if small.any():
            pad = pad & ~small[labels]
    return np.asarray(pad, dtype=np.bool_)


def open_unknown(view: GridView, cfg: FrontierConfig | None = None) -> BoolArray:
    """(ny + 2, nx + 2) the unknown cells that count for frontiers, padded by one unknown cell on each side.

    Unknown cells within ``wall_gap_cells`` (Chebyshev distance) of an occupied cell are
    taken as wall (closing the small gaps an occupancy map leaves in walls), and unknown
    components (8-connected) of fewer than ``min_unknown_cells`` cells that do not reach
    the map's edge are taken as known (the holes left between diverging beams).
    """
    return _open_unknown(view, cfg or FrontierConfig(), _dilate)


def frontier_mask(view: GridView, cfg: FrontierConfig | None = None) -> BoolArray:
    """(ny, nx) free cells 8-adjacent to an open unknown cell (:func:`open_unknown`; outside the map counts)."""
    near = _dilate(open_unknown(view, cfg), 1)[1:-1, 1:-1]
    return np.asarray(view.free & near, dtype=np.bool_)


def extract_frontiers(view: GridView, cfg: FrontierConfig | None = None) -> list[FrontierRegion]:
    """Frontier regions of ``view`` with at least ``cfg.min_region_cells`` cells, largest first.

    Each region's cells and unknown neighbours are listed in row-major order.  One pass over the
    whole map (the 8 neighbour offsets of every labelled cell), not one per region;
    :func:`extract_frontiers_reference` is the region-by-region scipy version, compared by a test.
    """
    cfg = cfg or FrontierConfig()
    unk_pad = open_unknown(view, cfg)
    mask = view.free & _dilate(unk_pad, 1)[1:-1, 1:-1]
    labels, n = ndimage.label(mask, structure=_EIGHT)
    if n == 0:
        return []
    flat_labels = labels.ravel()
    sizes = np.bincount(flat_labels[flat_labels > 0], minlength=n + 1)
    keep = sizes >= cfg.min_region_cells
    keep[0] = False
    if not keep.any():
        return []
    ny, nx = labels.shape
    flat = np.flatnonzero(flat_labels)
    lab_of = flat_labels[flat]
    flat, lab_of = flat[keep[lab_of]], lab_of[keep[lab_of]]
    order = np.argsort(lab_of, kind="stable")
    cells_all = np.column_stack(np.divmod(flat[order], nx)).astype(np.int64)
    cell_bounds = np.searchsorted(lab_of[order], np.arange(n + 2))
    # Unknown neighbours: (label, padded flat index) of every open unknown cell 8-adjacent to a kept cell.
    pw = nx + 2
    cell_lab = lab_of[order].astype(np.int64)
    keys = []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            pr = cells_all[:, 0] + 1 + dr
            pc = cells_all[:, 1] + 1 + dc
            hit = unk_pad[pr, pc]
            keys.append(cell_lab[hit] * (pw * (ny + 2)) + pr[hit] * pw + pc[hit])
    uk = np.unique(np.concatenate(keys))
    u_lab, u_idx = np.divmod(uk, pw * (ny + 2))
    unk_bounds = np.searchsorted(u_lab, np.arange(n + 2))
    out = []
    for lab in np.flatnonzero(keep):
        cells = cells_all[cell_bounds[lab] : cell_bounds[lab + 1]]
        idx = u_idx[unk_bounds[lab] : unk_bounds[lab + 1]]
        pr, pc = np.divmod(idx, pw)
        out.append(
            FrontierRegion(
                region_id=int(lab),
                cells_rc=cells,
                unknown_rc=np.column_stack([pr - 1, pc - 1]).astype(np.int64),
                centroid_xy=np.asarray(view.centre_of(cells).mean(axis=0), dtype=np.float64),
            )
        )
    out.sort(key=lambda g: -g.size_cells)
    return out


def extract_frontiers_reference(view: GridView, cfg: FrontierConfig | None = None) -> list[FrontierRegion]:
    """:func:`extract_frontiers` region by region with scipy's binary dilation (the reference)."""
    cfg = cfg or FrontierConfig()
    unk_pad = _open_unknown(view, cfg, _dilate_reference)
    mask = view.free & _dilate_reference(unk_pad, 1)[1:-1, 1:-1]
    labels, n = ndimage.label(mask, structure=_EIGHT)
    if n == 0:
        return []
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    out = []
    for lab, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None or sizes[lab] < cfg.min_region_cells:
            continue
        cells = (np.argwhere(labels[sl] == lab) + np.array([sl[0].start, sl[1].start])).astype(np.int64)
        r0, c0 = cells.min(axis=0)
        r1, c1 = cells.max(axis=0)
        # Unknown neighbours, in padded coordinates (pad = 1) over the region's box grown by 1.
        sub = np.zeros((r1 - r0 + 3, c1 - c0 + 3), dtype=bool)
        sub[cells[:, 0] - r0 + 1, cells[:, 1] - c0 + 1] = True
        grown = ndimage.binary_dilation(sub, structure=_EIGHT)
        unk_box = unk_pad[r0 : r1 + 3, c0 : c1 + 3]
        unk = np.argwhere(grown & unk_box).astype(np.int64) + np.array([r0 - 1, c0 - 1])
        out.append(
            FrontierRegion(
                region_id=lab,
                cells_rc=cells,
                unknown_rc=unk,
                centroid_xy=np.asarray(view.centre_of(cells).mean(axis=0), dtype=np.float64),
            )
        )
    out.sort(key=lambda g: -g.size_cells)
    return out


def unknown_side_yaw(region: FrontierRegion, view: GridView, p_xy: FloatArray) -> FloatArray:
    """(K,) yaw (rad) of the mean unit vector from each point (K, 2) to the region's unknown cells."""
    unk = region.unknown_rc
    if unk.shape[0] > 256:
        unk = unk[np.linspace(0, unk.shape[0] - 1, 256).astype(np.int64)]
    target = view.centre_of(unk) if unk.shape[0] else view.centre_of(region.cells_rc)
    d = target[None, :, :] - p_xy[:, None, :]
    norm = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9)
    u = (d / norm[..., None]).mean(axis=1)
    return np.asarray(np.arctan2(u[:, 1], u[:, 0]), dtype=np.float64)


def sample_candidates(
    region: FrontierRegion,
    view: GridView,
    costmap: Costmap,
    n: int,
    rng: np.random.Generator,
    cfg: FrontierConfig | None = None,
) -> FloatArray:
    """Up to ``n`` candidate poses (K, 3) (x m, y m, yaw rad) for ``region`` (see the module docstring).

    Candidates that see none of ``visibility_samples`` of the region's cells (evenly spread;
    a straight line of sight touching no occupied cell) are dropped.
    When no free cell outside the inflated obstacles lies in the standoff band, cells closer than
    ``standoff_min_m`` (the region's own cells included) are used; (0, 3) when none at all.
    """
    cfg = cfg or FrontierConfig()
    res = view.resolution_m
    k = math.ceil(cfg.standoff_max_m / res) + 1
    ny, nx = view.shape
    r0, c0 = np.maximum(region.cells_rc.min(axis=0) - k, 0)
    r1, c1 = np.minimum(region.cells_rc.max(axis=0) + k + 1, (ny, nx))
    sub = np.ones((r1 - r0, c1 - c0), dtype=bool)
    sub[region.cells_rc[:, 0] - r0, region.cells_rc[:, 1] - c0] = False
    d = obstacle_distance_m(~sub, res)
    inflation = costmap.cfg.inflation_m + 1e-9
    clear = np.isfinite(costmap.cost[r0:r1, c0:c1]) & (costmap.distance_m[r0:r1, c0:c1] > inflation)
    ok = view.free[r0:r1, c0:c1] & clear
    band = ok & (d >= cfg.standoff_min_m) & (d <= cfg.standoff_max_m)
    # Prefer cells with goal_clearance_m from obstacles (not at the edge of a door jamb's inflation).
    roomy = band & (costmap.distance_m[r0:r1, c0:c1] > cfg.goal_clearance_m)
    if roomy.any():
        band = roomy
    elif not band.any():
        band = ok & (d <= cfg.standoff_max_m)
    if not band.any() and cfg.goal_min_clearance_m > 0.0:
        # A frontier in clutter or behind a narrow door: no free cell clears the whole inflation, so take
        # those that clear goal_min_clearance_m (the margin band is costly but traversable).
        near = np.isfinite(costmap.cost[r0:r1, c0:c1]) & (costmap.distance_m[r0:r1, c0:c1] > cfg.goal_min_clearance_m)
        band = view.free[r0:r1, c0:c1] & near & (d <= cfg.standoff_max_m)
    rc = np.argwhere(band).astype(np.int64) + np.array([r0, c0])
    if rc.shape[0] == 0:
        return np.zeros((0, 3))
    # Three times as many draws as needed when the line-of-sight test below may drop some.
    draws = min(n * (3 if cfg.visibility_samples > 0 else 1), rc.shape[0])
    pick = rc[np.sort(rng.choice(rc.shape[0], size=draws, replace=False))]
    if cfg.visibility_samples > 0:
        # A candidate must see part of its frontier: free cells behind a wall (a map whose scans
        # were placed a few centimetres apart draws walls thick, with free cells on their far side)
        # border unknown space that no pose in the corridor can observe.
        cells = region.cells_rc
        if cells.shape[0] > cfg.visibility_samples:
            cells = cells[np.linspace(0, cells.shape[0] - 1, cfg.visibility_samples).astype(np.int64)]
        blocked = np.where(view.occupied[r0:r1, c0:c1], math.inf, 0.0)
        src = np.ascontiguousarray((pick - np.array([r0, c0]))[:, ::-1] + 0.5, dtype=np.float64)
        dst = np.ascontiguousarray((cells - np.array([r0, c0]))[:, ::-1] + 0.5, dtype=np.float64)
        pick = pick[_kernels.visible_counts(blocked, src, dst) > 0]
        if pick.shape[0] == 0:
            return np.zeros((0, 3))
    if pick.shape[0] > n:
        pick = pick[np.sort(rng.choice(pick.shape[0], size=n, replace=False))]
    xy = view.centre_of(pick)
    yaw = unknown_side_yaw(region, view, xy) + rng.normal(0.0, cfg.yaw_spread_rad, xy.shape[0])
    yaw = wrap_angle(yaw)
    return np.column_stack([xy, yaw])


# ---------------------------------------------------------------------------------- scans


def cast_scans_reference(
    occupied: BoolArray, unknown: BoolArray, poses: FloatArray, rel_angles: FloatArray, max_range_cells: float
) -> tuple[FloatArray, BoolArray, IntArray]:
    """Numpy reference of :func:`hoverfly.planning._kernels.cast_scans` (same arguments and results).

    Each beam's cells come from sorting all its grid-line crossings (x = integer and
    y = integer) up to max range: the cell of each crossing interval's midpoint.
    """
    ny, nx = occupied.shape
    p_n, n = poses.shape[0], rel_angles.shape[0]
    ranges = np.full((p_n, n), float(max_range_cells))
    hits = np.zeros((p_n, n), dtype=bool)
    counts = np.zeros(p_n, dtype=np.int64)
    for p in range(p_n):
        sx, sy, yaw = poses[p]
        seen: set[tuple[int, int]] = set()
        for i in range(n):
            a = yaw + rel_angles[i]
            dx, dy = math.cos(a), math.sin(a)
            r, c = math.floor(sy), math.floor(sx)
            if not (0 <= r < ny and 0 <= c < nx):
                continue
            if unknown[r, c]:
                seen.add((r, c))
            ts = []
            for d, s in ((dx, sx), (dy, sy)):
                if d != 0.0:
                    first = math.floor(s) + 1 if d > 0 else math.ceil(s) - 1
                    last = s + d * max_range_cells
                    lines = (
                        np.arange(first, math.floor(last) + 1) if d > 0 else np.arange(first, math.ceil(last) - 1, -1)
                    )
                    ts.append((lines - s) / d)
            t_all = np.unique(np.concatenate([*ts, np.array([0.0])]))
            t_all = t_all[t_all < max_range_cells]
            t_next = np.append(t_all[1:], max_range_cells)
            for t0, t1 in zip(t_all[1:], t_next[1:], strict=True):
                tm = 0.5 * (t0 + t1)
                rr, cc = math.floor(sy + dy * tm), math.floor(sx + dx * tm)
                if not (0 <= rr < ny and 0 <= cc < nx):
                    break
                if occupied[rr, cc]:
                    ranges[p, i] = t0
                    hits[p, i] = True
                    break
                if unknown[rr, cc]:
                    seen.add((rr, cc))
        counts[p] = len(seen)
    return ranges, hits, counts


def visible_counts_reference(blocked: FloatArray, src: FloatArray, dst: FloatArray) -> IntArray:
    """Plain-Python reference of :func:`hoverfly.planning._kernels.visible_counts` (same arguments, result)."""
    from hoverfly.planning.dp import segment_max_cost_reference

    out = np.zeros(src.shape[0], dtype=np.int64)
    for i, (sx, sy) in enumerate(src):
        for ex, ey in dst:
            if math.isfinite(segment_max_cost_reference(blocked, (float(sx), float(sy)), (float(ex), float(ey)))):
                out[i] += 1
    return out


def _window(view: GridView, poses_xyt: FloatArray, range_cells: int) -> tuple[BoolArray, BoolArray, FloatArray]:
    """Occupied and unknown masks over the poses' box grown by ``range_cells`` (outside the map: unknown),
    and the poses in the window's cell units."""
    res = view.resolution_m
    pc = (poses_xyt[:, :2] - np.asarray(view.origin_xy_m)) / res  # (x, y) in map cells
    c_lo = math.floor(pc[:, 0].min()) - range_cells - 2
    c_hi = math.floor(pc[:, 0].max()) + range_cells + 3
    r_lo = math.floor(pc[:, 1].min()) - range_cells - 2
    r_hi = math.floor(pc[:, 1].max()) + range_cells + 3
    ny, nx = view.shape
    occ = np.zeros((r_hi - r_lo, c_hi - c_lo), dtype=np.bool_)
    unk = np.ones((r_hi - r_lo, c_hi - c_lo), dtype=np.bool_)
    a0, a1 = max(r_lo, 0), min(r_hi, ny)
    b0, b1 = max(c_lo, 0), min(c_hi, nx)
    if a0 < a1 and b0 < b1:
        occ[a0 - r_lo : a1 - r_lo, b0 - c_lo : b1 - c_lo] = view.occupied[a0:a1, b0:b1]
        unk[a0 - r_lo : a1 - r_lo, b0 - c_lo : b1 - c_lo] = view.unknown[a0:a1, b0:b1]
    local = np.column_stack([pc[:, 0] - c_lo, pc[:, 1] - r_lo, poses_xyt[:, 2]])
    return occ, unk, np.ascontiguousarray(local, dtype=np.float64)


def _cast(view: GridView, poses_xyt: FloatArray, cfg: FrontierConfig) -> tuple[FloatArray, BoolArray, IntArray]:
    res = view.resolution_m
    range_cells = cfg.max_range_m / res
    occ, unk, local = _window(view, poses_xyt, math.ceil(range_cells))
    ranges, hit, counts = _kernels.cast_scans(occ, unk, local, cfg.beam_angles_rad(), float(range_cells))
    return ranges * res, hit, counts


def _pose3(pose_xyt: ArrayLike, where: str) -> FloatArray:
    p = np.asarray(pose_xyt, dtype=np.float64).reshape(-1)
    if p.shape[0] != 3 or not np.all(np.isfinite(p)):
        raise ValueError(f"{where}: pose_xyt must be 3 finite numbers (x m, y m, yaw rad), got {pose_xyt!r}")
    return p


def simulate_scan(view: GridView, pose_xyt: ArrayLike, cfg: FrontierConfig | None = None) -> SimulatedScan:
    """The scan (see the module docstring) that the laser would return at ``pose_xyt`` on the current map."""
    cfg = cfg or FrontierConfig()
    p = _pose3(pose_xyt, "simulate_scan")
    ranges, hit, counts = _cast(view, p[None, :], cfg)
    return SimulatedScan(ranges[0], hit[0], cfg.beam_angles_rad(), int(counts[0]))


@functools.lru_cache(maxsize=32)
def max_scan_cells(cfg: FrontierConfig, resolution_m: float) -> int:
    """Distinct cells the simulated beams enter in an all-unknown map: the I_UR normaliser."""
    k = math.ceil(cfg.max_range_m / resolution_m) + 3
    size = 2 * k + 1
    occ = np.zeros((size, size), dtype=np.bool_)
    unk = np.ones((size, size), dtype=np.bool_)
    pose = np.array([[k + 0.5, k + 0.5, 0.0]])
    _, _, counts = _kernels.cast_scans(occ, unk, pose, cfg.beam_angles_rad(), cfg.max_range_m / resolution_m)
    return max(int(counts[0]), 1)


def _i_ur(count: float, cfg: FrontierConfig, resolution_m: float) -> float:
    return float(min(count / max_scan_cells(cfg, resolution_m), 1.0))


def information_unexplored(view: GridView, pose_xyt: ArrayLike, cfg: FrontierConfig | None = None) -> float:
    """I_UR in [0, 1] at ``pose_xyt``: unknown cells the simulated scan enters over the most it can enter."""
    cfg = cfg or FrontierConfig()
    scan = simulate_scan(view, pose_xyt, cfg)
    return _i_ur(scan.n_unknown_cells, cfg, view.resolution_m)


def _sigma_steps(cov_xyt: ArrayLike, cfg: FrontierConfig) -> FloatArray:
    """(6, 3) offsets +- sigma_scale sqrt(lambda_k) e_k of the widened covariance, widest axis first."""
    cov = np.asarray(cov_xyt, dtype=np.float64)
    if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
        raise ValueError(f"sigma_points: cov_xyt must be a finite (3, 3) covariance (x, y, yaw), got shape {cov.shape}")
    cov = 0.5 * (cov + cov.T) + np.diag([cfg.min_sigma_xy_m**2, cfg.min_sigma_xy_m**2, cfg.min_sigma_yaw_rad**2])
    lam, vec = np.linalg.eigh(cov)
    if lam.min() < -1e-12 * max(1.0, float(lam.max())):
        raise ValueError(f"sigma_points: cov_xyt is not positive semi-definite (eigenvalues {lam})")
    lam, vec = lam[::-1], vec[:, ::-1]  # widest axis first
    steps = (cfg.sigma_scale * np.sqrt(np.maximum(lam, 0.0)))[None, :] * vec  # column k: sigma step k
    return np.asarray([s * steps[:, k] for k in range(3) for s in (1.0, -1.0)], dtype=np.float64)


def sigma_points(pose_xyt: ArrayLike, cov_xyt: ArrayLike, cfg: FrontierConfig | None = None) -> FloatArray:
    """(7, 3) the pose, then pose +- sigma_scale sqrt(lambda_k) e_k of the widened covariance, widest axis first."""
    cfg = cfg or FrontierConfig()
    p = _pose3(pose_xyt, "sigma_points")
    return np.vstack([p, p + _sigma_steps(cov_xyt, cfg)])


def _posterior(ranges: FloatArray, hit: BoolArray, cfg: FrontierConfig) -> tuple[float, FloatArray, int]:
    """I_SU, posterior (J,), informative beam count from ranges (J, N) / hit (J, N) of the sigma-point scans."""
    use = hit[0]
    m = int(use.sum())
    j = ranges.shape[0]
    if m == 0:
        return 0.0, np.full(j, 1.0 / j), 0
    err = (ranges[:, use] - ranges[0, use][None, :]) / cfg.range_sigma_m
    loglik = -0.5 * np.sum(err * err, axis=1)
    w = np.exp(loglik - loglik.max())
    post = w / w.sum()
    nz = post[post > 0.0]
    h_post = float(-np.sum(nz * np.log(nz)))
    return float(np.clip(1.0 - h_post / math.log(j), 0.0, 1.0)), post, m


def sensor_uncertainty(
    view: GridView, pose_xyt: ArrayLike, cov_xyt: ArrayLike, cfg: FrontierConfig | None = None
) -> SensorUncertainty:
    """I_SU at ``pose_xyt`` for pose covariance ``cov_xyt`` (3, 3), with what it was computed from."""
    cfg = cfg or FrontierConfig()
    pts = sigma_points(pose_xyt, cov_xyt, cfg)
    ranges, hit, _ = _cast(view, pts, cfg)
    i_su, post, m = _posterior(ranges, hit, cfg)
    return SensorUncertainty(i_su, pts, post, m)


def information_localization(
    view: GridView, pose_xyt: ArrayLike, cov_xyt: ArrayLike, cfg: FrontierConfig | None = None
) -> float:
    """I_SU in [0, 1] (paper eq. 3-5, computed as in the module docstring)."""
    return sensor_uncertainty(view, pose_xyt, cov_xyt, cfg).i_su


def score_candidates(
    view: GridView, candidates_xyt: FloatArray, cov_xyt: ArrayLike, cfg: FrontierConfig | None = None
) -> tuple[FloatArray, FloatArray]:
    """I_UR (K,) and I_SU (K,) of candidate poses (K, 3) for pose covariance ``cov_xyt`` (3, 3).

    One kernel call casts the 7 sigma-point scans of every candidate on one map window.
    """
    cfg = cfg or FrontierConfig()
    cand = np.asarray(candidates_xyt, dtype=np.float64).reshape(-1, 3)
    k = cand.shape[0]
    if k == 0:
        return np.zeros(0), np.zeros(0)
    steps = _sigma_steps(cov_xyt, cfg)
    pts = (cand[:, None, :] + np.vstack([np.zeros(3), steps])[None, :, :]).reshape(-1, 3)
    ranges, hit, counts = _cast(view, pts, cfg)
    ranges = ranges.reshape(k, 7, -1)
    hit = hit.reshape(k, 7, -1)
    i_ur = np.array([_i_ur(float(c), cfg, view.resolution_m) for c in counts.reshape(k, 7)[:, 0]])
    i_su = np.array([_posterior(ranges[i], hit[i], cfg)[0] for i in range(k)])
    return i_ur, i_su


def choose_goals(
    view: GridView,
    costmap: Costmap,
    pose_xyt: ArrayLike,
    cov_xyt: ArrayLike,
    cfg: FrontierConfig | None = None,
    rng: np.random.Generator | None = None,
    regions: list[FrontierRegion] | None = None,
) -> list[FrontierGoal]:
    """One goal per frontier region: its candidate maximising weight_ur I_UR + weight_su I_SU.

    ``pose_xyt`` is the vehicle's pose (only used for ``FrontierGoal.distance_m``);
    ``regions`` defaults to :func:`extract_frontiers` of ``view``.  Regions without a
    free candidate outside the inflated obstacles get no goal.  Sorted by region size, largest first.
    """
    cfg = cfg or FrontierConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    p = _pose3(pose_xyt, "choose_goals")
    regions = extract_frontiers(view, cfg) if regions is None else regions
    goals = []
    for region in regions:
        cand = sample_candidates(region, view, costmap, cfg.samples_per_region, rng, cfg)
        if cand.shape[0] == 0:
            continue
        goals.append(best_candidate(view, region, cand, p, cov_xyt, cfg))
    return goals


def best_candidate(
    view: GridView,
    region: FrontierRegion,
    candidates_xyt: FloatArray,
    pose_xyt: ArrayLike,
    cov_xyt: ArrayLike,
    cfg: FrontierConfig | None = None,
) -> FrontierGoal:
    """The :class:`FrontierGoal` of ``region``: its candidate (K >= 1, 3) maximising weight_ur I_UR + weight_su I_SU."""
    cfg = cfg or FrontierConfig()
    p = _pose3(pose_xyt, "best_candidate")
    cand = np.asarray(candidates_xyt, dtype=np.float64).reshape(-1, 3)
    if cand.shape[0] == 0:
        raise ValueError(f"best_candidate: region {region.region_id} has no candidates")
    i_ur, i_su = score_candidates(view, cand, cov_xyt, cfg)
    score = cfg.weight_ur * i_ur + cfg.weight_su * i_su
    b = int(np.argmax(score))
    return FrontierGoal(
        pose_xyt=cand[b].copy(),
        region_id=region.region_id,
        i_ur=float(i_ur[b]),
        i_su=float(i_su[b]),
        score=float(score[b]),
        region_size_cells=region.size_cells,
        region_centroid_xy=region.centroid_xy,
        distance_m=float(np.hypot(*(cand[b, :2] - p[:2]))),
    )
