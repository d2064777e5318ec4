"""Simulated sensors (hoverfly.sim.sensors): laser with deflected beams, IMU, attitude, mocap."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm

from hoverfly.sim.config import AttitudeSensorConfig, ImuConfig, LaserConfig, MocapConfig, VehicleConfig
from hoverfly.sim.sensors import AttitudeSensor, Imu, Laser, Mocap, rotation_log
from hoverfly.sim.vehicle import VehicleState
from hoverfly.transform import rot_from_rpy
from hoverfly.world.model import Prism, World
from hoverfly.world.raycast import RaycastIndex

VCFG = VehicleConfig()
EXACT = LaserConfig(noise_std_near_m=0.0, noise_std_far_m=0.0)
FORWARD = round(-LaserConfig().angle_min_rad / LaserConfig().angle_increment_rad)  # beam at angle 0


def box_room() -> World:
    """Inner faces at x = 0 and 10, y = 0 and 6; floor 0, ceiling 3."""
    t = 0.2
    walls = (
        Prism.box(-t, -t, 10 + t, 0.0, 0.0, 3.0, name="south"),
        Prism.box(-t, 6.0, 10 + t, 6 + t, 0.0, 3.0, name="north"),
        Prism.box(-t, 0.0, 0.0, 6.0, 0.0, 3.0, name="west"),
        Prism.box(10.0, 0.0, 10 + t, 6.0, 0.0, 3.0, name="east"),
    )
    return World("box", walls, floor_z_m=0.0, ceiling_z_m=3.0)


def open_world() -> World:
    return World("open", (), floor_z_m=0.0, ceiling_z_m=50.0)


@pytest.fixture(scope="module")
def room_index() -> RaycastIndex:
    return RaycastIndex.build(box_room())


@pytest.fixture(scope="module")
def open_index() -> RaycastIndex:
    return RaycastIndex.build(open_world())


def state(
    x: float, y: float, z: float, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, stamp_s: float = 0.0
) -> VehicleState:
    s = VehicleState.hovering(VCFG, np.array([x, y, z]), yaw, stamp_s)
    return dataclasses.replace(s, rpy_rad=np.array([roll, pitch, yaw]))


# ---------------------------------------------------------------------------------------------- laser


def test_rotation_log_inverts_rodrigues() -> None:
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(30, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, math.pi, 24), [0.0, 1e-9, 1e-5, math.pi - 1e-6, math.pi - 1e-3, math.pi]])
    for k, t in zip(axes, angles, strict=True):
        w = k * t
        K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        R = expm(K)
        w2 = rotation_log(R)
        assert np.allclose(expm(np.array([[0, -w2[2], w2[1]], [w2[2], 0, -w2[0]], [-w2[1], w2[0], 0]])), R, atol=1e-6)
        assert np.linalg.norm(w2) == pytest.approx(t, abs=1e-6)


def test_scan_layout_and_forward_wall(room_index: RaycastIndex) -> None:
    laser = Laser(LaserConfig(), room_index, np.random.default_rng(1))
    scan = laser.scan(state(4.0, 3.0, 1.0, stamp_s=2.5))
    assert scan.n_beams == 1081 and scan.stamp_s == 2.5
    assert scan.deflected_mask.sum() == 20 and scan.deflected_mask[:20].all()
    assert scan.angles_rad()[FORWARD] == pytest.approx(0.0, abs=1e-12)
    assert scan.time_increment_s == pytest.approx(0.025 * 0.75 / 1080)
    assert laser.sweep_duration_s == pytest.approx(0.01875)
    assert scan.ranges_m[FORWARD] == pytest.approx(6.0, abs=4 * 0.01)
    # Left (+90 deg) and right (-90 deg) walls; the walls are 3 m either side.
    left = FORWARD + 360
    right = FORWARD - 360
    assert scan.ranges_m[left] == pytest.approx(3.0, abs=0.04)
    assert scan.ranges_m[right] == pytest.approx(3.0, abs=0.04)
    # In a closed room every planar beam returns.
    assert scan.valid_mask().sum() == 1081 - 20


def test_range_noise_matches_config(room_index: RaycastIndex) -> None:
    laser = Laser(LaserConfig(), room_index, np.random.default_rng(2))
    exact = Laser(EXACT, room_index, np.random.default_rng(2))
    s = state(1.0, 3.0, 1.0)  # forward wall 9 m away (near regime), back wall 1 m away
    truth = exact.scan(s).ranges_m
    err = np.array([laser.scan(s).ranges_m - truth for _ in range(60)])
    planar = ~laser.deflected_mask
    assert err[:, planar].std() == pytest.approx(0.01, rel=0.05)
    s_far = state(0.5, 3.0, 1.0, yaw=0.0)
    far_cfg = LaserConfig(noise_near_limit_m=5.0)
    far = Laser(far_cfg, room_index, np.random.default_rng(3))
    truth_far = exact.scan(s_far).ranges_m
    err_far = np.array([far.scan(s_far).ranges_m - truth_far for _ in range(200)])[:, FORWARD - 20 : FORWARD + 20]
    assert np.all(truth_far[FORWARD - 20 : FORWARD + 20] > 5.0)
    assert err_far.std() == pytest.approx(0.03, rel=0.08)


@pytest.mark.parametrize("pitch", [0.1, 0.25, -0.2])
def test_tilted_scan_plane_hits_the_floor(open_index: RaycastIndex, pitch: float) -> None:
    laser = Laser(EXACT, open_index, np.random.default_rng(0))
    h = 1.2
    scan = laser.scan(state(0.0, 0.0, h, pitch=pitch))
    ox, _, oz = EXACT.offset_body_m
    origin_z = h + oz * math.cos(pitch) - ox * math.sin(pitch)
    if pitch > 0:  # nose down: the forward beam goes down at angle pitch
        beam, expected = FORWARD, origin_z / math.sin(pitch)
    else:  # nose up: the last beam (+135 deg, pointing back-left) goes down at asin(sin(-pitch) cos(45 deg))
        beam, expected = EXACT.beams - 1, origin_z / (-math.sin(pitch) * math.sqrt(0.5))
    assert scan.ranges_m[beam] == pytest.approx(expected, rel=1e-9)


def test_level_beams_see_nothing_in_open_world(open_index: RaycastIndex) -> None:
    laser = Laser(LaserConfig(), open_index, np.random.default_rng(0))
    scan = laser.scan(state(0.0, 0.0, 1.0))
    assert np.all(np.isinf(scan.ranges_m[~scan.deflected_mask]))
    assert not scan.valid_mask().any()


@pytest.mark.parametrize(("h", "roll"), [(0.5, 0.0), (1.7, 0.0), (1.0, 0.1)])
def test_deflected_beams_measure_height(open_index: RaycastIndex, h: float, roll: float) -> None:
    laser = Laser(EXACT, open_index, np.random.default_rng(0))
    scan = laser.scan(state(3.0, -2.0, h, roll=roll, yaw=1.0))
    d = scan.ranges_m[scan.deflected_mask]
    oz = EXACT.offset_body_m[2]
    if roll == 0.0:
        assert np.allclose(d, EXACT.mirror_distance_m + h + oz, rtol=1e-12)
    else:
        # Tilted: the down leg is slanted, so longer than the height; the mirror point moves with the roll.
        assert np.all(d > EXACT.mirror_distance_m + h + oz)
        R = rot_from_rpy(roll, 0.0, 1.0)
        a = EXACT.angle_min_rad + EXACT.angle_increment_rad * np.arange(20)
        mirror_body = np.array(EXACT.offset_body_m) + EXACT.mirror_distance_m * np.column_stack(
            [np.cos(a), np.sin(a), np.zeros(20)]
        )
        mirror_z = h + mirror_body @ R[2]
        assert np.allclose(d, EXACT.mirror_distance_m + mirror_z / math.cos(roll), rtol=1e-12)
    noisy = Laser(LaserConfig(), open_index, np.random.default_rng(0)).scan(state(3.0, -2.0, h, roll=roll))
    assert np.allclose(noisy.ranges_m[:20], d, atol=0.05)


def test_out_of_range_beams_are_inf(room_index: RaycastIndex) -> None:
    cfg = dataclasses.replace(EXACT, range_max_m=5.0)
    scan = Laser(cfg, room_index, np.random.default_rng(0)).scan(state(1.0, 3.0, 1.0))
    assert math.isinf(scan.ranges_m[FORWARD])  # wall 9 m away > 5 m
    assert scan.ranges_m[FORWARD + 360] == pytest.approx(3.0)
    # Too close: a wall nearer than range_min_m.
    cfg = dataclasses.replace(EXACT, range_min_m=0.5)
    scan = Laser(cfg, room_index, np.random.default_rng(0)).scan(state(9.7, 3.0, 1.0))
    assert math.isinf(scan.ranges_m[FORWARD])
    assert scan.ranges_m[FORWARD + 360] == pytest.approx(3.0)
    # Deflected beams whose total range exceeds range_max_m are also +inf.
    cfg = dataclasses.replace(EXACT, range_max_m=1.0)
    scan = Laser(cfg, room_index, np.random.default_rng(0)).scan(state(5.0, 3.0, 2.0))
    assert np.all(np.isinf(scan.ranges_m[:20]))


def test_sweep_motion_interpolates_each_beam_pose(room_index: RaycastIndex) -> None:
    laser = Laser(EXACT, room_index, np.random.default_rng(0))
    dur = laser.sweep_duration_s
    s0 = state(4.0, 3.0, 1.0, roll=0.02, pitch=0.05, yaw=0.3, stamp_s=1.0)
    s1 = state(4.3, 2.9, 1.05, roll=-0.01, pitch=0.08, yaw=0.6, stamp_s=1.0 + dur)
    o, d = laser.beam_rays_world(s0, s1)
    o0, d0 = laser.beam_rays_world(s0)
    o1, d1 = laser.beam_rays_world(s1)
    assert np.allclose(o[0], o0[0]) and np.allclose(d[0], d0[0])
    assert np.allclose(o[-1], o1[-1]) and np.allclose(d[-1], d1[-1])
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    # Reference: per beam, R_i = R0 expm(frac_i log(R0^T R1)) and a linear position.
    R0, R1 = s0.rotation_world_body(), s1.rotation_world_body()
    w = rotation_log(R0.T @ R1)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    a = EXACT.angle_min_rad + EXACT.angle_increment_rad * np.arange(EXACT.beams)
    for i in [0, 5, 19, 20, 300, 540, 777, 1080]:
        f = i / (EXACT.beams - 1)
        Ri = R0 @ expm(f * K)
        pi = s0.position_m + f * (s1.position_m - s0.position_m)
        planar = np.array([math.cos(a[i]), math.sin(a[i]), 0.0])
        if i < EXACT.deflected_beams:
            ob = np.array(EXACT.offset_body_m) + EXACT.mirror_distance_m * planar
            db = np.array([0.0, 0.0, -1.0])
        else:
            ob, db = np.array(EXACT.offset_body_m), planar
        assert np.allclose(o[i], pi + Ri @ ob, atol=1e-12)
        assert np.allclose(d[i], Ri @ db, atol=1e-12)
    # The moving scan differs from a static one.
    moving = laser.scan(s0, s1).ranges_m
    static = laser.scan(s0).ranges_m
    assert np.abs(moving - static)[~laser.deflected_mask].max() > 0.1
    # Without sweep_motion the end state is ignored and beams are simultaneous.
    still = Laser(dataclasses.replace(EXACT, sweep_motion=False), room_index, np.random.default_rng(0))
    s = still.scan(s0, s1)
    assert np.array_equal(s.ranges_m, static) and s.time_increment_s == 0.0


def test_sweep_with_pure_yaw_matches_linear_yaw(room_index: RaycastIndex) -> None:
    laser = Laser(EXACT, room_index, np.random.default_rng(0))
    s0 = state(5.0, 3.0, 1.0, yaw=3.1, stamp_s=0.0)
    s1 = state(5.0, 3.0, 1.0, yaw=-3.1, stamp_s=2 * laser.sweep_duration_s)  # crosses +-pi
    _, d = laser.beam_rays_world(s0, s1)
    mid = state(5.0, 3.0, 1.0, yaw=3.1 + 0.5 * (2 * math.pi - 6.2), stamp_s=0.0)  # beam 1080 is at frac 0.5
    _, dm = laser.beam_rays_world(mid)
    assert np.allclose(d[-1], dm[-1], atol=1e-12)


def test_sweep_end_before_start_is_refused(room_index: RaycastIndex) -> None:
    laser = Laser(LaserConfig(), room_index, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"state_end.stamp_s \(1.0\) must be after state_start.stamp_s \(1.0\)"):
        laser.scan(state(1.0, 1.0, 1.0, stamp_s=1.0), state(1.0, 1.0, 1.0, stamp_s=1.0))


# ---------------------------------------------------------------------------------------------- IMU


def test_imu_statistics_at_rest() -> None:
    cfg = ImuConfig()
    imu = Imu(cfg, np.random.default_rng(5), gravity_mps2=VCFG.gravity_mps2)
    s = state(0.0, 0.0, 1.0)
    n = 20000
    acc, gyr, ba, bg = (np.empty((n, 3)) for _ in range(4))
    for k in range(n):
        m = imu.sample(s)
        acc[k], gyr[k] = m.accel_mps2, m.gyro_radps
        ba[k], bg[k] = imu.accel_bias_mps2, imu.gyro_bias_radps
    assert m.stamp_s == s.stamp_s
    g = np.array([0.0, 0.0, VCFG.gravity_mps2])
    sa = cfg.accel_noise_density_mps2_per_sqrt_hz * math.sqrt(cfg.rate_hz)
    sg = cfg.gyro_noise_density_radps_per_sqrt_hz * math.sqrt(cfg.rate_hz)
    assert np.allclose((acc - g - ba).std(axis=0), sa, rtol=0.05)
    assert np.allclose((gyr - bg).std(axis=0), sg, rtol=0.05)
    assert np.allclose((acc - ba).mean(axis=0), g, atol=4 * sa / math.sqrt(n))
    assert np.allclose(acc.mean(axis=0), g + ba.mean(axis=0), atol=4 * sa / math.sqrt(n))
    # Bias random walk: increments with variance random_walk^2 * dt, independent of the white noise.
    dt = 1.0 / cfg.rate_hz
    assert np.allclose(
        np.diff(ba, axis=0).std(axis=0), cfg.accel_random_walk_mps3_per_sqrt_hz * math.sqrt(dt), rtol=0.05
    )
    assert np.allclose(
        np.diff(bg, axis=0).std(axis=0), cfg.gyro_random_walk_radps2_per_sqrt_hz * math.sqrt(dt), rtol=0.05
    )


def test_imu_initial_bias_spread() -> None:
    cfg = ImuConfig()
    b = np.array([Imu(cfg, np.random.default_rng(seed)).accel_bias_mps2 for seed in range(1500)])
    g = np.array([Imu(cfg, np.random.default_rng(seed)).gyro_bias_radps for seed in range(1500)])
    assert np.allclose(b.std(axis=0), cfg.accel_bias_initial_std_mps2, rtol=0.1)
    assert np.allclose(g.std(axis=0), cfg.gyro_bias_initial_std_radps, rtol=0.1)


def test_imu_specific_force_and_rates_in_body_frame() -> None:
    quiet = ImuConfig(
        accel_noise_density_mps2_per_sqrt_hz=0.0,
        accel_random_walk_mps3_per_sqrt_hz=0.0,
        accel_bias_initial_std_mps2=0.0,
        gyro_noise_density_radps_per_sqrt_hz=0.0,
        gyro_random_walk_radps2_per_sqrt_hz=0.0,
        gyro_bias_initial_std_radps=0.0,
    )
    imu = Imu(quiet, np.random.default_rng(0), gravity_mps2=9.81)
    pitch = 0.2
    s = state(0.0, 0.0, 1.0, pitch=pitch, yaw=1.3)
    m = imu.sample(s)
    # Still and pitched nose down: the "up" reaction points backwards in the body.
    assert np.allclose(m.accel_mps2, [-9.81 * math.sin(pitch), 0.0, 9.81 * math.cos(pitch)], atol=1e-12)
    # Free fall reads zero; a world acceleration is rotated into the body.
    s2 = dataclasses.replace(
        s, accel_world_mps2=np.array([1.0, -2.0, -9.81]), omega_body_radps=np.array([0.1, -0.2, 0.3])
    )
    m2 = imu.sample(s2)
    R = s2.rotation_world_body()
    assert np.allclose(m2.accel_mps2, R.T @ np.array([1.0, -2.0, 0.0]), atol=1e-12)
    assert np.allclose(m2.gyro_radps, [0.1, -0.2, 0.3], atol=1e-15)


# ---------------------------------------------------------------------------------------------- attitude, mocap


def test_attitude_sensor_bias_and_noise() -> None:
    cfg = AttitudeSensorConfig()
    att = AttitudeSensor(cfg, np.random.default_rng(9))
    s = state(0.0, 0.0, 1.0, roll=0.1, pitch=-0.05)
    r = np.array([(a.roll_rad, a.pitch_rad) for a in (att.sample(s) for _ in range(20000))])
    err = r - np.array([0.1, -0.05]) - np.array(att.bias_rad)
    assert np.allclose(err.std(axis=0), cfg.noise_std_rad, rtol=0.05)
    assert np.allclose(err.mean(axis=0), 0.0, atol=4 * cfg.noise_std_rad / math.sqrt(20000))
    assert np.all(np.abs(att.bias_rad) < 5 * cfg.bias_std_rad) and att.bias_rad != (0.0, 0.0)


def test_mocap_noise_and_yaw_wrap() -> None:
    cfg = MocapConfig()
    mocap = Mocap(cfg, np.random.default_rng(4))
    s = state(1.0, 2.0, 3.0, roll=0.01, pitch=0.02, yaw=math.pi - 1e-4, stamp_s=7.0)
    samples = [mocap.sample(s) for _ in range(5000)]
    p = np.array([m.position_m for m in samples])
    rpy = np.array([m.rpy_rad for m in samples])
    assert samples[0].stamp_s == 7.0
    assert np.allclose(p.std(axis=0), cfg.position_noise_std_m, rtol=0.06)
    assert np.allclose(p.mean(axis=0), [1.0, 2.0, 3.0], atol=1e-4)
    assert np.allclose(rpy[:, :2].std(axis=0), cfg.angle_noise_std_rad, rtol=0.06)
    assert np.all((rpy[:, 2] >= -math.pi) & (rpy[:, 2] < math.pi)) and (rpy[:, 2] < 0).any()
    yaw_err = (rpy[:, 2] - s.rpy_rad[2] + math.pi) % (2 * math.pi) - math.pi
    assert yaw_err.std() == pytest.approx(cfg.angle_noise_std_rad, rel=0.06)
