"""Trajectory metrics: relation errors, drift per 10 m, SE(2) alignment and ATE."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.eval.trajectory import (
    align_se2,
    ate_se2,
    drift_per_10m,
    path_length_m,
    relative_errors,
    rot_drift_per_10m,
    segment_errors,
)
from hoverfly.transform import se2_compose, se2_inverse, se2_relative, wrap_angle


def random_walk(rng: np.random.Generator, n: int, step_m: float = 1.0, turn_rad: float = 0.4) -> np.ndarray:
    """A trajectory (n, 3) built by composing random forward-ish steps."""
    poses = [np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)])]
    for _ in range(n - 1):
        d = np.array([rng.uniform(0.2, 1.0) * step_m, rng.normal(0, 0.1) * step_m, rng.normal(0, turn_rad)])
        poses.append(se2_compose(poses[-1], d))
    return np.array(poses)


def from_deltas(start: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    poses = [start]
    for d in deltas:
        poses.append(se2_compose(poses[-1], d))
    return np.array(poses)


def test_identical_trajectories_have_zero_error() -> None:
    ref = random_walk(np.random.default_rng(0), 40)
    t, r = relative_errors(ref, ref)
    assert t.shape == (39,) and r.shape == (39,)
    assert np.allclose(t, 0.0, atol=1e-12) and np.allclose(r, 0.0, atol=1e-12)
    assert drift_per_10m(ref, ref) == pytest.approx(0.0, abs=1e-9)
    rmse, aligned = ate_se2(ref, ref)
    assert rmse == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(aligned, ref, atol=1e-9)


def test_constant_bias_per_step_gives_that_error() -> None:
    rng = np.random.default_rng(1)
    ref = random_walk(rng, 30)
    d_ref = se2_relative(ref[:-1], ref[1:])
    bias = np.array([0.03, -0.04, math.radians(2.0)])
    est = from_deltas(np.zeros(3), se2_compose(d_ref, bias))
    t, r = relative_errors(est, ref)
    assert np.allclose(t, 0.05, atol=1e-9)
    assert np.allclose(r, math.radians(2.0), atol=1e-9)


def test_scale_error_on_a_straight_line_gives_known_drift() -> None:
    n = 41
    ref = np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)])
    est = ref * np.array([1.02, 1.0, 1.0])  # 2 % too long
    seg = segment_errors(est, ref, 10.0)
    assert seg.start.size == n - 10
    assert np.all(seg.end - seg.start == 10)
    assert np.allclose(seg.length_m, 10.0)
    assert np.allclose(seg.trans_err_m, 0.2)
    assert drift_per_10m(est, ref) == pytest.approx(0.2)
    assert rot_drift_per_10m(est, ref) == pytest.approx(0.0, abs=1e-12)
    assert path_length_m(ref) == pytest.approx(40.0)


def test_segments_end_where_reference_has_travelled_the_length() -> None:
    ref = np.column_stack([np.cumsum([0.0, 0.7, 1.5, 0.7, 3.0, 6.0, 0.5]), np.zeros(7), np.zeros(7)])
    seg = segment_errors(ref, ref, 5.0)
    s = ref[:, 0]
    for i, j in zip(seg.start, seg.end, strict=True):
        assert s[j] - s[i] >= 5.0 and (j - 1 == i or s[j - 1] - s[i] < 5.0)
    assert list(seg.start) == [0, 1, 2, 3, 4]


def test_short_reference_gives_nan_drift() -> None:
    ref = np.column_stack([np.linspace(0, 5, 6), np.zeros(6), np.zeros(6)])
    assert math.isnan(drift_per_10m(ref, ref))
    assert math.isnan(rot_drift_per_10m(ref, ref))


@pytest.mark.parametrize("seed", range(10))
def test_metrics_invariant_to_a_global_rigid_transform_of_est(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    ref = random_walk(rng, 60)
    noise = np.column_stack([rng.normal(0, 0.05, 59), rng.normal(0, 0.05, 59), rng.normal(0, 0.02, 59)])
    est = from_deltas(np.zeros(3), se2_compose(se2_relative(ref[:-1], ref[1:]), noise))
    T = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-np.pi, np.pi)])
    moved = se2_compose(T, est)
    t0, r0 = relative_errors(est, ref)
    t1, r1 = relative_errors(moved, ref)
    assert np.allclose(t0, t1, atol=1e-9) and np.allclose(r0, r1, atol=1e-9)
    assert drift_per_10m(est, ref) == pytest.approx(drift_per_10m(moved, ref), abs=1e-9)
    assert ate_se2(est, ref)[0] == pytest.approx(ate_se2(moved, ref)[0], abs=1e-9)
    # and the noise really is what the relation error measures
    assert np.allclose(t0, np.hypot(noise[:, 0], noise[:, 1]), atol=1e-9)
    assert np.allclose(r0, np.abs(wrap_angle(noise[:, 2])), atol=1e-9)


@pytest.mark.parametrize("seed", range(10))
def test_alignment_recovers_a_random_rigid_transform(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    ref = random_walk(rng, 25)
    T = np.array([rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(-np.pi, np.pi)])
    est = se2_compose(se2_inverse(T), ref)
    T_hat = align_se2(est, ref)
    assert np.allclose(T_hat[:2], T[:2], atol=1e-8)
    assert abs(wrap_angle(T_hat[2] - T[2])) < 1e-9
    rmse, aligned = ate_se2(est, ref)
    assert rmse < 1e-8 and np.allclose(aligned[:, :2], ref[:, :2], atol=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_ate_is_no_worse_than_the_unaligned_error(seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    ref = random_walk(rng, 30)
    est = ref + rng.normal(0, 0.2, ref.shape)
    rmse, _ = ate_se2(est, ref)
    raw = float(np.sqrt(np.mean(np.sum((est[:, :2] - ref[:, :2]) ** 2, axis=1))))
    assert 0.0 < rmse <= raw + 1e-12


def test_explicit_pairs_match_consecutive_default() -> None:
    ref = random_walk(np.random.default_rng(4), 12)
    est = ref + np.random.default_rng(5).normal(0, 0.05, ref.shape)
    pairs = np.column_stack([np.arange(11), np.arange(1, 12)])
    a = relative_errors(est, ref)
    b = relative_errors(est, ref, pairs)
    assert np.allclose(a[0], b[0]) and np.allclose(a[1], b[1])


def test_bad_inputs_raise() -> None:
    ref = np.zeros((5, 3))
    with pytest.raises(ValueError, match=r"est_xyt: expected an \(N, 3\) array"):
        relative_errors(np.zeros((5, 2)), ref)
    with pytest.raises(ValueError, match="must have the same shape"):
        relative_errors(np.zeros((4, 3)), ref)
    with pytest.raises(ValueError, match=r"pairs: expected a \(K, 2\) integer array"):
        relative_errors(ref, ref, np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"pairs: row indices must be in \[0, 4\]"):
        relative_errors(ref, ref, np.array([[0, 5]]))
    with pytest.raises(ValueError, match=r"segment_m = -1\.0: must be a finite number > 0"):
        segment_errors(ref, ref, -1.0)
    with pytest.raises(ValueError, match="align_se2: need at least one pose"):
        align_se2(np.zeros((0, 3)), np.zeros((0, 3)))
