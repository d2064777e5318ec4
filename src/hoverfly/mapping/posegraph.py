"""Pose-graph refinement of a SLAM trajectory: loop closures found by scan matching, then sparse least squares.

The particle filter closes a loop only when a particle comes back within its loop window, and a laser-only
run loses heading steadily, so on a long loop none may; this stage refines the filter's best trajectory as
a graph SLAM back end does (docs/slam.md, "Pose graph", has the reasons and the measurements):

1. *Chain edges* between consecutive poses: with ``local_edges`` each scan matched again against the one
   before it (``local_matcher``, around the trajectory's pose; standard deviations ``local_std_xy_m`` /
   ``local_std_theta_rad``), which has neither the proposal's sampling noise nor a sliding particle's
   jumps; where that match fails, and without ``local_edges``, the trajectory's own step
   (``chain_std_xy_m`` / ``chain_std_theta_rad``).
2. *Loop edges*: for each scan j, up to ``candidates_per_scan`` earlier scans i, at least ``loop_gap_scans``
   before it, within ``candidate_radius_m`` and ``candidate_spacing_scans`` apart; j's query matched
   (``matcher``) against the submap of scans i +- ``submap_half_scans`` at their current poses, in a window
   of ``window_xy_m`` / ``window_theta_rad``; kept with at least ``min_score_per_point`` and
   ``min_inlier_fraction``, standard deviations ``loop_std_xy_m`` / ``loop_std_theta_rad``, and only if
   ``consistency_min`` other edges of the same return ask for the same correction (:func:`consistent_loops`:
   lone false matches in repeated structure otherwise bend the map).
3. *Least squares* over every pose but the first of the whitened residuals under a soft-L1 loss of scale
   ``robust_scale`` standard deviations, so that a wrong loop edge pulls less than a right one: Gauss-Newton
   on the sparse normal equations with the analytic Jacobian, reweighted by the loss, Levenberg-damped
   (:func:`_gauss_newton`; ``max_evaluations`` iterations at most).

Steps 2 and 3 run up to ``rounds`` times, searching again around the refined poses, and stop early when a
search finds the same pairs as the one before.  :func:`refine_trajectory` is the stage; its input is a
trajectory and the scans in their sensor frame (:meth:`hoverfly.mapping.rbpf.Rbpf.reference_scans`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import csr_matrix, diags, identity
from scipy.sparse.linalg import spsolve

from hoverfly import signals
from hoverfly.mapping.rbpf import default_proposal_matcher
from hoverfly.messages import ScanReference
from hoverfly.scan_matching.batch import Query, match_query
from hoverfly.scan_matching.config import MatchConfig
from hoverfly.scan_matching.likelihood import table_from_points
from hoverfly.transform import se2_compose, se2_relative, se2_transform_points, wrap_angle
from hoverfly.validation import ConfigError, check_int, check_number

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def default_loop_matcher() -> MatchConfig:
    """The loop search's matcher: the proposal's (:func:`~hoverfly.mapping.rbpf.default_proposal_matcher`) in a
    +-2 m, +-25° window, accepting a heading uncertain by up to 10° but, like the proposal, refusing a position
    uncertain by more than 30 cm (a corridor, where the match slides along the walls)."""
    return dataclasses.replace(
        default_proposal_matcher(),
        window_xy_m=2.0,
        window_theta_rad=math.radians(25.0),
        max_std_theta_rad=math.radians(10.0),
    )


def default_local_matcher() -> MatchConfig:
    """The chain's matcher (:func:`local_edges`): the proposal's
    (:func:`~hoverfly.mapping.rbpf.default_proposal_matcher`) in a +-1 m, +-15° window, wide enough for the
    metre-long jumps of a sliding particle match and for one-scan heading glitches."""
    return dataclasses.replace(default_proposal_matcher(), window_xy_m=1.0, window_theta_rad=math.radians(15.0))


@dataclass(frozen=True)
class PoseGraphConfig:
    """The pose-graph stage (see the module docstring for each field's part)."""

    rounds: int = 4
    loop_gap_scans: int = 50
    candidate_radius_m: float = 4.0
    candidates_per_scan: int = 3
    candidate_spacing_scans: int = 20
    submap_half_scans: int = 5
    min_score_per_point: float = 0.5
    min_inlier_fraction: float = 0.7
    chain_std_xy_m: float = 0.05
    chain_std_theta_rad: float = math.radians(0.5)
    local_edges: bool = True
    local_std_xy_m: float = 0.02
    local_std_theta_rad: float = math.radians(0.3)
    loop_std_xy_m: float = 0.05
    loop_std_theta_rad: float = math.radians(0.5)
    robust_scale: float = 3.0
    consistency_min: int = 1
    consistency_scans: int = 5
    consistency_xy_m: float = 0.3
    consistency_theta_rad: float = math.radians(2.0)
    max_evaluations: int = 200
    matcher: MatchConfig = field(default_factory=default_loop_matcher)
    local_matcher: MatchConfig = field(default_factory=default_local_matcher)

    def __post_init__(self) -> None:
        n = "PoseGraphConfig"
        for name, lo in (
            ("rounds", 1),
            ("loop_gap_scans", 1),
            ("candidates_per_scan", 1),
            ("candidate_spacing_scans", 1),
            ("submap_half_scans", 0),
            ("consistency_min", 0),
            ("consistency_scans", 1),
            ("max_evaluations", 1),
        ):
            check_int(n, name, getattr(self, name), lo, 100_000)
        for name in (
            "candidate_radius_m",
            "chain_std_xy_m",
            "chain_std_theta_rad",
            "local_std_xy_m",
            "local_std_theta_rad",
            "loop_std_xy_m",
            "loop_std_theta_rad",
            "robust_scale",
            "consistency_xy_m",
            "consistency_theta_rad",
        ):
            check_number(n, name, getattr(self, name), 0.0, lo_open=True)
        check_number(n, "min_score_per_point", self.min_score_per_point, 0.0, 1.0)
        check_number(n, "min_inlier_fraction", self.min_inlier_fraction, 0.0, 1.0)
        if not isinstance(self.local_edges, bool):
            raise ConfigError(f"{n}.local_edges = {self.local_edges!r}: must be true or false")


@dataclass(frozen=True)
class PoseGraphResult:
    """The refined poses (N, 3), the loop edges of the last round (K, 2) scan pairs (i, j) with their
    relative poses (K, 3) (i to j, i's frame), the loop edges found in each round, the final cost (half the
    sum of the robust losses), the stage's wall time and how many chain edges are scan matches
    (:func:`local_edges`; 0 without ``local_edges``); the chain edges' relative poses (N - 1, 3) and standard
    deviations (N - 1, 3) (empty when not computed)."""

    poses_xyt: FloatArray
    loop_pairs: IntArray
    loop_relative_xyt: FloatArray
    loops_per_round: tuple[int, ...]
    cost: float
    wall_s: float
    local_edges: int = 0
    chain_relative_xyt: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    chain_std_xyt: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))


