"""The real-time EKF (hoverfly.estimation.ekf): accuracy and consistency on a simulated flight,
gating, the Joseph form, bias estimation, frames, and every bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from hoverfly.config import ConfigError, ImuConfig
from hoverfly.estimation.ekf import I_YAW, N_STATE, Ekf, EkfConfig, EkfSnapshot
from hoverfly.messages import AttitudeSample, ImuSample, ScanMatchEstimate
from hoverfly.sim.vehicle import rotation_world_body
from hoverfly.transform import wrap_angle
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
    st = ekf.stats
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
    effective = flight.accel_bias[-1] + g_body - rotation_world_body(br, bp, 0.0).T @ g_body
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
    assert ekf.stats.poses_rejected >= len(outliers)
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
    assert not ekf.update_height(t, z - 0.74, 0.003**2)
    assert ekf.stats.heights_rejected == 1
    assert ekf.last_height_mahalanobis2 > chi2.ppf(0.999, 1)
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
    o = rotation_world_body(0.2, -0.1, 0.5) @ np.array(offset)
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
    # 10 cm forward in the matcher's frame is 10 cm along yaw = 1 rad in the world.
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
    m = ScanMatchEstimate(0.0, np.full(3, np.nan), np.zeros(3), np.full((3, 3), np.nan), 0.0, False, "too few points")
    assert not ekf.update_pose(m)
    assert ekf.stats.poses_not_ok == 1 and ekf.odom_anchor_xyt is None
    good = dataclasses.replace(m, pose_xyt=np.zeros(3), covariance=1e-4 * np.eye(3), ok=True, failure="")
    assert ekf.update_pose(good) and ekf.stats.poses_accepted == 1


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
    with pytest.raises(ValueError, match=r"ImuSample.accel_mps2: must be finite"):
        ekf.predict_imu(ImuSample(1.1, np.array([0.0, np.nan, G]), np.zeros(3)))
    with pytest.raises(ValueError, match=r"ImuSample.gyro_radps: expected shape \(3,\), got \(2,\)"):
        ekf.predict_imu(ImuSample(1.1, np.zeros(3), np.zeros(2)))
    with pytest.raises(ValueError, match=r"ImuSample.stamp_s = 0.9.* is before the filter time .*backwards"):
        ekf.predict_imu(ImuSample(0.9, np.zeros(3), np.zeros(3)))
    with pytest.raises(ValueError, match=r"expected an ImuSample"):
        ekf.predict_imu((1.2, np.zeros(3), np.zeros(3)))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"AttitudeSample.roll_rad: expected a finite angle"):
        ekf.set_attitude(AttitudeSample(1.2, math.nan, 0.0))
    with pytest.raises(ValueError, match=r"AttitudeSample.pitch_rad = 1.5: must be in \(-1.2, 1.2\) rad"):
        ekf.set_attitude(AttitudeSample(1.2, 0.0, 1.5))
    with pytest.raises(ValueError, match=r"AttitudeSample.stamp_s = 0.5.* before the filter time"):
        ekf.set_attitude(AttitudeSample(0.5, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"pose xyt: expected shape \(3,\), got \(2,\)"):
        ekf.update_pose((1.2, np.zeros(2), np.eye(3)))
    with pytest.raises(ValueError, match=r"pose covariance: expected shape \(3, 3\)"):
        ekf.update_pose((1.2, np.zeros(3), np.eye(2)))
    with pytest.raises(ValueError, match=r"pose covariance: must be finite"):
        ekf.update_pose((1.2, np.zeros(3), np.full((3, 3), np.nan)))
    with pytest.raises(ValueError, match=r"pose covariance: must be symmetric"):
        ekf.update_pose((1.2, np.zeros(3), np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])))
    with pytest.raises(ValueError, match=r"pose covariance: must be positive semi-definite"):
        ekf.update_pose((1.2, np.zeros(3), np.diag([1.0, -1e-3, 1.0])))
    with pytest.raises(ValueError, match=r"ScanMatchEstimate.covariance: must be positive semi-definite"):
        ekf.update_pose(ScanMatchEstimate(1.2, np.zeros(3), np.zeros(3), -np.eye(3), 1.0, True))
    with pytest.raises(ValueError, match=r"pose stamp_s: expected a finite time"):
        ekf.update_pose((math.inf, np.zeros(3), np.eye(3)))
    with pytest.raises(ValueError, match=r"pose stamp_s = 0.5.* before the filter time"):
        ekf.update_pose((0.5, np.zeros(3), np.eye(3)))
    with pytest.raises(ValueError, match=r"expected a ScanMatchEstimate or"):
        ekf.update_pose([1.2, np.zeros(3), np.eye(3)])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"height_m: expected a finite height"):
        ekf.update_height(1.2, math.nan, 1e-4)
    with pytest.raises(ValueError, match=r"var_m2: expected a finite variance >= 0"):
        ekf.update_height(1.2, 1.0, -1e-4)
    with pytest.raises(ValueError, match=r"height stamp_s = 0.5.* before the filter time"):
        ekf.update_height(0.5, 1.0, 1e-4)
    with pytest.raises(ValueError, match=r"correction covariance: must be positive semi-definite"):
        ekf.replace_pose(1.2, np.zeros(3), -np.eye(3))
    with pytest.raises(ValueError, match=r"T_world_odom_xyt: must be finite"):
        ekf.set_odom_anchor([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match=r"set_state: expected an EkfSnapshot"):
        ekf.set_state(ekf.x)  # type: ignore[arg-type]
    # None of the refused inputs changed the filter.
    assert ekf.stamp_s == 1.0 and np.array_equal(ekf.x, fresh().x) and ekf.x.shape == (N_STATE,)
