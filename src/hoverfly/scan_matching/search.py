"""Correlative search for the best rigid alignment of a scan against a likelihood table
(paper §5.1; Olson, "Real-time correlative scan matching", ICRA 2009).

The candidates form a grid around a centre pose (x, y, theta): ``2 hx + 1`` translations
``step_xy_m`` apart along each axis and ``2 ht + 1`` angles ``step_theta_rad`` apart.  A
candidate's score is the sum, over the scan's points p, of the table at the cell of
R(theta) p + t (nearest cell).  The translation step is a whole number m of table cells,
so for one angle the points are rotated once and every translation is an integer shift
of their cell indices; the score is an exact integer.

* :func:`search_exhaustive` scores every candidate, a row of translations at a time
  (the paper's method: 7.5 mm and 0.15° steps).
* :func:`search_multires` is Olson's (2009) exact multi-resolution search: for every
  angle, blocks of 2^k x 2^k translations are bounded from above by the level-k
  max-table, and a best-first branch and bound over the blocks of all angles (a heap
  ordered by bound, then tie-break key) expands only blocks that can still beat the
  best candidate found so far.  It returns the same candidate as the exhaustive search.
* Ties (equal scores) go to the candidate with the smallest |theta offset|, then the
  smallest squared translation offset (in steps), then the lowest (theta, x, y) index,
  in both searches: with no information to choose, the one nearest the prediction.
* Sub-grid refinement: :func:`refine_pose` minimises the same cost, sum of
  min(d, d_sat) with exact point-to-contour distances, by a few reweighted
  Gauss-Newton steps from the grid pose (the search has already chosen the basin;
  this removes the 7.5 mm / 0.15° grid and the table's cell quantization, which matter
  for points 20 m away); :func:`refine_subgrid` fits a quadratic to the 3 x 3 x 3
  scores around the best candidate, the fallback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.scan_matching import _kernels
from hoverfly.scan_matching.config import MatchConfig
from hoverfly.scan_matching.likelihood import LikelihoodTable
from hoverfly.transform import wrap_angle

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class SearchWindow:
    """The candidate grid: centre pose (x m, y m, theta rad), half-widths in steps, and the steps."""

    center_xyt: FloatArray
    half_steps_xy: int
    half_steps_theta: int
    step_xy_m: float
    step_theta_rad: float

    def __post_init__(self) -> None:
        c = np.asarray(self.center_xyt, dtype=np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(
                f"SearchWindow: center_xyt must be 3 finite numbers (x, y, theta), got {self.center_xyt!r}"
            )
        object.__setattr__(self, "center_xyt", c)
        for name in ("half_steps_xy", "half_steps_theta"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or not 0 <= v <= 4000:
                raise ValueError(f"SearchWindow.{name} = {v!r}: must be an integer in [0, 4000]")
        if not (self.step_xy_m > 0 and math.isfinite(self.step_xy_m)):
            raise ValueError(f"SearchWindow.step_xy_m = {self.step_xy_m}: must be > 0")
        if not (self.step_theta_rad > 0 and math.isfinite(self.step_theta_rad)):
            raise ValueError(f"SearchWindow.step_theta_rad = {self.step_theta_rad}: must be > 0")

    @staticmethod
    def from_config(center_xyt: ArrayLike, cfg: MatchConfig, scale: float = 1.0) -> SearchWindow:
        """The window of ``cfg`` (half-widths window_xy_m and window_theta_rad, times ``scale``) around a centre."""
        eps = 1e-9
        return SearchWindow(
            np.asarray(center_xyt, dtype=np.float64),
            math.floor(scale * cfg.window_xy_m / cfg.step_xy_m + eps),
            math.floor(scale * cfg.window_theta_rad / cfg.step_theta_rad + eps),
            cfg.step_xy_m,
            cfg.step_theta_rad,
        )

    @property
    def shape(self) -> tuple[int, int, int]:
        """(n_theta, n_x, n_y) candidates."""
        return (2 * self.half_steps_theta + 1, 2 * self.half_steps_xy + 1, 2 * self.half_steps_xy + 1)

    @property
    def n_candidates(self) -> int:
        a, b, c = self.shape
        return a * b * c

    def theta_rad(self, offsets: ArrayLike | None = None) -> FloatArray:
        """Angles (K,) of theta offsets (steps; default the window's -ht..ht): centre + step * offset, not wrapped."""
        ht = self.half_steps_theta
        o = np.arange(-ht, ht + 1) if offsets is None else np.asarray(offsets)
        return np.asarray(self.center_xyt[2] + self.step_theta_rad * o.astype(np.float64))

    def pose_of(self, offset_steps: ArrayLike) -> FloatArray:
        """Pose (x, y, theta wrapped) of an offset (dtheta, dx, dy) in steps, fractional allowed."""
        o = np.asarray(offset_steps, dtype=np.float64)
        c = self.center_xyt
        return np.array(
            [
                c[0] + o[1] * self.step_xy_m,
                c[1] + o[2] * self.step_xy_m,
                float(wrap_angle(c[2] + o[0] * self.step_theta_rad)),
            ]
        )


@dataclass(frozen=True)
class SearchResult:
    """The best candidate: its offset (dtheta, dx, dy) in steps from the centre, its pose, its
    integer score (table units summed over the points), and the work done (lookup sums of
    coarse nodes and of candidates)."""

    offset_steps: tuple[int, int, int]
    pose_xyt: FloatArray
    score: int
    n_points: int
    n_candidates: int
    coarse_nodes: int
    leaves: int


def _points(points: ArrayLike, where: str) -> FloatArray:
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{where}: points must have shape (N, 2), got {p.shape}")
    if p.shape[0] == 0:
        raise ValueError(f"{where}: no points to match")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{where}: points contain NaN or inf")
    return p


def _cells_per_step(table: LikelihoodTable, window: SearchWindow, where: str) -> int:
    m = round(window.step_xy_m / table.resolution_m)
    if m < 1 or abs(m * table.resolution_m - window.step_xy_m) > 1e-9 * window.step_xy_m:
        raise ValueError(
            f"{where}: step_xy_m ({window.step_xy_m}) must be a whole multiple of the table resolution "
            f"({table.resolution_m})"
        )
    if m != table.cells_per_step and table.n_coarse_levels > 0:
        raise ValueError(
            f"{where}: the table's max-tables were built for {table.cells_per_step} cells per step, "
            f"the window steps {m} cells"
        )
    return m


def point_cells(
    table: LikelihoodTable, points: ArrayLike, theta_rad: ArrayLike, center_xy_m: ArrayLike, shift_cells: int = 0
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """Cells U, V (K, N) int32 of points (N, 2) rotated by each theta (K,), moved by center_xy_m, minus shift_cells."""
    p = _points(points, "point_cells")
    c, s = _kernels.cos_sin(np.ascontiguousarray(theta_rad, dtype=np.float64))
    cx, cy = (float(v) for v in np.asarray(center_xy_m, dtype=np.float64))
    ox, oy = table.origin_xy_m
    return _kernels.point_cells(p, c, s, cx, cy, ox, oy, 1.0 / table.resolution_m, -shift_cells, -shift_cells)


def point_cells_reference(
    table: LikelihoodTable, points: ArrayLike, theta_rad: ArrayLike, center_xy_m: ArrayLike, shift_cells: int = 0
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """Plain-numpy reference of :func:`point_cells` (same operations, same order; cos and sin from the kernel)."""
    p = _points(points, "point_cells_reference")
    c, s = _kernels.cos_sin(np.ascontiguousarray(theta_rad, dtype=np.float64))
    inv = 1.0 / table.resolution_m
    cx, cy = (float(v) for v in np.asarray(center_xy_m, dtype=np.float64))
    fx = (cx - table.origin_xy_m[0]) * inv
    fy = (cy - table.origin_xy_m[1]) * inv
    ci, si = (c * inv)[:, None], (s * inv)[:, None]
    u = np.floor(ci * p[:, 0] - si * p[:, 1] + fx).astype(np.int64) - shift_cells
    v = np.floor(si * p[:, 0] + ci * p[:, 1] + fy).astype(np.int64) - shift_cells
    return u.astype(np.int32), v.astype(np.int32)


_Split = tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.int32], NDArray[np.int32], NDArray[np.int64]]


def _prepare(
    table: LikelihoodTable, p: FloatArray, window: SearchWindow, m: int, pad_y: int = 1, all_slots: bool = True
) -> _Split:
    """The window's points per angle, sorted into those whose lookups (over the window's shifts,
    y padded to a multiple of pad_y) are all inside the table and those partly inside, with
    flat cells for every stride of the table's pyramid (see _kernels.prepare_cells)."""
    c, s = _kernels.cos_sin(window.theta_rad())
    h, w = table.table.shape
    n = 2 * window.half_steps_xy + 1
    span_u = (n - 1) * m
    span_v = ((n + pad_y - 1) // pad_y * pad_y - 1) * m
    cx, cy = (float(v) for v in window.center_xyt[:2])
    ox, oy = table.origin_xy_m
    shift = window.half_steps_xy * m
    return _kernels.prepare_cells(
        p,
        c,
        s,
        cx,
        cy,
        ox,
        oy,
        1.0 / table.resolution_m,
        shift,
        h,
        w,
        span_u,
        span_v,
        table.slot_widths if all_slots else table.slot_widths[:1],
    )


def _result(window: SearchWindow, best: tuple[int, int, int, int], n: int, nodes: int, leaves: int) -> SearchResult:
    score, it, ix, iy = (int(v) for v in best)
    off = (it - window.half_steps_theta, ix - window.half_steps_xy, iy - window.half_steps_xy)
    return SearchResult(off, window.pose_of(off), score, n, window.n_candidates, nodes, leaves)


def search_exhaustive(table: LikelihoodTable, points: ArrayLike, window: SearchWindow) -> SearchResult:
    """The best candidate of ``window`` for sensor-frame points (N, 2), scoring every candidate."""
    p = _points(points, "search_exhaustive")
    m = _cells_per_step(table, window, "search_exhaustive")
    flat, n_in, pu, pv, n_part = _prepare(table, p, window, m, pad_y=16, all_slots=False)
    _, nx, ny = window.shape
    h = window.half_steps_xy
    best = _kernels.exhaustive(table.table, flat[0], n_in, pu, pv, n_part, nx, ny, m, window.half_steps_theta, h, h)
    return _result(window, best, p.shape[0], 0, window.n_candidates)


def search_multires(
    table: LikelihoodTable, points: ArrayLike, window: SearchWindow, min_score: int = 0
) -> SearchResult:
    """The same best candidate as :func:`search_exhaustive`, by exact branch and bound over the max-tables.

    With ``min_score`` > 0 (table units summed over the points), blocks that cannot reach
    it are dropped early; if no candidate reaches it the result has score -1 and the
    window's centre (a match that would fail anyway costs little).
    """
    if not isinstance(min_score, (int, np.integer)) or min_score < 0:
        raise ValueError(f"search_multires: min_score = {min_score!r}: must be an integer >= 0")
    p = _points(points, "search_multires")
    m = _cells_per_step(table, window, "search_multires")
    if table.n_coarse_levels < 1:
        raise ValueError("search_multires: the table has no max-tables; build it with coarse_levels >= 1")
    split = _prepare(table, p, window, m)
    _, nx, ny = window.shape
    top = min(table.n_coarse_levels, max(1, math.ceil(math.log2(max(nx, ny)))))
    h = window.half_steps_xy
    score, it, ix, iy, nodes, leaves = _kernels.branch_and_bound(
        table.pyramid,
        table.level_offsets,
        table.level_heights,
        table.level_widths,
        table.level_shifts,
        *split,
        nx,
        ny,
        m,
        window.half_steps_theta,
        h,
        h,
        top,
        int(min_score),
    )
    if score < 0:
        return SearchResult((0, 0, 0), window.center_xyt.copy(), -1, p.shape[0], window.n_candidates, nodes, leaves)
    return _result(window, (score, it, ix, iy), p.shape[0], int(nodes), int(leaves))


def score_offsets(
    table: LikelihoodTable,
    points: ArrayLike,
    window: SearchWindow,
    dtheta_steps: ArrayLike,
    dx_steps: ArrayLike,
    dy_steps: ArrayLike,
) -> IntArray:
    """Scores (A, B, C) int64 of the candidates at offsets (dtheta[a], dx[b], dy[c]) steps from the window centre.

    The offsets may lie outside the window; the scores equal those the searches compute.
    """
    p = _points(points, "score_offsets")
    m = _cells_per_step(table, window, "score_offsets")
    uu, vv = point_cells(table, p, window.theta_rad(np.asarray(dtheta_steps)), window.center_xyt[:2])
    return _kernels.score_grid(
        table.table, uu, vv, np.ascontiguousarray(dx_steps, dtype=np.int64), np.ascontiguousarray(dy_steps, np.int64), m
    )


def score_offsets_reference(
    table: LikelihoodTable,
    points: ArrayLike,
    window: SearchWindow,
    dtheta_steps: ArrayLike,
    dx_steps: ArrayLike,
    dy_steps: ArrayLike,
) -> IntArray:
    """Plain-numpy reference of :func:`score_offsets`."""
    p = _points(points, "score_offsets_reference")
    m = _cells_per_step(table, window, "score_offsets_reference")
    uu, vv = point_cells_reference(table, p, window.theta_rad(np.asarray(dtheta_steps)), window.center_xyt[:2])
    t0 = table.table.astype(np.int64)
    h, w = t0.shape
    dx = np.asarray(dx_steps, dtype=np.int64) * m
    dy = np.asarray(dy_steps, dtype=np.int64) * m
    out = np.zeros((uu.shape[0], dx.size, dy.size), dtype=np.int64)
    for it in range(uu.shape[0]):
        a = uu[it][:, None, None].astype(np.int64) + dx[None, :, None]
        b = vv[it][:, None, None].astype(np.int64) + dy[None, None, :]
        inside = (a >= 0) & (a < h) & (b >= 0) & (b < w)
        out[it] = np.where(inside, t0[np.clip(a, 0, h - 1), np.clip(b, 0, w - 1)], 0).sum(axis=0)
    return out


def candidate_key(offset_steps: tuple[int, int, int], window: SearchWindow) -> tuple[int, int, int, int, int]:
    """The tie-break order of a candidate (lower wins), as a tuple: see the module docstring."""
    dt, dx, dy = offset_steps
    return (abs(dt), dx * dx + dy * dy, dt, dx, dy)


def search_exhaustive_reference(
    table: LikelihoodTable, points: ArrayLike, window: SearchWindow
) -> tuple[SearchResult, IntArray]:
    """Plain-numpy reference of :func:`search_exhaustive`; also returns every score (nt, nx, ny)."""
    p = _points(points, "search_exhaustive_reference")
    m = _cells_per_step(table, window, "search_exhaustive_reference")
    uu, vv = point_cells_reference(table, p, window.theta_rad(), window.center_xyt[:2], window.half_steps_xy * m)
    nt, nx, ny = window.shape
    t0 = table.table.astype(np.int64)
    hh, ww = t0.shape
    scores = np.zeros((nt, nx, ny), dtype=np.int64)
    ix = np.arange(nx) * m
    iy = np.arange(ny) * m
    for it in range(nt):
        a = uu[it][:, None, None].astype(np.int64) + ix[None, :, None]
        b = vv[it][:, None, None].astype(np.int64) + iy[None, None, :]
        inside = (a >= 0) & (a < hh) & (b >= 0) & (b < ww)
        vals = np.where(inside, t0[np.clip(a, 0, hh - 1), np.clip(b, 0, ww - 1)], 0)
        scores[it] = vals.sum(axis=0)
    top = scores.max()
    cands = np.argwhere(scores == top)
    h = window.half_steps_xy
    offs = [(int(c[0]) - window.half_steps_theta, int(c[1]) - h, int(c[2]) - h) for c in cands]
    best = min(offs, key=lambda o: candidate_key(o, window))
    res = SearchResult(best, window.pose_of(best), int(top), p.shape[0], window.n_candidates, 0, window.n_candidates)
    return res, scores


def refine_subgrid(scores_3x3x3: ArrayLike) -> FloatArray:
    """Sub-grid offset (dtheta, dx, dy) steps, each in [-1, 1], of the peak of scores (3, 3, 3) around the best.

    Least-squares quadratic over the 27 values; if its Hessian is not negative definite
    or its peak lies outside the cube, a per-axis parabola through the centre and its two
    neighbours (clamped to half a step) instead.
    """
    f = np.asarray(scores_3x3x3, dtype=np.float64)
    if f.shape != (3, 3, 3) or not np.all(np.isfinite(f)):
        raise ValueError(f"refine_subgrid: expected finite scores of shape (3, 3, 3), got {f.shape}")
    g = np.array(np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], indexing="ij")).reshape(3, -1).T
    a, b, c = g[:, 0], g[:, 1], g[:, 2]
    design = np.column_stack([np.ones(27), a, b, c, a * a, b * b, c * c, a * b, a * c, b * c])
    coef, *_ = np.linalg.lstsq(design, f.reshape(-1), rcond=None)
    grad = coef[1:4]
    hess = np.array(
        [
            [2 * coef[4], coef[7], coef[8]],
            [coef[7], 2 * coef[5], coef[9]],
            [coef[8], coef[9], 2 * coef[6]],
        ]
    )
    if np.all(np.linalg.eigvalsh(hess) < 0):
        delta = -np.linalg.solve(hess, grad)
        if np.all(np.abs(delta) <= 1.0):
            return np.asarray(delta)
    out = np.zeros(3)
    centre = f[1, 1, 1]
    lines = (f[:, 1, 1], f[1, :, 1], f[1, 1, :])
    for d, line in enumerate(lines):
        den = line[0] - 2.0 * centre + line[2]
        if den < 0:
            out[d] = float(np.clip(0.5 * (line[0] - line[2]) / den, -0.5, 0.5))
    return out


