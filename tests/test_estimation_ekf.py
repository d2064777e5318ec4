"""The real-time EKF (hoverfly.estimation.ekf): accuracy and consistency on a simulated flight,
gating, the Joseph form, bias estimation, frames, and every bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from hoverfly.estimation import _kernels
from hoverfly.estimation.ekf import (
    I_ANCHOR,
    I_ODOM_BIAS,
    I_YAW,
    N_STATE,
    AttitudeInput,
    CorrectionInput,
    Ekf,
    EkfConfig,
    EkfSnapshot,
    HeightInput,
    ImuInput,
    PoseInput,
    check_covariance,
    joseph_update_reference,
    propagate_reference,
)
from hoverfly.messages import AttitudeSample, ImuSample, MatchFailure, ScanMatchEstimate
from hoverfly.sim.config import ImuConfig
from hoverfly.transform import rot_from_rpy, se2_compose, se2_inverse, se2_relative, wrap_angle
from hoverfly.validation import ConfigError
from test_estimation_flight import CFG, RunResult, SyntheticFlight, make_flight, new_ekf, run, synth_poses

G = CFG.vehicle.gravity_mps2
NEES_LO, NEES_HI = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)


@pytest.fixture(scope="module")
def flight() -> SyntheticFlight:
    return make_flight(seed=1, duration_s=25.0)


@pytest.fixture(scope="module")
def base(flight: SyntheticFlight) -> tuple[Ekf, RunResult]:
    ekf = new_ekf(flight)
    return ekf, run(flight, ekf, synth_poses(flight, seed=2))


def errors(flight: SyntheticFlight, r: RunResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position error norm (K,), velocity error norm (K,), NEES of (p, v) (K,)."""
    e = np.hstack([r.p - flight.p, r.v - flight.v])
    nees = np.einsum("ki,kij,kj->k", e, np.linalg.inv(r.P_pv), e)
    return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1), nees


def test_accuracy_beats_the_paper_in_room(flight: SyntheticFlight, base: tuple[Ekf, RunResult]) -> None:
    ekf, r = base
    ep, ev, _ = errors(flight, r)
    print(f"pos err mean {ep.mean():.4f} max {ep.max():.4f} m; vel err mean {ev.mean():.4f} std {ev.std():.4f} m/s")
    # Paper §5.2: < 1.5 cm mean position error, 0.02 m/s mean and 0.025 m/s std velocity error.
    assert ep.mean() < 0.015 and ev.mean() < 0.02 and ev.std() < 0.025
    # What this filter actually achieves (about 3.5 mm and 6 mm/s), with margin.
    assert ep.mean() < 0.007 and ev.mean() < 0.012 and ev.std() < 0.012
    # The flight turns through +-pi: the yaw stays right across the wrap.
    assert np.max(np.abs(flight.rpy[:, 2])) > 3.0
    assert np.max(np.abs(wrap_angle(r.yaw - flight.rpy[:, 2]))) < 0.01
    st = ekf.counters
    assert st.heights_accepted == len(flight.scans) and st.heights_rejected == 0
    assert st.poses_rejected <= 5 and st.poses_accepted + st.poses_rejected == len(flight.scans)


def test_nees_inside_its_95pct_bounds_for_90pct_of_the_run(
    flight: SyntheticFlight, base: tuple[Ekf, RunResult]
) -> None:
    _, r = base
    _, _, nees = errors(flight, r)
    frac = float(np.mean((nees > NEES_LO) & (nees < NEES_HI)))
    print(f"NEES mean {nees.mean():.2f} (6 expected), fraction in [{NEES_LO:.2f}, {NEES_HI:.2f}]: {frac:.3f}")
    assert frac >= 0.90
    assert 4.5 < nees.mean() < 8.0


def test_biases_converge_to_the_true_imu_biases(flight: SyntheticFlight, base: tuple[Ekf, RunResult]) -> None:
    ekf, r = base
    # The attitude sensor's constant bias tips the measured gravity: in x, y the filter sees
    # b_a + (I - R(bias)^T) g e_z (see the ekf module docstring).
    br, bp = flight.attitude_bias_rad
    g_body = np.array([0.0, 0.0, G])
    effective = flight.accel_bias[-1] + g_body - rot_from_rpy(br, bp, 0.0).T @ g_body
    err_a = ekf.accel_bias_mps2 - effective
    err_g = ekf.gyro_bias_z_radps - flight.gyro_bias[-1, 2]
    sd = np.sqrt(np.diag(ekf.P))
    print(f"accel bias error {err_a} m/s^2 (prior std 0.05-0.07); gyro z bias error {err_g:.2e} rad/s")
    assert np.all(np.abs(err_a) < 4.0 * sd[7:10]) and np.all(np.abs(err_a) < 0.01)
    assert abs(err_g) < 4.0 * sd[10] and abs(err_g) < 0.001
    # The estimate moved from zero toward the truth and its uncertainty shrank from the prior.
    assert np.linalg.norm(err_a) < 0.2 * np.linalg.norm(effective)
    assert abs(err_g) < 0.2 * abs(flight.gyro_bias[-1, 2])
    assert np.all(sd[7:10] < 0.5 * CFG.imu.accel_bias_initial_std_mps2)
    # The mid-flight estimates keep getting closer.
    k = len(r.accel_bias) // 5
    assert np.linalg.norm(r.accel_bias[k] - effective) > np.linalg.norm(err_a)


