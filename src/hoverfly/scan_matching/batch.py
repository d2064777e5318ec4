"""One scan matched against many references: the particle filter's particles, the pose graph's edges.

A :class:`Query` holds the scan's points thinned once; :func:`match_query` is
:func:`~hoverfly.scan_matching.matcher.match_table` with the search, refinement and covariance in one
kernel that releases the GIL, so that many matches run on threads.  :func:`crop_chains` and
:func:`cropped_table` cut several scans placed in one frame to the box a match can reach and build its
table.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.messages import MatchFailure
from hoverfly.scan_matching import _kernels
from hoverfly.scan_matching.config import MatchConfig
from hoverfly.scan_matching.likelihood import QMAX, LikelihoodTable, table_from_points
from hoverfly.scan_matching.matcher import (
    MatchResult,
    covariance_failure,
    low_score_detail,
    match_table,
    window_covariance,
)
from hoverfly.scan_matching.points import thin_points

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["Query", "crop_chains", "crop_chains_reference", "cropped_table", "match_query"]


@dataclass(frozen=True)
class Query:
    """A scan's sensor-frame points (N, 2) and the same points thinned to ``point_min_spacing_m`` (M, 2)."""

    points: FloatArray
    thinned: FloatArray
    point_min_spacing_m: float

    @staticmethod
    def from_points(points: ArrayLike, cfg: MatchConfig) -> Query:
        p = np.asarray(points, dtype=np.float64)
        return Query(p, thin_points(p, cfg.point_min_spacing_m), cfg.point_min_spacing_m)


def match_query(
    table: LikelihoodTable,
    query: Query,
    center_xyt: FloatArray,
    cfg: MatchConfig,
    inlier_range_m: float = math.inf,
) -> MatchResult:
    """:func:`~hoverfly.scan_matching.matcher.match_table` (``table``, ``query.points``, ``center_xyt`` (3,),
    ``cfg``, ``inlier_range_m``), the same result bit for bit, its search, refinement and covariance in one
    kernel that releases the GIL.  Cases that kernel does not cover (the exhaustive strategy, thinning with
    smoothing, too few points, the refinement leaving the best cell) go to match_table itself."""
    if query.point_min_spacing_m != cfg.point_min_spacing_m:
        raise ValueError(
            f"match_query: the query was thinned to {query.point_min_spacing_m} m, "
            f"cfg.point_min_spacing_m is {cfg.point_min_spacing_m}"
        )
    thinned = query.thinned
    n = int(thinned.shape[0])
    if (
        cfg.strategy != "multires"
        or table.n_coarse_levels < 1
        or cfg.thinning_smoothing_points != 0
        or n < cfg.min_points
        or table.n_points < cfg.min_points
    ):
        return match_table(table, query.points, center_xyt, cfg, inlier_range_m=inlier_range_m)
    eps = 1e-9
    hxy = math.floor(cfg.window_xy_m / cfg.step_xy_m + eps)
    ht = math.floor(cfg.window_theta_rad / cfg.step_theta_rad + eps)
    n_candidates = (2 * ht + 1) * (2 * hxy + 1) ** 2
    min_units = math.ceil(cfg.min_score_per_point * QMAX * n)
    ix = table.index
    beta_nats = min(1.0, cfg.cov_effective_points / max(n, 1)) * table.nats_per_unit
    cx, cy, ct = (float(v) for v in center_xyt)
    status, grid, fine, cov, score, n_in, n_in_near, n_near, n_cov, evaluated = _kernels.match_core(
        table.pyramid, table.level_offsets, table.level_heights, table.level_widths, table.level_shifts,
        table.slot_widths, table.origin_xy_m[0], table.origin_xy_m[1], table.resolution_m, table.cells_per_step,
        table.n_coarse_levels, ix.segments, ix.packed, ix.offsets, ix.ids, ix.origin_xy_m[0], ix.origin_xy_m[1],
        ix.bucket_m, ix.shape[0], ix.shape[1], table.saturation_m, thinned, cx, cy, ct, hxy, ht, cfg.step_xy_m,
        cfg.step_theta_rad, min_units, cfg.refine_iterations, float(inlier_range_m), cfg.min_points,
        cfg.cov_half_steps, beta_nats, 0.02, cfg.cov_extent_steps_xy,
    )  # fmt: skip
    if status == 0:
        return match_table(table, query.points, center_xyt, cfg, inlier_range_m=inlier_range_m)
    if status == 2:
        per_point = max(score, 0) / (QMAX * n)
        return MatchResult(
            pose_xyt=grid,
            grid_pose_xyt=grid.copy(),
            covariance=window_covariance(cfg),
            score=table.log_likelihood_nats(max(score, 0), n),
            score_per_point=per_point,
            n_points=n,
            ok=False,
            failure=MatchFailure.LOW_SCORE,
            candidates=n_candidates,
            evaluated=int(evaluated),
            strategy=cfg.strategy,
            failure_detail=low_score_detail(per_point, cfg),
        )
    failure, detail = covariance_failure(cov, cfg)
    return MatchResult(
        pose_xyt=fine,
        grid_pose_xyt=grid,
        covariance=cov,
        score=table.log_likelihood_nats(score, n),
        score_per_point=score / (QMAX * n),
        n_points=n,
        ok=failure is MatchFailure.NONE,
        failure=failure,
        candidates=n_candidates,
        evaluated=int(evaluated + n_cov),
        strategy=cfg.strategy,
        inlier_fraction=n_in_near / n_near if n_near else n_in / n,
        failure_detail=detail,
    )


