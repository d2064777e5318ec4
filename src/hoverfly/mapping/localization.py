"""Localization on a fixed map: each scan matched against the map's likelihood field, no mapping.

The map is a saved occupancy grid (:mod:`hoverfly.mapping.state`).  Its occupied cells' centres, each a
lone point, make one likelihood table over the whole map (:func:`~hoverfly.scan_matching.likelihood.
table_from_points`: the exp(-d / sigma) field of the distance d to the nearest occupied cell, the
"likelihood field" of Thrun, Burgard and Fox, *Probabilistic Robotics*, 2005, §6.4), built once.  Each scan
is then matched against it (Olson's correlative matcher, the same branch-and-bound search the SLAM uses)
around the pose predicted by the motion since the previous scan (laser or wheel odometry):

* **Tracking.**  The match in ``matcher``'s window is *good* when it succeeds with at least
  ``min_score_per_point`` and ``min_inlier_fraction`` (a match whose covariance is only too wide, as along a
  corridor, counts too).  The pose is then the Gaussian product of the match and the prediction, whose
  standard deviations are ``motion_std_xy_m`` + ``motion_std_per_m`` |d| and ``motion_std_theta_rad`` +
  ``motion_std_per_rad`` |d_theta| for a motion d: along a corridor the position along it comes from the
  motion, as in the SLAM's proposal.  The window grows to ``window_sigmas`` standard deviations of the
  prediction (up to ``window_xy_max_m`` / ``window_theta_max_rad``), and where the constant velocity of the
  localized poses predicts elsewhere (an odometry that slid along a corridor) the scan is matched around
  that too and the better match taken.  Otherwise the pose is the prediction and the scan is *weak*.  When
  no motion was measured, the prediction is the median of the last ``motion_prior_scans`` steps of the
  localized trajectory (constant velocity).
* **Lost** (the measured criterion): ``lost_scans`` weak scans in a row.  A start pose that was given, not
  found, counts as lost until a scan is accepted.
* **Re-localization.**  While lost (and on the scan that would make it lost, or when no motion was
  measured), the scan is searched for in growing windows around the prediction (which is dead-reckoned
  from the last good pose): twice the tracking window, doubled until ``recovery_radius_m`` (square, |dx|,
  |dy| <= the radius) and ``recovery_theta_rad``; the first window whose match scores at least
  ``recovery_score_per_point`` (a higher bar than tracking: a wider window finds more false matches) is
  taken.  So a wrong start pose within the radius and angle is recovered on the first scan that matches.
* **Converged**: ``converge_scans`` good scans in a row (once; later losses are counted separately).  Five:
  on Intel and ACES a false re-localization (scans of the other building, or a start 90° off) was followed
  by at most 3 good scans before it was lost again.

Deviation from AMCL (a particle filter on the same field): a single hypothesis with a search instead of a
particle cloud.  The search is exhaustive inside its window (branch and bound), so within the stated radius
it finds what a cloud spread over the radius would, at the cost of one wide match per lost scan.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.mapping.grid import OccupancyGrid
from hoverfly.mapping.rbpf import default_proposal_matcher
from hoverfly.messages import LaserScan, MatchFailure
from hoverfly.scan_matching.batch import Query, match_query
from hoverfly.scan_matching.config import MatchConfig
from hoverfly.scan_matching.likelihood import LikelihoodTable, table_from_points
from hoverfly.scan_matching.matcher import MatchResult
from hoverfly.scan_matching.points import scan_points
from hoverfly.transform import se2_compose, se2_relative, wrap_angle
from hoverfly.validation import ConfigError, check_int, check_number

FloatArray = NDArray[np.float64]

__all__ = ["LocalizationConfig", "LocalizationStep", "MapLocalizer", "default_localization_matcher"]


def default_localization_matcher() -> MatchConfig:
    """The tracking match: the proposal's matcher (:func:`~hoverfly.mapping.rbpf.default_proposal_matcher`, 5 cm
    table and steps, sigma 5 cm, beams to 30 m) in a +-0.3 m, +-8° window around the predicted pose."""
    return dataclasses.replace(default_proposal_matcher(), window_xy_m=0.3, window_theta_rad=math.radians(8.0))


@dataclass(frozen=True)
class LocalizationConfig:
    """Localization on a saved map (see the module docstring for each field's part)."""

    matcher: MatchConfig = field(default_factory=default_localization_matcher)
    min_score_per_point: float = 0.45
    min_inlier_fraction: float = 0.6
    lost_scans: int = 3
    recovery_radius_m: float = 2.0
    recovery_theta_rad: float = math.radians(45.0)
    recovery_score_per_point: float = 0.55
    converge_scans: int = 5
    motion_std_xy_m: float = 0.05
    motion_std_per_m: float = 0.1
    motion_std_theta_rad: float = math.radians(1.0)
    motion_std_per_rad: float = 0.1
    motion_prior_scans: int = 5
    window_sigmas: float = 3.0
    window_xy_max_m: float = 1.0
    window_theta_max_rad: float = math.radians(20.0)

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_number(n, "min_score_per_point", self.min_score_per_point, 0.0, 1.0)
        check_number(n, "min_inlier_fraction", self.min_inlier_fraction, 0.0, 1.0)
        check_number(n, "recovery_score_per_point", self.recovery_score_per_point, 0.0, 1.0)
        check_int(n, "lost_scans", self.lost_scans, 1, 100_000)
        check_int(n, "converge_scans", self.converge_scans, 1, 100_000)
        check_int(n, "motion_prior_scans", self.motion_prior_scans, 1, 1000)
        check_number(n, "window_sigmas", self.window_sigmas, 0.0, 100.0, lo_open=True)
        check_number(n, "window_xy_max_m", self.window_xy_max_m, self.matcher.window_xy_m, 50.0)
        check_number(n, "window_theta_max_rad", self.window_theta_max_rad, self.matcher.window_theta_rad, math.pi)
        for name in ("motion_std_xy_m", "motion_std_theta_rad"):
            check_number(n, name, getattr(self, name), 0.0, 100.0, lo_open=True)
        for name in ("motion_std_per_m", "motion_std_per_rad"):
            check_number(n, name, getattr(self, name), 0.0, 100.0)
        check_number(n, "recovery_radius_m", self.recovery_radius_m, 0.0, 50.0, lo_open=True)
        check_number(n, "recovery_theta_rad", self.recovery_theta_rad, 0.0, math.pi, lo_open=True)
        if self.recovery_radius_m < self.matcher.window_xy_m:
            raise ConfigError(
                f"{n}.recovery_radius_m = {self.recovery_radius_m}: must be >= the tracking window "
                f"matcher.window_xy_m = {self.matcher.window_xy_m}"
            )
        if self.recovery_theta_rad < self.matcher.window_theta_rad:
            raise ConfigError(
                f"{n}.recovery_theta_rad = {self.recovery_theta_rad}: must be >= the tracking window "
                f"matcher.window_theta_rad = {self.matcher.window_theta_rad}"
            )


@dataclass(frozen=True)
class LocalizationStep:
    """One scan localized: its pose (3,) in the map frame; ``status`` "ok" (a good match), "weak" (no good match,
    the pose is the prediction) or "lost"; the match's score per point and inlier fraction (0 when none ran);
    whether a re-localization search ran and its widest window (m); whether the localizer has converged."""

    stamp_s: float
    pose_xyt: FloatArray
    status: str
    score_per_point: float
    inlier_fraction: float
    searched: bool
    search_window_xy_m: float
    converged: bool


def _is_pd(cov: FloatArray) -> bool:
    """Whether ``cov`` (3, 3) is finite and positive definite."""
    if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
        return False
    try:
        np.linalg.cholesky(0.5 * (cov + cov.T))
    except np.linalg.LinAlgError:
        return False
    return True


def _fuse(a: FloatArray, cov_a: FloatArray, b: FloatArray, cov_b: FloatArray) -> FloatArray:
    """The mean of the product of N(a, cov_a) and N(b, cov_b) over (x, y, theta) (the heading difference wrapped)."""
    diff = np.asarray(b, dtype=np.float64) - a
    diff[2] = float(wrap_angle(diff[2]))
    mean = a + cov_a @ np.linalg.solve(cov_a + cov_b, diff)
    mean[2] = float(wrap_angle(mean[2]))
    return np.asarray(mean)


class MapLocalizer:
    """Localization on a fixed map (module docstring): feed scans in time order to :meth:`step`."""

    def __init__(
        self, map_points_xy_m: ArrayLike, cfg: LocalizationConfig | None = None, start_pose_xyt: ArrayLike = (0, 0, 0)
    ) -> None:
        self.cfg = cfg or LocalizationConfig()
        pts = np.asarray(map_points_xy_m, dtype=np.float64)
        m = self.cfg.matcher
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < m.min_points:
            raise ValueError(
                f"MapLocalizer: the map has {pts.shape[0] if pts.ndim == 2 else 0} occupied points, "
                f"fewer than the matcher's min_points {m.min_points}"
            )
        p0 = np.asarray(start_pose_xyt, dtype=np.float64)
        if p0.shape != (3,) or not np.all(np.isfinite(p0)):
            raise ValueError(f"MapLocalizer: start_pose_xyt must be 3 finite numbers, got {start_pose_xyt!r}")
        # Each occupied cell is a chain of its own: the table is the field of the distance to the nearest one.
        self.table: LikelihoodTable = table_from_points(pts, np.ones(pts.shape[0], dtype=np.bool_), m)
        self._pose = p0.copy()
        self._searching = True  # the start pose is a guess until a scan is accepted
        self._bad = 0
        self._good_run = 0
        self.converged = False
        self.searches = 0
        self._wcfg: dict[tuple[float, float], MatchConfig] = {}
        self._steps: list[FloatArray] = []  # the last steps of the localized trajectory: the constant-velocity prior
        windows: list[MatchConfig] = []
        w_xy, w_t = m.window_xy_m, m.window_theta_rad
        while w_xy < self.cfg.recovery_radius_m or w_t < self.cfg.recovery_theta_rad:
            w_xy, w_t = min(2.0 * w_xy, self.cfg.recovery_radius_m), min(2.0 * w_t, self.cfg.recovery_theta_rad)
            windows.append(dataclasses.replace(m, window_xy_m=w_xy, window_theta_rad=w_t))
        self._windows = windows or [m]

    @classmethod
    def from_grid(
        cls, grid: OccupancyGrid, cfg: LocalizationConfig | None = None, start_pose_xyt: ArrayLike = (0, 0, 0)
    ) -> MapLocalizer:
        """A localizer on the occupied cells of ``grid``."""
        return cls(grid.occupied_points_xy(), cfg, start_pose_xyt)

    def _window(self, w_xy: float, w_t: float) -> MatchConfig:
        """The tracking matcher with the window (w_xy m, w_t rad), cached."""
        key = (round(w_xy, 3), round(w_t, 4))
        w = self._wcfg.get(key)
        if w is None:
            if len(self._wcfg) > 1024:
                self._wcfg.clear()
            w = dataclasses.replace(self.cfg.matcher, window_xy_m=key[0], window_theta_rad=key[1])
            self._wcfg[key] = w
        return w

    @property
    def pose_xyt(self) -> FloatArray:
        return self._pose.copy()

    @property
    def lost(self) -> bool:
        return self._searching

    def _good(self, r: MatchResult, min_score: float, degenerate_ok: bool = False) -> bool:
        usable = r.ok or (degenerate_ok and r.failure is MatchFailure.DEGENERATE and _is_pd(r.covariance))
        return bool(usable and r.score_per_point >= min_score and r.inlier_fraction >= self.cfg.min_inlier_fraction)

    def _motion_cov(self, d: FloatArray) -> FloatArray:
        """The prediction's covariance (3, 3) for a motion ``d`` (3,) (isotropic in x, y: the same in any frame)."""
        c = self.cfg
        s_xy = c.motion_std_xy_m + c.motion_std_per_m * math.hypot(d[0], d[1])
        s_t = c.motion_std_theta_rad + c.motion_std_per_rad * abs(float(wrap_angle(d[2])))
        return np.diag([s_xy**2, s_xy**2, s_t**2])

    def step(
        self,
        scan: LaserScan,
        motion_xyt: ArrayLike | None,
        motion_cov: ArrayLike | None = None,
        measured: bool = True,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> LocalizationStep:
        """Localize ``scan`` given the motion (3,) since the previous scan, in that scan's frame, and its covariance
        (3, 3) in that frame (None: the config's motion model).  ``motion_xyt`` None: the constant-velocity prior;
        ``measured`` False: the motion is a guess (a failed odometry); in both cases a scan that does not match
        at the prediction is searched for at once, without waiting to be lost."""
        c = self.cfg
        m = c.matcher
        if motion_xyt is None:
            d = np.median(np.array(self._steps), axis=0) if self._steps else np.zeros(3)
        else:
            d = np.asarray(motion_xyt, dtype=np.float64)
            if d.shape != (3,) or not np.all(np.isfinite(d)):
                raise ValueError(f"MapLocalizer.step: motion_xyt must be 3 finite numbers or None, got {motion_xyt!r}")
        measured = measured and motion_xyt is not None
        prev = self._pose
        pred = se2_compose(prev, d)
        if motion_cov is None:
            cov_pred = self._motion_cov(d)
        else:
            cov_d = np.asarray(motion_cov, dtype=np.float64)
            if cov_d.shape != (3, 3) or not np.all(np.isfinite(cov_d)):
                raise ValueError(f"MapLocalizer.step: motion_cov must be a finite (3, 3) array, got {cov_d.shape}")
            c_, s_ = math.cos(prev[2]), math.sin(prev[2])
            rot = np.array([[c_, -s_, 0.0], [s_, c_, 0.0], [0.0, 0.0, 1.0]])
            floor = np.diag([c.motion_std_xy_m**2, c.motion_std_xy_m**2, c.motion_std_theta_rad**2])
            cov_pred = rot @ cov_d @ rot.T + floor
        query = Query.from_points(scan_points(scan, m.range_max_m, roll_rad=roll_rad, pitch_rad=pitch_rad), m)
        best: MatchResult | None = None
        good = False
        fused = pred
        if query.thinned.shape[0] >= m.min_points:
            if not self._searching:
                # The window covers window_sigmas of the prediction's spread, within the tracking window's bounds.
                s_xy = math.sqrt(max(cov_pred[0, 0], cov_pred[1, 1]))
                w_xy = min(max(c.window_sigmas * s_xy, m.window_xy_m), c.window_xy_max_m)
                w_t = min(max(c.window_sigmas * math.sqrt(cov_pred[2, 2]), m.window_theta_rad), c.window_theta_max_rad)
                wcfg = m if (w_xy, w_t) == (m.window_xy_m, m.window_theta_rad) else self._window(w_xy, w_t)
                centres = [pred]
                if self._steps:
                    # A sliding odometry (a corridor) is caught by the constant velocity of the localized poses.
                    cv = se2_compose(prev, np.median(np.array(self._steps), axis=0))
                    if math.hypot(cv[0] - pred[0], cv[1] - pred[1]) > 0.5 * w_xy:
                        centres.append(cv)
                for centre in centres:
                    r = match_query(self.table, query, centre, wcfg)
                    ok = self._good(r, c.min_score_per_point, degenerate_ok=True)
                    if best is None or (ok and (not good or r.score_per_point > best.score_per_point)):
                        best, good = r, ok
                        if ok:
                            fused = _fuse(r.pose_xyt, r.covariance, centre, cov_pred)
            searched = not good and (self._searching or not measured or self._bad + 1 >= c.lost_scans)
        else:
            searched = False
        window = 0.0
        if searched:
            self.searches += 1
            for wcfg in self._windows:
                r = match_query(self.table, query, pred, wcfg)
                window = wcfg.window_xy_m
                if best is None or r.score_per_point > best.score_per_point:
                    best = r
                if self._good(r, c.recovery_score_per_point):
                    best, good, fused = r, True, r.pose_xyt.copy()
                    break
        if good:
            assert best is not None
            self._pose = fused
            self._steps = [*self._steps, np.asarray(se2_relative(prev, fused))][-c.motion_prior_scans :]
            self._bad = 0
            self._good_run += 1
            self._searching = False
        else:
            self._pose = pred
            self._bad += 1
            self._good_run = 0
            if self._bad >= c.lost_scans:
                self._searching = True
        if self._good_run >= c.converge_scans:
            self.converged = True
        status = "ok" if good else ("lost" if self._searching else "weak")
        return LocalizationStep(
            stamp_s=scan.stamp_s,
            pose_xyt=self._pose.copy(),
            status=status,
            score_per_point=0.0 if best is None else float(best.score_per_point),
            inlier_fraction=0.0 if best is None else float(best.inlier_fraction),
            searched=searched,
            search_window_xy_m=window,
            converged=self.converged,
        )
