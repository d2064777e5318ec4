"""Fitting the laser odometry's search to a log nobody configured it for.

A log's motion between scans decides the search window: GMapping's corrected logs keep about a
scan a metre, a 40 Hz flight log moves millimetres.  :func:`profile_scans` probes it by matching
a sample of consecutive scan pairs in the wide window (±1.6 m, ±80°) and measures how far they
moved; :func:`adapt_odometry` keeps the configured matcher when its window covers that motion
with margin, and otherwise switches to the wide matcher (coarser table, each scan against the
one before, no motion prediction).  Nothing here reads a pose from the log.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hoverfly.messages import LaserScan
from hoverfly.scan_matching.config import MatchConfig, OdometryConfig
from hoverfly.scan_matching.matcher import match, wide_window_config, wide_window_odometry
from hoverfly.scan_matching.points import scan_points

# The window must cover this multiple of the 95th-percentile motion between scans.
WINDOW_MARGIN = 2.0


@dataclass(frozen=True)
class LogProfile:
    """What a sample of consecutive scan pairs says about a log (NaN where nothing matched)."""

    scans: int
    beams: int
    fov_deg: float
    probed_pairs: int
    matched_pairs: int
    step_median_m: float
    step_p95_m: float
    turn_median_deg: float
    turn_p95_deg: float

    def line(self) -> str:
        if self.matched_pairs == 0:
            return f"{self.scans} scans of {self.beams} beams ({self.fov_deg:.0f} deg): no probed pair matched"
        return (
            f"{self.scans} scans of {self.beams} beams ({self.fov_deg:.0f} deg); motion between scans "
            f"(from {self.matched_pairs} of {self.probed_pairs} probed pairs): median {self.step_median_m:.3f} m, "
            f"{self.turn_median_deg:.1f} deg; 95th percentile {self.step_p95_m:.3f} m, {self.turn_p95_deg:.1f} deg"
        )


def profile_scans(scans: Sequence[LaserScan], pairs: int = 24) -> LogProfile:
    """Match ``pairs`` consecutive scan pairs, spread evenly over the log, in the wide window."""
    n = len(scans)
    if n == 0:
        raise ValueError("profile_scans: the log holds no scan")
    first = scans[0]
    fov = math.degrees(first.angle_increment_rad * (first.n_beams - 1))
    k = min(pairs, n - 1)
    starts = np.unique(np.linspace(0, n - 2, k).round().astype(int)) if k > 0 else np.zeros(0, dtype=int)
    cfg = wide_window_config()
    steps: list[float] = []
    turns: list[float] = []
    for i in starts:
        ref = scan_points(scans[i], cfg.range_max_m)
        cur = scan_points(scans[i + 1], cfg.range_max_m)
        if ref.shape[0] < cfg.min_points or cur.shape[0] < cfg.min_points:
            continue
        r = match(ref, cur, np.zeros(3), cfg)
        if r.ok:
            steps.append(float(np.hypot(r.pose_xyt[0], r.pose_xyt[1])))
            turns.append(abs(math.degrees(float(r.pose_xyt[2]))))
    nan = math.nan
    s, t = np.array(steps), np.array(turns)
    return LogProfile(
        scans=n,
        beams=first.n_beams,
        fov_deg=fov,
        probed_pairs=int(starts.size),
        matched_pairs=int(s.size),
        step_median_m=float(np.median(s)) if s.size else nan,
        step_p95_m=float(np.percentile(s, 95)) if s.size else nan,
        turn_median_deg=float(np.median(t)) if t.size else nan,
        turn_p95_deg=float(np.percentile(t, 95)) if t.size else nan,
    )


def adapt_odometry(
    match_cfg: MatchConfig, odometry: OdometryConfig, profile: LogProfile
) -> tuple[MatchConfig, OdometryConfig, str]:
    """The matcher for this log, and one line saying what was chosen and why."""
    if profile.matched_pairs == 0:
        return (
            match_cfg,
            odometry,
            "kept the configured matcher: no probed pair matched, so the log's motion is unknown",
        )
    need_xy = WINDOW_MARGIN * profile.step_p95_m
    need_theta = math.radians(WINDOW_MARGIN * profile.turn_p95_deg)
    window = f"±{match_cfg.window_xy_m:.2f} m, ±{math.degrees(match_cfg.window_theta_rad):.0f} deg"
    if need_xy <= match_cfg.window_xy_m and need_theta <= match_cfg.window_theta_rad:
        return match_cfg, odometry, f"kept the configured window ({window}): it covers twice the 95th-percentile motion"
    wide = wide_window_config(match_cfg)
    why = (
        f"the wide matcher (±{wide.window_xy_m:.1f} m, ±{math.degrees(wide.window_theta_rad):.0f} deg, "
        f"each scan against the last three): twice the 95th-percentile motion ({need_xy:.2f} m, "
        f"{math.degrees(need_theta):.0f} deg) exceeds the configured window ({window})"
    )
    return wide, wide_window_odometry(odometry), why