def _chains_args(
    pts: ArrayLike, starts: ArrayLike, offsets: ArrayLike, where: str
) -> tuple[FloatArray, BoolArray, IntArray]:
    p = np.ascontiguousarray(pts, dtype=np.float64)
    st = np.ascontiguousarray(starts, dtype=np.bool_)
    off = np.ascontiguousarray(offsets, dtype=np.int64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{where}: pts must have shape (P, 2), got {p.shape}")
    if st.shape != (p.shape[0],):
        raise ValueError(f"{where}: starts must have shape ({p.shape[0]},), got {st.shape}")
    if off.ndim != 1 or off.size < 1 or off[0] != 0 or off[-1] != p.shape[0] or np.any(np.diff(off) < 0):
        raise ValueError(f"{where}: offsets must rise from 0 to {p.shape[0]} (the points' count), got {off!r}")
    return p, st, off


def crop_chains(
    pts: ArrayLike, starts: ArrayLike, offsets: ArrayLike, box: tuple[float, float, float, float]
) -> tuple[FloatArray, BoolArray]:
    """The points of several scans in one frame, pts (P, 2) with scan j in rows ``offsets[j]`` to
    ``offsets[j + 1]``, that lie in ``box`` (x0, y0, x1, y1) m (edges included), in order, and their
    contour chain starts (M,) bool: a kept point starts a chain if it did in ``starts`` (P,) or the point
    before it in its scan was dropped (so no contour bridges a cut)."""
    p, st, off = _chains_args(pts, starts, offsets, "crop_chains")
    out, out_st = _kernels.crop_chains(p, st, off, float(box[0]), float(box[1]), float(box[2]), float(box[3]))
    return np.asarray(out), np.asarray(out_st)


def crop_chains_reference(
    pts: ArrayLike, starts: ArrayLike, offsets: ArrayLike, box: tuple[float, float, float, float]
) -> tuple[FloatArray, BoolArray]:
    """Plain-numpy reference of :func:`crop_chains` (the tests compare the two)."""
    p, st, off = _chains_args(pts, starts, offsets, "crop_chains_reference")
    pts_out: list[FloatArray] = [np.zeros((0, 2))]
    st_out: list[BoolArray] = [np.zeros(0, dtype=np.bool_)]
    for a, b in itertools.pairwise(off):
        w = p[a:b]
        m = (w[:, 0] >= box[0]) & (w[:, 0] <= box[2]) & (w[:, 1] >= box[1]) & (w[:, 1] <= box[3])
        prev_kept = np.concatenate([[False], m[:-1]])
        pts_out.append(w[m])
        st_out.append((st[a:b] | ~prev_kept)[m])
    return np.concatenate(pts_out), np.concatenate(st_out)


def cropped_table(
    pts: ArrayLike,
    starts: ArrayLike,
    offsets: ArrayLike,
    box: tuple[float, float, float, float],
    cfg: MatchConfig,
) -> LikelihoodTable | None:
    """The likelihood table of the scans' points (as :func:`crop_chains` takes them) inside ``box``, or None
    with fewer than ``cfg.min_points`` points there."""
    p, st = crop_chains(pts, starts, offsets, box)
    if p.shape[0] < cfg.min_points:
        return None
    return table_from_points(p, st, cfg, where="cropped_table")
