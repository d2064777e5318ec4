"""Estimate scoring: exact errors, and NEES of a consistent synthetic estimator lands in its bounds."""

import numpy as np
import pytest

from hoverfly.eval.estimation import interpolate_truth, score_estimates


def test_errors_are_exact_for_a_constant_offset() -> None:
    n = 50
    t = np.arange(n) * 0.1
    p = np.zeros((n, 3))
    v = np.zeros((n, 3))
    cov = np.tile(np.eye(6), (n, 1, 1))
    s = score_estimates(t, p + np.array([0.03, 0.04, 0.0]), v + np.array([0.0, 0.0, 0.02]), cov, p, v)
    assert s.pos_error_mean_m == pytest.approx(0.05)
    assert s.pos_error_max_m == pytest.approx(0.05)
    assert s.vel_error_mean_mps == pytest.approx(0.02)
    assert s.vel_error_std_mps == pytest.approx(0.0, abs=1e-12)


def test_consistent_estimator_has_nees_in_bounds_and_overconfident_one_not() -> None:
    rng = np.random.default_rng(0)
    n = 4000
    a = rng.normal(size=(6, 6))
    cov = a @ a.T * 1e-4 + np.eye(6) * 1e-5
    e = rng.multivariate_normal(np.zeros(6), cov, n)
    t = np.arange(n) * 0.01
    truth = np.zeros((n, 3))
    covs = np.tile(cov, (n, 1, 1))
    s = score_estimates(t, e[:, :3], e[:, 3:], covs, truth, truth)
    assert s.nees_fraction_in_bounds == pytest.approx(0.95, abs=0.02)
    assert s.nees_mean == pytest.approx(6.0, rel=0.05)
    bad = score_estimates(t, e[:, :3], e[:, 3:], covs / 10.0, truth, truth)
    assert bad.nees_fraction_in_bounds < 0.5


def test_interpolation_and_shape_errors() -> None:
    tt = np.array([0.0, 1.0, 2.0])
    vals = np.array([[0.0, 0.0], [1.0, 10.0], [2.0, 20.0]])
    np.testing.assert_allclose(interpolate_truth(tt, vals, np.array([0.5, 1.5])), [[0.5, 5.0], [1.5, 15.0]])
    with pytest.raises(ValueError, match=r"est_vel_mps has shape \(2, 2\), expected \(2, 3\)"):
        score_estimates(
            np.zeros(2), np.zeros((2, 3)), np.zeros((2, 2)), np.zeros((2, 6, 6)), np.zeros((2, 3)), np.zeros((2, 3))
        )
