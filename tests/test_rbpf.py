"""The Rao-Blackwellized particle filter: resampling, and a loop closed better than odometry."""

from __future__ import annotations

import dataclasses
import itertools
import math
import pickle

import numpy as np
import pytest

from hoverfly.config import preset_config
from hoverfly.mapping.posegraph import (
    PoseGraphConfig,
    consistent_loops,
    local_edges,
    optimize_poses,
    refine_trajectory,
)
from hoverfly.mapping.rbpf import (
    Rbpf,
    RbpfConfig,
    systematic_resample,
)
from hoverfly.messages import LaserScan
from hoverfly.transform import se2_compose, se2_relative, wrap_angle
from hoverfly.validation import ConfigError


def _segments() -> np.ndarray:
    def box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
        return [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]]

    segs = box(-6, -6, 6, 6) + box(-2, -2, 2, 2) + box(-5, 3.5, -4.5, 4) + box(4.2, -5, 4.8, -4.4)
    segs += box(3.0, 4.6, 3.6, 5.4) + box(-5.2, -4.0, -4.6, -3.6) + [[-6, 0.5, -5, 1.5], [5, -1, 6, 0]]
    return np.array(segs, dtype=float)


def _ray_ranges(pose: np.ndarray, segs: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
    """Range from ``pose`` (x, y, theta) along each world-frame angle to the nearest of the segments (S, 4)."""
    d = np.column_stack([np.cos(angles_rad), np.sin(angles_rad)])
    p = segs[:, 0:2]
    e = segs[:, 2:4] - p
    o = pose[:2]
    # Solve o + t d = p + u e for every ray x segment.
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    w = p[None, :, :] - o[None, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / den
    t = np.where((np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    return t.min(axis=1)


def _scan(pose: np.ndarray, segs: np.ndarray, stamp: float, n: int = 360) -> LaserScan:
    r = _ray_ranges(pose, segs, pose[2] + np.linspace(-math.pi, math.pi, n, endpoint=False))
    return LaserScan(stamp, -math.pi, 2 * math.pi / n, 0.0, 20.0, r, np.zeros(n, dtype=bool))


def _loop_poses() -> np.ndarray:
    pts: list[np.ndarray] = []
    corners = [(-4.0, -4.0), (4.0, -4.0), (4.0, 4.0), (-4.0, 4.0), (-4.0, -4.0)]
    for (x0, y0), (x1, y1) in itertools.pairwise(corners):
        th = math.atan2(y1 - y0, x1 - x0)
        # Turn at the corner in two 45 deg steps (a matcher without prediction searches +-80 deg).
        pts.append(np.array([x0, y0, th - math.pi / 4]))
        for s in np.arange(0.0, 8.0, 0.5):
            pts.append(np.array([x0 + s * math.cos(th), y0 + s * math.sin(th), th]))
    return np.array(pts)


def test_systematic_resampling_counts_follow_the_weights() -> None:
    rng = np.random.default_rng(1)
    w = rng.random(50) ** 3
    w /= w.sum()
    for _ in range(20):
        idx = systematic_resample(w, rng)
        counts = np.bincount(idx, minlength=w.size)
        assert counts.sum() == w.size
        # Low-variance resampling: each count is floor(N w) or ceil(N w).
        assert np.all(counts >= np.floor(w.size * w) - 1e-9)
        assert np.all(counts <= np.ceil(w.size * w) + 1e-9)
    with pytest.raises(ValueError, match="weights"):
        systematic_resample(np.array([0.0, 0.0]), rng)
    with pytest.raises(ValueError, match="weights"):
        systematic_resample(np.array([1.0, -0.5]), rng)


def test_config_errors() -> None:
    with pytest.raises(ConfigError, match="particles"):
        RbpfConfig(particles=0)
    with pytest.raises(ConfigError, match="resample_threshold"):
        RbpfConfig(resample_threshold=2.0)
    with pytest.raises(ConfigError, match="window_xy_max_m"):
        RbpfConfig(window_xy_min_m=0.5, window_xy_max_m=0.2)
    with pytest.raises(ConfigError, match="ref_recent_scans"):
        RbpfConfig(ref_recent_scans=0)
    with pytest.raises(ConfigError, match="motion_prior_std_xy_m"):
        RbpfConfig(motion_prior_std_xy_m=0.0)
    with pytest.raises(ConfigError, match="motion_prior_scans"):
        RbpfConfig(motion_prior_scans=0)
    with pytest.raises(ConfigError, match="lo_alt_score_ratio"):
        RbpfConfig(lo_alt_score_ratio=-1.0)
    with pytest.raises(ConfigError, match="far_range_m"):
        RbpfConfig(far_range_m=math.inf)
    with pytest.raises(ConfigError, match="threads"):
        RbpfConfig(threads=0)
    with pytest.raises(ConfigError, match=r"proposal_window_sigmas = 0.0: must be a finite number in \(0.0, 100.0\]"):
        RbpfConfig(proposal_window_sigmas=0.0)
    with pytest.raises(ConfigError, match=r"loop_box_margin_m = -0.1: must be a finite number in \[0.0, 100.0\]"):
        RbpfConfig(loop_box_margin_m=-0.1)
    with pytest.raises(ConfigError, match="loop_window_sigmas"):
        RbpfConfig(loop_window_sigmas=math.nan)
    with pytest.raises(ConfigError, match="local_box_margin_m"):
        RbpfConfig(local_box_margin_m=math.inf)


def test_process_errors() -> None:
    f = Rbpf(RbpfConfig(particles=2))
    s = _scan(np.zeros(3), _segments(), 0.0)
    with pytest.raises(ValueError, match="odometry_delta_xyt"):
        f.process(s, np.array([0.0, math.nan, 0.0]))
    with pytest.raises(ValueError, match="odometry_cov given without"):
        f.process(s, None, np.eye(3))
    with pytest.raises(ValueError, match="initial_pose_xyt"):
        Rbpf(RbpfConfig(particles=2), initial_pose_xyt=[0.0, 1.0])
    with pytest.raises(ValueError, match="pitch_rad"):
        f.process(s, roll_rad=0.0, pitch_rad=math.nan)


def test_a_tilted_scan_is_levelled_before_it_is_matched() -> None:
    """A scan plane pitched by 0.2 rad sees walls ahead and behind 1 / cos(0.2) farther (2 %, 12 cm at
    6 m); levelled with its pitch, the scan is matched where it was taken."""
    segs = _segments()

    def tilted(pose: np.ndarray, pitch: float, stamp: float) -> LaserScan:
        sc = _scan(pose, segs, stamp)
        a = sc.angles_rad()
        # The beam at bearing a on the plane tilted about the sensor's y axis: its horizontal projection
        # is (r cos a cos p, r sin a), so the measured range is the level one over that factor.
        f = np.sqrt((np.cos(a) * math.cos(pitch)) ** 2 + np.sin(a) ** 2)
        return dataclasses.replace(sc, ranges_m=sc.ranges_m / f)

    truth = np.array([0.6, 0.2, 0.05])
    errors = []
    for pitch_given in (0.2, 0.0):
        f = Rbpf(RbpfConfig(particles=1, linear_update_m=0.0, angular_update_rad=0.0))
        f.process(tilted(np.zeros(3), 0.2, 0.0), roll_rad=0.0, pitch_rad=pitch_given)
        guess = truth + np.array([0.04, -0.03, 0.01])
        f.process(tilted(truth, 0.2, 1.0), guess, np.diag([0.05**2, 0.05**2, 0.02**2]), 0.0, pitch_given)
        errors.append(float(np.linalg.norm(f.best_pose()[:2] - truth[:2])))
    assert errors[0] < 0.02 and errors[0] < errors[1], errors


def test_a_loop_closes_better_than_odometry() -> None:
    segs = _segments()
    truth = _loop_poses()
    rng = np.random.default_rng(3)
    cfg = RbpfConfig(particles=8, linear_update_m=0.0, angular_update_rad=0.0, seed=2)
    f = Rbpf(cfg, initial_pose_xyt=truth[0])
    odo = [truth[0]]
    for i, pose in enumerate(truth):
        scan = _scan(pose, segs, float(i))
        if i == 0:
            assert f.process(scan)
            continue
        d = se2_relative(truth[i - 1], pose)
        # Biased, noisy wheel odometry: 3 % scale error, 1.5 deg per step of heading drift.
        d_odo = np.array([d[0] * 1.03, d[1], d[2] + math.radians(1.5)]) + rng.normal(0, [0.01, 0.01, 0.005])
        odo.append(se2_compose(odo[-1], d_odo))
        assert f.process(scan, d_odo)
    stamps, est = f.best_trajectory()
    assert est.shape == truth.shape and stamps.shape == (truth.shape[0],)
    odo_arr = np.array(odo)
    end_odo = float(np.hypot(*(odo_arr[-1, :2] - truth[-1, :2])))
    end_slam = float(np.hypot(*(est[-1, :2] - truth[-1, :2])))
    assert end_odo > 1.0
    assert end_slam < 0.1
    assert abs(float(wrap_angle(est[-1, 2] - truth[-1, 2]))) < math.radians(2.0)
    assert 1.0 <= f.neff <= cfg.particles + 1e-9
    assert f.memory_bytes() > 0
    grid = f.best_map()
    occ = grid.occupied_points_xy()
    assert occ.shape[0] > 100
    # The map's occupied cells lie on the true walls, within two 5 cm cells (the true poses give
    # half a cell; sampling each pose from the proposal adds a random walk of a few cm).
    p, e = segs[:, 0:2], segs[:, 2:4] - segs[:, 0:2]
    rel = occ[:, None, :] - p[None]
    t = np.clip((rel * e[None]).sum(-1) / (e * e).sum(-1)[None], 0, 1)
    dist = np.hypot(*(rel - t[..., None] * e[None]).transpose(2, 0, 1)).min(axis=1)
    assert float(np.median(dist)) < 0.1


def test_skips_scans_until_it_has_moved_enough() -> None:
    segs = _segments()
    f = Rbpf(RbpfConfig(particles=3, linear_update_m=0.4, angular_update_rad=1.0))
    pose = np.array([-4.0, -4.0, 0.0])
    assert f.process(_scan(pose, segs, 0.0))
    assert not f.process(_scan(pose + np.array([0.2, 0, 0]), segs, 1.0), np.array([0.2, 0.0, 0.0]))
    assert f.process(_scan(pose + np.array([0.45, 0, 0]), segs, 2.0), np.array([0.25, 0.0, 0.0]))
    assert f.n_processed == 2 and f.scans_seen == 3
    # The accumulated motion (0.45 m) moved the particles there.
    assert np.all(np.abs(f.particle_poses()[:, 0] - 0.45) < 0.1)


def _swept_scans(sweep_s: float, k: int, n: int = 360) -> tuple[list[LaserScan], np.ndarray]:
    """``k`` scans of a sensor that sweeps without a pause (a scan every ``sweep_s``, its beams cast one after
    another, each from where the sensor is then), starting from rest: its speed rises to 1 m/s over 0.4 s and
    it turns at 1.5 sin(pi t / 0.6) rad/s; and the sensor's pose at each scan's first beam."""
    segs = _segments()
    h = 1e-4
    ts = np.arange(0.0, k * sweep_s + h, h)
    v = np.minimum(1.0, ts / 0.4)
    w = 1.5 * np.sin(math.pi * ts / 0.6)
    th = 0.3 + np.concatenate([[0.0], np.cumsum(w[:-1] * h)])
    xy = np.array([-3.0, -3.5]) + np.concatenate(
        [[[0.0, 0.0]], np.cumsum((v * [np.cos(th), np.sin(th)]).T[:-1] * h, axis=0)]
    )

    def pose_at(t: float) -> np.ndarray:
        m = min(round(t / h), ts.size - 1)
        return np.array([xy[m, 0], xy[m, 1], th[m]])

    dt = sweep_s / n
    a = -math.pi + 2 * math.pi / n * np.arange(n)
    scans, poses = [], []
    for j in range(k):
        t0 = j * sweep_s
        r = np.array(
            [_ray_ranges(pose_at(t0 + i * dt), segs, pose_at(t0 + i * dt)[2] + a[i : i + 1])[0] for i in range(n)]
        )
        scans.append(LaserScan(t0, -math.pi, 2 * math.pi / n, 0.0, 20.0, r, np.zeros(n, dtype=bool), dt))
        poses.append(pose_at(t0))
    return scans, np.array(poses)


def test_a_swept_scan_is_deskewed_with_the_motion_between_scans() -> None:
    """Beams measured one after another while the sensor moves (up to 1 m/s and 1.5 rad/s over a 50 ms sweep: 5 cm
    and 4 deg from the first beam to the last) are moved back into the first beam's frame with the motion
    from the previous scan over their stamps, so the scans are matched where they were taken; without it
    the filter drifts by the skew's change from scan to scan."""
    scans, truth = _swept_scans(0.05, 24)
    errors = {}
    for deskew in (True, False):
        cfg = RbpfConfig(
            particles=1, linear_update_m=0.0, angular_update_rad=0.0, deskew=deskew, proposal_sample_scale=0.0
        )
        f = Rbpf(cfg, truth[0])
        prev = truth[0]
        for sc, pose in zip(scans, truth, strict=True):
            f.process(sc, se2_relative(prev, pose), np.diag([0.02**2, 0.02**2, 0.01**2]))
            prev = pose
        _, est = f.best_trajectory()
        e = np.asarray(est) - truth
        errors[deskew] = (float(np.hypot(e[:, 0], e[:, 1]).max()), float(np.abs(wrap_angle(e[:, 2])).max()))
    # The twist from the previous step lags a turn rate that changes: 7 mm and 0.5 deg at most, against 36 mm
    # and 2.6 deg without de-skewing.
    assert errors[True][0] < 0.012 and errors[True][1] < math.radians(1.0), errors
    assert errors[False][0] > 3 * errors[True][0] and errors[False][1] > 3 * errors[True][1], errors


def test_the_proposal_sample_scale_is_the_spread_of_the_particles_around_the_proposal() -> None:
    """The particles are drawn from the proposal's Gaussian with its standard deviation times
    ``proposal_sample_scale``: 0 puts every particle at the proposal's mean, so identical particles stay
    identical; the default spreads them."""
    segs = _segments()
    truth = _loop_poses()[:6]
    spread = {}
    for scale in (0.0, 1.0):
        f = Rbpf(
            RbpfConfig(particles=5, linear_update_m=0.0, angular_update_rad=0.0, proposal_sample_scale=scale), truth[0]
        )
        prev = truth[0]
        for i, pose in enumerate(truth):
            f.process(_scan(pose, segs, float(i)), se2_relative(prev, pose), np.diag([0.03**2, 0.03**2, 0.01**2]))
            prev = pose
        p = f.particle_poses()
        spread[scale] = float(np.ptp(p[:, 0]) + np.ptp(p[:, 1]))
    assert spread[0.0] == 0.0 and spread[1.0] > 1e-3, spread


def _laser_only_loop(local_map_old_scans: bool = False) -> tuple[Rbpf, np.ndarray, np.ndarray]:
    """The filter, its best trajectory and the truth after the synthetic loop without odometry."""
    segs = _segments()
    truth = _loop_poses()
    cfg = RbpfConfig(
        particles=4, linear_update_m=0.0, angular_update_rad=0.0, seed=1, local_map_old_scans=local_map_old_scans
    )
    f = Rbpf(cfg, initial_pose_xyt=truth[0])
    for i, pose in enumerate(truth):
        assert f.process(_scan(pose, segs, float(i)))
    _, est = f.best_trajectory()
    return f, np.asarray(est), truth


def test_laser_only_loop_closes() -> None:
    """Without odometry the motion comes from matching consecutive scans (the paper's change)."""
    f, est, truth = _laser_only_loop()
    # Without odometry every pose is sampled from a proposal a few cm wide: over 36 m the end
    # error stays within 0.2 m (0.02-0.15 m over seeds 0-3), and no match fails.
    assert float(np.hypot(*(est[-1, :2] - truth[-1, :2]))) < 0.2
    assert f.failed_matches == 0
    assert f.loop_matches > 0


def test_local_map_with_old_scans_closes_the_loop() -> None:
    """``local_map_old_scans``: the local match's reference also holds the particle's old scans near its
    prediction, so the estimate differs from the recent-scans-only one once the loop comes back, and the
    loop still closes."""
    ends = []
    for flag in (False, True):
        f, est, truth = _laser_only_loop(local_map_old_scans=flag)
        assert float(np.hypot(*(est[-1, :2] - truth[-1, :2]))) < 0.2
        assert f.failed_matches == 0
        ends.append(est)
    n_old = RbpfConfig().loop_gap_scans
    assert np.allclose(ends[0][:n_old], ends[1][:n_old])  # no old scans yet: the same filter
    assert not np.allclose(ends[0], ends[1])  # the old scans entered the matches


def _bent(truth: np.ndarray, drift_rad: float) -> np.ndarray:
    """The trajectory whose steps are the true ones, each turned by drift_rad more (a chained matcher's bias)."""
    steps = se2_relative(truth[:-1], truth[1:])
    out = [truth[0]]
    for d in steps:
        out.append(se2_compose(out[-1], d + np.array([0.0, 0.0, drift_rad])))
    return np.array(out)


def test_optimize_poses_spreads_a_loop_edge_along_the_chain() -> None:
    """A ring of 40 poses whose chain edges each lose 0.5° of heading: the true loop edge (last to first) pulls the
    end back, and the error left is spread evenly instead of piling up at the end; without loop edges the
    optimum is the chain itself."""
    a = np.linspace(0.0, 2 * math.pi, 41)[:-1]
    truth = np.column_stack([5 * np.cos(a), 5 * np.sin(a), a + math.pi / 2])
    bent = _bent(truth, math.radians(-0.5))
    chain = se2_relative(bent[:-1], bent[1:])
    cfg = PoseGraphConfig()
    same, cost0 = optimize_poses(bent, chain, np.zeros((0, 2)), np.zeros((0, 3)), cfg)
    assert np.allclose(same, bent, atol=1e-9) and cost0 < 1e-12
    loop = se2_relative(truth[-1], truth[0])
    fixed, _ = optimize_poses(bent, chain, np.array([[39, 0]]), loop[None], cfg)
    err_bent = np.hypot(*(bent[:, :2] - truth[:, :2]).T)
    err_fixed = np.hypot(*(fixed[:, :2] - truth[:, :2]).T)
    assert err_bent[-1] > 1.0
    assert err_fixed.max() < 0.5 * err_bent.max()
    assert abs(float(wrap_angle(se2_relative(fixed[-1], fixed[0])[2] - loop[2]))) < math.radians(1.0)


def test_pose_graph_takes_back_a_bent_loop() -> None:
    """The synthetic loop's true poses bent by 0.2° a step (about 13° by the return): the loop search finds
    the return to the start within its +-25° window, and the refined trajectory's end is back near the truth.
    The chain keeps the bent steps (no ``local_edges``), so only the loop edges can take the bend back."""
    f, _, truth = _laser_only_loop()
    bent = _bent(truth, math.radians(-0.2))
    end_bent = float(np.hypot(*(bent[-1, :2] - truth[-1, :2])))
    r = refine_trajectory(bent, f.reference_scans(), PoseGraphConfig(loop_gap_scans=20, local_edges=False))
    assert r.local_edges == 0
    end = float(np.hypot(*(r.poses_xyt[-1, :2] - truth[-1, :2])))
    assert r.loops_per_round[0] > 0 and r.loop_pairs.shape == (r.loop_relative_xyt.shape[0], 2)
    assert np.all(r.loop_pairs[:, 1] - r.loop_pairs[:, 0] >= 20)
    assert end_bent > 0.5 and end < 0.1, (end_bent, end)
    with pytest.raises(ValueError, match="scans"):
        refine_trajectory(bent[:-1], f.reference_scans())


def test_local_edges_take_out_the_steps_noise_and_a_jump() -> None:
    """The synthetic loop's true poses with every step disturbed (3 cm, 0.3°, as the proposal's sampling does) and
    one step 0.6 m off (a particle's match that slid): matching each scan against the one before recovers the
    true steps, and the refined trajectory's consecutive poses are right where the disturbed ones are not."""
    f, _, truth = _laser_only_loop()
    rng = np.random.default_rng(5)
    steps = np.asarray(se2_relative(truth[:-1], truth[1:]))
    noisy_steps = steps + rng.normal(0.0, [0.03, 0.03, math.radians(0.3)], steps.shape)
    noisy_steps[30, 0] += 0.6
    noisy = [truth[0]]
    for d in noisy_steps:
        noisy.append(se2_compose(noisy[-1], d))
    disturbed = np.array(noisy)
    scans = f.reference_scans()
    rel, ok = local_edges(disturbed, scans, PoseGraphConfig())
    assert rel.shape == steps.shape and ok.all()
    err = np.hypot(*(rel[:, :2] - steps[:, :2]).T)
    assert err.max() < 0.03 and np.abs(wrap_angle(rel[:, 2] - steps[:, 2])).max() < math.radians(0.3), err.max()
    r = refine_trajectory(disturbed, scans, PoseGraphConfig(loop_gap_scans=20))
    assert r.local_edges == steps.shape[0]

    def step_errors(x: np.ndarray) -> np.ndarray:
        return np.asarray(np.hypot(*(se2_relative(x[:-1], x[1:])[:, :2] - steps[:, :2]).T))

    assert step_errors(disturbed).mean() > 0.03 and step_errors(disturbed).max() > 0.5
    assert step_errors(r.poses_xyt).mean() < 0.015 and step_errors(r.poses_xyt).max() < 0.05
    with pytest.raises(ValueError, match="chain_std_xyt"):
        optimize_poses(disturbed, rel, np.zeros((0, 2)), np.zeros((0, 3)), PoseGraphConfig(), np.zeros((3, 3)))


def test_consistent_loops_drop_a_lone_edge() -> None:
    """Four edges of one return asking for the same correction (0.5 m along x) are kept; a fifth among them asking
    for another (1.5 m) and a lone one elsewhere are dropped; with ``consistency_min`` 0 all are kept."""
    x = np.column_stack([np.arange(200.0) * 0.3, np.zeros(200), np.zeros(200)])
    pairs = np.array([[10, 100], [11, 101], [12, 102], [13, 103], [12, 104], [60, 180]])
    rel = np.asarray(se2_relative(x[pairs[:, 0]], x[pairs[:, 1]]))
    rel[:4, 0] += 0.5
    rel[4, 0] += 1.5
    rel[5, 1] += 0.8
    keep = consistent_loops(x, pairs, rel, PoseGraphConfig(consistency_min=1))
    assert keep.tolist() == [True, True, True, True, False, False]
    assert consistent_loops(x, pairs, rel, PoseGraphConfig(consistency_min=0)).all()


def test_pose_graph_config_errors() -> None:
    with pytest.raises(ConfigError, match="rounds"):
        PoseGraphConfig(rounds=0)
    with pytest.raises(ConfigError, match="loop_std_theta_rad"):
        PoseGraphConfig(loop_std_theta_rad=0.0)
    with pytest.raises(ConfigError, match="min_inlier_fraction"):
        PoseGraphConfig(min_inlier_fraction=1.5)
    with pytest.raises(ConfigError, match="local_std_xy_m"):
        PoseGraphConfig(local_std_xy_m=-0.01)
    with pytest.raises(ConfigError, match="local_edges"):
        PoseGraphConfig(local_edges="yes")  # type: ignore[arg-type]


def test_selective_resampling_waits_for_the_threshold() -> None:
    """Resampling happens exactly when N_eff falls below ``resample_threshold`` x N (the weights are then reset),
    so a quarter resamples less often than a half on the same loop."""
    segs = _segments()
    truth = _loop_poses()[:40]
    counts = {}
    for thr in (0.25, 0.5):
        cfg = RbpfConfig(particles=8, linear_update_m=0.0, angular_update_rad=0.0, seed=2, resample_threshold=thr)
        f = Rbpf(cfg, initial_pose_xyt=truth[0])
        for i, pose in enumerate(truth):
            before = f.resamples
            f.process(_scan(pose, segs, float(i)))
            if f.resamples > before:
                assert f.neff == pytest.approx(8.0)
            else:
                assert f.neff >= thr * 8 - 1e-9
        counts[thr] = f.resamples
    assert 0 < counts[0.25] < counts[0.5]


def _corridor() -> np.ndarray:
    """A corridor 2 m wide and 60 m long with a few door recesses, closed at both ends."""
    segs = [[-15.0, -1.0, 45.0, -1.0], [-15.0, 1.0, 45.0, 1.0], [-15.0, -1.0, -15.0, 1.0], [45.0, -1.0, 45.0, 1.0]]
    for x in (-8.0, 3.0, 20.0):
        segs += [[x, 1.0, x, 1.4], [x, 1.4, x + 0.9, 1.4], [x + 0.9, 1.4, x + 0.9, 1.0]]
    return np.array(segs, dtype=float)


def test_laser_odometry_keeps_going_in_a_corridor() -> None:
    """Scans 1 m apart down a 60 m corridor: the scan matcher's covariance along the corridor grows beyond
    its limit as the end walls leave the 12 m of the proposal; those degenerate matches are kept (fused with
    the motion prior) instead of failing, and the vehicle keeps its place across and along the corridor
    for the first 12 m (beyond that, with the start wall out of range too, the estimate stalls: the
    range-limit bias of the module docstring, which ``query_range_margin_m`` addresses but which is off by
    default because it cost accuracy on Intel).  The proposal reaches 12 m here, the flight's (the replay's
    default is 30 m), so that the end walls leave it within the corridor."""
    segs = _corridor()
    truth = np.array([[-14.0 + 1.0 * i, 0.1, 0.0] for i in range(12)])
    proposal = preset_config("flight").slam.rbpf.proposal
    cfg = RbpfConfig(particles=3, linear_update_m=0.0, angular_update_rad=0.0, seed=0, proposal=proposal)
    f = Rbpf(cfg, initial_pose_xyt=truth[0])
    for i, pose in enumerate(truth):
        assert f.process(_scan(pose, segs, float(i)))
    _, est = f.best_trajectory()
    assert float(np.max(np.abs(est[:, 1] - truth[:, 1]))) < 0.1  # across the corridor: measured
    assert float(np.max(np.abs(est[:, 0] - truth[:, 0]))) < 0.5
    assert f.lo_failures == 0
    assert f.failed_matches == 0


def test_laser_odometry_finds_a_step_beyond_its_window() -> None:
    """1 m steps, then a 2 m step (beyond the +-1.6 m window): found around the constant-velocity prior."""
    segs = _segments()
    truth = np.array([[-4.5 + x, -4.8, 0.0] for x in (0.0, 1.0, 2.0, 3.0, 5.0)])
    f = Rbpf(RbpfConfig(particles=3, linear_update_m=0.0, angular_update_rad=0.0), initial_pose_xyt=truth[0])
    for i, pose in enumerate(truth):
        assert f.process(_scan(pose, segs, float(i)))
    _, est = f.best_trajectory()
    assert float(np.max(np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1]))) < 0.1
    assert f.lo_failures == 0


def test_threads_do_not_change_the_filter_and_it_pickles() -> None:
    """The particles' matches on 2 threads give the same filter as on one, bit for bit; a filter pickled
    mid-run (its laser-odometry table may be building on a thread) carries on the same."""
    segs = _segments()
    truth = _loop_poses()[:9]
    runs = []
    for threads in (1, 2):
        cfg = RbpfConfig(particles=4, linear_update_m=0.0, angular_update_rad=0.0, seed=5, threads=threads)
        f = Rbpf(cfg, initial_pose_xyt=truth[0])
        for i, pose in enumerate(truth[:5]):
            f.process(_scan(pose, segs, float(i)))
        g = pickle.loads(pickle.dumps(f))
        for i, pose in enumerate(truth[5:], start=5):
            f.process(_scan(pose, segs, float(i)))
            g.process(_scan(pose, segs, float(i)))
        assert np.array_equal(f.best_trajectory()[1], g.best_trajectory()[1])
        runs.append(f)
    a, b = runs
    assert np.array_equal(a.best_trajectory()[1], b.best_trajectory()[1])
    assert np.array_equal(a.particle_poses(), b.particle_poses()) and np.array_equal(a.weights, b.weights)
    assert (a.matches, a.loop_matches, a.failed_matches) == (b.matches, b.loop_matches, b.failed_matches)


def test_the_online_graph_closes_the_loop_as_it_comes_and_agrees_with_the_batch_graph() -> None:
    """The synthetic loop's scans fed one at a time with the odometry bent by 0.2° a step (about 13° by the
    return): the in-flight graph confirms loop edges when the loop comes back, its end is back near the
    truth where the odometry's is not, and its poses agree with one batch least squares over the same edges."""
    from hoverfly.mapping.online_graph import OnlineGraphConfig, OnlinePoseGraph

    f, _, truth = _laser_only_loop()
    odom = _bent(truth, math.radians(-0.2))
    scans = f.reference_scans()
    loops = PoseGraphConfig(loop_gap_scans=20)
    g = OnlinePoseGraph(OnlineGraphConfig(), loops, truth[0])
    closed = [g.add(s, o) for s, o in zip(scans, odom, strict=True)]
    assert any(closed) and g.counters.loop_edges > 0 and g.counters.rounds > 0
    g.finish()  # the edges of the last nodes wait for their round (one every round_every_nodes along a revisit)
    inc = g.trajectory()
    end_odom = float(np.hypot(*(odom[-1, :2] - truth[-1, :2])))
    end_inc = float(np.hypot(*(inc[-1, :2] - truth[-1, :2])))
    assert end_odom > 0.5 and end_inc < 0.15, (end_odom, end_inc)
    batch, _ = optimize_poses(
        odom, np.asarray(g.chain), g.loop_pairs(), np.asarray(g.rel), loops, np.asarray(g.chain_std)
    )
    assert float(np.hypot(*(inc[:, :2] - batch[:, :2]).T).max()) < 0.01
    c = g.correction()
    assert c is not None and c.node == len(scans) - 1 and np.allclose(c.pose_xyt, inc[-1])
    assert np.allclose(g.odometry_pose(), odom[-1])


def test_the_online_graph_knows_nothing_beyond_the_odometry_without_a_loop() -> None:
    from hoverfly.mapping.online_graph import OnlineGraphConfig, OnlinePoseGraph

    f, _, truth = _laser_only_loop()
    odom = _bent(truth, math.radians(-0.2))
    g = OnlinePoseGraph(OnlineGraphConfig(), PoseGraphConfig(loop_gap_scans=20), truth[0])
    for s, o in list(zip(f.reference_scans(), odom, strict=True))[:25]:  # the first side and a half: no return
        assert not g.add(s, o)
    assert g.correction() is None and g.counters.loop_edges == 0
    assert np.allclose(g.trajectory(), odom[:25], atol=1e-9)


def test_the_pose_graph_jacobian_is_the_residuals_derivative() -> None:
    """The analytic sparse Jacobian of the edge residuals against central finite differences (the reference)."""
    from hoverfly.mapping.posegraph import _EdgeProblem

    rng = np.random.default_rng(3)
    x = np.column_stack([rng.uniform(-5, 5, 12), rng.uniform(-5, 5, 12), rng.uniform(-3, 3, 12)])
    a = np.array([*range(11), 0, 3, 7])
    b = np.array([*range(1, 12), 9, 11, 2])
    z = rng.normal(0.0, 0.5, (a.size, 3))
    w = rng.uniform(1.0, 50.0, (a.size, 3))
    p = _EdgeProblem(x[0], a, b, z, w)
    v = x[1:].ravel()
    jac = p.jacobian(v).toarray()
    h = 1e-6
    num = np.column_stack([(p.residuals(v + h * e) - p.residuals(v - h * e)) / (2 * h) for e in np.eye(v.size)])
    assert jac.shape == num.shape == (3 * a.size, 33)
    assert np.allclose(jac, num, atol=1e-5 * np.abs(num).max())


def test_incremental_rounds_agree_with_one_batch_round_on_a_long_flight() -> None:
    """Two and a half laps of a 96 m ring, 0.4 m a node, the odometry losing 0.1° and 0.5 % a step: each
    lap-on-lap loop edge (every 5th node) taken as it comes in an incremental round (the window from 50
    nodes before its old node, the rest held; a full round every 20th) ends where one batch round over all
    the edges does to within 0.2 m, as accurate to within half again, and both take out 96 % of the drift."""
    from hoverfly.mapping.posegraph import optimize_window

    n, per_lap = 600, 240
    a = np.arange(n) * 2 * math.pi / per_lap
    r = 96.0 / (2 * math.pi)
    truth = np.column_stack([r * np.cos(a), r * np.sin(a), wrap_angle(a + math.pi / 2)])
    steps = np.asarray(se2_relative(truth[:-1], truth[1:]))
    steps[:, :2] *= 1.005
    steps[:, 2] += math.radians(0.1)
    odom = [truth[0]]
    for d in steps:
        odom.append(se2_compose(odom[-1], d))
    odom_a = np.array(odom)
    sd = np.tile([0.02, 0.02, math.radians(0.3)], (n - 1, 1))
    cfg = PoseGraphConfig()
    j = np.arange(per_lap, n, 5)
    pairs = np.column_stack([j - per_lap, j])
    rel = np.asarray(se2_relative(truth[pairs[:, 0]], truth[pairs[:, 1]]))
    x = odom_a.copy()
    for k in range(pairs.shape[0]):
        m = int(pairs[k, 1]) + 1  # the graph as it was when node j came
        grown = np.vstack([x[: m - 1], se2_compose(x[m - 2], steps[m - 2])]) if k else odom_a[:m]
        if k:
            grown[pairs[k - 1, 1] + 1 : m] = [grown[pairs[k - 1, 1]]] * (m - pairs[k - 1, 1] - 1)
            for q in range(pairs[k - 1, 1] + 1, m):
                grown[q] = se2_compose(grown[q - 1], steps[q - 1])
        k0 = 0 if (k + 1) % 20 == 0 else max(0, int(pairs[k, 0]) - 50)
        x_new, _ = optimize_window(grown, k0, steps[: m - 1], sd[: m - 1], pairs[: k + 1], rel[: k + 1], cfg)
        x = np.vstack([x_new, odom_a[m:]])
    m = int(pairs[-1, 1]) + 1
    batch, _ = optimize_poses(odom_a[:m], steps[: m - 1], pairs, rel, cfg, sd[: m - 1])
    inc = x[:m]
    err = lambda p: np.hypot(*(p[:, :2] - truth[:m, :2]).T)  # noqa: E731
    assert err(odom_a[:m]).mean() > 2.0
    assert err(batch).mean() < 0.04 * err(odom_a[:m]).mean() and err(inc).mean() < 0.04 * err(odom_a[:m]).mean()
    # Measured: odometry 7.55 m mean error, batch 0.189 m, incremental 0.242 m; they differ by 0.127 m at most
    # (the nodes held in a round keep what the rounds before gave them, with fewer edges).
    assert err(inc).mean() < 1.5 * err(batch).mean()
    assert float(np.hypot(*(inc[:, :2] - batch[:, :2]).T).max()) < 0.2


def test_a_loop_edge_asking_more_than_the_chain_can_have_drifted_is_gated() -> None:
    """A match of an alike place nearby asks for a move of metres where the odometry since can have drifted
    centimetres: the edge that puts node 29 where it is passes the gate, one that moves it 3 m (or 1 m) does
    not, and with ``gate_sigmas`` 0 every edge passes."""
    from hoverfly.mapping.online_graph import OnlineGraphConfig, OnlinePoseGraph

    f, _, truth = _laser_only_loop()
    scans = f.reference_scans()
    for cfg, expect in ((OnlineGraphConfig(), (True, False, False)), (OnlineGraphConfig(gate_sigmas=0.0), (True,) * 3)):
        g = OnlinePoseGraph(cfg, PoseGraphConfig(loop_gap_scans=20), truth[0])
        for s, o in list(zip(scans, truth, strict=True))[:30]:
            g.add(s, o)
        z = np.asarray(se2_relative(truth[0], truth[29]))
        got = tuple(g._plausible(0, 29, z + np.array([dx, 0.0, 0.0])) for dx in (0.0, 3.0, 1.0))
        assert got == expect, (cfg.gate_sigmas, got)
