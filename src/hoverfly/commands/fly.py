"""``hoverfly fly``: a waypoint mission flown on onboard sensors only (scan matcher, EKF, LQR).

The simulator flies the vehicle; the onboard stack (runtime/onboard.py) sees only the
sensors.  The run folder holds the estimated and true trajectories (TUM), a figure in
the style of the paper's Figure 5, the flight log and metrics.json.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from hoverfly.commands.simulate import _progress, parse_waypoints
from hoverfly.config import HoverflyConfig, dump_config
from hoverfly.control.model import LinearModel, load_model
from hoverfly.control.reference import PathReference, PathReferenceConfig
from hoverfly.eval.estimation import interpolate_truth, score_estimates
from hoverfly.io.tum import Trajectory, write_tum
from hoverfly.rundir import write_metrics
from hoverfly.runtime.onboard import OnboardConfig, OnboardStack
from hoverfly.runtime.scheduler import LatencyConfig
from hoverfly.sim.route import default_route
from hoverfly.sim.simulate import FlightResult, simulate_flight
from hoverfly.transform import wrap_angle
from hoverfly.world.model import World

FloatArray = NDArray[np.float64]


def default_model() -> LinearModel:
    """The model fitted by ``hoverfly sysid --seed 0`` on the simulated vehicle, shipped with hoverfly."""
    ref = resources.files("hoverfly.control").joinpath("data/sim_hummingbird.yaml")
    with resources.as_file(ref) as p:
        return load_model(p)


def default_pattern(
    world: World,
    start_xy: tuple[float, float],
    height_m: float,
    duration_s: float,
    speed_mps: float,
    clearance_m: float,
) -> FloatArray:
    """A waypoint pattern that fits the world and lasts about ``duration_s`` at ``speed_mps``:
    the default route flown out and back as often as needed."""
    xy = default_route(world, start_xy, height_m, clearance_m=clearance_m, legs=3)
    pts = [xy]
    length = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
    if length <= 0:
        return np.column_stack([xy, np.full(len(xy), height_m)])
    total = length
    forward = False
    while total < duration_s * speed_mps:
        pts.append((xy if forward else xy[::-1])[1:])
        total += length
        forward = not forward
    all_xy = np.vstack(pts)
    return np.column_stack([all_xy, np.full(len(all_xy), height_m)])


@dataclass
class FlyResult:
    """A flown mission: the simulator's truth, the onboard stack (its logs), the waypoints and the reference."""

    flight: FlightResult
    stack: OnboardStack
    waypoints_m: FloatArray
    reference: PathReference


def fly_mission(
    world: World,
    cfg: HoverflyConfig,
    seed: int = 0,
    duration_s: float | None = None,
    waypoints_text: str | None = None,
    height_m: float = 1.0,
    speed_mps: float = 0.5,
    controller: str = "lqr",
    model: LinearModel | None = None,
    latency: str = "fixed",
    log_path: Path | None = None,
    progress: Callable[[float], None] | None = None,
    onboard: OnboardConfig | None = None,
) -> FlyResult:
    """Fly waypoints (``waypoints_text`` "x,y[,z];...", else :func:`default_pattern` for ``duration_s``,
    default 60 s) on onboard sensors only; ``onboard`` overrides the stack's wiring (its controller and
    latency then come from it, not from ``controller`` and ``latency``)."""
    sim = cfg.sim
    if world.start_xyz_yaw is None:
        raise ValueError(f"world {world.name!r} declares no start pose")
    if controller not in ("lqr", "proportional"):
        raise ValueError(f"controller {controller!r}: must be 'lqr' or 'proportional'")
    if latency not in ("fixed", "measured"):
        raise ValueError(f"latency {latency!r}: must be 'fixed' or 'measured'")
    sx, sy, _, syaw = world.start_xyz_yaw
    duration = duration_s or 60.0
    if waypoints_text:
        wp = np.vstack([[sx, sy, height_m], parse_waypoints(waypoints_text, height_m)])
    else:
        wp = default_pattern(world, (sx, sy), height_m, duration, speed_mps, sim.vehicle.radius_m + 0.45)
        sx, sy = float(wp[0, 0]), float(wp[0, 1])
    start = (sx, sy, height_m, syaw)
    reference = PathReference(wp, PathReferenceConfig(cruise_speed_mps=speed_mps), yaw0_rad=syaw)
    onboard_cfg = onboard or OnboardConfig(
        controller=controller,
        scan_match_latency=LatencyConfig(
            "measured" if latency == "measured" else "fixed", 0.005 if latency != "measured" else 0.0
        ),
    )
    stack = OnboardStack(cfg, model or default_model(), reference, start, 0.0, onboard_cfg)
    res = simulate_flight(
        world,
        sim,
        None,
        duration,
        seed,
        start,
        log_path=log_path,
        onboard=stack,
        progress=progress,
        stop_when=lambda: reference.done and waypoints_text is not None,
    )
    return FlyResult(res, stack, wp, reference)


