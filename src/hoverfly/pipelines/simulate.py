"""``hoverfly simulate`` / ``hoverfly demo``: a scripted flight that writes a run folder."""

from __future__ import annotations

import math
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly import signals
from hoverfly.config import HoverflyConfig, dump_config, with_run
from hoverfly.io.flightlog import FLIGHT_LOG_NAME
from hoverfly.io.tum import Trajectory, write_tum
from hoverfly.progress import Progress
from hoverfly.rundir import write_metrics
from hoverfly.sim.autopilot import AutopilotConfig, WaypointAutopilot, read_command_script
from hoverfly.sim.route import default_route
from hoverfly.sim.simulate import FlightResult, Pilot, ScriptPilot, WaypointPilot, simulate_flight
from hoverfly.world.model import World

FloatArray = NDArray[np.float64]


def check_waypoints(world: World, waypoints_m: FloatArray, radius_m: float, what: str = "--waypoints") -> None:
    """Refuse, with the reason, a waypoint outside the world or where the vehicle of ``radius_m`` does not fit."""
    from hoverfly.world.placement import Clearance

    slices: dict[float, Clearance] = {}
    for i, (x, y, z) in enumerate(np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 3)):
        c = slices.setdefault(float(z), Clearance(world, float(z)))
        why = c.problem(float(x), float(y), radius_m)
        if why is not None:
            raise ValueError(f"{what}: point {i + 1} {why}")


def parse_waypoints(text: str, default_z_m: float) -> FloatArray:
    """'x,y[,z];x,y[,z];...' -> (K, 3); a missing z takes ``default_z_m``."""
    pts: list[list[float]] = []
    for i, item in enumerate(s for s in text.split(";") if s.strip()):
        vals = item.split(",")
        if len(vals) not in (2, 3):
            raise ValueError(f"--waypoints: item {i + 1} {item.strip()!r}: expected x,y or x,y,z")
        try:
            xyz = [float(v) for v in vals]
        except ValueError:
            raise ValueError(f"--waypoints: item {i + 1} {item.strip()!r}: values must be numbers") from None
        if len(xyz) == 2:
            xyz.append(default_z_m)
        pts.append(xyz)
    if not pts:
        raise ValueError("--waypoints: no waypoints given")
    return np.array(pts)


def sim_progress(duration_s: float) -> Progress:
    """Progress of a simulated flight in simulated seconds, with the real-time factor."""
    return Progress(duration_s, "s simulated")


def progress_callback(bar: Progress) -> Callable[[float], None]:
    def report(t: float) -> None:
        el = time.perf_counter() - bar.t0
        bar.update(t, f"{t / max(el, 1e-9):5.1f}x real time")

    return report


