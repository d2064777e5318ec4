"""The scan matcher's options for flight (hoverfly.scan_matching.matcher): debiased thinning, keyframes kept
while they explain the scan, keyframe placement by the caller, refinement iterations, and the covariance
without the sub-grid fit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hoverfly.messages import LaserScan, MatchFailure
from hoverfly.scan_matching import ScanMatcher
from hoverfly.scan_matching.config import MatchConfig, OdometryConfig
from hoverfly.scan_matching.covariance import estimate_covariance
from hoverfly.scan_matching.likelihood import build_likelihood_table, chain_starts
from hoverfly.scan_matching.matcher import (
    covariance_failure,
    likelihood_covariance,
    match_table,
    thin_points_debiased,
    thin_points_debiased_reference,
)
from hoverfly.scan_matching.points import scan_points, thin_points
from hoverfly.scan_matching.search import SearchWindow, search_multires
from hoverfly.sim.config import LaserConfig, VehicleConfig
from hoverfly.sim.sensors import Laser
from hoverfly.sim.vehicle import VehicleState
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world
from hoverfly.world.raycast import RaycastIndex

CFG = MatchConfig()
VCFG = VehicleConfig()
ROOM = builtin_world("room")
INDEX = RaycastIndex.build(ROOM)


def scan_at(laser: Laser, x: float, y: float, yaw: float) -> LaserScan:
    return laser.scan(VehicleState.hovering(VCFG, np.array([x, y, 1.0]), yaw))


def test_debiased_thinning_removes_the_yaw_bias_of_plain_thinning() -> None:
    """A wall seen obliquely with range noise: plain thinning keeps points that the noise pushed forward
    along the sweep, which also sit to one side of the wall, a side that flips with the incidence: every
    wall tilts the same way.  Deciding on smoothed points leaves the kept points on the wall on average."""
    rng = np.random.default_rng(1)
    # A wall y = 2 seen from the origin, beams at 0.25 deg from 30 to 150 deg: incidence of both signs.
    a = np.radians(np.arange(30.0, 150.0, 0.25))
    r_true = 2.0 / np.sin(a)
    tilt = {"plain": [], "debiased": []}
    for _ in range(200):
        r = r_true + 0.01 * rng.standard_normal(a.size)
        p = np.column_stack([r * np.cos(a), r * np.sin(a)])
        for name, q in (("plain", thin_points(p, 0.075)), ("debiased", thin_points_debiased(p, 0.075, 2))):
            # Line fit y = c + s x of the kept points: the slope s is the wall's apparent tilt.
            s, _ = np.polyfit(q[:, 0], q[:, 1], 1)
            tilt[name].append(s)
    plain, debiased = float(np.mean(tilt["plain"])), float(np.mean(tilt["debiased"]))
    se = float(np.std(tilt["debiased"])) / math.sqrt(200)
    print(f"apparent wall tilt: plain {math.degrees(plain):.4f} deg, debiased {math.degrees(debiased):.4f} deg")
    assert abs(plain) > 5.0 * abs(debiased) and abs(debiased) < 3.0 * se + 1e-5
    # Half width 0 is plain thinning; the kept points are input points.
    p = np.column_stack([r_true * np.cos(a), r_true * np.sin(a)])
    np.testing.assert_array_equal(thin_points_debiased(p, 0.075, 0), thin_points(p, 0.075))
    kept = thin_points_debiased(p, 0.075, 3)
    assert all(np.any(np.all(p == k, axis=1)) for k in kept)
    with pytest.raises(ValueError, match=r"thin_points_debiased: half_width = -1: must be an integer >= 0"):
        thin_points_debiased(p, 0.075, -1)
    with pytest.raises(ValueError, match=r"thin_points_debiased: points must have shape \(N, 2\)"):
        thin_points_debiased(np.zeros((3, 3)), 0.075, 2)


def test_the_inlier_fraction_says_how_much_of_a_scan_the_map_explains() -> None:
    laser = Laser(LaserConfig(), INDEX, np.random.default_rng(2))
    ref = scan_points(scan_at(laser, 4.0, 3.0, 0.0), CFG.range_max_m)
    table = build_likelihood_table([ref], CFG, starts=[chain_starts(ref, CFG.contour_gap_m, CFG.contour_gap_ratio)])
    same = match_table(table, scan_points(scan_at(laser, 4.0, 3.0, 0.0), CFG.range_max_m), np.zeros(3), CFG)
    # Turned by 150 deg: much of what the laser sees now is behind the first scan's 270 deg.
    turned = scan_points(scan_at(laser, 4.0, 3.0, math.radians(150.0)), CFG.range_max_m)
    other = match_table(table, turned, np.array([0.0, 0.0, math.radians(150.0)]), CFG)
    assert same.ok and same.inlier_fraction > 0.97
    assert other.inlier_fraction < 0.8 * same.inlier_fraction


def test_keyframes_are_kept_while_they_explain_the_scans() -> None:
    """With the overlap rule and no distance or angle rule, a keyframe is taken only once the scans see
    what the map does not (turning away), not for moving about in view of the same walls."""
    laser = Laser(LaserConfig(sweep_motion=False), INDEX, np.random.default_rng(3))
    od = OdometryConfig(keyframe_distance_m=100.0, keyframe_angle_rad=2 * math.pi, keyframe_min_inlier_fraction=0.8)
    m = ScanMatcher(CFG, od)
    poses = [(4.0 + 0.05 * k, 3.0 + 0.02 * k, 0.0) for k in range(20)]  # 1 m of motion
    poses += [(5.0, 3.4, math.radians(10.0 * k)) for k in range(1, 19)]  # then a half turn
    added_at = []
    for k, (x, y, yaw) in enumerate(poses):
        before = m.keyframes_added
        est = m.process(scan_at(laser, x, y, yaw))
        assert est.ok
        if m.keyframes_added > before:
            added_at.append(k)
    assert added_at[0] == 0 and all(k >= 20 for k in added_at[1:]) and len(added_at) >= 2
    # The default rule (0.25 m) would have taken several keyframes in the first metre.
    m2 = ScanMatcher(CFG)
    for x, y, yaw in poses[:20]:
        m2.process(scan_at(laser, x, y, yaw))
    assert m2.keyframes_added >= 4


def test_the_caller_places_new_keyframes() -> None:
    laser = Laser(LaserConfig(sweep_motion=False), INDEX, np.random.default_rng(4))
    m = ScanMatcher(CFG, OdometryConfig(keyframe_policy="previous"))  # a keyframe at every scan
    m.process(scan_at(laser, 4.0, 3.0, 0.0))
    asked: list[tuple[np.ndarray, np.ndarray]] = []

    def place(pose: np.ndarray, cov: np.ndarray) -> np.ndarray:
        asked.append((pose, cov))
        return pose + np.array([0.002, -0.001, 0.0005])

    est = m.process(scan_at(laser, 4.05, 3.0, 0.0), keyframe_pose=place)
    assert len(asked) == 1 and np.array_equal(asked[0][0], est.pose_xyt) and asked[0][1].shape == (3, 3)
    # The estimate is the match; the keyframe and the matcher's own pose are where the caller said.
    np.testing.assert_allclose(m.pose_xyt, est.pose_xyt + np.array([0.002, -0.001, 0.0005]), atol=1e-12)
    np.testing.assert_allclose(est.pose_xyt, [0.05, 0.0, 0.0], atol=0.005)
    with pytest.raises(ValueError, match=r"keyframe_pose must return 3 finite numbers"):
        m.process(scan_at(laser, 4.1, 3.0, 0.0), keyframe_pose=lambda p, c: np.array([np.nan, 0.0, 0.0]))


def test_the_covariance_without_the_subgrid_fit_is_the_same() -> None:
    laser = Laser(LaserConfig(), INDEX, np.random.default_rng(5))
    ref = scan_points(scan_at(laser, 4.0, 3.0, 0.0), CFG.range_max_m)
    table = build_likelihood_table([ref], CFG, starts=[chain_starts(ref, CFG.contour_gap_m, CFG.contour_gap_ratio)])
    q = thin_points(scan_points(scan_at(laser, 4.1, 2.95, 0.03), CFG.range_max_m), CFG.point_min_spacing_m)
    for k, eff in ((4, 50.0), (3, 1000.0), (2, 20.0)):
        window = SearchWindow.from_config(np.array([0.1, -0.05, 0.03]), CFG)
        best = search_multires(table, q, window, 0)
        est = estimate_covariance(table, q, window, best, k, eff)
        cov, n = likelihood_covariance(table, q, window, best, k, eff)
        assert np.array_equal(cov, est.covariance) and n == est.n_candidates


def test_covariance_failures_are_classified_as_by_the_eigenvalues() -> None:
    rng = np.random.default_rng(6)
    for _ in range(500):
        A = rng.normal(size=(3, 3)) * rng.choice([1e-3, 1e-2, 0.1, 0.5])
        C = A @ A.T
        if rng.random() < 0.2:
            C[2, 2] = -abs(C[2, 2])
        w = np.linalg.eigvalsh(C)
        if w[0] <= 0.0:
            want = "not finite or not positive definite"
        elif math.sqrt(np.linalg.eigvalsh(C[:2, :2])[-1]) > CFG.max_std_xy_m:
            want = "xy std"
        elif math.sqrt(C[2, 2]) > CFG.max_std_theta_rad:
            want = "theta std"
        else:
            want = ""
        kind, detail = covariance_failure(C, CFG)
        assert (
            (kind is MatchFailure.DEGENERATE and want in detail) if want else (kind, detail) == (MatchFailure.NONE, "")
        )
    assert covariance_failure(np.full((3, 3), np.nan), CFG) == (
        MatchFailure.DEGENERATE,
        "not finite or not positive definite",
    )


def test_fewer_refinement_iterations_still_refine() -> None:
    laser = Laser(LaserConfig(), INDEX, np.random.default_rng(8))
    ref = scan_points(scan_at(laser, 4.0, 3.0, 0.0), CFG.range_max_m)
    table = build_likelihood_table([ref], CFG, starts=[chain_starts(ref, CFG.contour_gap_m, CFG.contour_gap_ratio)])
    truth = np.array([0.0123, -0.0071, 0.0021])
    pts = scan_points(scan_at(laser, 4.0123, 2.9929, 0.0021), CFG.range_max_m)
    for it in (10, 5, 1):
        r = match_table(table, pts, np.zeros(3), dataclasses.replace(CFG, refine_iterations=it))
        assert r.ok
        err = r.pose_xyt - truth
        # Even one step removes most of the grid's 7.5 mm / 0.15 deg quantization.
        assert np.hypot(err[0], err[1]) < (0.004 if it > 1 else 0.006) and abs(err[2]) < 0.0015


def test_new_config_fields_are_validated() -> None:
    with pytest.raises(ConfigError, match=r"OdometryConfig.keyframe_min_inlier_fraction = 1.5: must be <= 1.0"):
        OdometryConfig(keyframe_min_inlier_fraction=1.5)
    with pytest.raises(ConfigError, match=r"thinning_smoothing_points = -1: must be an integer in \[0, 100\]"):
        MatchConfig(thinning_smoothing_points=-1)
    with pytest.raises(ConfigError, match=r"MatchConfig.refine_iterations = 0: must be an integer in \[1, 100\]"):
        MatchConfig(refine_iterations=0)
    assert MatchConfig().refine_iterations == 10 and OdometryConfig().keyframe_min_inlier_fraction == 0.0


def test_debiased_thinning_kernel_equals_its_numpy_reference() -> None:
    rng = np.random.default_rng(8)
    for n, hw in ((3, 1), (50, 2), (400, 3), (1000, 2)):
        p = np.cumsum(rng.normal(0.0, 0.03, (n, 2)), axis=0)
        np.testing.assert_array_equal(thin_points_debiased(p, 0.075, hw), thin_points_debiased_reference(p, 0.075, hw))