def _chain_std(cfg: PoseGraphConfig, n: int) -> FloatArray:
    """The (n - 1, 3) standard deviations of n poses' chain edges where they are the trajectory's own steps."""
    return np.tile([cfg.chain_std_xy_m, cfg.chain_std_xy_m, cfg.chain_std_theta_rad], (n - 1, 1))


def local_edges(
    poses_xyt: ArrayLike, scans: Sequence[ScanReference], cfg: PoseGraphConfig
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The chain edges from scan matching (step 1 of the module docstring): for each scan j >= 1, its query
    points matched (``local_matcher``) against scan j - 1's points placed at pose j - 1, around pose j.
    Returns the relative poses (N - 1, 3) from j - 1 to the match and which matches succeeded (N - 1,); where
    one failed its row is the poses' own step."""
    x = np.asarray(poses_xyt, dtype=np.float64)
    n = x.shape[0]
    rel = np.asarray(se2_relative(x[:-1], x[1:])).reshape(-1, 3)
    ok = np.zeros(max(n - 1, 0), dtype=bool)
    m = cfg.local_matcher
    for j in range(1, n):
        prev, q = scans[j - 1], scans[j].query
        if q.shape[0] < m.min_points or prev.points.shape[0] < m.min_points:
            continue
        table = table_from_points(se2_transform_points(x[j - 1], prev.points), prev.starts, m, where="local_edges")
        r = match_query(table, Query.from_points(q, m), x[j], m)
        if r.ok:
            rel[j - 1] = se2_relative(x[j - 1], r.pose_xyt)
            ok[j - 1] = True
    return rel, ok


def loop_matches(
    x: FloatArray, scans: Sequence[ScanReference], j: int, cfg: PoseGraphConfig
) -> tuple[int, list[tuple[int, FloatArray]]]:
    """Scan j's loop edges against the scans at least ``loop_gap_scans`` before it, around the poses ``x``
    (N, 3): how many candidates were matched, and the (i, relative pose i -> j's match) of those kept."""
    gap = cfg.loop_gap_scans
    q = scans[j].query
    if j < gap or q.shape[0] < cfg.matcher.min_points:
        return 0, []
    d = np.hypot(x[: j - gap + 1, 0] - x[j, 0], x[: j - gap + 1, 1] - x[j, 1])
    query = Query.from_points(q, cfg.matcher)
    used: list[int] = []
    out: list[tuple[int, FloatArray]] = []
    for i in np.argsort(d, kind="stable"):
        if d[i] > cfg.candidate_radius_m or len(used) >= cfg.candidates_per_scan:
            break
        if any(abs(int(i) - u) < cfg.candidate_spacing_scans for u in used):
            continue
        used.append(int(i))
        sub = range(max(0, i - cfg.submap_half_scans), min(j - gap + 1, i + cfg.submap_half_scans + 1))
        pts = np.concatenate([se2_transform_points(x[k], scans[k].points) for k in sub])
        if pts.shape[0] < cfg.matcher.min_points:
            continue
        st = np.concatenate([scans[k].starts for k in sub])
        r = match_query(table_from_points(pts, st, cfg.matcher, where="find_loops"), query, x[j], cfg.matcher)
        if r.ok and r.score_per_point >= cfg.min_score_per_point and r.inlier_fraction >= cfg.min_inlier_fraction:
            out.append((int(i), np.asarray(se2_relative(x[i], r.pose_xyt), dtype=np.float64)))
    return len(used), out


def find_loops(
    poses_xyt: ArrayLike, scans: Sequence[ScanReference], cfg: PoseGraphConfig
) -> tuple[IntArray, FloatArray]:
    """Loop edges around the poses (N, 3) (step 2 of the module docstring): scan pairs (K, 2) (i, j), i < j,
    and the relative poses (K, 3) from i to j's match (:func:`loop_matches` for each scan)."""
    x = np.asarray(poses_xyt, dtype=np.float64)
    pairs: list[tuple[int, int]] = []
    rel: list[FloatArray] = []
    for j in range(cfg.loop_gap_scans, x.shape[0]):
        for i, z in loop_matches(x, scans, j, cfg)[1]:
            pairs.append((i, j))
            rel.append(z)
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3))
    return np.array(pairs, dtype=np.int64), np.array(rel)


