"""Errors of a planar trajectory against a reference: relative errors, drift per distance, ATE.

Pure numpy, no I/O.  Trajectories are (N, 3) arrays of SE(2) poses (x m, y m, theta rad),
row i of the estimate and row i of the reference being the same instant (e.g. the same
scan).  Estimate and reference may live in different frames: every metric here except
the unaligned parts of :func:`ate_se2` is invariant to a rigid transform of either.
Rows are compared in the order given; nothing assumes time order.

* :func:`relative_errors` -- the relation error of Kümmerle et al., "On measuring the
  accuracy of SLAM algorithms", Autonomous Robots 27(4), 2009: for a relation (i, j)
  with reference motion d_ref = ref_i^-1 (+) ref_j and estimated motion
  d_est = est_i^-1 (+) est_j, the error is e = d_ref^-1 (+) d_est; its translational
  part |e_xy| (m) and rotational part |e_theta| (rad) are reported separately.  By
  default the relations are consecutive rows (i, i+1), i.e. scan-to-scan odometry error;
  Kümmerle's published numbers use hand-made relations instead.
* :func:`drift_per_10m` -- segment drift in the manner of the KITTI odometry benchmark
  (Geiger et al., CVPR 2012), with segments measured in reference path length: see its
  docstring for the exact definition.
* :func:`ate_se2` -- absolute trajectory error after the least-squares rigid alignment of
  Umeyama (IEEE PAMI 13(4), 1991) restricted to SE(2) (no scale).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.transform import se2_compose, se2_relative, wrap_angle

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _poses(a: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected an (N, 3) array of (x, y, theta) poses, got shape {arr.shape}")
    return arr


def _pair(est: ArrayLike, ref: ArrayLike) -> tuple[FloatArray, FloatArray]:
    e = _poses(est, "est_xyt")
    r = _poses(ref, "ref_xyt")
    if e.shape != r.shape:
        raise ValueError(f"est_xyt {e.shape} and ref_xyt {r.shape} must have the same shape (N, 3)")
    return e, r


def relative_errors(
    est_xyt: ArrayLike, ref_xyt: ArrayLike, pairs: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]:
    """Relation errors (Kümmerle et al. 2009) of ``est_xyt`` (N, 3) against ``ref_xyt`` (N, 3).

    ``pairs`` (K, 2) holds row indices (i, j); default: consecutive rows (i, i + 1), K = N - 1.
    Returns (trans_err_m (K,), rot_err_rad (K,)), the translational norm and the absolute
    rotation of d_ref^-1 (+) d_est per relation.
    """
    e, r = _pair(est_xyt, ref_xyt)
    n = e.shape[0]
    if pairs is None:
        i = np.arange(n - 1)
        j = i + 1
    else:
        pr = np.asarray(pairs)
        if pr.ndim != 2 or pr.shape[1] != 2 or not np.issubdtype(pr.dtype, np.integer):
            raise ValueError(f"pairs: expected a (K, 2) integer array of row indices, got {pr.dtype} {pr.shape}")
        if pr.size and (pr.min() < 0 or pr.max() >= n):
            raise ValueError(f"pairs: row indices must be in [0, {n - 1}], got [{pr.min()}, {pr.max()}]")
        i, j = pr[:, 0], pr[:, 1]
    d_est = se2_relative(e[i], e[j])
    d_ref = se2_relative(r[i], r[j])
    err = se2_relative(d_ref, d_est)
    return np.hypot(err[:, 0], err[:, 1]), np.abs(wrap_angle(err[:, 2]))


def path_length_m(xyt: ArrayLike) -> float:
    """Length (m) of the polyline through the positions of ``xyt`` (N, 3), in row order."""
    a = _poses(xyt, "xyt")
    if a.shape[0] < 2:
        return 0.0
    return float(np.sum(np.hypot(*np.diff(a[:, :2], axis=0).T)))


@dataclass(frozen=True)
class SegmentErrors:
    """Per-segment endpoint errors: K segments from row ``start[k]`` to row ``end[k]``.

    ``length_m`` (K,) is each segment's reference path length (>= the segment length asked
    for); ``trans_err_m`` (K,) and ``rot_err_rad`` (K,) the relation error between its ends.
    """

    start: IntArray
    end: IntArray
    length_m: FloatArray
    trans_err_m: FloatArray
    rot_err_rad: FloatArray


def segment_errors(est_xyt: ArrayLike, ref_xyt: ArrayLike, segment_m: float = 10.0) -> SegmentErrors:
    """Endpoint errors of every segment of ``segment_m`` reference path length.

    For every start row i, the end row j is the first row after i whose reference path
    length from i (sum of the distances between consecutive rows) reaches ``segment_m``;
    starts with no such row are dropped.  The error of segment (i, j) is the relation
    error of :func:`relative_errors` on the pair (i, j): the estimate is aligned to the
    reference at row i and the translational / rotational discrepancy at row j is taken.
    """
    if not (math.isfinite(segment_m) and segment_m > 0.0):
        raise ValueError(f"segment_m = {segment_m}: must be a finite number > 0")
    e, r = _pair(est_xyt, ref_xyt)
    n = e.shape[0]
    steps = np.hypot(*np.diff(r[:, :2], axis=0).T) if n > 1 else np.zeros(0)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    # Small tolerance so a segment of exactly segment_m (up to rounding) counts as reaching it.
    end = np.searchsorted(s, s + segment_m * (1.0 - 1e-9), side="left")
    start = np.arange(n)
    keep = end < n
    start, end = start[keep].astype(np.int64), end[keep].astype(np.int64)
    pairs = np.column_stack([start, end]).astype(np.int64).reshape(-1, 2)
    t_err, r_err = relative_errors(e, r, pairs)
    return SegmentErrors(start, end, s[end] - s[start], t_err, r_err)


def drift_per_10m(est_xyt: ArrayLike, ref_xyt: ArrayLike, segment_m: float = 10.0) -> float:
    """Mean translational drift (m) per 10 m travelled, NaN if the reference is shorter than ``segment_m``.

    Definition (KITTI-style, every start row): take every segment (i, j) of
    :func:`segment_errors` (the first row j at which the reference has travelled
    ``segment_m`` from row i); align the estimate to the reference at row i; take the
    translational error at row j, divide it by the segment's reference path length L_ij
    and multiply by 10 m; average over all segments.  So 0.5 means the estimate's
    endpoint is off by 0.5 m, on average, after 10 m of travel.
    """
    seg = segment_errors(est_xyt, ref_xyt, segment_m)
    if seg.start.size == 0:
        return math.nan
    return float(np.mean(seg.trans_err_m / seg.length_m) * 10.0)


def rot_drift_per_10m(est_xyt: ArrayLike, ref_xyt: ArrayLike, segment_m: float = 10.0) -> float:
    """Mean rotational drift (rad) per 10 m travelled, defined as :func:`drift_per_10m` with |e_theta|."""
    seg = segment_errors(est_xyt, ref_xyt, segment_m)
    if seg.start.size == 0:
        return math.nan
    return float(np.mean(seg.rot_err_rad / seg.length_m) * 10.0)


def align_se2(est_xyt: ArrayLike, ref_xyt: ArrayLike) -> FloatArray:
    """The rigid transform T (3,) = (x, y, theta) minimising sum |T (+) p_est_i - p_ref_i|^2 over positions.

    Umeyama (1991) / Horn closed form in 2D, without scale.  ``T (+) est`` (via
    :func:`hoverfly.transform.se2_compose`) is the estimate in the reference frame.
    """
    e, r = _pair(est_xyt, ref_xyt)
    if e.shape[0] == 0:
        raise ValueError("align_se2: need at least one pose")
    pe, pr = e[:, :2], r[:, :2]
    me, mr = pe.mean(axis=0), pr.mean(axis=0)
    a, b = pe - me, pr - mr
    # Optimal rotation angle of the 2D Procrustes problem: atan2(sum cross, sum dot).
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    dot = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    if abs(cross) < 1e-12 and abs(dot) < 1e-12:
        # Positions carry no rotation (a single point or no spread): use the headings.
        theta = float(np.angle(np.mean(np.exp(1j * (r[:, 2] - e[:, 2])))))
    else:
        theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    t = mr - np.array([c * me[0] - s * me[1], s * me[0] + c * me[1]])
    return np.array([t[0], t[1], theta])


def ate_se2(est_xyt: ArrayLike, ref_xyt: ArrayLike) -> tuple[float, FloatArray]:
    """Absolute trajectory error: RMSE (m) of positions after :func:`align_se2`, and the aligned estimate (N, 3)."""
    e, r = _pair(est_xyt, ref_xyt)
    T = align_se2(e, r)
    aligned = se2_compose(T, e)
    rmse = float(np.sqrt(np.mean(np.sum((aligned[:, :2] - r[:, :2]) ** 2, axis=1))))
    return rmse, aligned


def _stats(prefix: str, values: FloatArray, unit: str, scale: float = 1.0) -> dict[str, float]:
    if values.size == 0:
        return {}
    v = values * scale
    return {
        f"{prefix}_mean_{unit}": float(np.mean(v)),
        f"{prefix}_std_{unit}": float(np.std(v)),
        f"{prefix}_median_{unit}": float(np.median(v)),
        f"{prefix}_max_{unit}": float(np.max(v)),
    }


def score_odometry(est_xyt: FloatArray, ref_xyt: FloatArray, ok: NDArray[np.bool_]) -> dict[str, float]:
    """Flat error metrics of ``est_xyt`` (N, 3) against ``ref_xyt`` (N, 3); ``ok`` (N,) marks matched scans."""
    m: dict[str, float] = {}
    if est_xyt.shape[0] < 2:
        return m
    t_err, r_err = relative_errors(est_xyt, ref_xyt)
    m.update(_stats("rel_trans_error", t_err, "m"))
    m.update(_stats("rel_rot_error", r_err, "deg", math.degrees(1.0)))
    ok_pair = ok[1:]
    if ok_pair.any():
        m["rel_trans_error_mean_ok_m"] = float(np.mean(t_err[ok_pair]))
        m["rel_rot_error_mean_ok_deg"] = math.degrees(float(np.mean(r_err[ok_pair])))
    m["pairs"] = int(t_err.size)
    m["pairs_over_10cm_or_2deg"] = int(np.sum((t_err > 0.10) | (r_err > math.radians(2.0))))
    m["drift_per_10m_m"] = drift_per_10m(est_xyt, ref_xyt)
    m["rot_drift_per_10m_deg"] = math.degrees(rot_drift_per_10m(est_xyt, ref_xyt))
    m["ate_m"] = ate_se2(est_xyt, ref_xyt)[0]
    m["path_length_m"] = path_length_m(ref_xyt)
    d = se2_relative(ref_xyt[:-1], ref_xyt[1:])
    step = np.hypot(d[:, 0], d[:, 1])
    turn = np.degrees(np.abs(wrap_angle(d[:, 2])))
    m["ref_step_median_m"] = float(np.median(step))
    m["ref_step_max_m"] = float(np.max(step))
    m["ref_turn_median_deg"] = float(np.median(turn))
    m["ref_turn_max_deg"] = float(np.max(turn))
    return m
