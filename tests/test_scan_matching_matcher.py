"""Scan matching end to end (hoverfly.scan_matching.matcher, .covariance): known offsets, corridor
covariance, failure flags, laser odometry over a simulated flight, configuration errors."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hoverfly.config import HoverflyConfig, from_dict, preset_config, to_dict
from hoverfly.io.flightlog import read_flight_log
from hoverfly.messages import LaserScan, MatchFailure
from hoverfly.scan_matching import (
    MatchConfig,
    OdometryConfig,
    ScanMatcher,
    match,
    wide_window_config,
    wide_window_odometry,
)
from hoverfly.scan_matching.covariance import estimate_covariance, likelihood_moments, likelihood_moments_reference
from hoverfly.scan_matching.likelihood import build_likelihood_table
from hoverfly.scan_matching.points import scan_points, thin_points
from hoverfly.scan_matching.search import SearchWindow, search_multires
from hoverfly.sim.autopilot import WaypointAutopilot
from hoverfly.sim.config import LaserConfig, SimConfig, VehicleConfig
from hoverfly.sim.sensors import Laser
from hoverfly.sim.simulate import WaypointPilot, simulate_flight
from hoverfly.sim.vehicle import VehicleState
from hoverfly.transform import se2_compose, se2_relative, wrap_angle
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world
from hoverfly.world.model import Prism, World
from hoverfly.world.raycast import RaycastIndex

CFG = MatchConfig()
VCFG = VehicleConfig()


def level_scan(laser: Laser, pose_xyt: np.ndarray) -> LaserScan:
    return laser.scan(VehicleState.hovering(VCFG, np.array([pose_xyt[0], pose_xyt[1], 1.0]), float(pose_xyt[2])))


def corridor() -> World:
    """Two parallel walls 2 m apart along x, 200 m long: nothing to fix x within laser range."""
    walls = (Prism.box(-100.0, 1.0, 100.0, 1.2, 0.0, 3.0), Prism.box(-100.0, -1.2, 100.0, -1.0, 0.0, 3.0))
    return World("corridor", walls, floor_z_m=0.0, ceiling_z_m=3.0)


@pytest.mark.parametrize("world_name", ["room", "lab"])
def test_fifty_random_offsets_are_recovered_within_a_centimetre(world_name: str) -> None:
    world = builtin_world(world_name)
    laser = Laser(LaserConfig(), RaycastIndex.build(world), np.random.default_rng(1))
    rng = np.random.default_rng(2)
    s = world.start_xyz_yaw
    assert s is not None
    worst_m = worst_rad = 0.0
    for _ in range(50):
        base = np.array([s[0] + rng.uniform(-0.5, 0.5), s[1] + rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi)])
        off = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), math.radians(rng.uniform(-5.0, 5.0))])
        r = match(
            scan_points(level_scan(laser, base)),
            scan_points(level_scan(laser, se2_compose(base, off))),
            np.zeros(3),
            CFG,
        )
        assert r.ok, r.failure
        worst_m = max(worst_m, float(np.hypot(*(r.pose_xyt - off)[:2])))
        worst_rad = max(worst_rad, abs(float(wrap_angle(r.pose_xyt[2] - off[2]))))
    assert worst_m < 0.01 and worst_rad < math.radians(0.2), (worst_m, math.degrees(worst_rad))


def test_both_strategies_give_the_same_match() -> None:
    world = builtin_world("room")
    laser = Laser(LaserConfig(), RaycastIndex.build(world), np.random.default_rng(3))
    a, b = level_scan(laser, np.array([3.0, 2.5, 0.4])), level_scan(laser, np.array([3.1, 2.45, 0.43]))
    ra = match(scan_points(a), scan_points(b), np.zeros(3), CFG)
    rb = match(scan_points(a), scan_points(b), np.zeros(3), dataclasses.replace(CFG, strategy="exhaustive"))
    assert ra.ok and rb.ok
    np.testing.assert_array_equal(ra.grid_pose_xyt, rb.grid_pose_xyt)
    np.testing.assert_array_equal(ra.pose_xyt, rb.pose_xyt)
    np.testing.assert_array_equal(ra.covariance, rb.covariance)
    assert ra.evaluated < rb.evaluated / 20


def test_a_corridor_gives_a_covariance_elongated_along_it() -> None:
    laser = Laser(LaserConfig(), RaycastIndex.build(corridor()), np.random.default_rng(4))
    a, b = level_scan(laser, np.zeros(3)), level_scan(laser, np.array([0.1, 0.03, 0.01]))
    r = match(scan_points(a, 10.0), scan_points(b, 10.0), np.zeros(3), dataclasses.replace(CFG, range_max_m=10.0))
    cov = r.covariance
    assert cov[0, 0] > 100.0 * cov[1, 1]
    assert math.sqrt(cov[0, 0]) > 0.05  # honest along the corridor: it cannot tell x
    assert abs(r.pose_xyt[1] - 0.03) < 0.01 and abs(r.pose_xyt[2] - 0.01) < math.radians(0.2)  # but knows y, theta
    assert not r.ok and r.failure is MatchFailure.DEGENERATE and r.failure_text.startswith("degenerate covariance: xy")


def test_a_narrow_window_does_not_cap_the_covariance_along_a_corridor() -> None:
    # Flight searches +-5 cm around the filter's prediction.  Capped at that window, a corridor match
    # claimed about 2 cm along it, however flat the likelihood, and so confirmed whatever the prediction
    # was (lab-903: the estimate slid 2.4 m along a corridor).  With cov_max_extent_m the support grows on.
    laser = Laser(LaserConfig(), RaycastIndex.build(corridor()), np.random.default_rng(4))
    a, b = level_scan(laser, np.zeros(3)), level_scan(laser, np.array([0.02, 0.01, 0.005]))
    narrow = dataclasses.replace(CFG, range_max_m=10.0, window_xy_m=0.05, window_theta_rad=math.radians(2.0))
    capped = match(scan_points(a, 10.0), scan_points(b, 10.0), np.zeros(3), narrow)
    grown = match(
        scan_points(a, 10.0), scan_points(b, 10.0), np.zeros(3), dataclasses.replace(narrow, cov_max_extent_m=1.0)
    )
    assert math.sqrt(capped.covariance[0, 0]) < 0.05
    assert math.sqrt(grown.covariance[0, 0]) > 0.15  # 0.21 m here: it cannot tell x
    assert math.sqrt(grown.covariance[1, 1]) < 0.01 and math.sqrt(grown.covariance[2, 2]) < math.radians(0.3)
    np.testing.assert_array_equal(grown.pose_xyt, capped.pose_xyt)  # the pose is the search's either way
    # Within a room the likelihood decays inside the window: the extent changes nothing.
    room = Laser(LaserConfig(), RaycastIndex.build(builtin_world("room")), np.random.default_rng(5))
    ra, rb = level_scan(room, np.array([3.0, 2.5, 0.4])), level_scan(room, np.array([3.02, 2.49, 0.405]))
    c0 = match(scan_points(ra), scan_points(rb), np.zeros(3), narrow)
    c1 = match(scan_points(ra), scan_points(rb), np.zeros(3), dataclasses.replace(narrow, cov_max_extent_m=1.0))
    np.testing.assert_array_equal(c0.covariance, c1.covariance)


def test_a_match_the_map_no_longer_pins_down_takes_a_keyframe() -> None:
    # In flight the keyframes faced west down a corridor whose east end lay in the laser's blind sector;
    # facing east, the vehicle saw that end, which no keyframe had, 12 m off: beyond the inlier rule's
    # range, so the rule kept the keyframes while they left the scan free along the corridor.  Here: a
    # corridor with nothing to fix x within the 10 m range, the inlier rule counting the nearest 8 m.
    laser = Laser(LaserConfig(range_max_m=10.0), RaycastIndex.build(corridor()), np.random.default_rng(6))
    narrow = dataclasses.replace(
        CFG, range_max_m=10.0, window_xy_m=0.05, window_theta_rad=math.radians(2.0), cov_max_extent_m=1.0,
        max_std_xy_m=1.0,
    )  # fmt: skip
    step = np.array([0.03, 0.0, 0.0])
    placed = np.array([0.031, 0.001, 0.0])
    for limit, want in ((math.inf, 1), (0.05, 2)):
        odo = OdometryConfig(keyframe_min_inlier_fraction=0.8, keyframe_inlier_range_m=8.0, keyframe_max_std_xy_m=limit)
        m = ScanMatcher(narrow, odo)
        assert m.process(level_scan(laser, np.zeros(3))).ok
        est = m.process(level_scan(laser, step), prediction_delta_xyt=step, keyframe_pose=lambda p, c: placed)
        assert est.ok and math.sqrt(est.covariance[0, 0]) > 0.1 and math.sqrt(est.covariance[1, 1]) < 0.01
        assert m.n_keyframes == want, limit
    # The new keyframe goes where keyframe_pose (in flight: the filter's prediction fused with the match) says.
    np.testing.assert_array_equal(m.pose_xyt, placed)


def test_covariance_moments_of_a_gaussian_and_the_grid_floor() -> None:
    t = np.linspace(-0.02, 0.02, 9)
    x = np.linspace(-0.04, 0.04, 9)
    y = np.linspace(-0.04, 0.04, 9)
    T, X, Y = np.meshgrid(t, x, y, indexing="ij")
    sd = np.array([0.012, 0.008, 0.005])  # x, y, theta
    L = -0.5 * ((X - 0.004) ** 2 / sd[0] ** 2 + Y**2 / sd[1] ** 2 + T**2 / sd[2] ** 2)
    mean, cov, edges = likelihood_moments(L, t, x, y)
    np.testing.assert_allclose(mean, [0.004, 0.0, 0.0], atol=2e-4)
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), sd, rtol=0.1)
    assert np.all(edges < 0.1)
    # The matcher's covariance never claims more than the grid resolves.
    world = builtin_world("room")
    laser = Laser(LaserConfig(), RaycastIndex.build(world), np.random.default_rng(5))
    table = build_likelihood_table(scan_points(level_scan(laser, np.array([4.0, 3.0, 0.0]))), CFG)
    q = thin_points(scan_points(level_scan(laser, np.array([4.02, 3.0, 0.01]))), CFG.point_min_spacing_m)
    win = SearchWindow.from_config(np.zeros(3), CFG)
    est = estimate_covariance(table, q, win, search_multires(table, q, win))
    floor = np.array([CFG.step_xy_m, CFG.step_xy_m, CFG.step_theta_rad]) ** 2 / 12.0
    assert np.all(np.diag(est.covariance) >= floor) and np.all(np.linalg.eigvalsh(est.covariance) > 0)
    with pytest.raises(ValueError, match="half_steps = 0"):
        estimate_covariance(table, q, win, search_multires(table, q, win), half_steps=0)
    with pytest.raises(ValueError, match="does not match its axes"):
        likelihood_moments(L, t[:3], x, y)


def test_moments_kernel_equals_its_numpy_reference() -> None:
    rng = np.random.default_rng(3)
    for shape in ((7, 7, 7), (3, 9, 5), (1, 4, 6)):
        L = rng.normal(0.0, 3.0, shape)
        axes = [np.sort(rng.normal(0.0, 0.05, n)) for n in shape]
        got = likelihood_moments(L, *axes)
        want = likelihood_moments_reference(L, *axes)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=1e-10, atol=1e-15)
    with pytest.raises(ValueError, match="not finite"):
        likelihood_moments(np.full((2, 2, 2), np.nan), np.zeros(2), np.zeros(2), np.zeros(2))


def test_failures_are_flagged_with_their_reason() -> None:
    world = builtin_world("room")
    laser = Laser(LaserConfig(), RaycastIndex.build(world), np.random.default_rng(6))
    ref = scan_points(level_scan(laser, np.array([4.0, 3.0, 0.0])))
    scan = level_scan(laser, np.array([4.0, 3.0, 0.0]))
    blind = dataclasses.replace(scan, ranges_m=np.where(np.arange(scan.n_beams) % 200 == 0, scan.ranges_m, np.inf))
    r = match(ref, scan_points(blind), np.zeros(3), CFG)
    assert not r.ok and r.failure is MatchFailure.TOO_FEW_POINTS and r.failure_detail.endswith("< min_points 30")
    r = match(ref[:5], scan_points(scan), np.zeros(3), CFG)
    assert not r.ok and r.failure_text == "too few reference points: 5 < min_points 30"
    lab = builtin_world("lab")
    other = Laser(LaserConfig(), RaycastIndex.build(lab), np.random.default_rng(7))
    s = lab.start_xyz_yaw
    assert s is not None
    r = match(ref, scan_points(level_scan(other, np.array([s[0], s[1], 0.0]))), np.zeros(3), CFG)
    assert not r.ok and r.failure is MatchFailure.LOW_SCORE and r.failure_text.startswith("low score: ")


def test_bad_match_inputs_say_what_is_wrong() -> None:
    ref = np.column_stack([np.linspace(0, 3, 100), np.ones(100)])
    with pytest.raises(ValueError, match="center_xyt must be 3 finite numbers"):
        match(ref, ref, [0.0, 0.0], CFG)
    with pytest.raises(ValueError, match=r"match: reference scan 0 must have shape \(M, 2\)"):
        match(np.zeros((5, 3)), ref, np.zeros(3), CFG)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 2\)"):
        match(ref, np.zeros(5), np.zeros(3), CFG)
    with pytest.raises(ValueError, match="points contain NaN or inf"):
        match(ref, np.array([[np.nan, 0.0]] * 40), np.zeros(3), CFG)
    m = ScanMatcher()
    scan = LaserScan(0.0, -1.0, 0.01, 0.1, 30.0, np.full(201, 2.0), np.zeros(201, dtype=bool))
    m.process(scan)
    with pytest.raises(ValueError, match="prediction_delta_xyt must be 3 finite numbers"):
        m.process(scan, prediction_delta_xyt=[0.0, np.nan, 0.0])


def test_config_is_validated_and_round_trips() -> None:
    for cls, kwargs, msg in (
        (MatchConfig, {"strategy": "fast"}, r"MatchConfig\.strategy = 'fast': must be one of \['multires', 'exh"),
        (MatchConfig, {"step_xy_m": 0.01}, r"step_xy_m = 0\.01: must be a whole multiple of table_resolution_m"),
        (MatchConfig, {"window_xy_m": 100.0}, r"window_xy_m = 100\.0: must be <= 20\.0"),
        (MatchConfig, {"window_xy_m": 19.0}, "at most 2000 steps"),
        (MatchConfig, {"multires_levels": 0}, r"multires_levels = 0: must be an integer in \[1, 12\]"),
        (MatchConfig, {"sigma_m": math.nan}, "sigma_m: expected a finite number"),
        (MatchConfig, {"min_score_per_point": 1.5}, r"min_score_per_point = 1\.5: must be <= 1\.0"),
        (OdometryConfig, {"keyframe_policy": "all"}, "OdometryConfig.keyframe_policy = 'all'"),
        (OdometryConfig, {"prediction": "imu"}, "prediction = 'imu'"),
        (OdometryConfig, {"deskew": 1}, "deskew = 1: must be true or false"),
    ):
        with pytest.raises(ConfigError, match=msg):
            cls(**kwargs)
    # The shipped wide preset is the wide matcher; a root config round-trips through its dict.
    cfg = preset_config("wide")
    assert cfg.onboard.match == wide_window_config() and cfg.onboard.odometry == wide_window_odometry()
    back = from_dict(HoverflyConfig, to_dict(cfg))
    assert back == cfg and back.onboard.match.window_theta_rad == pytest.approx(math.radians(80.0))
    assert back.onboard.odometry.keyframe_policy == "local_map" and back.onboard.odometry.keyframes_kept == 3


def test_laser_odometry_tracks_a_simulated_flight(tmp_path: Path) -> None:
    world = builtin_world("room")
    s = world.start_xyz_yaw
    assert s is not None
    sim = SimConfig()
    v = sim.vehicle
    wp = np.array([[s[0], s[1], 1.0], [s[0] + 1.2, s[1] + 0.4, 1.0]])
    pilot = WaypointPilot(WaypointAutopilot(wp, v.hover_thrust, v.gravity_mps2, v.max_tilt_rad))
    simulate_flight(world, sim, pilot, 3.0, seed=3, log_path=tmp_path / "f.log")
    log = read_flight_log(tmp_path / "f.log")
    att_t = np.array([a.stamp_s for a in log.attitude])
    m = ScanMatcher(CFG)
    first = log.scan_true_pose[0]
    errs = []
    for scan, truth in zip(log.scans, log.scan_true_pose, strict=True):
        a = log.attitude[min(int(np.searchsorted(att_t, scan.stamp_s)), len(att_t) - 1)]
        est = m.process(scan, roll_pitch_rad=(a.roll_rad, a.pitch_rad))
        assert est.ok, est.failure
        errs.append(est.pose_xyt - se2_relative(first, truth))
    e = np.array(errs)
    assert len(e) > 100 and np.hypot(*(log.scan_true_pose[-1] - first)[:2]) > 0.5
    assert np.hypot(e[:, 0], e[:, 1]).max() < 0.04
    assert np.abs(wrap_angle(e[:, 2])).max() < math.radians(1.0)
    assert 1 < m.n_keyframes <= OdometryConfig().keyframes_kept


def test_odometry_holds_the_prediction_when_a_match_fails() -> None:
    world = builtin_world("room")
    laser = Laser(LaserConfig(), RaycastIndex.build(world), np.random.default_rng(8))
    m = ScanMatcher(CFG, OdometryConfig(reset_after_failures=2))
    first = m.process(level_scan(laser, np.array([4.0, 3.0, 0.0])))
    assert first.ok and np.all(first.pose_xyt == 0.0)
    scan = level_scan(laser, np.array([4.05, 3.0, 0.0]))
    blind = dataclasses.replace(scan, ranges_m=np.full(scan.n_beams, np.inf))
    est = m.process(blind, prediction_delta_xyt=[0.05, 0.0, 0.0])
    assert not est.ok and est.failure is MatchFailure.TOO_FEW_POINTS
    assert est.failure_text == "too few points: 0 < min_points 30"
    np.testing.assert_allclose(est.pose_xyt, [0.05, 0.0, 0.0])
    good = m.process(level_scan(laser, np.array([4.1, 3.0, 0.0])))
    assert good.ok and abs(good.pose_xyt[0] - 0.1) < 0.01
    # Two failures in a row (here: another building) restart the local map from the current scan.
    lab = builtin_world("lab")
    elsewhere = Laser(LaserConfig(), RaycastIndex.build(lab), np.random.default_rng(9))
    s = lab.start_xyz_yaw
    assert s is not None
    for _ in range(2):
        lost = m.process(level_scan(elsewhere, np.array([s[0], s[1], 0.0])), prediction_delta_xyt=np.zeros(3))
        assert not lost.ok
    assert m.n_keyframes == 1
    again = m.process(level_scan(elsewhere, np.array([s[0] + 0.05, s[1], 0.0])), prediction_delta_xyt=np.zeros(3))
    assert again.ok and abs(again.delta_xyt[0] - 0.05) < 0.01


def test_a_step_past_the_window_is_found_around_the_last_motion() -> None:
    # A room 6 m x 4 m with pillars, flown at 0.3 m a scan, then a 0.65 m step: past the no-motion window
    # (+-0.3 m, retried at +-0.45 m), within it around the last step.
    pillars = tuple(
        Prism.box(x, y, x + 0.3, y + 0.3, 0.0, 3.0) for x, y in ((1.0, 1.4), (2.7, -1.7), (3.4, 1.4), (-0.9, -1.7))
    )
    walls = (
        Prism.box(-2.0, 2.0, 4.2, 2.2, 0.0, 3.0),
        Prism.box(-2.0, -2.2, 4.2, -2.0, 0.0, 3.0),
        Prism.box(-2.2, -2.2, -2.0, 2.2, 0.0, 3.0),
        Prism.box(4.0, -2.2, 4.2, 2.2, 0.0, 3.0),
    )
    world = World("pillars", walls + pillars, floor_z_m=0.0, ceiling_z_m=3.0)
    laser = Laser(LaserConfig(), RaycastIndex.build(world), np.random.default_rng(4))
    xs = (0.0, 0.3, 0.6, 1.25)
    odo = OdometryConfig(keyframe_policy="previous", prediction="zero", retry_window_scale=1.5)
    # Right matches here score 0.75 or more per point; at the window's edge, 0.3 m short, about 0.5.
    strict = dataclasses.replace(CFG, min_score_per_point=0.65)
    for retry, want in ((False, False), (True, True)):
        m = ScanMatcher(strict, dataclasses.replace(odo, retry_last_motion=retry))
        ests = [m.process(level_scan(laser, np.array([x, 0.0, 0.0]))) for x in xs]
        assert all(e.ok for e in ests[:3])
        assert ests[3].ok is want, (retry, ests[3].failure_text)
        if want:
            assert abs(ests[3].pose_xyt[0] - 1.25) < 0.02 and abs(ests[3].pose_xyt[1]) < 0.02