def consistent_loops(
    poses_xyt: ArrayLike, loop_pairs: ArrayLike, loop_relative_xyt: ArrayLike, cfg: PoseGraphConfig
) -> NDArray[np.bool_]:
    """Which loop edges (K,) agree with at least ``consistency_min`` others of the same return: edges whose
    scan j lies within ``consistency_scans`` of its own and scan i within twice that, and whose correction of
    the current poses (the edge's relative pose against the poses' own, composed) is within
    ``consistency_xy_m`` / ``consistency_theta_rad`` of its correction.  A true return is seen by several
    consecutive scans alike; a false match in a repeated structure mostly stands alone."""
    x = np.asarray(poses_xyt, dtype=np.float64)
    lp = np.asarray(loop_pairs, dtype=np.int64).reshape(-1, 2)
    z = np.asarray(loop_relative_xyt, dtype=np.float64).reshape(-1, 3)
    if cfg.consistency_min == 0 or lp.shape[0] == 0:
        return np.ones(lp.shape[0], dtype=bool)
    # The correction: where the edge puts j in the frame of j as the poses place it.
    corr = np.asarray(se2_relative(se2_relative(x[lp[:, 0]], x[lp[:, 1]]), z))
    corr[:, 2] = wrap_angle(corr[:, 2])
    w = cfg.consistency_scans
    near = (np.abs(lp[:, None, 0] - lp[None, :, 0]) <= 2 * w) & (np.abs(lp[:, None, 1] - lp[None, :, 1]) <= w)
    same = (
        np.hypot(corr[:, None, 0] - corr[None, :, 0], corr[:, None, 1] - corr[None, :, 1]) <= cfg.consistency_xy_m
    ) & (np.abs(wrap_angle(corr[:, None, 2] - corr[None, :, 2])) <= cfg.consistency_theta_rad)
    agree = (near & same).sum(axis=1) - 1
    return np.asarray(agree >= cfg.consistency_min)