def refine_pose(
    table: LikelihoodTable, points: ArrayLike, pose_xyt: ArrayLike, iterations: int = 10, eps_m: float = 1e-3
) -> tuple[FloatArray, int]:
    """:func:`refine_pose_inliers` without the near-point counts."""
    pose, n_in, _, _ = refine_pose_inliers(table, points, pose_xyt, iterations, eps_m)
    return pose, n_in


def refine_pose_inliers(
    table: LikelihoodTable,
    points: ArrayLike,
    pose_xyt: ArrayLike,
    iterations: int = 10,
    eps_m: float = 1e-3,
    near_m: float = math.inf,
) -> tuple[FloatArray, int, int, int]:
    """Continuous refinement of a grid pose: the local minimum of sum_i min(d_i, d_sat) (the paper's
    exp(-d / sigma) log-likelihood, floored), d_i the exact distance of point i to its nearest contour
    segment, by Gauss-Newton with L1 reweighting (weights 1 / max(d, eps_m)).

    Returns the pose (3,), the points within d_sat of a contour at the end, and the same count and
    the number of points among those closer than ``near_m`` to the sensor.  The
    exhaustive or branch-and-bound search has already found the right basin; this only
    removes the grid's and the table's quantization (steps of 7.5 mm and 0.15° move a
    point at 20 m by 5 cm).
    """
    p = _points(points, "refine_pose")
    x0 = np.asarray(pose_xyt, dtype=np.float64)
    if x0.shape != (3,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"refine_pose: pose_xyt must be 3 finite numbers, got {pose_xyt!r}")
    ix = table.index
    if not near_m > 0.0:
        raise ValueError(f"refine_pose: near_m = {near_m}: must be > 0")
    x, y, th, n_in, _, n_in_near, n_near = _kernels.refine_pose(
        p,
        float(x0[0]),
        float(x0[1]),
        float(x0[2]),
        ix.segments,
        ix.packed,
        ix.offsets,
        ix.ids,
        ix.origin_xy_m[0],
        ix.origin_xy_m[1],
        ix.bucket_m,
        ix.shape[0],
        ix.shape[1],
        table.saturation_m,
        eps_m,
        iterations,
        float(near_m),
    )
    return np.array([x, y, float(wrap_angle(th))]), int(n_in), int(n_in_near), int(n_near)