def run_scripted_flight(
    world: World,
    out: Path,
    cfg: HoverflyConfig,
    quiet: bool = False,
    **run: Any,
) -> dict[str, Any]:
    """Fly ``run.waypoints`` (or a default route that fits the world) or the command script
    ``run.commands_csv`` at ``run.height_m`` (1 m) and ``run.speed_mps`` (0.6 m/s); write flight.log.bz2
    (unless ``run.write_log`` is False), truth.tum, figures, config.yaml and metrics.json into ``out``."""
    cfg = with_run(cfg, command="simulate", **run)
    r = cfg.run
    seed, duration_s, waypoints_text = r.seed, r.duration_s, r.waypoints
    commands_path = Path(r.commands_csv) if r.commands_csv else None
    height_m, speed_mps = r.height_m or 1.0, r.speed_mps or 0.6
    if waypoints_text and commands_path is None:  # refused before the run folder holds anything
        check_waypoints(world, parse_waypoints(waypoints_text, height_m), cfg.sim.vehicle.radius_m)
    out.mkdir(parents=True, exist_ok=True)
    dump_config(cfg, out / "config.yaml")
    sim = cfg.sim
    if world.start_xyz_yaw is None:
        raise ValueError(f"world {world.name!r} declares no start pose")
    start = (world.start_xyz_yaw[0], world.start_xyz_yaw[1], height_m, world.start_xyz_yaw[3])
    waypoints: FloatArray | None = None
    autopilot: WaypointAutopilot | None = None
    pilot: Pilot
    if commands_path is not None:
        script = read_command_script(commands_path)
        pilot = ScriptPilot(script)
        duration = duration_s or script.duration_s
    else:
        if waypoints_text:
            waypoints = parse_waypoints(waypoints_text, height_m)
            check_waypoints(world, waypoints, sim.vehicle.radius_m)
            waypoints = np.vstack([np.array(start[:3]), waypoints])
        else:
            xy = default_route(world, (start[0], start[1]), height_m, clearance_m=sim.vehicle.radius_m + 0.45)
            waypoints = np.column_stack([xy, np.full(len(xy), height_m)])
            start = (float(xy[0, 0]), float(xy[0, 1]), height_m, start[3])
        autopilot = WaypointAutopilot(
            waypoints,
            sim.vehicle.hover_thrust,
            sim.vehicle.gravity_mps2,
            sim.vehicle.max_tilt_rad,
            AutopilotConfig(cruise_speed_mps=speed_mps),
        )
        pilot = WaypointPilot(autopilot)
        duration = duration_s or min(300.0, autopilot.length_m / speed_mps + 10.0)
    if not quiet:
        print(f"hoverfly: flying in {world.name!r} for up to {duration:.0f} s (seed {seed}) -> {out}", file=sys.stderr)
    metrics: dict[str, Any] = {"world": world.name, "seed": seed, "ended": "crashed"}
    res: FlightResult | None = None
    bar = None if quiet else sim_progress(duration)
    try:
        res = simulate_flight(
            world,
            sim,
            pilot,
            duration,
            seed,
            start,
            log_path=out / FLIGHT_LOG_NAME if r.write_log else None,
            progress=None if bar is None else progress_callback(bar),
            stop_when=lambda: signals.stop_or(autopilot is not None and autopilot.done),
        )
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        write_metrics(out, metrics)
        raise
    if bar is not None:
        bar.close()
    ended = "collision" if res.collision else (signals.ended() if res.interrupted else "complete")
    write_tum(out / "truth.tum", Trajectory(res.stamps_s, res.positions_m, res.rpy_rad))
    metrics.update(
        {
            "ended": ended,
            "duration_s": res.duration_s,
            "distance_m": res.distance_m,
            "scans": res.scans,
            "imu_samples": res.imu_samples,
            "attitude_samples": res.attitude_samples,
            "mocap_samples": res.mocap_samples,
            "collisions": 1 if res.collision else 0,
            "collision_what": res.collision.what if res.collision else "",
            "waypoints": 0 if waypoints is None else len(waypoints),
            "reached_waypoints": autopilot.reached if autopilot is not None else 0,
            "height_mean_m": float(np.mean(res.positions_m[:, 2])) if len(res.positions_m) else math.nan,
            "wall_s": res.wall_s,
            "realtime_factor": res.duration_s / res.wall_s if res.wall_s > 0 else math.nan,
        }
    )
    write_metrics(out, metrics)
    from hoverfly.viz.flight_plot import plot_flight_states, plot_flight_top, plot_scan

    plot_flight_top(
        world,
        res.positions_m,
        res.snapshot_scans,
        sim.laser.offset_body_m,
        out / "flight_top.png",
        waypoints,
        res.collision.position_m if res.collision else None,
    )
    plot_flight_states(res.stamps_s, res.positions_m, res.velocities_mps, res.rpy_rad, out / "flight_states.png")
    if res.snapshot_scans:
        scan, pose = res.snapshot_scans[len(res.snapshot_scans) // 2]
        plot_scan(scan, out / "scan.png", f"{world.name}: scan at t = {scan.stamp_s:.1f} s, height {pose[2]:.2f} m")
    return metrics
