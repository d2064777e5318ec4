"""Scoring a state estimate against ground truth: errors and filter consistency (NEES).

NEES (normalised estimation error squared, Bar-Shalom et al. 2001, §5.4) of a state
error e with covariance P is e^T P^-1 e; for a consistent filter it is chi-square
distributed with dim(e) degrees of freedom.  We report the fraction of samples inside
the two-sided 95% bounds of that distribution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import stats

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EstimationScore:
    pos_error_mean_m: float
    pos_error_max_m: float
    pos_error_rms_m: float
    vel_error_mean_mps: float
    vel_error_std_mps: float
    vel_error_max_mps: float
    nees_fraction_in_bounds: float
    nees_mean: float
    nees_dof: int


def interpolate_truth(t_truth_s: FloatArray, values: FloatArray, t_s: FloatArray) -> FloatArray:
    """Linear interpolation of truth rows (M, K) at times t_s (N,); times outside are clamped."""
    return np.column_stack([np.interp(t_s, t_truth_s, values[:, k]) for k in range(values.shape[1])])


def score_estimates(
    t_s: FloatArray,
    est_pos_m: FloatArray,
    est_vel_mps: FloatArray,
    est_cov_posvel: FloatArray,
    true_pos_m: FloatArray,
    true_vel_mps: FloatArray,
    confidence: float = 0.95,
) -> EstimationScore:
    """Errors of estimates (N, 3) against truth sampled at the same times, and NEES of the
    stacked (position, velocity) error with covariances ``est_cov_posvel`` (N, 6, 6).

    The position error is the 3D distance; velocity error the norm of the 3D velocity difference.
    """
    n = t_s.shape[0]
    for name, a, shape in (
        ("est_pos_m", est_pos_m, (n, 3)),
        ("est_vel_mps", est_vel_mps, (n, 3)),
        ("est_cov_posvel", est_cov_posvel, (n, 6, 6)),
        ("true_pos_m", true_pos_m, (n, 3)),
        ("true_vel_mps", true_vel_mps, (n, 3)),
    ):
        if a.shape != shape:
            raise ValueError(f"score_estimates: {name} has shape {a.shape}, expected {shape}")
    if n == 0:
        raise ValueError("score_estimates: no samples")
    dp = est_pos_m - true_pos_m
    dv = est_vel_mps - true_vel_mps
    ep = np.linalg.norm(dp, axis=1)
    ev = np.linalg.norm(dv, axis=1)
    e = np.concatenate([dp, dv], axis=1)
    nees = np.einsum("ni,ni->n", e, np.linalg.solve(est_cov_posvel, e[:, :, None])[:, :, 0])
    lo = stats.chi2.ppf((1.0 - confidence) / 2.0, 6)
    hi = stats.chi2.ppf(1.0 - (1.0 - confidence) / 2.0, 6)
    inside = (nees >= lo) & (nees <= hi)
    return EstimationScore(
        pos_error_mean_m=float(ep.mean()),
        pos_error_max_m=float(ep.max()),
        pos_error_rms_m=float(np.sqrt(np.mean(ep**2))),
        vel_error_mean_mps=float(ev.mean()),
        vel_error_std_mps=float(ev.std()),
        vel_error_max_mps=float(ev.max()),
        nees_fraction_in_bounds=float(inside.mean()),
        nees_mean=float(nees.mean()),
        nees_dof=6,
    )