def refine_pose_reference(
    table: LikelihoodTable, points: ArrayLike, pose_xyt: ArrayLike, iterations: int = 10, eps_m: float = 1e-3
) -> tuple[FloatArray, int]:
    """Plain-numpy reference of :func:`refine_pose` (nearest segment by brute force over all segments)."""
    p = _points(points, "refine_pose_reference")
    x, y, th = (float(v) for v in np.asarray(pose_xyt, dtype=np.float64))
    segs = table.index.segments
    a = segs[:, 0:2]
    dvec = segs[:, 2:4] - a
    l2 = np.sum(dvec * dvec, axis=1)
    dsat = table.saturation_m
    n_in = 0
    for _ in range(iterations):
        c, s = math.cos(th), math.sin(th)
        q = p @ np.array([[c, s], [-s, c]]) + [x, y]
        t = np.where(l2 > 0, np.einsum("ksd,sd->ks", q[:, None, :] - a[None], dvec) / np.where(l2 > 0, l2, 1.0), 0.0)
        t = np.clip(t, 0.0, 1.0)
        cl = a[None] + t[:, :, None] * dvec[None]
        dist = np.linalg.norm(q[:, None, :] - cl, axis=2)
        k = np.argmin(dist, axis=1)
        d = dist[np.arange(len(q)), k]
        inl = d < dsat
        n_in = int(inl.sum())
        cp = cl[np.arange(len(q)), k]
        with np.errstate(invalid="ignore", divide="ignore"):
            nrm = (q - cp) / d[:, None]
        on = d <= 1e-12
        seg_n = np.column_stack([-dvec[k, 1], dvec[k, 0]]) / np.sqrt(np.where(l2[k] > 0, l2[k], 1.0))[:, None]
        nrm[on] = seg_n[on]
        use = inl & ~(on & (l2[k] == 0))
        jt = nrm[:, 0] * (-s * p[:, 0] - c * p[:, 1]) + nrm[:, 1] * (c * p[:, 0] - s * p[:, 1])
        J = np.column_stack([nrm[:, 0], nrm[:, 1], jt])[use]
        w = 1.0 / np.maximum(d[use], eps_m)
        H = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ d[use]
        if not abs(np.linalg.det(H)) > 1e-30:
            break
        delta = -np.linalg.solve(H, g)
        x, y, th = x + delta[0], y + delta[1], th + delta[2]
        if abs(delta[0]) < 1e-5 and abs(delta[1]) < 1e-5 and abs(delta[2]) < 1e-6:
            break
    return np.array([x, y, float(wrap_angle(th))]), n_in