class _EdgeProblem:
    """The whitened residuals (3 per edge: x, y, theta of ``se2_relative(x_a, x_b) - z``, times ``w``) of
    relative-pose edges a -> b over poses [fixed (F, 3); free], indices into that stack: the free poses are
    the variables.  Their Jacobian is analytic and sparse, a 3 x 3 block per edge end on a free pose
    (``tests/test_rbpf.py`` checks it against finite differences)."""

    def __init__(self, fixed: FloatArray, a: IntArray, b: IntArray, z: FloatArray, w: FloatArray) -> None:
        self.fixed = np.asarray(fixed, dtype=np.float64).reshape(-1, 3)
        self.a, self.b, self.z, self.w = a, b, z, w
        nf = self.fixed.shape[0]
        n_var = 3 * max(int(max(a.max(initial=0), b.max(initial=0))) + 1 - nf, 0)
        rows: list[IntArray] = []
        cols: list[IntArray] = []
        self._ends: list[IntArray] = []
        for ends in (a, b):
            e = np.flatnonzero(ends >= nf)
            rows.append((3 * e[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2).ravel())
            cols.append((3 * (ends[e] - nf)[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1).ravel())
            self._ends.append(e)
        self._rows = np.concatenate(rows)
        self._cols = np.concatenate(cols)
        self._shape = (3 * a.size, n_var)

    def _poses(self, v: FloatArray) -> FloatArray:
        return np.vstack([self.fixed, v.reshape(-1, 3)])

    def residuals(self, v: FloatArray) -> FloatArray:
        xs = self._poses(v)
        r = np.asarray(se2_relative(xs[self.a], xs[self.b])) - self.z
        r[:, 2] = wrap_angle(r[:, 2])
        return np.asarray((r * self.w).ravel())

    def jacobian(self, v: FloatArray) -> csr_matrix:
        xs = self._poses(v)
        pa, pb = xs[self.a], xs[self.b]
        c, s = np.cos(pa[:, 2]), np.sin(pa[:, 2])
        dx, dy = pb[:, 0] - pa[:, 0], pb[:, 1] - pa[:, 1]
        k = self.a.size
        ja = np.zeros((k, 3, 3))
        ja[:, 0, 0], ja[:, 0, 1], ja[:, 0, 2] = -c, -s, -s * dx + c * dy
        ja[:, 1, 0], ja[:, 1, 1], ja[:, 1, 2] = s, -c, -c * dx - s * dy
        ja[:, 2, 2] = -1.0
        jb = np.zeros((k, 3, 3))
        jb[:, 0, 0], jb[:, 0, 1] = c, s
        jb[:, 1, 0], jb[:, 1, 1] = -s, c
        jb[:, 2, 2] = 1.0
        ja *= self.w[:, :, None]
        jb *= self.w[:, :, None]
        data = np.concatenate([ja[self._ends[0]].ravel(), jb[self._ends[1]].ravel()])
        return csr_matrix((data, (self._rows, self._cols)), shape=self._shape)


def _robust_cost(f: FloatArray, scale: float) -> float:
    """Half the sum of the soft-L1 losses of the residuals ``f``: scale^2 * 2 (sqrt(1 + (f/scale)^2) - 1) each."""
    z = (f / scale) ** 2
    return float(0.5 * scale**2 * np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)))


