"""The scan matcher's two configs: the match itself (:class:`MatchConfig`) and the laser-odometry policy
around it (:class:`OdometryConfig`)."""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Literal

from hoverfly.validation import ConfigError, check_bool, check_choice, check_int, check_number

Strategy = Literal["multires", "exhaustive"]
KeyframePolicy = Literal["local_map", "previous"]
Prediction = Literal["constant_velocity", "zero"]


@dataclass(frozen=True)
class MatchConfig:
    """One correlative scan match (paper §5.1, after Olson, "Real-time correlative scan matching", ICRA 2009).

    Likelihood: the reference is reduced to piece-wise linear contours (consecutive points
    closer than ``contour_gap_m``, or than ``contour_gap_ratio`` times the arc between
    their beams, are joined, then simplified to ``contour_tolerance_m``),
    rasterized at ``table_resolution_m``; a point at distance d from the nearest contour
    has log-likelihood max(-d / sigma_m, ln score_floor) nats, so a point far from every
    contour (occlusion, 3D effects) costs at most -ln score_floor.

    Search: a grid of (x, y, theta) candidates ``step_xy_m`` and ``step_theta_rad`` apart,
    within +-``window_xy_m`` and +-``window_theta_rad`` of the centre; ``step_xy_m`` must
    be a whole multiple of ``table_resolution_m`` (translations are then integer cell
    shifts).  ``strategy`` is "multires" (exact branch and bound over ``multires_levels``
    max-pooled tables) or "exhaustive"; both return the same best candidate.

    Query points: beams beyond ``range_max_m`` are dropped and the remaining points are
    thinned along the scan to at least ``point_min_spacing_m`` apart (0 keeps all); with
    ``thinning_smoothing_points`` > 0 the thinning decides on the points smoothed by a moving
    average of that many neighbours each side (plain thinning of noisy points biases yaw,
    see ``matcher.thin_points_debiased``).

    Refinement: the best grid candidate is refined continuously by ``refine_iterations``
    Gauss-Newton steps with L1 reweighting.

    Covariance: the candidates within +-``cov_half_steps`` steps of the best (the support
    is widened where the likelihood has not decayed at its edge) weighted by
    exp(n_eff / n * (L - L_best)), L the log-likelihood in nats, n_eff =
    min(n, ``cov_effective_points``): the scan's points are not independent, so it counts
    as at most that many independent measurements.  Plus a floor of step^2 / 12 per axis.
    The support grows to the search window's edge, or in x and y to ``cov_max_extent_m`` from the
    best where that is further (0: the window): a narrow window around a prediction would otherwise
    cap the covariance along a corridor at the window's width, however flat the likelihood is there.

    Failure: fewer than ``min_points`` query points, a best score per point (fraction of
    the on-contour score, in [0, 1]) under ``min_score_per_point``, or a covariance whose
    largest xy standard deviation exceeds ``max_std_xy_m`` (or theta std ``max_std_theta_rad``).
    """

    range_max_m: float = 30.0
    point_min_spacing_m: float = 0.075
    sigma_m: float = 0.03
    score_floor: float = 0.05
    table_resolution_m: float = 0.0075
    contour_gap_m: float = 0.25
    contour_gap_ratio: float = 10.0
    contour_tolerance_m: float = 0.01
    step_xy_m: float = 0.0075
    step_theta_rad: float = math.radians(0.15)
    window_xy_m: float = 0.3
    window_theta_rad: float = math.radians(10.0)
    strategy: Strategy = "multires"
    multires_levels: int = 6
    cov_half_steps: int = 4
    cov_effective_points: float = 50.0
    cov_max_extent_m: float = 0.0
    min_points: int = 30
    min_score_per_point: float = 0.3
    max_std_xy_m: float = 0.1
    max_std_theta_rad: float = math.radians(3.0)
    thinning_smoothing_points: int = 0
    refine_iterations: int = 10

    @property
    def cov_extent_steps_xy(self) -> int:
        """``cov_max_extent_m`` in whole steps of ``step_xy_m``."""
        return math.floor(self.cov_max_extent_m / self.step_xy_m + 1e-9)

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_number(n, "range_max_m", self.range_max_m, 0.0, 1000.0, lo_open=True)
        check_number(n, "point_min_spacing_m", self.point_min_spacing_m, 0.0, 1.0)
        check_number(n, "sigma_m", self.sigma_m, 1e-4, 1.0)
        check_number(n, "score_floor", self.score_floor, 1e-6, 0.9)
        check_number(n, "table_resolution_m", self.table_resolution_m, 1e-3, 0.5)
        check_number(n, "contour_gap_m", self.contour_gap_m, 0.0, 10.0)
        check_number(n, "contour_gap_ratio", self.contour_gap_ratio, 0.0, 1000.0)
        check_number(n, "contour_tolerance_m", self.contour_tolerance_m, 0.0, 1.0)
        check_number(n, "step_xy_m", self.step_xy_m, self.table_resolution_m, 1.0)
        ratio = self.step_xy_m / self.table_resolution_m
        if abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ConfigError(
                f"{n}.step_xy_m = {self.step_xy_m}: must be a whole multiple of table_resolution_m "
                f"({self.table_resolution_m})"
            )
        check_number(n, "step_theta_rad", self.step_theta_rad, 1e-5, 0.2)
        check_number(n, "window_xy_m", self.window_xy_m, 0.0, 20.0)
        check_number(n, "window_theta_rad", self.window_theta_rad, 0.0, math.pi)
        if self.window_xy_m / self.step_xy_m > 2000:
            raise ConfigError(f"{n}.window_xy_m = {self.window_xy_m}: at most 2000 steps of step_xy_m each side")
        if self.window_theta_rad / self.step_theta_rad > 2000:
            raise ConfigError(
                f"{n}.window_theta_rad = {self.window_theta_rad}: at most 2000 steps of step_theta_rad each side"
            )
        check_choice(n, "strategy", self.strategy, typing.get_args(Strategy))
        check_int(n, "multires_levels", self.multires_levels, 1, 12)
        check_int(n, "cov_half_steps", self.cov_half_steps, 1, 50)
        check_number(n, "cov_effective_points", self.cov_effective_points, 1.0)
        check_number(n, "cov_max_extent_m", self.cov_max_extent_m, 0.0, 20.0)
        if self.cov_max_extent_m / self.step_xy_m > 4000:
            raise ConfigError(f"{n}.cov_max_extent_m = {self.cov_max_extent_m}: at most 4000 steps of step_xy_m")
        check_int(n, "min_points", self.min_points, 1, 100000)
        check_number(n, "min_score_per_point", self.min_score_per_point, 0.0, 1.0)
        check_number(n, "max_std_xy_m", self.max_std_xy_m, 0.0, lo_open=True)
        check_number(n, "max_std_theta_rad", self.max_std_theta_rad, 0.0, lo_open=True)
        check_int(n, "thinning_smoothing_points", self.thinning_smoothing_points, 0, 100)
        check_int(n, "refine_iterations", self.refine_iterations, 1, 100)


