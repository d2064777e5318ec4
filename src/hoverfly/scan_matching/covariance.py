"""Covariance of a scan match from the likelihood around the best pose (Olson, "Real-time
correlative scan matching", ICRA 2009, §IV: the search's scores, exponentiated, form a
distribution over poses whose moments are the estimate and its uncertainty).

The candidates (dtheta, dx, dy) within +-k steps of the best form a dense 3D grid; each
is weighted by exp(beta (L - L_max)), L its log-likelihood in nats and beta = min(1,
n_eff / n): the n points of a scan are not independent (they share range biases,
mirror and 3D effects, sweep skew), so the scan counts as at most n_eff independent
measurements.  Where the weight has not decayed at the grid's edge along an axis (more
than ``edge_fraction`` of the mass on the two outer slabs), that axis's stride doubles
and the grid is scored again, up to a stride that reaches the search window's edge, or in x
and y ``extent_steps_xy`` steps from the best where that is further.  In a featureless
corridor this widens the support along the corridor to the whole window (or that extent),
so the covariance is elongated along it rather than falsely confident: a narrow window
around a prediction must not cap it, or the match confirms whatever the prediction was.

The weighted mean and covariance of the offsets (in m and rad) follow; a floor of
(stride step)^2 / 12 per axis (the variance of a uniform error over one grid cell)
keeps the covariance from claiming more than the grid resolves.  The multi-resolution
search never scores the whole window, so both searches use this same dense
neighbourhood; given the same best candidate they report the same covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.scan_matching import _kernels
from hoverfly.scan_matching.likelihood import LikelihoodTable
from hoverfly.scan_matching.search import SearchResult, SearchWindow, refine_subgrid, score_offsets
from hoverfly.transform import wrap_angle

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CovarianceEstimate:
    """Moments of the likelihood around a best candidate.

    ``mean_xyt`` (3,) and ``covariance`` (3, 3) (m^2, m rad, rad^2) in the table's frame;
    ``refined_xyt`` (3,) the sub-grid peak (:func:`refine_subgrid`); ``strides_steps`` the
    final (theta, x, y) strides; ``truncated`` per axis whether the likelihood still had
    not decayed at the support's edge at the largest stride; ``n_candidates`` scored.
    """

    mean_xyt: FloatArray
    covariance: FloatArray
    refined_xyt: FloatArray
    strides_steps: tuple[int, int, int]
    truncated: tuple[bool, bool, bool]
    n_candidates: int


def _moment_axes(
    where: str, shape: tuple[int, ...], offsets_theta_rad: ArrayLike, offsets_x_m: ArrayLike, offsets_y_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    ot = np.ascontiguousarray(offsets_theta_rad, dtype=np.float64)
    ox = np.ascontiguousarray(offsets_x_m, dtype=np.float64)
    oy = np.ascontiguousarray(offsets_y_m, dtype=np.float64)
    if shape != (ot.size, ox.size, oy.size) or 0 in shape:
        raise ValueError(
            f"{where}: grid of shape {shape} does not match its axes ({ot.size}, {ox.size}, {oy.size}) or is empty"
        )
    return ot, ox, oy


def likelihood_moments(
    log_likelihood_nats: ArrayLike, offsets_theta_rad: ArrayLike, offsets_x_m: ArrayLike, offsets_y_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Weights exp(L - max L) of a grid L (A, B, C) with axis offsets theta (A,), x (B,), y (C,).

    Returns the mean (3,) as (x, y, theta), the covariance (3, 3) in that order, and the
    marginal weights' edge fractions (3,) as (theta, x, y).  A numba kernel (it runs for
    every flight match); :func:`likelihood_moments_reference` is its numpy reference.
    """
    L = np.ascontiguousarray(log_likelihood_nats, dtype=np.float64)
    ot, ox, oy = _moment_axes("likelihood_moments", L.shape, offsets_theta_rad, offsets_x_m, offsets_y_m)
    if not np.isfinite(L).all():
        raise ValueError("likelihood_moments: the grid is not finite")
    return _kernels.likelihood_moments(L, 1.0, ot, ox, oy)