def _gauss_newton(problem: _EdgeProblem, v0: FloatArray, scale: float, max_iterations: int) -> tuple[FloatArray, float]:
    """Minimise the soft-L1 cost of ``problem``'s residuals from ``v0``: iteratively reweighted Gauss-Newton
    (each residual weighted by the loss's slope, 1 / sqrt(1 + (f/scale)^2)) on the sparse normal equations,
    solved directly (SuperLU), with Levenberg damping that grows when a step does not lower the cost.
    Stops when a step changes no coordinate by more than 1e-7 or the cost by less than 1e-10 of itself."""
    v = v0.copy()
    f = problem.residuals(v)
    cost = _robust_cost(f, scale)
    lam = 1e-6
    n = v.size
    if n == 0:
        return v, cost
    eye = identity(n, format="csc")
    for _ in range(max_iterations):
        jac = problem.jacobian(v)
        wts = 1.0 / np.sqrt(1.0 + (f / scale) ** 2)
        jw = jac.multiply(wts[:, None]).tocsr()
        h = (jac.T @ jw).tocsc()
        g = jac.T @ (wts * f)
        diag = h.diagonal()
        while True:
            step = spsolve(h + lam * diags(np.maximum(diag, 1e-12), format="csc") + 1e-12 * eye, -g)
            v_new = v + step
            f_new = problem.residuals(v_new)
            c_new = _robust_cost(f_new, scale)
            if np.isfinite(c_new) and c_new <= cost:
                break
            lam *= 10.0
            if lam > 1e8:
                return v, cost
        done = float(np.max(np.abs(step))) < 1e-7 or cost - c_new <= 1e-10 * max(cost, 1e-300)
        v, f, cost = v_new, f_new, c_new
        lam = max(lam / 10.0, 1e-9)
        if done:
            break
    return v, cost


def optimize_window(
    poses_xyt: FloatArray,
    free_from: int,
    chain_xyt: FloatArray,
    chain_std_xyt: FloatArray,
    loop_pairs: IntArray,
    loop_relative_xyt: FloatArray,
    cfg: PoseGraphConfig,
) -> tuple[FloatArray, float]:
    """An incremental round: the poses (N, 3) with those after ``free_from`` re-optimised and the rest held,
    over the chain edges among them and every loop edge with an end among them (its other end held where
    it is).  Pose ``free_from`` itself is held (the gauge).  The free poses start from the chain composed
    from it, not from where earlier rounds left them: a robust loss makes the optimum depend on the start,
    and one round after another from their own results ended at a higher cost than one batch round (the
    synthetic loop of tests/test_rbpf.py: 12.7 against 8.7).  Returns all N poses and the cost."""
    x = np.asarray(poses_xyt, dtype=np.float64)
    n = x.shape[0]
    k0 = int(free_from)
    lp = np.asarray(loop_pairs, dtype=np.int64).reshape(-1, 2)
    lz = np.asarray(loop_relative_xyt, dtype=np.float64).reshape(-1, 3)
    if n - k0 < 2:
        return x.copy(), 0.0
    sel = lp[:, 1] > k0  # a loop edge's later end is the free one (i < j)
    lp, lz = lp[sel], lz[sel]
    held = np.unique(np.concatenate([[k0], lp[:, 0][lp[:, 0] <= k0]]))
    index = {int(k): q for q, k in enumerate(held)}
    nf = held.size
    for k in range(k0 + 1, n):
        index[k] = nf + k - k0 - 1
    a = np.array([index[k] for k in range(k0, n - 1)] + [index[int(i)] for i in lp[:, 0]], dtype=np.int64)
    b = np.array([index[k] for k in range(k0 + 1, n)] + [index[int(j)] for j in lp[:, 1]], dtype=np.int64)
    z = np.vstack([np.asarray(chain_xyt, dtype=np.float64)[k0 : n - 1], lz])
    w_loop = [1.0 / cfg.loop_std_xy_m, 1.0 / cfg.loop_std_xy_m, 1.0 / cfg.loop_std_theta_rad]
    w = np.vstack([1.0 / np.asarray(chain_std_xyt, dtype=np.float64)[k0 : n - 1], np.tile(w_loop, (lp.shape[0], 1))])
    problem = _EdgeProblem(x[held], a, b, z, w)
    start = [x[k0]]
    for d in np.asarray(chain_xyt, dtype=np.float64)[k0 : n - 1]:
        start.append(se2_compose(start[-1], d))
    v, cost = _gauss_newton(problem, np.array(start[1:]).ravel(), cfg.robust_scale, cfg.max_evaluations)
    out = x.copy()
    out[k0 + 1 :] = v.reshape(-1, 3)
    out[:, 2] = wrap_angle(out[:, 2])
    return out, cost


