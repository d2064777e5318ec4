"""Private numba kernels of the particle filter (:mod:`hoverfly.mapping.rbpf`): one particle's reference points
cropped to a box, and a likelihood table built from them, without the Python glue of
:func:`~hoverfly.scan_matching.likelihood.build_likelihood_table` and with the GIL released, so that the
particles' tables can be built on several threads.

Call them only through :mod:`hoverfly.mapping.rbpf`, which validates input.  Each kernel has a plain-numpy
reference there (:func:`~hoverfly.mapping.rbpf.crop_chains_reference`) that a test compares it with.  The
table itself is built by :func:`hoverfly.scan_matching.likelihood.table_from_points`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from hoverfly.scan_matching import _kernels


@numba.njit(cache=True, nogil=True)
def crop_chains(
    pts: np.ndarray, starts: np.ndarray, offsets: np.ndarray, x0: float, y0: float, x1: float, y1: float
) -> tuple[np.ndarray, np.ndarray]:
    """The points of several scans (pts (P, 2), scan j in rows offsets[j]..offsets[j + 1]) inside the box
    [x0, x1] x [y0, y1], in order, and their chain starts (M,): a kept point starts a chain if it started
    one (``starts`` (P,)) or the point before it in its scan was not kept."""
    n = pts.shape[0]
    out = np.empty((n, 2))
    st = np.empty(n, dtype=np.bool_)
    k = 0
    for j in range(offsets.shape[0] - 1):
        prev_kept = False
        for i in range(offsets[j], offsets[j + 1]):
            px = pts[i, 0]
            py = pts[i, 1]
            keep = px >= x0 and px <= x1 and py >= y0 and py <= y1
            if keep:
                out[k, 0] = px
                out[k, 1] = py
                st[k] = starts[i] or not prev_kept
                k += 1
            prev_kept = keep
    return out[:k].copy(), st[:k].copy()


@numba.njit(cache=True, nogil=True)
def _wrap(a: float) -> float:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True, nogil=True)
def match_core(
    pyr: np.ndarray,
    lv_off: np.ndarray,
    lv_h: np.ndarray,
    lv_w: np.ndarray,
    lv_sh: np.ndarray,
    slot_w: np.ndarray,
    tox: float,
    toy: float,
    res: float,
    m: int,
    n_coarse: int,
    segs: np.ndarray,
    packed: np.ndarray,
    b_off: np.ndarray,
    ids: np.ndarray,
    iox: float,
    ioy: float,
    bucket_m: float,
    nbx: int,
    nby: int,
    dsat: float,
    q: np.ndarray,
    cx: float,
    cy: float,
    ct: float,
    hxy: int,
    ht: int,
    step_xy: float,
    step_t: float,
    min_units: int,
    refine_iters: int,
    near_m: float,
    min_points: int,
    cov_k: int,
    beta_nats: float,
    edge_fraction: float,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, int, int, int, int, int, int]:
    """The steps of :func:`hoverfly.scan_matching.matcher.match_table` for a multi-resolution table and
    thinned points q (N, 2), with the same kernels in the same order (so the same numbers bit for bit): the
    branch-and-bound search around (cx, cy, ct) in a window of +-hxy, +-ht steps, the continuous
    refinement and the covariance of :func:`hoverfly.scan_matching.covariance.estimate_covariance`
    (``fit_peak`` False).

    Returns (status, grid pose (3,), refined pose (3,), covariance (3, 3), score units, inliers, inliers
    near, points near, candidates of the covariance, nodes + leaves of the search).  Status 1: done; 2: the
    best score is below ``min_units`` (refined pose and covariance unset); 0: the refinement left the best
    cell's neighbourhood or kept too few inliers (match_table then takes the sub-grid peak fit: call it).
    """
    nt = 2 * ht + 1
    nx = 2 * hxy + 1
    theta = np.empty(nt)
    for a in range(nt):
        theta[a] = ct + step_t * float(a - ht)
    cos_t, sin_t = _kernels.cos_sin(theta)
    span = (nx - 1) * m
    flat, n_in, pu, pv, n_part = _kernels.prepare_cells(
        q, cos_t, sin_t, cx, cy, tox, toy, 1.0 / res, hxy * m, lv_h[0], lv_w[0], span, span, slot_w
    )
    top = 0
    while (1 << top) < nx:
        top += 1
    top = min(n_coarse, max(1, top))
    score, it, ix, iy, nodes, leaves = _kernels.branch_and_bound(
        pyr, lv_off, lv_h, lv_w, lv_sh, flat, n_in, pu, pv, n_part, nx, nx, m, ht, hxy, hxy, top, min_units
    )
    grid = np.empty(3)
    fine = np.zeros(3)
    cov = np.zeros((3, 3))
    b_t = it - ht
    b_x = ix - hxy
    b_y = iy - hxy
    if score < 0:
        grid[0] = cx
        grid[1] = cy
        grid[2] = ct
    else:
        grid[0] = cx + float(b_x) * step_xy
        grid[1] = cy + float(b_y) * step_xy
        grid[2] = _wrap(ct + float(b_t) * step_t)
    if score < min_units:
        return 2, grid, fine, cov, score, 0, 0, 0, 0, nodes + leaves
    x, y, th, n_inl, _, n_in_near, n_near = _kernels.refine_pose(
        q, grid[0], grid[1], grid[2], segs, packed, b_off, ids, iox, ioy, bucket_m, nbx, nby, dsat, 1e-3,
        refine_iters, near_m,
    )  # fmt: skip
    fine[0] = x
    fine[1] = y
    fine[2] = _wrap(th)
    d2 = _wrap(fine[2] - grid[2])
    if not (
        max(abs(fine[0] - grid[0]), abs(fine[1] - grid[1])) <= 4.0 * step_xy
        and abs(d2) <= 4.0 * step_t
        and n_inl >= min_points
    ):
        return 0, grid, fine, cov, score, n_inl, n_in_near, n_near, 0, nodes + leaves
    # estimate_covariance(fit_peak=False): a (2k + 1)^3 grid around the best, strides doubled along the
    # axes whose likelihood has not decayed at the grid's edge.
    k = cov_k
    t0 = pyr[lv_off[0] : lv_off[0] + lv_h[0] * lv_w[0]].reshape((lv_h[0], lv_w[0]))
    caps = (max(1, math.ceil(ht / k)), max(1, math.ceil(hxy / k)), max(1, math.ceil(hxy / k)))
    st0 = 1
    st1 = 1
    st2 = 1
    n_scored = 0
    na = 2 * k + 1
    ot = np.empty(na, dtype=np.int64)
    oxs = np.empty(na, dtype=np.int64)
    oys = np.empty(na, dtype=np.int64)
    at = np.empty(na)
    ax = np.empty(na)
    ay = np.empty(na)
    th_k = np.empty(na)
    while True:
        for a in range(na):
            o = a - k
            ot[a] = b_t + st0 * o
            oxs[a] = b_x + st1 * o
            oys[a] = b_y + st2 * o
            th_k[a] = ct + step_t * float(ot[a])
            at[a] = float(ot[a] - b_t) * step_t
            ax[a] = float(oxs[a] - b_x) * step_xy
            ay[a] = float(oys[a] - b_y) * step_xy
        c_k, s_k = _kernels.cos_sin(th_k)
        uu, vv = _kernels.point_cells(q, c_k, s_k, cx, cy, tox, toy, 1.0 / res, 0, 0)
        scores = _kernels.score_grid(t0, uu, vv, oxs, oys, m)
        n_scored += scores.size
        _, cv, edges = _kernels.likelihood_moments(scores.astype(np.float64), beta_nats, at, ax, ay)
        g0 = edges[0] > edge_fraction and st0 < caps[0]
        g1 = edges[1] > edge_fraction and st1 < caps[1]
        g2 = edges[2] > edge_fraction and st2 < caps[2]
        if not (g0 or g1 or g2):
            break
        if g0:
            st0 = min(2 * st0, caps[0])
        if g1:
            st1 = min(2 * st1, caps[1])
        if g2:
            st2 = min(2 * st2, caps[2])
    # cov + diag(floor), floor the variance of a uniform error over one (strided) grid cell.
    floor = ((st1 * step_xy) ** 2 / 12.0, (st2 * step_xy) ** 2 / 12.0, (st0 * step_t) ** 2 / 12.0)
    for r in range(3):
        for c in range(3):
            cov[r, c] = cv[r, c] + (floor[r] if r == c else 0.0)
    return 1, grid, fine, cov, score, n_inl, n_in_near, n_near, n_scored, nodes + leaves