def flight_metrics(r: FlyResult) -> dict[str, Any]:
    """The metrics of a flown mission (see :func:`run_fly`): errors of the estimate the controller used,
    at each control tick, against the truth at its stamp; NEES of (p, v) against its 95% chi-square bounds."""
    res, stack = r.flight, r.stack
    log = stack.log
    n = len(log.t_s)
    ended = "collision" if res.collision else ("interrupted" if res.interrupted else "complete")
    m: dict[str, Any] = {
        "ended": ended,
        "duration_s": res.duration_s,
        "distance_m": res.distance_m,
        "collisions": 1 if res.collision else 0,
        "collision_what": res.collision.what if res.collision else "",
        "waypoints": len(r.waypoints_m),
        "reached_waypoints": r.reference.reached,
        "scans": res.scans,
        "scan_matches_ok": stack.matches_ok,
        "scan_matches_failed": stack.matches_failed,
        "poses_gated": stack.poses_rejected,
        "heights_used": stack.heights_used,
        "keyframes": stack.matcher.keyframes_added,
        "commands": stack.commands,
        "late_inputs": stack.estimator.late_inputs,
        "replayed_inputs": stack.estimator.replayed_inputs,
        "wall_s": res.wall_s,
        "realtime_factor": res.duration_s / res.wall_s if res.wall_s > 0 else math.nan,
    }
    t = np.array(log.t_s)
    # Score from when the filter has had its first matched scan (the first tick has none).
    skip = int(np.searchsorted(t, 0.1)) if n else 0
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


def run_fly(
    world: World,
    out: Path,
    cfg: HoverflyConfig,
    seed: int = 0,
    duration_s: float | None = None,
    waypoints_text: str | None = None,
    height_m: float = 1.0,
    speed_mps: float = 0.5,
    controller: str = "lqr",
    model: LinearModel | None = None,
    latency: str = "fixed",
    quiet: bool = False,
    write_log: bool = True,
) -> dict[str, Any]:
    """Fly waypoints on onboard sensors; write the run folder and return its metrics.

    The folder: ``config.yaml`` (the configuration flown, the scan matcher's flight
    settings included), ``flight.log`` (unless ``write_log`` is False: writing every scan
    as text costs ~10% of the run's wall time, which ``realtime_factor`` includes),
    ``estimate.tum`` and ``truth.tum``, ``estimate_vs_truth.png`` (paper Figure 5),
    ``flight_top.png`` and ``metrics.json``.
    """
    metrics: dict[str, Any] = {"world": world.name, "seed": seed, "controller": controller, "ended": "crashed"}
    duration = duration_s or 60.0
    if not quiet:
        print(
            f"hoverfly: flying in {world.name!r} on onboard sensors ({controller}), "
            f"up to {duration:.0f} s, seed {seed} -> {out}",
            file=sys.stderr,
        )
    try:
        r = fly_mission(
            world,
            cfg,
            seed,
            duration_s,
            waypoints_text,
            height_m,
            speed_mps,
            controller,
            model,
            latency,
            log_path=out / "flight.log" if write_log else None,
            progress=None if quiet else _progress(duration),
        )
    except Exception:
        dump_config(cfg, out / "config.yaml")
        (out / "error.txt").write_text(traceback.format_exc())
        write_metrics(out, metrics)
        raise
    dump_config(
        dataclasses.replace(cfg, match=r.stack.matcher_cfg[0], odometry=r.stack.matcher_cfg[1]), out / "config.yaml"
    )
    if not quiet:
        print(file=sys.stderr)
    res, log = r.flight, r.stack.log
    n = len(log.t_s)
    t = np.array(log.t_s)
    est_p = np.array(log.position_m).reshape(-1, 3)
    est_v = np.array(log.velocity_mps).reshape(-1, 3)
    write_tum(out / "truth.tum", Trajectory(res.stamps_s, res.positions_m, res.rpy_rad))
    est_rpy = np.column_stack([np.zeros(n), np.zeros(n), np.array(log.yaw_rad)])
    write_tum(out / "estimate.tum", Trajectory(t, est_p, est_rpy))
    metrics.update(flight_metrics(r))
    write_metrics(out, metrics)
    from hoverfly.viz.estimate_plot import plot_estimate_vs_truth
    from hoverfly.viz.flight_plot import plot_flight_top

    if n > 1:
        true_p = interpolate_truth(res.stamps_s, res.positions_m, t)
        true_v = interpolate_truth(res.stamps_s, res.velocities_mps, t)
        plot_estimate_vs_truth(
            t,
            est_p,
            true_p,
            est_v,
            true_v,
            out / "estimate_vs_truth.png",
            f"{world.name}, seed {seed}: onboard estimate (scan matcher + EKF) against truth",
        )
    plot_flight_top(
        world,
        res.positions_m,
        res.snapshot_scans,
        cfg.sim.laser.offset_body_m,
        out / "flight_top.png",
        r.waypoints_m,
        res.collision.position_m if res.collision else None,
    )
    return metrics
