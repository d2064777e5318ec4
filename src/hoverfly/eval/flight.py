"""Metrics of a flight on onboard sensors: the estimate the controller used against the simulator's truth."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.stats import chi2

from hoverfly import signals
from hoverfly.eval.estimation import interpolate_truth, score_estimates
from hoverfly.runtime.onboard import OnboardStack
from hoverfly.sim.simulate import FlightResult
from hoverfly.transform import wrap_angle

# The first control tick has seen no matched scan: estimates are scored from this time on.
SCORED_FROM_S = 0.1


def flight_metrics(res: FlightResult, stack: OnboardStack, waypoints: int, reached_waypoints: int) -> dict[str, Any]:
    """The metrics of a flown mission : errors of the estimate the controller used,
    at each control tick, against the truth at its stamp; NEES of (p, v) against its 95% chi-square bounds."""
    log = stack.log
    n = len(log.t_s)
    ended = "collision" if res.collision else (signals.ended() if res.interrupted else "complete")
    m: dict[str, Any] = {
        "ended": ended,
        "duration_s": res.duration_s,
        "distance_m": res.distance_m,
        "collisions": 1 if res.collision else 0,
        "collision_what": res.collision.what if res.collision else "",
        "waypoints": waypoints,
        "reached_waypoints": reached_waypoints,
        "scans": res.scans,
        "scan_matches_ok": stack.counters.matches_ok,
        "scan_matches_failed": stack.counters.matches_failed,
        "poses_gated": stack.counters.poses_gated,
        "heights_used": stack.counters.heights_used,
        "keyframes": stack.matcher.keyframes_added,
        "commands": stack.counters.commands,
        "late_inputs": stack.estimator.late_inputs,
        "replayed_inputs": stack.estimator.replayed_inputs,
        "wall_s": res.wall_s,
        "realtime_factor": res.duration_s / res.wall_s if res.wall_s > 0 else math.nan,
    }
    t = np.array(log.t_s)
    # Score from when the filter has had its first matched scan (the first tick has none).
    skip = int(np.searchsorted(t, SCORED_FROM_S)) if n else 0
    if n - skip > 1:
        est_p = np.array(log.position_m).reshape(-1, 3)[skip:]
        est_v = np.array(log.velocity_mps).reshape(-1, 3)[skip:]
        cov = np.array(log.cov_posvel).reshape(-1, 6, 6)[skip:]
        ts = t[skip:]
        # Each estimate is scored against the truth at its own stamp (the last IMU sample it has seen).
        true_p = interpolate_truth(res.stamps_s, res.positions_m, ts)
        true_v = interpolate_truth(res.stamps_s, res.velocities_mps, ts)
        s = score_estimates(ts, est_p, est_v, cov, true_p, true_v)
        e = np.hstack([est_p - true_p, est_v - true_v])
        nees = np.einsum("ki,kij,kj->k", e, np.linalg.inv(cov), e)
        lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
        m.update(
            {
                "pos_error_mean_m": s.pos_error_mean_m,
                "pos_error_max_m": s.pos_error_max_m,
                "pos_error_rms_m": s.pos_error_rms_m,
                "vel_error_mean_mps": s.vel_error_mean_mps,
                "vel_error_std_mps": s.vel_error_std_mps,
                "vel_error_max_mps": s.vel_error_max_mps,
                "nees_fraction_in_bounds": s.nees_fraction_in_bounds,
                "nees_fraction_below": float(np.mean(nees <= lo)),
                "nees_fraction_above": float(np.mean(nees >= hi)),
                "nees_mean": s.nees_mean,
                "nees_median": float(np.median(nees)),
                "horizontal_pos_error_mean_m": float(np.mean(np.linalg.norm(e[:, :2], axis=1))),
                "yaw_error_mean_rad": float(
                    np.mean(
                        np.abs(
                            wrap_angle(
                                np.array(log.yaw_rad)[skip:] - np.interp(ts, res.stamps_s, np.unwrap(res.rpy_rad[:, 2]))
                            )
                        )
                    )
                ),
            }
        )
    return m