def test_outlier_poses_are_gated(flight: SyntheticFlight) -> None:
    every = 37
    poses = synth_poses(flight, seed=2, outlier_every=every, outlier_offset_m=1.0)
    ekf = new_ekf(flight)
    r = run(flight, ekf, poses)
    outliers = [j for j in range(1, len(poses)) if j % every == 0]
    assert not any(r.pose_accepted[j] for j in outliers)
    good = [ok for j, ok in enumerate(r.pose_accepted) if j % every or j == 0]
    assert np.mean(good) > 0.99
    assert ekf.counters.poses_rejected >= len(outliers)
    ep, ev, _ = errors(flight, r)
    assert ep.mean() < 0.007 and ev.mean() < 0.012


def test_joseph_form_keeps_the_covariance_symmetric_and_positive_definite(base: tuple[Ekf, RunResult]) -> None:
    _, r = base
    assert np.all(r.min_eig > 0.0)
    assert np.all(r.max_asym == 0.0)
    # Near-perfect measurements over and over: the plain (I - K H) P form loses definiteness here.
    ekf = Ekf(EkfConfig(), ImuConfig(), np.array([1.0, 2.0, 1.0]), 0.3, 0.0)
    ekf.set_odom_anchor(np.zeros(3))
    for k in range(1, 301):
        t = 0.005 * k
        ekf.predict_imu(ImuSample(t, np.array([0.0, 0.0, G]), np.zeros(3)))
        if k % 5 == 0:
            assert ekf.update_pose((t, ekf.x[[0, 1, I_YAW]], 1e-16 * np.eye(3)))
            assert ekf.update_height(t, float(ekf.x[2]), 1e-16)
    P = ekf.P
    assert np.array_equal(P, P.T)
    assert np.linalg.eigvalsh(P)[0] > 0.0


def test_a_height_over_a_desk_is_gated(flight: SyntheticFlight, base: tuple[Ekf, RunResult]) -> None:
    ekf, _ = base
    snap = ekf.get_state()
    t, z = ekf.stamp_s, float(ekf.x[2])
    out = ekf.apply(HeightInput(t, z - 0.74, 0.003**2))
    assert not out.accepted and out.mahalanobis2 > chi2.ppf(0.999, 1)
    assert ekf.counters.heights_rejected == 1
    assert ekf.update_height(t, z + 0.002, 0.003**2)
    ekf.set_state(snap)


def test_still_and_tilted_specific_force_give_the_right_acceleration() -> None:
    # Hovering level: the accelerometer's +g cancels gravity.
    ekf = Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0)
    for k in range(1, 201):
        ekf.predict_imu(ImuSample(0.005 * k, np.array([0.0, 0.0, G]), np.zeros(3)))
    assert np.allclose(ekf.x[0:6], 0.0, atol=1e-12)
    # Pitched nose-down by 0.1 rad with the thrust holding height: accelerate along +x (FLU, positive pitch).
    ekf = Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0)
    ekf.set_attitude(AttitudeSample(0.0, 0.0, 0.1))
    f = np.array([0.0, 0.0, G / math.cos(0.1)])
    for k in range(1, 201):
        ekf.predict_imu(ImuSample(0.005 * k, f, np.zeros(3)))
    est = ekf.estimate()
    assert est.acceleration_mps2 == pytest.approx([G * math.tan(0.1), 0.0, 0.0], abs=1e-9)
    assert est.velocity_mps == pytest.approx([G * math.tan(0.1), 0.0, 0.0], abs=1e-9)
    # Positive roll accelerates to -y.
    ekf = Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0)
    ekf.set_attitude(AttitudeSample(0.0, 0.1, 0.0))
    ekf.predict_imu(ImuSample(0.0, np.array([0.0, 0.0, G / math.cos(0.1)]), np.zeros(3)))
    assert ekf.estimate().acceleration_mps2 == pytest.approx([0.0, -G * math.tan(0.1), 0.0], abs=1e-9)


def test_yaw_rate_follows_the_euler_rate_map() -> None:
    roll, q, r = 0.3, 0.2, 0.5
    ekf = Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0)
    ekf.set_attitude(AttitudeSample(0.0, roll, 0.0))
    # Body rates that hold roll and pitch still while yawing: p = 0 needs q sin(roll) + r cos(roll) = yaw rate
    # and q cos(roll) - r sin(roll) = 0 (pitch rate) -> q = r tan(roll).
    q = r * math.tan(roll)
    w = np.array([0.0, q, r])
    ekf.predict_imu(ImuSample(0.0, np.array([0.0, 0.0, G]), w))
    expected = q * math.sin(roll) + r * math.cos(roll)
    assert ekf.estimate().yaw_rate_radps == pytest.approx(expected, rel=1e-12)
    for k in range(1, 101):
        ekf.predict_imu(ImuSample(0.005 * k, np.array([0.0, 0.0, G]), w))
    assert float(ekf.x[I_YAW]) == pytest.approx(expected * 0.5, rel=1e-9)
    assert ekf.roll_pitch_rad == pytest.approx((roll, 0.0), abs=1e-12)


def test_the_laser_mount_offset_is_accounted_for_under_tilt() -> None:
    offset = (0.0, 0.0, 0.08)
    ekf = Ekf(EkfConfig(laser_offset_body_m=offset), ImuConfig(), np.array([1.0, 2.0, 1.0]), 0.5, 0.0)
    ekf.set_odom_anchor(np.zeros(3))
    ekf.set_attitude(AttitudeSample(0.0, 0.2, -0.1))
    o = rot_from_rpy(0.2, -0.1, 0.5) @ np.array(offset)
    assert np.hypot(o[0], o[1]) > 0.015  # the laser sits 1.8 cm sideways of the body origin
    laser = np.array([1.0 + o[0], 2.0 + o[1], 0.5])
    assert ekf.update_pose((0.0, laser, np.diag([1e-6, 1e-6, 1e-8])))
    assert ekf.x[0:2] == pytest.approx([1.0, 2.0], abs=1e-12)