@dataclass(frozen=True)
class OdometryConfig:
    """Laser odometry around the match (:class:`~hoverfly.scan_matching.matcher.ScanMatcher`).

    ``keyframe_policy`` "local_map" matches against the last ``keyframes_kept`` keyframes, a
    new one taken after moving ``keyframe_distance_m`` or turning ``keyframe_angle_rad`` from
    the last; "previous" matches against the previous scan.  Without a prediction the search
    centre is the last motion repeated (``prediction`` "constant_velocity") or no motion
    ("zero").  After a low-score failure the match is retried once with the window scaled by
    ``retry_window_scale`` (1 disables); with ``retry_last_motion`` a match that still fails, with no
    prediction given, is tried once more around the last matched motion repeated.  With ``deskew`` the
    motion during each sweep is removed from the points before matching.  After ``reset_after_failures`` failures in a
    row the local map restarts from the current scan at the predicted pose.

    ``keyframe_min_inlier_fraction`` > 0 also takes a new keyframe when fewer than that
    fraction of a matched scan's points lie near the map (the scan sees what the map does
    not), so a keyframe is kept as long as it still explains the scans.  The fraction counts
    only the points closer than ``keyframe_inlier_range_m`` to the sensor (default: all):
    far beams are too sparse for a keyframe's contours there to be whole.  A match whose largest xy
    standard deviation exceeds ``keyframe_max_std_xy_m`` also takes one (default: never): the map no
    longer pins the scan down along some direction (a corridor whose end the keyframes, taken facing
    the other way, never saw), while the scan itself may see what would.
    """

    keyframe_policy: KeyframePolicy = "local_map"
    keyframe_distance_m: float = 0.25
    keyframe_angle_rad: float = math.radians(10.0)
    keyframes_kept: int = 5
    prediction: Prediction = "constant_velocity"
    deskew: bool = True
    retry_window_scale: float = 1.0
    retry_last_motion: bool = False
    reset_after_failures: int = 3
    keyframe_min_inlier_fraction: float = 0.0
    keyframe_inlier_range_m: float = math.inf
    keyframe_max_std_xy_m: float = math.inf

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_choice(n, "keyframe_policy", self.keyframe_policy, typing.get_args(KeyframePolicy))
        check_number(n, "keyframe_distance_m", self.keyframe_distance_m, 0.0, 100.0)
        check_number(n, "keyframe_angle_rad", self.keyframe_angle_rad, 0.0, 2 * math.pi)
        check_int(n, "keyframes_kept", self.keyframes_kept, 1, 100)
        check_choice(n, "prediction", self.prediction, typing.get_args(Prediction))
        check_bool(n, "deskew", self.deskew)
        check_number(n, "retry_window_scale", self.retry_window_scale, 1.0, 20.0)
        check_bool(n, "retry_last_motion", self.retry_last_motion)
        check_int(n, "reset_after_failures", self.reset_after_failures, 1, 1000000)
        check_number(n, "keyframe_min_inlier_fraction", self.keyframe_min_inlier_fraction, 0.0, 1.0)
        if not (isinstance(self.keyframe_inlier_range_m, (int, float)) and self.keyframe_inlier_range_m > 0.0):
            raise ConfigError(f"{n}.keyframe_inlier_range_m = {self.keyframe_inlier_range_m!r}: must be > 0 (inf: all)")
        if not (isinstance(self.keyframe_max_std_xy_m, (int, float)) and self.keyframe_max_std_xy_m > 0.0):
            raise ConfigError(f"{n}.keyframe_max_std_xy_m = {self.keyframe_max_std_xy_m!r}: must be > 0 (inf: never)")
