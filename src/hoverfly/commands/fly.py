"""``hoverfly fly``: a waypoint mission flown on onboard sensors only (scan matcher, EKF, LQR).

The simulator flies the vehicle; the onboard stack (runtime/onboard.py) sees only the
sensors.  The run folder holds the estimated and true trajectories (TUM), a figure in
the style of the paper's Figure 5, the flight log and metrics.json.
"""

from __future__ import annotations

import math
import sys
import traceback
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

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
) -> dict[str, Any]:
    """Fly waypoints on onboard sensors; write the run folder and return its metrics."""
    dump_config(cfg, out / "config.yaml")
    sim = cfg.sim
    if world.start_xyz_yaw is None:
        raise ValueError(f"world {world.name!r} declares no start pose")
    sx, sy, _, syaw = world.start_xyz_yaw
    if waypoints_text:
        wp = np.vstack([[sx, sy, height_m], parse_waypoints(waypoints_text, height_m)])
        duration = duration_s or 60.0
    else:
        duration = duration_s or 60.0
        wp = default_pattern(world, (sx, sy), height_m, duration, speed_mps, sim.vehicle.radius_m + 0.45)
        sx, sy = float(wp[0, 0]), float(wp[0, 1])
    start = (sx, sy, height_m, syaw)
    reference = PathReference(wp, PathReferenceConfig(cruise_speed_mps=speed_mps), yaw0_rad=syaw)
    onboard_cfg = OnboardConfig(
        controller=controller,
        scan_match_latency=LatencyConfig(
            "measured" if latency == "measured" else "fixed", 0.005 if latency != "measured" else 0.0
        ),
    )
    stack = OnboardStack(cfg, model or default_model(), reference, start, 0.0, onboard_cfg)
    metrics: dict[str, Any] = {"world": world.name, "seed": seed, "controller": controller, "ended": "crashed"}
    if not quiet:
        print(
            f"hoverfly: flying {len(wp)} waypoints in {world.name!r} on onboard sensors ({controller}), "
            f"up to {duration:.0f} s, seed {seed} -> {out}",
            file=sys.stderr,
        )
    res: FlightResult
    try:
        res = simulate_flight(
            world,
            sim,
            None,
            duration,
            seed,
            start,
            log_path=out / "flight.log",
            onboard=stack,
            progress=None if quiet else _progress(duration),
            stop_when=lambda: reference.done and waypoints_text is not None,
        )
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        write_metrics(out, metrics)
        raise
    if not quiet:
        print(file=sys.stderr)
    log = stack.log
    n = len(log.t_s)
    t = np.array(log.t_s)
    est_p = np.array(log.position_m).reshape(-1, 3)
    est_v = np.array(log.velocity_mps).reshape(-1, 3)
    est_yaw = np.array(log.yaw_rad)
    cov = np.array(log.cov_posvel).reshape(-1, 6, 6)
    # Each estimate is scored against the truth at its own stamp (the last IMU sample it has seen).
    true_p = interpolate_truth(res.stamps_s, res.positions_m, t) if n else np.zeros((0, 3))
    true_v = interpolate_truth(res.stamps_s, res.velocities_mps, t) if n else np.zeros((0, 3))
    write_tum(out / "truth.tum", Trajectory(res.stamps_s, res.positions_m, res.rpy_rad))
    est_rpy = np.column_stack([np.zeros(n), np.zeros(n), est_yaw])
    write_tum(out / "estimate.tum", Trajectory(t, est_p, est_rpy))
    ended = "collision" if res.collision else ("interrupted" if res.interrupted else "complete")
    metrics.update(
        {
            "ended": ended,
            "duration_s": res.duration_s,
            "distance_m": res.distance_m,
            "collisions": 1 if res.collision else 0,
            "collision_what": res.collision.what if res.collision else "",
            "waypoints": len(wp),
            "reached_waypoints": reference.reached,
            "scans": res.scans,
            "scan_matches_ok": stack.matches_ok,
            "scan_matches_failed": stack.matches_failed,
            "poses_gated": stack.poses_rejected,
            "heights_used": stack.heights_used,
            "wall_s": res.wall_s,
            "realtime_factor": res.duration_s / res.wall_s if res.wall_s > 0 else math.nan,
        }
    )
    # Score from when the filter has had its first matched scan (the first tick has none).
    skip = int(np.searchsorted(t, 0.1)) if n else 0
    if n - skip > 1:
        s = score_estimates(t[skip:], est_p[skip:], est_v[skip:], cov[skip:], true_p[skip:], true_v[skip:])
        metrics.update(
            {
                "pos_error_mean_m": s.pos_error_mean_m,
                "pos_error_max_m": s.pos_error_max_m,
                "pos_error_rms_m": s.pos_error_rms_m,
                "vel_error_mean_mps": s.vel_error_mean_mps,
                "vel_error_std_mps": s.vel_error_std_mps,
                "vel_error_max_mps": s.vel_error_max_mps,
                "nees_fraction_in_bounds": s.nees_fraction_in_bounds,
                "nees_mean": s.nees_mean,
                "horizontal_pos_error_mean_m": float(
                    np.mean(np.linalg.norm(est_p[skip:, :2] - true_p[skip:, :2], axis=1))
                ),
            }
        )
    write_metrics(out, metrics)
    from hoverfly.viz.estimate_plot import plot_estimate_vs_truth
    from hoverfly.viz.flight_plot import plot_flight_top

    if n > 1:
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
        sim.laser.offset_body_m,
        out / "flight_top.png",
        wp,
        res.collision.position_m if res.collision else None,
    )
    return metrics