def likelihood_moments_reference(
    log_likelihood_nats: ArrayLike, offsets_theta_rad: ArrayLike, offsets_x_m: ArrayLike, offsets_y_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Plain-numpy reference of :func:`likelihood_moments`."""
    L = np.asarray(log_likelihood_nats, dtype=np.float64)
    ot, ox, oy = _moment_axes("likelihood_moments_reference", L.shape, offsets_theta_rad, offsets_x_m, offsets_y_m)
    if not np.all(np.isfinite(L)):
        raise ValueError("likelihood_moments_reference: the grid is not finite")
    w = np.exp(L - L.max())
    total = float(w.sum())
    mt = w.sum(axis=(1, 2)) / total
    mx = w.sum(axis=(0, 2)) / total
    my = w.sum(axis=(0, 1)) / total
    mean = np.array([mx @ ox, my @ oy, mt @ ot])
    dt = ot - mean[2]
    dx = ox - mean[0]
    dy = oy - mean[1]
    wn = w / total
    cxx = float(mx @ (dx * dx))
    cyy = float(my @ (dy * dy))
    ctt = float(mt @ (dt * dt))
    cxy = float(np.einsum("abc,b,c->", wn, dx, dy))
    cxt = float(np.einsum("abc,a,b->", wn, dt, dx))
    cyt = float(np.einsum("abc,a,c->", wn, dt, dy))
    cov = np.array([[cxx, cxy, cxt], [cxy, cyy, cyt], [cxt, cyt, ctt]])

    def edge(mg: FloatArray) -> float:
        return float(mg[0] + mg[-1]) if mg.size > 1 else 0.0

    return mean, cov, np.array([edge(mt), edge(mx), edge(my)])


def estimate_covariance(
    table: LikelihoodTable,
    points: ArrayLike,
    window: SearchWindow,
    best: SearchResult,
    half_steps: int = 4,
    effective_points: float = 50.0,
    edge_fraction: float = 0.02,
    fit_peak: bool = True,
    extent_steps_xy: int = 0,
) -> CovarianceEstimate:
    """Mean, covariance and sub-grid peak of the match around ``best`` (see the module docstring).

    With ``fit_peak`` False the sub-grid peak fit is skipped and ``refined_xyt`` is the grid pose;
    ``extent_steps_xy`` (steps of the window's xy step) lets the support grow in x and y past the window."""
    if not isinstance(half_steps, int) or half_steps < 1:
        raise ValueError(f"estimate_covariance: half_steps = {half_steps!r}: must be an integer >= 1")
    if not effective_points >= 1.0:
        raise ValueError(f"estimate_covariance: effective_points = {effective_points}: must be >= 1")
    if not 0.0 < edge_fraction < 1.0:
        raise ValueError(f"estimate_covariance: edge_fraction = {edge_fraction}: must be in (0, 1)")
    if isinstance(extent_steps_xy, bool) or not isinstance(extent_steps_xy, int) or extent_steps_xy < 0:
        raise ValueError(f"estimate_covariance: extent_steps_xy = {extent_steps_xy!r}: must be an integer >= 0")
    k = half_steps
    beta = min(1.0, effective_points / max(best.n_points, 1))
    nats = table.nats_per_unit
    b_t, b_x, b_y = best.offset_steps
    reach_xy = max(window.half_steps_xy, extent_steps_xy)
    caps = (
        max(1, math.ceil(window.half_steps_theta / k)),
        max(1, math.ceil(reach_xy / k)),
        max(1, math.ceil(reach_xy / k)),
    )
    strides = [1, 1, 1]
    steps = (window.step_theta_rad, window.step_xy_m, window.step_xy_m)
    ar = np.arange(-k, k + 1)
    refined_off: FloatArray | None = None
    n_scored = 0
    while True:
        ot = b_t + strides[0] * ar
        ox = b_x + strides[1] * ar
        oy = b_y + strides[2] * ar
        scores = score_offsets(table, points, window, ot, ox, oy)
        n_scored += scores.size
        if fit_peak and refined_off is None:
            refined_off = np.array([b_t, b_x, b_y], dtype=np.float64) + refine_subgrid(
                scores[k - 1 : k + 2, k - 1 : k + 2, k - 1 : k + 2] * nats
            )
        # Integer scores times beta * nats are the grid's log-likelihood: the kernel takes them as they are.
        mean, cov, edges = _kernels.likelihood_moments(
            scores.astype(np.float64),
            beta * nats,
            (ot - b_t) * steps[0],
            (ox - b_x) * steps[1],
            (oy - b_y) * steps[2],
        )
        grow = [edges[d] > edge_fraction and strides[d] < caps[d] for d in range(3)]
        if not any(grow):
            break
        for d in range(3):
            if grow[d]:
                strides[d] = min(2 * strides[d], caps[d])
    # covariance is ordered (x, y, theta); strides and steps (theta, x, y)
    floor = np.array([(strides[1] * steps[1]) ** 2, (strides[2] * steps[2]) ** 2, (strides[0] * steps[0]) ** 2]) / 12.0
    cov = cov + np.diag(floor)
    best_pose = best.pose_xyt
    mean_xyt = np.array([best_pose[0] + mean[0], best_pose[1] + mean[1], float(wrap_angle(best_pose[2] + mean[2]))])
    return CovarianceEstimate(
        mean_xyt=mean_xyt,
        covariance=cov,
        refined_xyt=window.pose_of(refined_off) if refined_off is not None else best_pose.copy(),
        strides_steps=(strides[0], strides[1], strides[2]),
        truncated=(bool(edges[0] > edge_fraction), bool(edges[1] > edge_fraction), bool(edges[2] > edge_fraction)),
        n_candidates=n_scored,
    )
