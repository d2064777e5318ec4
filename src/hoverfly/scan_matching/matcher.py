"""Laser odometry by correlative scan matching (paper §5.1; Olson, "Real-time correlative
scan matching", ICRA 2009).

:func:`match` aligns one scan with a reference (a pure function: table, search,
covariance, failure checks); :class:`ScanMatcher` holds the little state laser odometry
needs: the pose so far, the last motion, and a local map of recent keyframe scans that
each new scan is matched against (a map of several scans rather than the previous one
limits drift: while the vehicle hovers every scan meets the same keyframe).

The search is centred on the given prediction (e.g. the EKF's), else on the last motion
repeated or on no motion (:class:`~hoverfly.scan_matching.config.OdometryConfig`); logs with
a metre between scans need :func:`wide_window_config`.  Keyframes are few and kept while they
explain the scans, since each new one keeps its placement error.  Scans are levelled with the
vehicle's roll and pitch (paper §3.3) and de-skewed by the motion during the sweep.  A failed
match (:class:`~hoverfly.messages.MatchFailure`) leaves the pose at the prediction.  The
measurements behind these choices: docs/slam.md, "Scan matcher".
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.messages import LaserScan, MatchFailure, ScanMatchEstimate
from hoverfly.scan_matching import _kernels
from hoverfly.scan_matching.config import MatchConfig, OdometryConfig
from hoverfly.scan_matching.covariance import estimate_covariance
from hoverfly.scan_matching.likelihood import QMAX, LikelihoodTable, as_scans, build_likelihood_table, chain_starts
from hoverfly.scan_matching.points import scan_points, thin_points
from hoverfly.scan_matching.search import (
    SearchResult,
    SearchWindow,
    refine_pose_inliers,
    search_exhaustive,
    search_multires,
)
from hoverfly.transform import se2_compose, se2_relative, se2_transform_points, wrap_angle

FloatArray = NDArray[np.float64]

# Poses kept for the de-skewing velocity: a baseline of this many scans (4 intervals, 0.1 s at 40 Hz).
_TWIST_BASELINE_SCANS = 5


@dataclass(frozen=True)
class MatchResult:
    """One scan matched against a reference.

    ``pose_xyt`` (3,): the sub-grid refined pose (x m, y m, theta rad) of the scan's
    sensor in the reference frame; ``grid_pose_xyt`` the best grid candidate;
    ``covariance`` (3, 3) in (x, y, theta) order, m^2 / m rad / rad^2; ``score`` the
    log-likelihood in nats (<= 0; 0 if every point lies on a contour) and
    ``score_per_point`` the mean table value as a fraction of the on-contour value, in
    [0, 1]; ``n_points`` the query points after thinning; ``candidates`` the window's
    size and ``evaluated`` the lookup sums done (coarse nodes + candidates + covariance);
    ``inlier_fraction`` the share of the query points within the table's saturation
    distance of a contour at the refined pose (0 when no refinement ran).  When ``ok`` is
    False, ``failure`` says why (``failure_detail`` with the numbers) and the pose must not
    be used (it is the search's best, or the centre when no search ran).
    """

    pose_xyt: FloatArray
    grid_pose_xyt: FloatArray
    covariance: FloatArray
    score: float
    score_per_point: float
    n_points: int
    ok: bool
    failure: MatchFailure
    candidates: int
    evaluated: int
    strategy: str
    inlier_fraction: float = 0.0
    failure_detail: str = ""

    @property
    def failure_text(self) -> str:
        """The failure as one line, "kind: detail" ("" when ``ok``)."""
        return self.failure.text(self.failure_detail)


def thin_points_debiased(points: ArrayLike, min_spacing_m: float, half_width: int) -> FloatArray:
    """Along-scan thinning (:func:`thin_points`) whose keep-or-drop decisions are made on the points
    smoothed by a centred moving average of up to ``half_width`` neighbours each side (shrinking at the
    scan's ends); the kept points (M, 2) are the original ones.  ``half_width`` 0 is plain thinning.

    Why: plain thinning prefers the points that range noise pushed forward along the sweep, which on
    oblique walls tilts every wall the same way (a yaw bias; docs/slam.md); deciding on smoothed points
    makes the choice nearly independent of each point's own noise."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"thin_points_debiased: points must have shape (N, 2), got {p.shape}")
    if isinstance(half_width, bool) or not isinstance(half_width, int) or half_width < 0:
        raise ValueError(f"thin_points_debiased: half_width = {half_width!r}: must be an integer >= 0")
    n = p.shape[0]
    if half_width == 0 or n < 3 or min_spacing_m == 0.0:
        return thin_points(p, min_spacing_m)
    if not np.isfinite(p).all():
        raise ValueError("thin_points_debiased: points contain NaN or inf")
    return p[_kernels.thin_mask_smoothed(p, float(min_spacing_m), half_width)]


def thin_points_debiased_reference(points: ArrayLike, min_spacing_m: float, half_width: int) -> FloatArray:
    """Plain-numpy reference of :func:`thin_points_debiased` (the tests compare the two)."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    n = p.shape[0]
    if half_width == 0 or n < 3 or min_spacing_m == 0.0:
        return thin_points(p, min_spacing_m)
    i = np.arange(n)
    h = np.minimum(np.minimum(i, n - 1 - i), half_width)
    c = np.vstack([np.zeros((1, 2)), np.cumsum(p, axis=0)])
    smooth = (c[i + h + 1] - c[i - h]) / (2 * h + 1)[:, None]
    return p[_kernels.thin_mask(np.ascontiguousarray(smooth), float(min_spacing_m))]


def likelihood_covariance(
    table: LikelihoodTable,
    points: FloatArray,
    window: SearchWindow,
    best: SearchResult,
    half_steps: int,
    effective_points: float,
    edge_fraction: float = 0.02,
    extent_steps_xy: int = 0,
) -> tuple[FloatArray, int]:
    """The covariance (3, 3) of :func:`estimate_covariance` (the same grid, growth and floor, bit for bit)
    and the candidates it scored, without the sub-grid peak fit, which is not needed when the continuous
    refinement gives the pose."""
    est = estimate_covariance(
        table, points, window, best, half_steps, effective_points, edge_fraction, False, extent_steps_xy
    )
    return est.covariance, est.n_candidates


def window_covariance(cfg: MatchConfig) -> FloatArray:
    """The covariance (3, 3) a failed match reports: the search window's half-widths plus one step, squared."""
    return np.diag([cfg.window_xy_m**2, cfg.window_xy_m**2, cfg.window_theta_rad**2]) + np.diag(
        [cfg.step_xy_m**2, cfg.step_xy_m**2, cfg.step_theta_rad**2]
    )


def low_score_detail(per_point: float, cfg: MatchConfig) -> str:
    return f"{per_point:.3f} per point < min_score_per_point {cfg.min_score_per_point}"


def _failed(
    center: FloatArray, cfg: MatchConfig, n: int, kind: MatchFailure, detail: str, window: SearchWindow
) -> MatchResult:
    return MatchResult(
        pose_xyt=center.copy(),
        grid_pose_xyt=center.copy(),
        covariance=window_covariance(cfg),
        score=math.nan,
        score_per_point=0.0,
        n_points=n,
        ok=False,
        failure=kind,
        candidates=window.n_candidates,
        evaluated=0,
        strategy=cfg.strategy,
        failure_detail=detail,
    )


def _center(center_xyt: ArrayLike) -> FloatArray:
    c = np.asarray(center_xyt, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"match: center_xyt must be 3 finite numbers (x m, y m, theta rad), got {center_xyt!r}")
    return c


def max_std_xy(cov: FloatArray) -> float:
    """The largest standard deviation (m) of a covariance's (3, 3) xy block: its major axis."""
    a, b, e = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
    return math.sqrt(max(0.5 * (a + e) + math.hypot(0.5 * (a - e), b), 0.0))


def covariance_failure(cov: FloatArray, cfg: MatchConfig) -> tuple[MatchFailure, str]:
    """Whether a match covariance (3, 3) is degenerate (not finite, not positive definite, or wider than
    ``cfg.max_std_xy_m`` / ``max_std_theta_rad``), with the numbers; (NONE, "") if it is not."""
    # Plain floats: this runs for every scan, and numpy's per-call overhead on a 3 x 3 is most of its cost.
    (a, b, c), (d, e, f), (g, h, i) = cov.tolist()
    finite = all(math.isfinite(v) for v in (a, b, c, d, e, f, g, h, i))
    symmetric = finite and all(abs(u - v) <= 1e-8 + 1e-5 * abs(v) for u, v in ((b, d), (c, g), (f, h)))
    # Sylvester's criterion: a symmetric matrix is positive definite iff its leading minors are positive.
    if not (symmetric and a > 0.0 and a * e - b * b > 0.0 and float(np.linalg.det(cov)) > 0.0):
        return MatchFailure.DEGENERATE, "not finite or not positive definite"
    std_xy = max_std_xy(cov)
    if std_xy > cfg.max_std_xy_m:
        return MatchFailure.DEGENERATE, f"xy std {std_xy:.3f} m > max_std_xy_m {cfg.max_std_xy_m}"
    std_t = math.sqrt(float(cov[2, 2]))
    if std_t > cfg.max_std_theta_rad:
        return MatchFailure.DEGENERATE, f"theta std {std_t:.4f} rad > max_std_theta_rad {cfg.max_std_theta_rad}"
    return MatchFailure.NONE, ""


def match_table(
    table: LikelihoodTable,
    points: ArrayLike,
    center_xyt: ArrayLike,
    cfg: MatchConfig,
    window_scale: float = 1.0,
    inlier_range_m: float = math.inf,
) -> MatchResult:
    """Match sensor-frame points (N, 2) (thinned here per ``cfg``) against a built table, around ``center_xyt``,
    in ``cfg``'s window scaled by ``window_scale``; the result's ``inlier_fraction`` counts the points closer
    than ``inlier_range_m`` to the sensor (all by default)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"match: points must have shape (N, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("match: points contain NaN or inf")
    c = _center(center_xyt)
    window = SearchWindow.from_config(c, cfg, window_scale)
    q = thin_points_debiased(p, cfg.point_min_spacing_m, cfg.thinning_smoothing_points)
    n = int(q.shape[0])
    if n < cfg.min_points:
        return _failed(c, cfg, n, MatchFailure.TOO_FEW_POINTS, f"{n} < min_points {cfg.min_points}", window)
    if table.n_points < cfg.min_points:
        detail = f"{table.n_points} < min_points {cfg.min_points}"
        return _failed(c, cfg, n, MatchFailure.TOO_FEW_REFERENCE_POINTS, detail, window)
    min_units = math.ceil(cfg.min_score_per_point * QMAX * n)
    if cfg.strategy == "multires" and table.n_coarse_levels >= 1:
        best = search_multires(table, q, window, min_units)
    else:
        best = search_exhaustive(table, q, window)
    if best.score < min_units:
        per_point = max(best.score, 0) / (QMAX * n)
        res = _failed(c, cfg, n, MatchFailure.LOW_SCORE, low_score_detail(per_point, cfg), window)
        return dataclasses.replace(
            res,
            pose_xyt=best.pose_xyt,
            grid_pose_xyt=best.pose_xyt,
            score=table.log_likelihood_nats(max(best.score, 0), n),
            score_per_point=per_point,
            evaluated=best.coarse_nodes + best.leaves,
        )
    fine, n_inliers, n_in_near, n_near = refine_pose_inliers(
        table, q, best.pose_xyt, cfg.refine_iterations, near_m=inlier_range_m
    )
    # The fraction the keyframe rule looks at: over the points within inlier_range_m (all by default).
    inlier_fraction = n_in_near / n_near if n_near else n_inliers / n
    step = fine - best.pose_xyt
    step[2] = float(wrap_angle(step[2]))
    # The continuous refinement may only move within the best grid cell's neighbourhood: the global
    # answer is the search's; outside it (or with few inliers) the quadratic sub-grid fit stands.
    if (
        max(abs(step[0]), abs(step[1])) <= 4.0 * window.step_xy_m
        and abs(step[2]) <= 4.0 * window.step_theta_rad
        and n_inliers >= cfg.min_points
    ):
        pose = fine
        cov, n_cov = likelihood_covariance(
            table, q, window, best, cfg.cov_half_steps, cfg.cov_effective_points, 0.02, cfg.cov_extent_steps_xy
        )
    else:
        est = estimate_covariance(
            table,
            q,
            window,
            best,
            cfg.cov_half_steps,
            cfg.cov_effective_points,
            extent_steps_xy=cfg.cov_extent_steps_xy,
        )
        pose, cov, n_cov = est.refined_xyt, est.covariance, est.n_candidates
    per_point = best.score / (QMAX * n)
    evaluated = best.coarse_nodes + best.leaves + n_cov
    failure, detail = covariance_failure(cov, cfg)
    return MatchResult(
        pose_xyt=pose,
        grid_pose_xyt=best.pose_xyt,
        covariance=cov,
        score=table.log_likelihood_nats(best.score, n),
        score_per_point=per_point,
        n_points=n,
        ok=failure is MatchFailure.NONE,
        failure=failure,
        candidates=window.n_candidates,
        evaluated=evaluated,
        strategy=cfg.strategy,
        inlier_fraction=inlier_fraction,
        failure_detail=detail,
    )


def match(
    reference_points: ArrayLike | Sequence[ArrayLike],
    points: ArrayLike,
    center_xyt: ArrayLike,
    cfg: MatchConfig,
) -> MatchResult:
    """Match sensor-frame points (N, 2) against reference points (M, 2) (or a sequence of scans, one frame).

    The result's pose is the scan's sensor pose in the reference frame; the search is
    centred on ``center_xyt`` (x m, y m, theta rad).
    """
    c = _center(center_xyt)
    scans = as_scans(reference_points, "match")
    n_ref = sum(int(r.shape[0]) for r in scans)
    if n_ref < cfg.min_points:
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"match: points must have shape (N, 2), got {p.shape}")
        window = SearchWindow.from_config(c, cfg)
        detail = f"{n_ref} < min_points {cfg.min_points}"
        return _failed(c, cfg, int(p.shape[0]), MatchFailure.TOO_FEW_REFERENCE_POINTS, detail, window)
    table = build_likelihood_table(scans, cfg)
    return match_table(table, points, c, cfg)


def wide_window_config(base: MatchConfig | None = None) -> MatchConfig:
    """A preset for logs with large motion between scans and no prediction (the corrected CARMEN logs).

    +-1.6 m and +-80° at 2 cm and 0.5° steps on a 2 cm table (sigma 5 cm), searched by the
    multi-resolution search; the covariance counts 20 effective points and a match is accepted
    up to 0.3 m xy standard deviation.  Its odometry counterpart is :func:`wide_window_odometry`.
    """
    b = base or MatchConfig()
    return dataclasses.replace(
        b,
        table_resolution_m=0.02,
        step_xy_m=0.02,
        step_theta_rad=math.radians(0.5),
        sigma_m=0.05,
        window_xy_m=1.6,
        window_theta_rad=math.radians(80.0),
        strategy="multires",
        cov_effective_points=20.0,
        max_std_xy_m=0.3,
    )


def wide_window_odometry(base: OdometryConfig | None = None) -> OdometryConfig:
    """The odometry of the :func:`wide_window_config` preset: each scan matched against the last three
    matched scans, the search centred on no motion, and a failed match tried again around the last matched
    motion."""
    # A failed scan restarts the chain at once (reset_after_failures 1): the next scan is matched against it,
    # not against the scans before the gap, which the vehicle has left further behind still.  Three scans
    # rather than one: at a metre a scan, the one before often sees too little of what this one sees (on
    # Örebro the right match scores under 0.3 per point against it).  The second centre takes the steps
    # longer than the window (up to 3.3 m on Örebro) that a vehicle makes at its speed along a corridor.
    return dataclasses.replace(
        base or OdometryConfig(),
        keyframe_policy="local_map",
        keyframes_kept=3,
        prediction="zero",
        reset_after_failures=1,
        retry_window_scale=1.5,
        retry_last_motion=True,
    )


def _as_pose(p: ArrayLike) -> FloatArray:
    a = np.asarray(p, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(
            f"ScanMatcher.process: keyframe_pose must return 3 finite numbers (x m, y m, theta rad), got {p!r}"
        )
    return a.copy()


def _as_delta(prediction_delta_xyt: ArrayLike) -> FloatArray:
    d = np.asarray(prediction_delta_xyt, dtype=np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise ValueError(
            f"ScanMatcher.process: prediction_delta_xyt must be 3 finite numbers (dx m, dy m, dtheta rad) "
            f"in the previous scan's frame, got {prediction_delta_xyt!r}"
        )
    return d


class ScanMatcher:
    """Laser odometry: feed scans in time order to :meth:`process`.

    The odometry frame is the first usable scan's (levelled) sensor pose.  In each
    estimate, ``covariance`` is the match's uncertainty of ``pose_xyt`` against the local
    map, in the odometry frame, and ``score`` the match's score per point in [0, 1]
    (1 for the first scan).
    """

    def __init__(self, match: MatchConfig | None = None, odometry: OdometryConfig | None = None) -> None:
        self.match_cfg = match or MatchConfig()
        self.odometry_cfg = odometry or OdometryConfig()
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next scan starts a new odometry frame."""
        # (pose_xyt, points in the odometry frame, their contour chain starts)
        self._keyframes: list[tuple[FloatArray, FloatArray, NDArray[np.bool_]]] = []
        self._table: LikelihoodTable | None = None
        self._pose = np.zeros(3)
        self._last_delta = np.zeros(3)
        self._last_ok_delta = np.zeros(3)
        self._started = False
        self._fails = 0
        self._last_stamp_s = math.nan
        self._history: deque[tuple[float, FloatArray]] = deque(maxlen=_TWIST_BASELINE_SCANS)
        self.keyframes_added = 0
        """Keyframes taken since the last reset (the first scan's included)."""

    @property
    def pose_xyt(self) -> FloatArray:
        """The current pose estimate (3,) in the odometry frame."""
        return self._pose.copy()

    @property
    def n_keyframes(self) -> int:
        return len(self._keyframes)

    def _add_keyframe(self, pose: FloatArray, pts_sensor: FloatArray) -> None:
        cfg, od = self.match_cfg, self.odometry_cfg
        # Contours are chained in the keyframe's own sensor frame (the rule needs ranges and bearings).
        starts = chain_starts(pts_sensor, cfg.contour_gap_m, cfg.contour_gap_ratio)
        pts = se2_transform_points(pose, pts_sensor)
        self.keyframes_added += 1
        frames = [] if od.keyframe_policy == "previous" else list(self._keyframes)
        frames.append((pose.copy(), pts, starts))
        self._keyframes = frames[-od.keyframes_kept :]
        self._table = build_likelihood_table(
            [f[1] for f in self._keyframes], cfg, starts=[f[2] for f in self._keyframes]
        )

    def _twist(self, now_s: float, pose: FloatArray | None) -> FloatArray | None:
        """Planar velocity (vx, vy, omega) in the sensor frame, from the poses of the last scans
        (and ``pose`` at ``now_s`` if given): a baseline of several scans, so that an error in
        one match does not feed back through the de-skewing into the next."""
        hist = list(self._history)
        if pose is not None:
            hist.append((now_s, pose))
        if len(hist) < 2:
            return None
        (t0, p0), (t1, p1) = hist[0], hist[-1]
        if not t1 - t0 > 0.0:
            return None
        d = se2_relative(p1, p0)  # the old pose in the newest frame: motion backwards
        return np.asarray(-d / (t1 - t0))

    def process(
        self,
        scan: LaserScan,
        prediction_delta_xyt: ArrayLike | None = None,
        roll_pitch_rad: tuple[float, float] | None = None,
        keyframe_pose: Callable[[FloatArray, FloatArray], ArrayLike] | None = None,
    ) -> ScanMatchEstimate:
        """Match one scan.

        ``prediction_delta_xyt`` (3,) is the predicted motion since the previous scan, in
        the previous scan's frame (dx m, dy m, dtheta rad).  ``roll_pitch_rad`` is the
        sensor's attitude during the scan (e.g. the vehicle's onboard estimate): the
        points are then levelled before matching, so the pose is that of the levelled
        sensor frame.  With ``deskew`` each scan is de-skewed with the predicted
        motion when one is given, else with the velocity of the last few estimates.

        ``keyframe_pose(pose_xyt, covariance)``, if given, is asked where to place a new
        keyframe taken from this scan (odometry frame), given the match's pose (3,) and
        covariance (3, 3), e.g. fused with a filter's prediction: a keyframe keeps its
        placement error for as long as it is in the map, so a better pose than one match's
        is worth having there.  The matcher's own pose then moves with it; the estimate
        returned is still the match.
        """
        cfg, od = self.match_cfg, self.odometry_cfg
        given = None if prediction_delta_xyt is None else _as_delta(prediction_delta_xyt)
        roll, pitch = (0.0, 0.0) if roll_pitch_rad is None else (float(roll_pitch_rad[0]), float(roll_pitch_rad[1]))
        dt = scan.stamp_s - self._last_stamp_s
        twist = None
        if od.deskew and self._started and math.isfinite(dt) and dt > 0.0:
            twist = given / dt if given is not None else self._twist(scan.stamp_s, None)

        def points(tw: FloatArray | None) -> FloatArray:
            return scan_points(scan, cfg.range_max_m, roll_rad=roll, pitch_rad=pitch, twist_xyt_per_s=tw)

        pts = points(twist)
        if not self._started:
            n = int(thin_points(pts, cfg.point_min_spacing_m).shape[0]) if pts.shape[0] else 0
            if n < cfg.min_points or pts.shape[0] < cfg.min_points:
                return ScanMatchEstimate(
                    scan.stamp_s,
                    np.zeros(3),
                    np.zeros(3),
                    np.zeros((3, 3)),
                    0.0,
                    False,
                    MatchFailure.TOO_FEW_POINTS,
                    f"{n} < min_points {cfg.min_points}",
                )
            self._started = True
            self._pose = np.zeros(3)
            self._last_delta = np.zeros(3)
            self._last_stamp_s = scan.stamp_s
            self._history.append((scan.stamp_s, self._pose.copy()))
            self._add_keyframe(self._pose, pts)
            return ScanMatchEstimate(scan.stamp_s, np.zeros(3), np.zeros(3), np.zeros((3, 3)), 1.0, True)
        if given is not None:
            pred = given
        else:
            pred = self._last_delta.copy() if od.prediction == "constant_velocity" else np.zeros(3)
        predicted = se2_compose(self._pose, pred)
        assert self._table is not None
        if pts.shape[0] == 0:
            window = SearchWindow.from_config(predicted, cfg)
            detail = f"0 < min_points {cfg.min_points}"
            res = _failed(predicted, cfg, 0, MatchFailure.TOO_FEW_POINTS, detail, window)
        else:
            near = od.keyframe_inlier_range_m
            res = match_table(self._table, pts, predicted, cfg, inlier_range_m=near)
            if res.failure is MatchFailure.LOW_SCORE and od.retry_window_scale > 1.0:
                res = match_table(self._table, pts, predicted, cfg, od.retry_window_scale, near)
            if not res.ok and od.retry_last_motion and given is None and np.any(self._last_ok_delta):
                # A second centre: the last matched motion repeated (a vehicle keeps its speed along a
                # corridor, so a step longer than the window around no motion lies near this one).
                again = se2_compose(self._pose, self._last_ok_delta)
                res2 = match_table(self._table, pts, again, cfg, od.retry_window_scale, near)
                if res2.ok:
                    res = res2
        previous = self._pose
        if res.ok:
            pose = res.pose_xyt.copy()
            self._fails = 0
        else:
            pose = predicted
            self._fails += 1
        delta = se2_relative(previous, pose)
        if res.ok:
            self._last_ok_delta = delta
        self._pose = pose
        self._last_delta = delta
        self._last_stamp_s = scan.stamp_s
        if res.ok:
            last_kf = self._keyframes[-1][0]
            moved = se2_relative(last_kf, pose)
            if (
                od.keyframe_policy == "previous"
                or math.hypot(moved[0], moved[1]) > od.keyframe_distance_m
                or abs(float(wrap_angle(moved[2]))) > od.keyframe_angle_rad
                or res.inlier_fraction < od.keyframe_min_inlier_fraction
                or (od.keyframe_max_std_xy_m < math.inf and max_std_xy(res.covariance) > od.keyframe_max_std_xy_m)
            ):
                if twist is not None and given is None:
                    # The reference outlives this scan: de-skew it with the velocity including this match.
                    pts = points(self._twist(scan.stamp_s, pose))
                kf_pose = pose
                if keyframe_pose is not None:
                    kf_pose = _as_pose(keyframe_pose(pose.copy(), res.covariance.copy()))
                    self._pose = kf_pose
                self._add_keyframe(kf_pose, pts)
        elif self._fails >= od.reset_after_failures and pts.shape[0] >= cfg.min_points:
            # Lost: restart the local map from this scan at the predicted pose.
            self._keyframes = []
            self._add_keyframe(pose, pts)
            self._fails = 0
        self._history.append((scan.stamp_s, pose.copy()))
        return ScanMatchEstimate(
            stamp_s=scan.stamp_s,
            pose_xyt=pose.copy(),
            delta_xyt=delta,
            covariance=res.covariance,
            score=res.score_per_point,
            ok=res.ok,
            failure=res.failure,
            failure_detail=res.failure_detail,
        )
