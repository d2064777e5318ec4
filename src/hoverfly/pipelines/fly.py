"""``hoverfly fly``: a waypoint mission flown on onboard sensors only (scan matcher, EKF, LQR).

The simulator flies the vehicle; the onboard stack (runtime/onboard.py) sees only the
sensors.  The run folder holds the estimated and true trajectories (TUM), a figure in
the style of the paper's Figure 5, the flight log (flight.log.bz2) and metrics.json.
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly import signals
from hoverfly.config import HoverflyConfig, dump_config, with_run
from hoverfly.control.model import LinearModel, load_model
from hoverfly.control.reference import PathReference, PathReferenceConfig
from hoverfly.eval.estimation import interpolate_truth
from hoverfly.eval.flight import SCORED_FROM_S, flight_metrics
from hoverfly.io.flightlog import FLIGHT_LOG_NAME
from hoverfly.io.tum import Trajectory, write_tum
from hoverfly.pipelines.simulate import check_waypoints, parse_waypoints, progress_callback, sim_progress
from hoverfly.rundir import write_metrics
from hoverfly.runtime.onboard import EstimateLog, OnboardStack
from hoverfly.sim.route import default_route
from hoverfly.sim.simulate import FlightResult, simulate_flight
from hoverfly.world.model import World

FloatArray = NDArray[np.float64]


def write_estimate_and_truth(out: Path, res: FlightResult, log: EstimateLog) -> None:
    """``estimate.tum`` (the estimate the controller used: EKF position and yaw, the onboard roll and pitch)
    and ``truth.tum`` (the simulator's truth interpolated at the estimate's stamps), both from the first tick
    that :func:`hoverfly.eval.flight.flight_metrics` scores (0.1 s): ``evo_ape tum truth.tum estimate.tum``
    then gives ``pos_error_mean_m`` / ``_rms_m`` / ``_max_m`` of metrics.json as its mean, rmse and max."""
    t = np.array(log.t_s)
    skip = int(np.searchsorted(t, SCORED_FROM_S)) if t.size else 0
    t = t[skip:]
    n = t.size
    est_p = np.array(log.position_m).reshape(-1, 3)[skip:]
    est_rpy = np.column_stack([log.roll_rad, log.pitch_rad, log.yaw_rad]).reshape(-1, 3)[skip:]
    write_tum(out / "estimate.tum", Trajectory(t, est_p, est_rpy))
    if n and res.stamps_s.size:
        true_p = interpolate_truth(res.stamps_s, res.positions_m, t)
        rpy = res.rpy_rad.copy()
        rpy[:, 2] = np.unwrap(rpy[:, 2])
        true_rpy = interpolate_truth(res.stamps_s, rpy, t)
        write_tum(out / "truth.tum", Trajectory(t, true_p, true_rpy))
    else:
        write_tum(out / "truth.tum", Trajectory(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))))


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
    model: LinearModel | None = None,
    log_path: Path | None = None,
    progress: Callable[[float], None] | None = None,
    **run: Any,
) -> FlyResult:
    """Fly waypoints on onboard sensors only: ``run.waypoints`` "x,y[,z];...", else :func:`default_pattern`
    for ``run.duration_s`` (default 60 s) at ``run.height_m`` (1 m) and ``run.speed_mps`` (0.5 m/s).
    ``run`` fields given as keywords override ``cfg.run``."""
    cfg = with_run(cfg, **run)
    r = cfg.run
    sim = cfg.sim
    if world.start_xyz_yaw is None:
        raise ValueError(f"world {world.name!r} declares no start pose")
    height_m = r.height_m or 1.0
    speed_mps = r.speed_mps or 0.5
    sx, sy, _, syaw = world.start_xyz_yaw
    duration = r.duration_s or 60.0
    if r.waypoints:
        given = parse_waypoints(r.waypoints, height_m)
        check_waypoints(world, given, sim.vehicle.radius_m)
        wp = np.vstack([[sx, sy, height_m], given])
    else:
        wp = default_pattern(world, (sx, sy), height_m, duration, speed_mps, sim.vehicle.radius_m + 0.45)
        sx, sy = float(wp[0, 0]), float(wp[0, 1])
    start = (sx, sy, height_m, syaw)
    reference = PathReference(wp, PathReferenceConfig(cruise_speed_mps=speed_mps), yaw0_rad=syaw)
    stack = OnboardStack(cfg, model or default_model(), reference, start, 0.0)
    res = simulate_flight(
        world,
        sim,
        None,
        duration,
        r.seed,
        start,
        log_path=log_path,
        onboard=stack,
        progress=progress,
        stop_when=lambda: signals.stop_or(reference.done and bool(r.waypoints)),
    )
    return FlyResult(res, stack, wp, reference)


def run_fly(
    world: World,
    out: Path,
    cfg: HoverflyConfig,
    model: LinearModel | None = None,
    quiet: bool = False,
    **run: Any,
) -> dict[str, Any]:
    """Fly waypoints on onboard sensors; write the run folder and return its metrics.

    The folder: ``config.yaml`` (the configuration flown, written first), ``flight.log.bz2`` (unless
    ``run.write_log`` is False: writing every scan
    as text costs ~10% of the run's wall time, which ``realtime_factor`` includes),
    ``estimate.tum`` and ``truth.tum`` (:func:`write_estimate_and_truth`), ``estimate_vs_truth.png`` (paper Figure 5),
    ``flight_top.png`` and ``metrics.json``.
    """
    cfg = with_run(cfg, command="fly", **run)
    seed, controller = cfg.run.seed, cfg.onboard.controller
    metrics: dict[str, Any] = {"world": world.name, "seed": seed, "controller": controller, "ended": "crashed"}
    duration = cfg.run.duration_s or 60.0
    if cfg.run.waypoints:  # bad waypoints are refused before the run folder holds anything
        check_waypoints(world, parse_waypoints(cfg.run.waypoints, cfg.run.height_m or 1.0), cfg.sim.vehicle.radius_m)
    out.mkdir(parents=True, exist_ok=True)
    dump_config(cfg, out / "config.yaml")
    if not quiet:
        print(
            f"hoverfly: flying in {world.name!r} on onboard sensors ({controller}), "
            f"up to {duration:.0f} s, seed {seed} -> {out}",
            file=sys.stderr,
        )
    bar = None if quiet else sim_progress(duration)
    try:
        r = fly_mission(
            world,
            cfg,
            model,
            log_path=out / FLIGHT_LOG_NAME if cfg.run.write_log else None,
            progress=None if bar is None else progress_callback(bar),
        )
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        write_metrics(out, metrics)
        raise
    if bar is not None:
        bar.close()
    res, log = r.flight, r.stack.log
    n = len(log.t_s)
    t = np.array(log.t_s)
    est_p = np.array(log.position_m).reshape(-1, 3)
    est_v = np.array(log.velocity_mps).reshape(-1, 3)
    write_estimate_and_truth(out, res, log)
    metrics.update(flight_metrics(r.flight, r.stack, len(r.waypoints_m), r.reference.reached))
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