def optimize_poses(
    initial_xyt: ArrayLike,
    chain_xyt: ArrayLike,
    loop_pairs: ArrayLike,
    loop_relative_xyt: ArrayLike,
    cfg: PoseGraphConfig,
    chain_std_xyt: ArrayLike | None = None,
) -> tuple[FloatArray, float]:
    """Step 3 of the module docstring: the poses (N, 3) minimising the chain edges (N - 1, 3) and loop edges
    (pairs (K, 2), relative poses (K, 3)) from ``initial_xyt`` (N, 3), the first pose held fixed; and the cost.
    ``chain_std_xyt`` (N - 1, 3) gives each chain edge's standard deviations (x, y, theta); default
    ``chain_std_xy_m`` / ``chain_std_theta_rad`` for all."""
    x0 = np.asarray(initial_xyt, dtype=np.float64)
    n = x0.shape[0]
    lp = np.asarray(loop_pairs, dtype=np.int64).reshape(-1, 2)
    a = np.concatenate([np.arange(n - 1), lp[:, 0]])
    b = np.concatenate([np.arange(1, n), lp[:, 1]])
    chain = np.asarray(chain_xyt, dtype=np.float64).reshape(-1, 3)
    z = np.vstack([chain, np.asarray(loop_relative_xyt, dtype=np.float64).reshape(-1, 3)])
    if chain_std_xyt is None:
        sd = _chain_std(cfg, n)
    else:
        sd = np.asarray(chain_std_xyt, dtype=np.float64)
        if sd.shape != (n - 1, 3) or not np.all(np.isfinite(sd) & (sd > 0)):
            raise ValueError(f"optimize_poses: chain_std_xyt must be positive ({n - 1}, 3), got shape {sd.shape}")
    w_loop = [1.0 / cfg.loop_std_xy_m, 1.0 / cfg.loop_std_xy_m, 1.0 / cfg.loop_std_theta_rad]
    w = np.vstack([1.0 / sd, np.tile(w_loop, (lp.shape[0], 1))])
    problem = _EdgeProblem(x0[:1], a, b, z, w)
    v, cost = _gauss_newton(problem, x0[1:].ravel(), cfg.robust_scale, cfg.max_evaluations)
    first = x0[0]
    out = np.vstack([first, v.reshape(-1, 3)])
    out[:, 2] = wrap_angle(out[:, 2])
    return out, cost


def refine_trajectory(
    poses_xyt: ArrayLike, scans: Sequence[ScanReference], cfg: PoseGraphConfig | None = None
) -> PoseGraphResult:
    """The trajectory ``poses_xyt`` (N, 3) of the scans ``scans`` (N) refined by loop closures and least
    squares (the module docstring); the input unchanged where no loop edge is found."""
    t0 = time.perf_counter()
    cfg = cfg or PoseGraphConfig()
    x = np.asarray(poses_xyt, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or not np.all(np.isfinite(x)):
        raise ValueError(f"refine_trajectory: poses must be finite (N, 3), got shape {x.shape}")
    if len(scans) != x.shape[0]:
        raise ValueError(f"refine_trajectory: {len(scans)} scans for {x.shape[0]} poses")
    n = x.shape[0]
    pairs = np.zeros((0, 2), dtype=np.int64)
    rel = np.zeros((0, 3))
    counts: list[int] = []
    cost = 0.0
    if n < 2:
        return PoseGraphResult(x.copy(), pairs, rel, (), cost, time.perf_counter() - t0)
    sd = _chain_std(cfg, n)
    if cfg.local_edges:
        chain, matched = local_edges(x, scans, cfg)
        sd[matched] = [cfg.local_std_xy_m, cfg.local_std_xy_m, cfg.local_std_theta_rad]
    else:
        chain, matched = np.asarray(se2_relative(x[:-1], x[1:])), np.zeros(n - 1, dtype=bool)
    # The first search runs around the filter's poses: the matched chain alone would throw away the filter's
    # own loop closures, and where no loop edge is found the input comes back unchanged.
    cur = x.copy()
    for _ in range(cfg.rounds):
        signals.checkpoint()
        prev = pairs
        pairs, rel = find_loops(cur, scans, cfg)
        ok = consistent_loops(cur, pairs, rel, cfg)
        pairs, rel = pairs[ok], rel[ok]
        counts.append(int(pairs.shape[0]))
        if pairs.shape[0] == 0 or (len(counts) > 1 and np.array_equal(pairs, prev)):
            break
        cur, cost = optimize_poses(cur, chain, pairs, rel, cfg, sd)
    wall_s = time.perf_counter() - t0
    return PoseGraphResult(cur, pairs, rel, tuple(counts), cost, wall_s, int(matched.sum()), chain, sd)