def test_the_odometry_frame_is_anchored_at_the_first_pose() -> None:
    cfg = EkfConfig(laser_offset_body_m=(0.0, 0.0, 0.0), initial_position_std_m=1.0)
    ekf = Ekf(cfg, ImuConfig(), np.array([2.0, 1.0, 1.0]), 1.0, 0.0)
    assert ekf.odom_anchor_xyt is None
    assert ekf.update_pose((0.0, np.zeros(3), np.zeros((3, 3))))
    assert ekf.odom_anchor_xyt == pytest.approx([2.0, 1.0, 1.0])
    # The anchor is the pose then: as uncertain as it, and fully correlated with it.
    P = ekf.P
    pose, anchor = [0, 1, I_YAW], list(range(I_ANCHOR.start, I_ANCHOR.stop))
    np.testing.assert_allclose(P[np.ix_(anchor, anchor)], P[np.ix_(pose, pose)], atol=1e-9)
    np.testing.assert_allclose(P[np.ix_(anchor, pose)], P[np.ix_(pose, pose)], atol=1e-9)
    # With a known anchor, 10 cm forward in the matcher's frame is 10 cm along yaw = 1 rad in the world.
    ekf = Ekf(cfg, ImuConfig(), np.array([2.0, 1.0, 1.0]), 1.0, 0.0)
    ekf.set_odom_anchor([2.0, 1.0, 1.0])
    assert ekf.update_pose((0.0, np.array([0.1, 0.0, 0.0]), 1e-10 * np.eye(3)))
    assert ekf.x[0:2] == pytest.approx([2.0 + 0.1 * math.cos(1.0), 1.0 + 0.1 * math.sin(1.0)], abs=1e-6)
    # The covariance turns with the frame: uncertain only along the odometry x axis.
    ekf2 = Ekf(EkfConfig(laser_offset_body_m=(0.0, 0.0, 0.0)), ImuConfig(), np.zeros(3), math.pi / 2, 0.0)
    ekf2.set_odom_anchor([0.0, 0.0, math.pi / 2])
    assert ekf2.update_pose((0.0, np.zeros(3), np.diag([1.0, 1e-8, 1e-8])))
    P = ekf2.P
    assert P[0, 0] < 1e-6 < P[1, 1]  # odometry x is world y


def test_failed_matches_are_skipped_and_counted() -> None:
    ekf = Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0)
    m = ScanMatchEstimate(
        0.0, np.full(3, np.nan), np.zeros(3), np.full((3, 3), np.nan), 0.0, False, MatchFailure.TOO_FEW_POINTS
    )
    assert not ekf.update_pose(m)
    assert ekf.counters.poses_not_ok == 1 and ekf.odom_anchor_xyt is None
    good = dataclasses.replace(m, pose_xyt=np.zeros(3), covariance=1e-4 * np.eye(3), ok=True, failure=MatchFailure.NONE)
    assert ekf.update_pose(good) and ekf.counters.poses_accepted == 1


def test_snapshots_restore_exactly(flight: SyntheticFlight) -> None:
    ekf = new_ekf(flight)
    poses = synth_poses(flight, seed=4)
    run(flight, ekf, poses, until_s=2.0)
    snap = ekf.get_state()
    assert isinstance(snap, EkfSnapshot)
    run(flight, ekf, None, heights=None, since_s=2.0, until_s=2.5)
    after = ekf.x
    ekf.set_state(snap)
    assert ekf.stamp_s == snap.stamp_s and np.array_equal(ekf.x, snap.x)
    for t, kind, payload in flight.events:
        if 2.0 < t <= 2.5 and kind == 0:
            ekf.predict_imu(payload)
        elif 2.0 < t <= 2.5 and kind == 1:
            ekf.set_attitude(payload)
    assert np.array_equal(ekf.x, after)


def test_estimate_reports_the_state_and_its_covariance(base: tuple[Ekf, RunResult]) -> None:
    ekf, _ = base
    est = ekf.estimate()
    x = ekf.x
    assert est.stamp_s == ekf.stamp_s
    assert np.array_equal(est.position_m, x[0:3]) and np.array_equal(est.velocity_mps, x[3:6])
    assert est.yaw_rad == x[I_YAW]
    assert est.covariance.shape == (8, 8) and np.allclose(est.covariance, est.covariance.T)
    assert np.linalg.eigvalsh(est.covariance)[0] > 0.0
    assert np.linalg.norm(est.acceleration_mps2) < 3.0


def test_config_validation_names_the_field_and_range() -> None:
    with pytest.raises(ConfigError, match=r"EkfConfig.initial_position_std_m = 0.0: must be in \(0.0, 100.0\]"):
        EkfConfig(initial_position_std_m=0.0)
    with pytest.raises(ConfigError, match=r"EkfConfig.gate_probability = 0.3: must be in \[0.5, 1.0\]"):
        EkfConfig(gate_probability=0.3)
    with pytest.raises(ConfigError, match=r"EkfConfig.laser_offset_body_m: expected 3 values"):
        EkfConfig(laser_offset_body_m=(0.0, 0.1))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"EkfConfig.attitude_noise_std_rad: expected a finite number"):
        EkfConfig(attitude_noise_std_rad=math.nan)
    assert math.isinf(Ekf(EkfConfig(gate_probability=1.0), ImuConfig(), np.zeros(3), 0.0, 0.0)._gate3)


