"""Olson's measurement likelihood as a lookup table (paper §5.1; Olson, "Real-time
correlative scan matching", ICRA 2009).

The reference (one scan, or a local map of keyframe scans in a common frame) is reduced
to piece-wise linear contours: consecutive points of a scan closer than ``contour_gap_m``
(or than ``contour_gap_ratio`` beam spacings, for surfaces seen at grazing incidence) are
joined into a chain, and each chain is simplified by Douglas-Peucker with tolerance
``contour_tolerance_m``.  A scan point at distance d from the nearest contour has
likelihood proportional to exp(-d / sigma) (paper §5.1), floored at ``score_floor`` of
the on-contour value, so a point that sees something the reference did not (occlusion,
3D effects, new area) costs a bounded amount.  The table stores the per-point
log-likelihood l(d) = max(-d / sigma, ln score_floor) nats, quantized linearly to
0..QMAX (QMAX on a contour, 0 at and beyond the floor distance d_sat = -sigma ln
score_floor), in uint8 cells of ``table_resolution_m``, each holding the value at the
cell's centre.  Integer cells make a pose's score an exact integer sum, so every search
order gives the same number and branch and bound can be exact.

For the multi-resolution search the table also carries a pyramid of max-tables (Olson
2009: a coarse score bounds every fine score inside it).  Level k bounds a block of 2^k x
2^k translation steps, whose candidates read, for a point at cell u, the cells u + a m,
0 <= a < 2^k (m = step / resolution cells per step).  Levels 1..3 are sliding maxima at
full resolution: L_k[u] = max(L_{k-1}[u], L_{k-1}[u + 2^(k-1) m]) per axis, so L_k[u] is
the maximum over exactly those cells.  Above level 3 a level is stored at a stride of s_k
= 2^(k-3) cells: D_k[b] = max of L_k over the block [b s_k, (b + 1) s_k), which bounds
L_k at any u in the block, so a lookup at b = floor(u / s_k) is still an upper bound (at
most s_k / (2^k m) = 1/8 looser).  D_k follows from D_{k-1} exactly: D_k[b] = max of
D_{k-1} at 2b, 2b + 1, 2b + c, 2b + 1 + c per axis, c = 2^(k-1) m / s_{k-1}.  The strided
levels are small enough to stay in cache, which is what makes the top of the search
fast, and they cost little to build.

Deviation from Olson: he rasterizes a Gaussian-blurred (exp(-d^2 / sigma^2)) cost; the
paper (§5.1) gives exp(-d / sigma), which is what this table holds.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.scan_matching import _kernels
from hoverfly.scan_matching.config import MatchConfig

FloatArray = NDArray[np.float64]
QMAX = 255
# A table larger than this many cells (per level) is refused: the reference spans too much for the resolution.
MAX_TABLE_CELLS = 100_000_000
# Levels 1..FULL_RES_LEVELS of the max-table pyramid are stored at full resolution; level k
# above them at a stride of 2^(k - FULL_RES_LEVELS) cells (see the module docstring).
FULL_RES_LEVELS = 3


@dataclass(frozen=True)
class SegmentIndex:
    """The contour segments (S, 4) [x0, y0, x1, y1] m and a bucket grid listing, per bucket of
    ``bucket_m`` from ``origin_xy_m``, the segments within ``pad_m`` of it (CSR ``offsets``, ``ids``),
    so that the nearest segment within pad_m of any point is found in the point's own bucket."""

    segments: FloatArray
    origin_xy_m: tuple[float, float]
    bucket_m: float
    shape: tuple[int, int]
    pad_m: float
    offsets: NDArray[np.int64]
    ids: NDArray[np.int32]
    packed: FloatArray  # (len(ids), 5): each listed segment as [x0, y0, dx, dy, length^2], bucket by bucket

    @staticmethod
    def build(segments: FloatArray, pad_m: float, bucket_m: float) -> SegmentIndex:
        segs = np.ascontiguousarray(segments, dtype=np.float64)
        lo = np.minimum(segs[:, 0:2].min(axis=0), segs[:, 2:4].min(axis=0)) - pad_m
        hi = np.maximum(segs[:, 0:2].max(axis=0), segs[:, 2:4].max(axis=0)) + pad_m
        nbx = int((hi[0] - lo[0]) // bucket_m) + 1
        nby = int((hi[1] - lo[1]) // bucket_m) + 1
        ox, oy = float(lo[0]), float(lo[1])
        offsets, ids = _kernels.segment_buckets(segs, ox, oy, bucket_m, nbx, nby, pad_m)
        packed = _kernels.pack_buckets(segs, ids)
        return SegmentIndex(segs, (ox, oy), bucket_m, (nbx, nby), pad_m, offsets, ids, packed)

    def nearest(self, xy_m: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Distances (K,) m and closest points (K, 2) of points (K, 2) to their nearest segment within pad_m, or inf."""
        p = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        d = np.full(p.shape[0], np.inf)
        c = np.zeros((p.shape[0], 2))
        for k in range(p.shape[0]):
            d[k], c[k, 0], c[k, 1], _ = _kernels.nearest_on_segments(
                p[k, 0], p[k, 1], self.packed, self.offsets, self.ids, *self.origin_xy_m, self.bucket_m, *self.shape
            )
        d[d >= self.pad_m] = np.inf
        return d, c


@dataclass(frozen=True)
class LikelihoodTable:
    """A rasterized likelihood (see the module docstring).

    The pyramid holds level 0, the table (H, W) uint8, then the max-tables of levels
    1..L for translations ``cells_per_step`` cells apart, level k (``level_shapes[k]``)
    at a stride of 2^``level_shifts[k]`` level-0 cells, all flattened into ``pyramid``
    from ``level_offsets[k]``.  Level-0 cell (u, v) covers x in [ox + u res, ox + (u + 1)
    res), y likewise, with (ox, oy) = ``origin_xy_m`` in the reference frame.
    """

    origin_xy_m: tuple[float, float]
    resolution_m: float
    sigma_m: float
    score_floor: float
    cells_per_step: int
    pyramid: NDArray[np.uint8]
    level_offsets: NDArray[np.int64]
    level_shapes: NDArray[np.int64]
    level_shifts: NDArray[np.int64]
    index: SegmentIndex
    n_points: int
    level_heights: NDArray[np.int64] = field(init=False, repr=False)
    level_widths: NDArray[np.int64] = field(init=False, repr=False)
    slot_widths: NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Contiguous copies for the kernels; slot_widths[s] is the row length of the levels at stride 2^s.
        object.__setattr__(self, "level_heights", np.ascontiguousarray(self.level_shapes[:, 0]))
        object.__setattr__(self, "level_widths", np.ascontiguousarray(self.level_shapes[:, 1]))
        slots = np.zeros(int(self.level_shifts.max()) + 1, dtype=np.int64)
        slots[self.level_shifts] = self.level_shapes[:, 1]
        object.__setattr__(self, "slot_widths", slots)

    @property
    def table(self) -> NDArray[np.uint8]:
        """The base level (H, W) uint8."""
        return self.level(0)

    def level(self, k: int) -> NDArray[np.uint8]:
        """Level k (H_k, W_k) uint8 of the pyramid (a view); cell (a, b) starts at level-0 cell (a, b) 2^shift_k."""
        h, w = (int(v) for v in self.level_shapes[k])
        o = int(self.level_offsets[k])
        return self.pyramid[o : o + h * w].reshape(h, w)

    @property
    def saturation_m(self) -> float:
        """Distance d_sat (m) at and beyond which a point scores the floor."""
        return -self.sigma_m * math.log(self.score_floor)

    @property
    def n_coarse_levels(self) -> int:
        return int(self.level_offsets.shape[0]) - 1

    @property
    def floor_nats(self) -> float:
        """Per-point log-likelihood of a point at or beyond the floor distance (nats, < 0)."""
        return math.log(self.score_floor)

    @property
    def nats_per_unit(self) -> float:
        """Log-likelihood (nats) of one table unit."""
        return -self.floor_nats / QMAX

    def log_likelihood_nats(self, score_units: float, n_points: int) -> float:
        """Log-likelihood (nats, <= 0, 0 if every point lies on a contour) of a summed score of n points."""
        return score_units * self.nats_per_unit + n_points * self.floor_nats

    def value_at(self, xy_m: ArrayLike) -> NDArray[np.int64]:
        """Base-table values (K,) at points (K, 2) of the reference frame (0 outside the table)."""
        p = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        inv = 1.0 / self.resolution_m
        u = np.floor((p[:, 0] - self.origin_xy_m[0]) * inv).astype(np.int64)
        v = np.floor((p[:, 1] - self.origin_xy_m[1]) * inv).astype(np.int64)
        h, w = self.table.shape
        inside = (u >= 0) & (u < h) & (v >= 0) & (v < w)
        out = np.zeros(p.shape[0], dtype=np.int64)
        out[inside] = self.table[u[inside], v[inside]]
        return out


def as_scans(reference: ArrayLike | Sequence[ArrayLike], where: str) -> list[FloatArray]:
    """One (M, 2) array or a sequence of them as a list of validated float arrays; errors name ``where``."""
    if isinstance(reference, np.ndarray) or not isinstance(reference, Sequence):
        scans = [np.asarray(reference, dtype=np.float64)]
    else:
        scans = [np.asarray(r, dtype=np.float64) for r in reference]
    for i, s in enumerate(scans):
        if s.ndim != 2 or s.shape[1] != 2:
            raise ValueError(f"{where}: reference scan {i} must have shape (M, 2), got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"{where}: reference scan {i} contains NaN or inf")
    return scans


def _stack(scans: list[FloatArray]) -> tuple[FloatArray, NDArray[np.bool_]]:
    pts = np.ascontiguousarray(np.concatenate(scans) if scans else np.zeros((0, 2)))
    start = np.zeros(pts.shape[0], dtype=np.bool_)
    k = 0
    for s in scans:
        if s.shape[0]:
            start[k] = True
        k += s.shape[0]
    return pts, start


def chain_starts(points: ArrayLike, contour_gap_m: float, contour_gap_ratio: float = 0.0) -> NDArray[np.bool_]:
    """(N,) bool: True where a contour chain starts in ordered points (N, 2) of one scan.

    Point i joins point i - 1 when they are closer than max(contour_gap_m,
    contour_gap_ratio * min(r_i, r_(i-1)) * |alpha_i - alpha_(i-1)|), with range r and
    bearing alpha measured from the frame's origin, which must be the scan's sensor.  The
    second term is the gap between the beams' hits on a surface seen at grazing
    incidence (ratio 10: down to asin(1/10) = 6° incidence), so that a far wall along a
    corridor stays one contour instead of isolated points, while a depth jump (whose
    length is many beam spacings) still breaks it.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not (contour_gap_m >= 0.0 and contour_gap_ratio >= 0.0):
        raise ValueError(
            f"chain_starts: contour_gap_m ({contour_gap_m}) and contour_gap_ratio ({contour_gap_ratio}) must be >= 0"
        )
    start = np.ones(p.shape[0], dtype=np.bool_)
    if p.shape[0] > 1:
        d = np.hypot(*np.diff(p, axis=0).T)
        limit = np.full(d.shape, float(contour_gap_m))
        if contour_gap_ratio > 0.0:
            r = np.hypot(p[:, 0], p[:, 1])
            da = np.abs(np.diff(np.unwrap(np.arctan2(p[:, 1], p[:, 0]))))
            limit = np.maximum(limit, contour_gap_ratio * np.minimum(r[1:], r[:-1]) * da)
        start[1:] = ~(d < limit)
    return start


def _starts(
    scans: list[FloatArray],
    contour_gap_m: float,
    contour_gap_ratio: float,
    starts: Sequence[ArrayLike] | None,
) -> NDArray[np.bool_]:
    if starts is None:
        per_scan = [chain_starts(s, contour_gap_m, contour_gap_ratio) for s in scans]
    else:
        if len(starts) != len(scans):
            raise ValueError(f"contour_segments: {len(starts)} chain-start masks for {len(scans)} scans")
        per_scan = []
        for i, (st, sc) in enumerate(zip(starts, scans, strict=True)):
            m = np.asarray(st, dtype=np.bool_).copy()
            if m.shape != (sc.shape[0],):
                raise ValueError(
                    f"contour_segments: chain-start mask {i} has shape {m.shape}, scan has {sc.shape[0]} points"
                )
            if m.size:
                m[0] = True
            per_scan.append(m)
    return np.concatenate(per_scan) if per_scan else np.zeros(0, dtype=np.bool_)


def contour_segments(
    reference: ArrayLike | Sequence[ArrayLike],
    contour_gap_m: float,
    contour_tolerance_m: float,
    contour_gap_ratio: float = 0.0,
    starts: Sequence[ArrayLike] | None = None,
) -> FloatArray:
    """Piece-wise linear contours (S, 4) [x0, y0, x1, y1] m of one or several ordered scans (each (M, 2)).

    Chains follow :func:`chain_starts` (each scan's points in a frame whose origin is its
    sensor), or the given per-scan ``starts`` masks; chains never join points of
    different scans.  Each chain is simplified by Douglas-Peucker with tolerance
    ``contour_tolerance_m``; a lone point is a zero-length segment.
    """
    if not contour_tolerance_m >= 0.0:
        raise ValueError(f"contour_segments: contour_tolerance_m ({contour_tolerance_m}) must be >= 0")
    scans = as_scans(reference, "contour_segments")
    pts, _ = _stack(scans)
    start = _starts(scans, contour_gap_m, contour_gap_ratio, starts)
    return _kernels.contour_segments(pts, start, math.inf, float(contour_tolerance_m))


def contour_segments_reference(
    reference: ArrayLike | Sequence[ArrayLike],
    contour_gap_m: float,
    contour_tolerance_m: float,
    contour_gap_ratio: float = 0.0,
    starts: Sequence[ArrayLike] | None = None,
) -> FloatArray:
    """Plain-Python reference of :func:`contour_segments` (recursive Douglas-Peucker)."""
    scans = as_scans(reference, "contour_segments_reference")
    pts, _ = _stack(scans)
    start = _starts(scans, contour_gap_m, contour_gap_ratio, starts)

    def dist(q: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
        d = b - a
        l2 = float(d @ d)
        t = np.clip(((q - a) @ d) / l2, 0.0, 1.0) if l2 > 0 else np.zeros(len(q))
        e = q - (a + t[:, None] * d)
        return np.asarray(np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2))

    def dp(chain: FloatArray) -> list[int]:
        if len(chain) <= 2:
            return list(range(len(chain)))
        d = dist(chain[1:-1], chain[0], chain[-1])
        k = int(np.argmax(d))
        if d[k] <= contour_tolerance_m:
            return [0, len(chain) - 1]
        left = dp(chain[: k + 2])
        right = dp(chain[k + 1 :])
        return left + [k + 1 + i for i in right[1:]]

    segs: list[list[float]] = []
    n = len(pts)
    a = 0
    while a < n:
        b = a + 1
        while b < n and not start[b]:
            b += 1
        chain = pts[a:b]
        if len(chain) == 1:
            segs.append([chain[0, 0], chain[0, 1], chain[0, 0], chain[0, 1]])
        else:
            keep = dp(chain)
            for i, j in itertools.pairwise(keep):
                segs.append([chain[i, 0], chain[i, 1], chain[j, 0], chain[j, 1]])
        a = b
    return np.array(segs, dtype=np.float64).reshape(-1, 4)


def rasterize_reference(
    segs: FloatArray, shape: tuple[int, int], origin_xy_m: tuple[float, float], resolution_m: float, dsat_m: float
) -> NDArray[np.uint8]:
    """Plain-numpy reference of the rasterizer: cell value round(QMAX (1 - d / dsat_m)) for d < dsat_m, else 0."""
    h, w = shape
    ox, oy = origin_xy_m
    res = resolution_m
    t = np.zeros((h, w), dtype=np.uint8)
    for x0, y0, x1, y1 in np.asarray(segs, dtype=np.float64):
        i0 = max(0, math.floor((min(x0, x1) - dsat_m - ox) / res))
        i1 = min(h - 1, math.floor((max(x0, x1) + dsat_m - ox) / res))
        j0 = max(0, math.floor((min(y0, y1) - dsat_m - oy) / res))
        j1 = min(w - 1, math.floor((max(y0, y1) + dsat_m - oy) / res))
        if i1 < i0 or j1 < j0:
            continue
        cx = ox + (np.arange(i0, i1 + 1) + 0.5) * res
        cy = oy + (np.arange(j0, j1 + 1) + 0.5) * res
        px, py = np.meshgrid(cx, cy, indexing="ij")
        dx, dy = x1 - x0, y1 - y0
        l2 = dx * dx + dy * dy
        tt = np.clip(((px - x0) * dx + (py - y0) * dy) / l2, 0.0, 1.0) if l2 > 0 else np.zeros_like(px)
        ex = px - (x0 + tt * dx)
        ey = py - (y0 + tt * dy)
        d = np.sqrt(ex * ex + ey * ey)
        q = np.where(d < dsat_m, np.floor(QMAX * (1.0 - d / dsat_m) + 0.5), 0.0).astype(np.uint8)
        view = t[i0 : i1 + 1, j0 : j1 + 1]
        np.maximum(view, q, out=view)
    return t


def pool_reference(src: NDArray[np.uint8], shift: int) -> NDArray[np.uint8]:
    """Plain-numpy reference of one max-pooling step: max over (u, v) + {0, shift}^2, outside reads 0."""
    h, w = src.shape
    p = np.zeros((h + shift, w + shift), dtype=np.uint8)
    p[:h, :w] = src
    return np.maximum(np.maximum(p[:h, :w], p[shift:, :w]), np.maximum(p[:h, shift:], p[shift:, shift:]))


def pool_strided_reference(src: NDArray[np.uint8], c: int) -> NDArray[np.uint8]:
    """Plain-numpy reference of the strided pooling step: max over rows and columns {2i, 2i + 1, 2i + c, 2i + 1 + c}."""
    h, w = src.shape
    ho, wo = (h + 1) // 2, (w + 1) // 2
    p = np.zeros((2 * ho + c + 2, 2 * wo + c + 2), dtype=np.uint8)
    p[:h, :w] = src
    rows = [p[o : o + 2 * ho : 2] for o in (0, 1, c, c + 1)]
    r = np.maximum(np.maximum(rows[0], rows[1]), np.maximum(rows[2], rows[3]))
    cols = [r[:, o : o + 2 * wo : 2] for o in (0, 1, c, c + 1)]
    return np.maximum(np.maximum(cols[0], cols[1]), np.maximum(cols[2], cols[3]))


def build_likelihood_table(
    reference: ArrayLike | Sequence[ArrayLike],
    cfg: MatchConfig,
    coarse_levels: int | None = None,
    starts: Sequence[ArrayLike] | None = None,
) -> LikelihoodTable:
    """The likelihood table of a reference: one scan's points (M, 2) or a sequence of scans, in one frame (m).

    Without ``starts`` each scan's contours are chained by :func:`chain_starts`, which
    needs the frame's origin at the scan's sensor (a single scan in its own frame); for
    scans moved into a common frame pass their chain-start masks, computed in their own
    sensor frames.  ``coarse_levels`` max-tables are built for the multi-resolution
    search (default ``cfg.multires_levels`` for the "multires" strategy, else 0).
    """
    if not cfg.contour_tolerance_m >= 0.0:
        raise ValueError(f"contour_segments: contour_tolerance_m ({cfg.contour_tolerance_m}) must be >= 0")
    scans = as_scans(reference, "build_likelihood_table")
    pts, _ = _stack(scans)
    start = _starts(scans, cfg.contour_gap_m, cfg.contour_gap_ratio, starts)
    return table_from_points(pts, start, cfg, coarse_levels, "build_likelihood_table")


def table_from_points(
    pts: ArrayLike,
    starts: ArrayLike,
    cfg: MatchConfig,
    coarse_levels: int | None = None,
    where: str = "table_from_points",
) -> LikelihoodTable:
    """:func:`build_likelihood_table` of points (P >= 1, 2) in one frame with their contour chain starts (P,)
    bool, built by one kernel that releases the GIL (the particle filter builds its particles' tables on
    several threads); :func:`build_likelihood_table_reference` is the same table step by step."""
    p = np.ascontiguousarray(pts, dtype=np.float64)
    st = np.ascontiguousarray(starts, dtype=np.bool_)
    if p.ndim != 2 or p.shape[1] != 2 or st.shape != (p.shape[0],):
        raise ValueError(f"{where}: points must have shape (P, 2) and starts (P,), got {p.shape} and {st.shape}")
    if p.shape[0] == 0:
        raise ValueError(f"{where}: the reference has no points")
    if coarse_levels is None:
        coarse_levels = cfg.multires_levels if cfg.strategy == "multires" else 0
    if not 0 <= coarse_levels <= 12:
        raise ValueError(f"{where}: coarse_levels = {coarse_levels}: must be in [0, 12]")
    res = cfg.table_resolution_m
    m = round(cfg.step_xy_m / res)
    dsat = -cfg.sigma_m * math.log(cfg.score_floor)
    bucket = max(dsat, 0.1)
    pyr, loff, shapes, shifts, ox, oy, segs, iox, ioy, nbx, nby, boff, ids, packed = _kernels.table_arrays(
        p, st, cfg.contour_tolerance_m, res, m, dsat, coarse_levels, FULL_RES_LEVELS, QMAX, MAX_TABLE_CELLS, bucket
    )
    if pyr.size == 0:
        h, w = (int(v) for v in shapes[0])
        raise ValueError(
            f"{where}: the reference spans {h} x {w} cells of {res} m (limit {MAX_TABLE_CELLS}); lower "
            "MatchConfig.range_max_m or raise table_resolution_m"
        )
    index = SegmentIndex(segs, (float(iox), float(ioy)), bucket, (int(nbx), int(nby)), dsat, boff, ids, packed)
    return LikelihoodTable(
        origin_xy_m=(float(ox), float(oy)),
        resolution_m=res,
        sigma_m=cfg.sigma_m,
        score_floor=cfg.score_floor,
        cells_per_step=m,
        pyramid=pyr,
        level_offsets=loff,
        level_shapes=shapes,
        level_shifts=shifts,
        index=index,
        n_points=int(p.shape[0]),
    )


def build_likelihood_table_reference(
    reference: ArrayLike | Sequence[ArrayLike],
    cfg: MatchConfig,
    coarse_levels: int | None = None,
    starts: Sequence[ArrayLike] | None = None,
) -> LikelihoodTable:
    """:func:`build_likelihood_table` step by step in Python around the kernels (contours, rasterizing,
    max-tables, segment index, one call each): the reference the tests compare it with, array for array."""
    scans = as_scans(reference, "build_likelihood_table_reference")
    n_points = sum(s.shape[0] for s in scans)
    if n_points == 0:
        raise ValueError("build_likelihood_table_reference: the reference has no points")
    if coarse_levels is None:
        coarse_levels = cfg.multires_levels if cfg.strategy == "multires" else 0
    if not 0 <= coarse_levels <= 12:
        raise ValueError(f"build_likelihood_table_reference: coarse_levels = {coarse_levels}: must be in [0, 12]")
    segs = contour_segments(scans, cfg.contour_gap_m, cfg.contour_tolerance_m, cfg.contour_gap_ratio, starts)
    res = cfg.table_resolution_m
    m = round(cfg.step_xy_m / res)
    dsat = -cfg.sigma_m * math.log(cfg.score_floor)
    shifts = [max(0, k - FULL_RES_LEVELS) for k in range(coarse_levels + 1)]
    # Zero margin so that a coarse cell starting outside the table never covers content (exact bounds).
    margin = math.ceil(dsat / res) + ((1 << coarse_levels) - 1) * m + (1 << shifts[-1]) + 2
    lo = segs[:, 0:2].min(axis=0)
    lo = np.minimum(lo, segs[:, 2:4].min(axis=0))
    hi = np.maximum(segs[:, 0:2].max(axis=0), segs[:, 2:4].max(axis=0))
    ox = float(lo[0]) - margin * res
    oy = float(lo[1]) - margin * res
    h = math.ceil((float(hi[0]) - float(lo[0])) / res) + 2 * margin + 1
    w = math.ceil((float(hi[1]) - float(lo[1])) / res) + 2 * margin + 1
    if h * w > MAX_TABLE_CELLS:
        raise ValueError(
            f"build_likelihood_table_reference: the reference spans {hi[0] - lo[0]:.1f} x {hi[1] - lo[1]:.1f} m, "
            f"{h} x {w} cells of {res} m (limit {MAX_TABLE_CELLS}); lower MatchConfig.range_max_m "
            "or raise table_resolution_m"
        )
    shapes = [(h, w)]
    for k in range(1, coarse_levels + 1):
        ph, pw = shapes[-1]
        shapes.append((ph, pw) if shifts[k] == 0 else ((ph + 1) // 2, (pw + 1) // 2))
    sizes = [a * b for a, b in shapes]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    pyramid = np.empty(int(offsets[-1]), dtype=np.uint8)

    def view(k: int) -> NDArray[np.uint8]:
        return pyramid[offsets[k] : offsets[k] + sizes[k]].reshape(shapes[k])

    _kernels.rasterize(segs, view(0), ox, oy, res, dsat, QMAX)
    for k in range(1, coarse_levels + 1):
        if shifts[k] == 0:
            _kernels.pool(view(k - 1), (1 << (k - 1)) * m, view(k))
        else:
            _kernels.pool_strided(view(k - 1), ((1 << (k - 1)) * m) >> shifts[k - 1], view(k))
    return LikelihoodTable(
        origin_xy_m=(ox, oy),
        resolution_m=res,
        sigma_m=cfg.sigma_m,
        score_floor=cfg.score_floor,
        cells_per_step=m,
        pyramid=pyramid,
        level_offsets=offsets[:-1].copy(),
        level_shapes=np.array(shapes, dtype=np.int64),
        level_shifts=np.array(shifts, dtype=np.int64),
        index=SegmentIndex.build(segs, dsat, max(dsat, 0.1)),
        n_points=n_points,
    )