def test_bad_inputs_raise_clear_errors() -> None:
    def fresh() -> Ekf:
        e = Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 1.0)
        e.predict_imu(ImuSample(1.0, np.array([0.0, 0.0, G]), np.zeros(3)))
        return e

    with pytest.raises(ValueError, match=r"initial_position_m: expected shape \(3,\), got \(2,\)"):
        Ekf(EkfConfig(), ImuConfig(), np.zeros(2), 0.0, 0.0)
    with pytest.raises(ValueError, match=r"cfg must be an EkfConfig"):
        Ekf(ImuConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0)  # type: ignore[arg-type]
    ekf = fresh()
    with pytest.raises(ValueError, match=r"ImuInput.accel_mps2: must be finite"):
        ekf.predict_imu(ImuSample(1.1, np.array([0.0, np.nan, G]), np.zeros(3)))
    with pytest.raises(ValueError, match=r"ImuInput.gyro_radps: expected shape \(3,\), got \(2,\)"):
        ekf.predict_imu(ImuSample(1.1, np.zeros(3), np.zeros(2)))
    with pytest.raises(ValueError, match=r"ImuInput.stamp_s = 0.9.* is before the filter time .*backwards"):
        ekf.predict_imu(ImuSample(0.9, np.zeros(3), np.zeros(3)))
    with pytest.raises(ValueError, match=r"expected an ImuSample"):
        ekf.predict_imu((1.2, np.zeros(3), np.zeros(3)))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"AttitudeInput.roll_rad: expected a finite angle"):
        ekf.set_attitude(AttitudeSample(1.2, math.nan, 0.0))
    with pytest.raises(ValueError, match=r"AttitudeInput.pitch_rad = 1.5: must be in \(-1.2, 1.2\) rad"):
        ekf.set_attitude(AttitudeSample(1.2, 0.0, 1.5))
    with pytest.raises(ValueError, match=r"AttitudeInput.stamp_s = 0.5.* before the filter time"):
        ekf.set_attitude(AttitudeSample(0.5, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"PoseInput.pose_xyt_odom: expected shape \(3,\), got \(2,\)"):
        ekf.update_pose((1.2, np.zeros(2), np.eye(3)))
    with pytest.raises(ValueError, match=r"PoseInput.covariance: expected shape \(3, 3\)"):
        ekf.update_pose((1.2, np.zeros(3), np.eye(2)))
    with pytest.raises(ValueError, match=r"PoseInput.covariance: must be finite"):
        ekf.update_pose((1.2, np.zeros(3), np.full((3, 3), np.nan)))
    with pytest.raises(ValueError, match=r"PoseInput.covariance: must be symmetric"):
        ekf.update_pose((1.2, np.zeros(3), np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])))
    with pytest.raises(ValueError, match=r"PoseInput.covariance: must be positive semi-definite"):
        ekf.update_pose((1.2, np.zeros(3), np.diag([1.0, -1e-3, 1.0])))
    with pytest.raises(ValueError, match=r"PoseInput.covariance: must be positive semi-definite"):
        ekf.update_pose(ScanMatchEstimate(1.2, np.zeros(3), np.zeros(3), -np.eye(3), 1.0, True))
    with pytest.raises(ValueError, match=r"PoseInput.stamp_s: expected a finite time"):
        ekf.update_pose((math.inf, np.zeros(3), np.eye(3)))
    with pytest.raises(ValueError, match=r"PoseInput.stamp_s = 0.5.* before the filter time"):
        ekf.update_pose((0.5, np.zeros(3), np.eye(3)))
    with pytest.raises(ValueError, match=r"expected a ScanMatchEstimate or"):
        ekf.update_pose([1.2, np.zeros(3), np.eye(3)])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"HeightInput.height_m: expected a finite height"):
        ekf.update_height(1.2, math.nan, 1e-4)
    with pytest.raises(ValueError, match=r"HeightInput.var_m2: expected a finite variance >= 0"):
        ekf.update_height(1.2, 1.0, -1e-4)
    with pytest.raises(ValueError, match=r"HeightInput.stamp_s = 0.5.* before the filter time"):
        ekf.update_height(0.5, 1.0, 1e-4)
    with pytest.raises(ValueError, match=r"CorrectionInput.covariance: must be positive semi-definite"):
        ekf.replace_pose(1.2, np.zeros(3), -np.eye(3))
    with pytest.raises(ValueError, match=r"T_world_odom_xyt: must be finite"):
        ekf.set_odom_anchor([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match=r"set_state: expected an EkfSnapshot"):
        ekf.set_state(ekf.x)  # type: ignore[arg-type]
    # None of the refused inputs changed the filter.
    assert ekf.stamp_s == 1.0 and np.array_equal(ekf.x, fresh().x) and ekf.x.shape == (N_STATE,)


# ------------------------------------------------------------------ kernels against their references


def _random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = rng.normal(size=N_STATE) * 0.1
    x[I_YAW] = rng.uniform(-math.pi, math.pi)
    A = rng.normal(size=(N_STATE, N_STATE)) * 0.01
    return x, A @ A.T + 1e-6 * np.eye(N_STATE)


def test_the_prediction_kernel_matches_its_numpy_reference() -> None:
    rng = np.random.default_rng(3)
    ekf = Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0)
    q = ekf._q
    for k in range(20):
        x, P = _random_state(rng)
        roll, pitch = rng.uniform(-0.3, 0.3, size=2)
        f = np.array([0.3, -0.2, G]) + rng.normal(size=3) * 0.5
        w = rng.normal(size=3) * 0.5
        has = k % 5 != 0
        xr, Pr, rr, pr = propagate_reference(x, P, roll, pitch, 0.005, f if has else None, w if has else None, G, q)
        xk, Pk = x.copy(), P.copy()
        rk, pk = _kernels.propagate(xk, Pk, roll, pitch, 0.005, f, w, has, G, q)
        np.testing.assert_allclose(xk, xr, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(Pk, Pr, rtol=0.0, atol=1e-12 * float(np.max(np.abs(Pr))))
        assert np.array_equal(Pk, Pk.T)
        assert (rk, pk) == pytest.approx((rr, pr), abs=1e-14)


def test_the_update_kernel_matches_its_numpy_reference_and_gates() -> None:
    rng = np.random.default_rng(4)
    for m in (1, 3):
        x, P = _random_state(rng)
        H = rng.normal(size=(m, N_STATE))
        Rm = np.diag(rng.uniform(1e-4, 1e-3, size=m))
        y = rng.normal(size=m) * 0.01
        ok_r, d2_r, xr, Pr = joseph_update_reference(x, P, y, H, Rm, math.inf)
        xk, Pk = x.copy(), P.copy()
        ok_k, d2_k = _kernels.joseph_update(xk, Pk, y, H, Rm, math.inf)
        assert ok_r and ok_k and d2_k == pytest.approx(d2_r, rel=1e-9)
        np.testing.assert_allclose(xk, xr, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(Pk, Pr, rtol=0.0, atol=1e-12 * float(np.max(np.abs(Pr))))
        # A gate below the distance leaves the state untouched.
        xg, Pg = x.copy(), P.copy()
        ok_g, d2_g = _kernels.joseph_update(xg, Pg, y, H, Rm, 0.5 * d2_r)
        assert not ok_g and d2_g == pytest.approx(d2_r, rel=1e-9)
        assert np.array_equal(xg, x) and np.array_equal(Pg, P)


def test_the_estimate_covariance_is_the_jacobian_product() -> None:
    ekf = Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0)
    rng = np.random.default_rng(5)
    _, P = _random_state(rng)
    ekf._P = P
    ekf.set_attitude(AttitudeSample(0.0, 0.2, -0.1))
    J = np.zeros((8, N_STATE))
    J[0, 0] = J[1, 1] = J[2, 2] = J[3, I_YAW] = J[4, 3] = J[5, 4] = J[6, 5] = 1.0
    J[7, 10] = -math.cos(0.2) / math.cos(-0.1)
    np.testing.assert_allclose(ekf.estimate().covariance, J @ P @ J.T, rtol=0.0, atol=1e-15)


def test_covariance_checks_accept_psd_and_refuse_the_rest() -> None:
    rng = np.random.default_rng(6)
    for _ in range(300):
        A = rng.normal(size=(3, 3)) * rng.choice([1e-4, 1e-2, 1.0])
        C = A @ A.T
        if rng.random() < 0.3:
            w, V = np.linalg.eigh(C)
            w[0] = -abs(w[-1]) * rng.uniform(1e-6, 1.0)
            C = V @ np.diag(w) @ V.T
        psd = np.linalg.eigvalsh(C)[0] >= -1e-9 * np.max(np.abs(C))
        if psd:
            assert np.allclose(check_covariance(C, 3, "c"), C)
        else:
            with pytest.raises(ValueError, match=r"c: must be positive semi-definite"):
                check_covariance(C, 3, "c")
    assert np.array_equal(check_covariance(np.zeros((3, 3)), 3, "c"), np.zeros((3, 3)))


# ------------------------------------------------------------------ the odometry's drift model

DRIFT = EkfConfig(
    laser_offset_body_m=(0.0, 0.0, 0.0),
    odom_bias_std_m=0.002,
    odom_bias_std_rad=0.001,
    odom_bias_length_m=2.0,
    odom_bias_yaw_length_m=1.0,
    odom_keyframe_std_m=0.003,
    odom_keyframe_std_rad=0.002,
)


def test_the_odometry_bias_is_gauss_markov_in_the_distance_moved() -> None:
    ekf = Ekf(DRIFT, ImuConfig(), np.zeros(3), 0.0, 0.0)
    ekf.set_odom_anchor(np.zeros(3))
    ib = list(range(I_ODOM_BIAS.start, I_ODOM_BIAS.stop))
    assert np.all(np.diag(ekf.P)[ib] < 1e-11)  # zero at the odometry's origin
    # Huge measurement noise: the poses carry no information, only their motion drives the bias.
    big = np.diag([1e6, 1e6, 1e6])
    assert ekf.update_pose((0.0, np.zeros(3), big))
    assert ekf.update_pose((0.0, np.array([1.0, 0.0, 0.0]), big))
    phi_xy, phi_t = math.exp(-1.0 / 2.0), math.exp(-1.0 / 1.0)
    P = ekf.P
    assert P[ib[0], ib[0]] == pytest.approx(0.002**2 * (1.0 - phi_xy**2), rel=1e-6)
    assert P[ib[2], ib[2]] == pytest.approx(0.001**2 * (1.0 - phi_t**2), rel=1e-6)
    # Far away, it reaches its stationary variance; standing still changes nothing.
    assert ekf.update_pose((0.0, np.array([50.0, 0.0, 0.0]), big))
    before = ekf.P
    assert ekf.update_pose((0.0, np.array([50.0, 0.0, 0.0]), big))
    assert np.diag(before)[ib] == pytest.approx([0.002**2, 0.002**2, 0.001**2], rel=1e-6)
    assert np.diag(ekf.P)[ib] == pytest.approx(np.diag(before)[ib], rel=1e-9)


def test_a_keyframe_turns_the_odometry_frame_about_the_vehicle() -> None:
    cfg = dataclasses.replace(DRIFT, odom_keyframe_std_m=0.0, odom_bias_std_m=0.0, odom_bias_std_rad=0.0)
    ekf = Ekf(cfg, ImuConfig(), np.array([3.0, 1.0, 1.0]), 0.0, 0.0)
    ekf.set_odom_anchor(np.zeros(3))
    big = np.diag([1e6, 1e6, 1e6])
    assert ekf.update_pose((0.0, np.array([3.0, 1.0, 0.0]), big), new_keyframe=True)
    assert ekf.counters.keyframes == 1
    ia = list(range(I_ANCHOR.start, I_ANCHOR.stop))
    A = ekf.P[np.ix_(ia, ia)]
    # T_world_odom (+) z for the vehicle's own odometry pose z = (3, 1, 0): its world position does not move
    # with a pure yaw error of the keyframe (the map turned about the vehicle), its heading does.
    z = np.array([3.0, 1.0, 0.0])
    Jz = np.array([[1.0, 0.0, -z[1]], [0.0, 1.0, z[0]], [0.0, 0.0, 1.0]])  # d (a (+) z) / d a at a = 0
    W = Jz @ A @ Jz.T
    assert np.all(np.abs(W[:2, :2]) < 1e-9) and W[2, 2] == pytest.approx(0.002**2, rel=1e-6)
    # ... while the odometry's origin swings on a 3.2 m lever arm.
    assert A[0, 0] + A[1, 1] == pytest.approx(0.002**2 * 10.0, rel=1e-6)


def test_nees_stays_consistent_when_the_odometry_drifts_as_modelled(flight: SyntheticFlight) -> None:
    """Poses from an odometry whose frame steps at 'keyframes' and whose error wanders as a Gauss-Markov
    process in the distance moved (the EKF's drift model): the filter's NEES stays in its bounds."""
    rng = np.random.default_rng(8)
    cfg = dataclasses.replace(DRIFT, laser_offset_body_m=CFG.laser.offset_body_m)
    white = np.diag([0.002**2, 0.002**2, math.radians(0.05) ** 2])
    Lw = np.linalg.cholesky(white)
    poses, kf_flags = [], []
    anchor = flight.laser_xyt[0].copy()
    b = np.zeros(3)
    last = flight.laser_xyt[0]
    for j, t in enumerate(flight.scan_t_s):
        true = flight.laser_xyt[j]
        new_kf = j > 0 and j % 200 == 0
        if new_kf:  # the map's new keyframe, misplaced in its own frame
            d = rng.normal(size=3) * [0.003, 0.003, 0.002]
            anchor = se2_compose(se2_compose(true, se2_compose(d, se2_inverse(true))), anchor)
        s = math.hypot(*(true[:2] - last[:2]))
        last = true
        f = np.exp(-s / np.array([2.0, 2.0, 1.0]))
        b = f * b + np.sqrt(1.0 - f * f) * rng.normal(size=3) * [0.002, 0.002, 0.001]
        z = se2_compose(se2_inverse(anchor), true + b)
        if j > 0:
            z = z + Lw @ rng.normal(size=3)
        poses.append((float(t), z, white))
        kf_flags.append(new_kf)
    ekf = new_ekf(flight, cfg)
    r = run(flight, _KeyframeFeeder(ekf, kf_flags), poses)
    _, _, nees = errors(flight, r)
    frac = float(np.mean((nees > NEES_LO) & (nees < NEES_HI)))
    print(f"drifting odometry: NEES mean {nees.mean():.2f}, in bounds {frac:.3f}")
    assert frac >= 0.9 and 4.0 < nees.mean() < 8.5
    assert ekf.counters.keyframes == sum(kf_flags)
    # Without the drift model the same poses make the filter overconfident.
    plain = new_ekf(flight)
    _, _, nees_plain = errors(flight, run(flight, plain, poses))
    assert np.mean(nees_plain > NEES_HI) > 0.2


class _KeyframeFeeder:
    """An Ekf driven through ``run``'s estimator interface, with each pose's keyframe flag passed on."""

    def __init__(self, ekf: Ekf, flags: list[bool]) -> None:
        self.ekf = ekf
        self.flags = flags
        self.j = 0
        self.imu = ekf.predict_imu
        self.attitude = ekf.set_attitude
        self.height = ekf.update_height

    def pose(self, m: tuple[float, np.ndarray, np.ndarray]) -> bool:
        out = self.ekf.update_pose(m, new_keyframe=self.flags[self.j])
        self.j += 1
        return out


def test_the_attitude_bias_keeps_the_height_consistent_when_tilted() -> None:
    """A hover tilted back and forth whose roll and pitch read (0.01, -0.008) rad off: the tilt-corrected laser
    height is then off by -d (sin(roll) b_roll + sin(pitch) b_pitch), the same error in every scan at a given
    tilt.  With the attitude-bias states the filter's z covers it; without them it claims too much."""
    bias = np.array([0.01, -0.008])
    out = {}
    for std in (0.01, 0.0):
        cfg = EkfConfig(attitude_bias_std_rad=std, accel_unmodelled_vertical_density_mps2_per_sqrt_hz=0.0005)
        ekf = Ekf(cfg, ImuConfig(), np.array([0.0, 0.0, 1.0]), 0.0, 0.0)
        nz = []
        for k in range(1, 3001):
            t = 0.005 * k
            roll_t, pitch_t = 0.15 * math.sin(1.5 * t), 0.12 * math.sin(1.1 * t + 1.0)
            ekf.set_attitude(AttitudeSample(t, roll_t + bias[0], pitch_t + bias[1]))
            R = rot_from_rpy(roll_t, pitch_t, 0.0)
            ekf.predict_imu(ImuSample(t, R.T @ np.array([0.0, 0.0, G]), np.zeros(3)))
            if k % 5 == 0:
                # The height the deflected beams give with the biased attitude (floor distance d = 1 / (cos cos)).
                d = 1.0 / (math.cos(roll_t) * math.cos(pitch_t))
                assert ekf.update_height(t, d * math.cos(roll_t + bias[0]) * math.cos(pitch_t + bias[1]), 0.002**2)
                nz.append((float(ekf.x[2]) - 1.0) ** 2 / float(ekf.P[2, 2]))
        out[std] = float(np.mean(nz[100:]))
    print(f"mean z NEES with the attitude-bias states {out[0.01]:.2f}, without {out[0.0]:.2f}")
    assert out[0.01] < 1.5 < 2.0 < out[0.0]


def test_the_predicted_odometry_pose_is_the_measurement_model() -> None:
    ekf = Ekf(EkfConfig(laser_offset_body_m=(0.0, 0.0, 0.0)), ImuConfig(), np.array([2.0, 1.0, 1.0]), 0.5, 0.0)
    assert ekf.predicted_odom_pose() is None
    ekf.set_odom_anchor([1.0, 0.0, 0.25])
    pred = ekf.predicted_odom_pose()
    assert pred is not None
    z, C = pred
    np.testing.assert_allclose(z, se2_relative(np.array([1.0, 0.0, 0.25]), np.array([2.0, 1.0, 0.5])), atol=1e-12)
    assert C.shape == (3, 3) and np.linalg.eigvalsh(C)[0] > 0.0
    # A pose measurement equal to the prediction changes nothing but the covariance.
    x = ekf.x
    out = ekf.apply(PoseInput(0.0, z, 1e-4 * np.eye(3)))
    np.testing.assert_allclose(ekf.x, x, atol=1e-12)
    assert out.accepted and out.mahalanobis2 == pytest.approx(0.0, abs=1e-12)


def test_drift_config_validation_names_the_field() -> None:
    with pytest.raises(ConfigError, match=r"EkfConfig.odom_bias_length_m = 0.0: must be in \(0.0, 1000.0\]"):
        EkfConfig(odom_bias_length_m=0.0)
    with pytest.raises(ConfigError, match=r"EkfConfig.pose_covariance_scale = -1.0: must be in \(0.0, 1000.0\]"):
        EkfConfig(pose_covariance_scale=-1.0)
    with pytest.raises(ConfigError, match=r"EkfConfig.odom_keyframe_std_rad = 2.0: must be in \[0.0, 1.0\]"):
        EkfConfig(odom_keyframe_std_rad=2.0)
    with pytest.raises(ConfigError, match=r"EkfConfig.accel_unmodelled_vertical_density_mps2_per_sqrt_hz"):
        EkfConfig(accel_unmodelled_vertical_density_mps2_per_sqrt_hz=math.inf)
    with pytest.raises(ValueError, match=r"odom anchor covariance: must be symmetric"):
        Ekf(EkfConfig(), ImuConfig(), np.zeros(3), 0.0, 0.0).set_odom_anchor(np.zeros(3), np.triu(np.ones((3, 3))))


@pytest.mark.parametrize("recover_after", [0, 10])
def test_a_filter_that_gates_every_pose_comes_back_to_the_matcher(recover_after: int) -> None:
    cfg = EkfConfig(laser_offset_body_m=(0.0, 0.0, 0.0), initial_position_std_m=0.001, gate_recover_after=recover_after)
    ekf = Ekf(cfg, ImuConfig(), np.zeros(3), 0.0, 0.0)
    ekf.set_odom_anchor([0.0, 0.0, 0.0])
    # The matcher is sure the laser is 0.3 m away from where the filter is sure it is.
    accepted = [ekf.update_pose((0.0, np.array([0.3, 0.0, 0.0]), 1e-6 * np.eye(3))) for _ in range(15)]
    if recover_after == 0:
        assert not any(accepted) and ekf.counters.poses_recovered == 0
    else:
        assert not any(accepted[:9]) and all(accepted[9:])
        assert ekf.counters.poses_recovered == 6
        x_before = float(ekf.x[0])
        assert x_before > 0.0  # it moved toward the matcher, a step per pose
        for _ in range(20):
            ekf.update_pose((0.0, np.array([0.3, 0.0, 0.0]), 1e-6 * np.eye(3)))
        assert ekf.x[0] > x_before
    with pytest.raises(ConfigError, match="gate_recover_after"):
        EkfConfig(gate_recover_after=-1)


def test_a_gated_run_widens_the_filter_not_the_matches_with_gate_recover_state() -> None:
    # The same sure matcher, 0.3 m from where the filter is sure it is: "state" recovery widens the vehicle's
    # states and takes the tenth pose at its own noise, so the filter is at the matcher at once and every
    # pose after it passes the gate as it is; the odometry frame (the anchor) is left where it was.
    cfg = EkfConfig(
        laser_offset_body_m=(0.0, 0.0, 0.0), initial_position_std_m=0.001, gate_recover_after=10, gate_recover="state"
    )
    ekf = Ekf(cfg, ImuConfig(), np.zeros(3), 0.0, 0.0)
    ekf.set_odom_anchor([0.0, 0.0, 0.0])
    anchor_before = ekf.odom_anchor_xyt
    accepted = [ekf.update_pose((0.0, np.array([0.3, 0.0, 0.0]), 1e-6 * np.eye(3))) for _ in range(15)]
    assert not any(accepted[:9]) and all(accepted[9:])
    assert ekf.counters.poses_recovered == 1  # one recovery; the five after it passed as they were
    assert abs(float(ekf.x[0]) - 0.3) < 0.002
    assert anchor_before is not None and np.allclose(ekf.odom_anchor_xyt, anchor_before, atol=1e-6)
    np.testing.assert_allclose(ekf.P, ekf.P.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(ekf.P) > -1e-12)
    with pytest.raises(ConfigError, match="gate_recover = 'both'"):
        EkfConfig(gate_recover="both")


def test_apply_takes_only_input_records_and_counts_each_kind() -> None:
    ekf = Ekf(EkfConfig(laser_offset_body_m=(0.0, 0.0, 0.0)), ImuConfig(), np.zeros(3), 0.0, 0.0)
    with pytest.raises(ValueError, match=r"Ekf.apply: expected an ImuInput, .* got ImuSample"):
        ekf.apply(ImuSample(0.0, np.zeros(3), np.zeros(3)))  # type: ignore[arg-type]
    assert ekf.apply(ImuInput(0.01, np.array([0.0, 0.0, G]), np.zeros(3))).accepted
    assert ekf.apply(AttitudeInput(0.01, 0.0, 0.0)).accepted
    assert not ekf.apply(PoseInput(0.01, np.zeros(3), np.zeros((3, 3)), ok=False)).accepted
    first = ekf.apply(PoseInput(0.01, np.zeros(3), 1e-4 * np.eye(3)))
    assert first.accepted and math.isnan(first.mahalanobis2)  # the anchor, not an update
    out = ekf.apply(CorrectionInput(0.02, np.array([0.1, 0.0, 0.0]), 1e-4 * np.eye(3)))
    assert out.delta_xyt is not None and out.delta_xyt == pytest.approx([0.1, 0.0, 0.0], abs=1e-9)
    c = ekf.counters
    assert (c.imu_samples, c.attitude_samples, c.poses_not_ok, c.poses_accepted, c.pose_replacements) == (1, 1, 1, 1, 1)
    c.imu_samples = 99  # a copy: the filter's own counters are untouched
    assert ekf.counters.imu_samples == 1 and ekf.get_state().counters == ekf.counters


def test_the_excess_terms_see_the_match_capped_at_match_excess_cap_m() -> None:
    """A match free along a corridor (0.4 m std) moved the keyframe's frame by as much (lab-901: 1.1 m of error
    in 10 s); with match_excess_cap_m the excess is that of a 3 cm match, the most a window-capped one had."""
    base = dataclasses.replace(
        DRIFT, odom_keyframe_std_m=0.0, odom_keyframe_std_rad=0.0, odom_bias_std_m=0.0, odom_bias_std_rad=0.0
    )
    ia = list(range(I_ANCHOR.start, I_ANCHOR.stop))
    free_x = np.diag([0.4**2, 0.001**2, 1e-6])
    steps = []
    for cap in (math.inf, 0.03):
        cfg = dataclasses.replace(
            base, odom_keyframe_match_excess=1.0, pose_covariance_scale=1.0, match_excess_cap_m=cap
        )
        ekf = Ekf(cfg, ImuConfig(), np.array([3.0, 1.0, 1.0]), 0.0, 0.0)
        ekf.set_odom_anchor(np.zeros(3))
        before = ekf.P[np.ix_(ia, ia)].copy()
        ekf._keyframe_added(np.array([3.0, 1.0, 0.0]), free_x)
        steps.append(float((ekf.P[np.ix_(ia, ia)] - before)[0, 0]))
    assert steps[0] == pytest.approx(0.4**2 - 0.001**2, rel=1e-6)
    assert steps[1] == pytest.approx(0.03**2 - 0.001**2, rel=1e-6)
    with pytest.raises(ConfigError, match="match_excess_cap_m"):
        EkfConfig(match_excess_cap_m=0.0)


def test_a_keyframe_placed_along_a_corridor_moves_the_frame_along_it() -> None:
    """odom_keyframe_match_excess: the match's covariance beyond its best direction joins the keyframe's step
    (issue 23: along a corridor the match hardly constrains the along-corridor position)."""
    base = dataclasses.replace(
        DRIFT, odom_keyframe_std_m=0.001, odom_keyframe_std_rad=0.0, odom_bias_std_m=0.0, odom_bias_std_rad=0.0
    )
    ia = list(range(I_ANCHOR.start, I_ANCHOR.stop))
    steps = []
    for excess in (0.0, 1.0):
        cfg = dataclasses.replace(base, odom_keyframe_match_excess=excess, pose_covariance_scale=1.0)
        ekf = Ekf(cfg, ImuConfig(), np.array([3.0, 1.0, 1.0]), 0.0, 0.0)
        ekf.set_odom_anchor(np.zeros(3))
        before = ekf.P[np.ix_(ia, ia)].copy()
        along_x = np.diag([0.004**2, 0.001**2, 1e-6])  # the match's covariance at the keyframe
        ekf._keyframe_added(np.array([3.0, 1.0, 0.0]), along_x)  # the step an update with new_keyframe takes
        steps.append(ekf.P[np.ix_(ia, ia)] - before)
    assert steps[0][0, 0] == pytest.approx(0.001**2, rel=1e-6) and steps[0][1, 1] == pytest.approx(0.001**2, rel=1e-6)
    # x gains the excess 0.004^2 - 0.001^2 of the match; y, its best direction, nothing more.
    assert steps[1][0, 0] - steps[0][0, 0] == pytest.approx(0.004**2 - 0.001**2, rel=1e-6)
    assert steps[1][1, 1] - steps[0][1, 1] == pytest.approx(0.0, abs=1e-15)
