"""One simulated flight: vehicle truth, every sensor at its own rate, a pilot, and a log.

The vehicle steps at ``VehicleConfig.rate_hz``; each sensor samples when its next
sample time has come (so sample times are quantized to the vehicle step).  The laser
emits a scan at the end of its sweep, interpolating the pose across the sweep.  The
pilot is called at the motion-capture rate.  Collision with the world ends the flight
with a :class:`~hoverfly.messages.CollisionEvent`.  Ctrl-C ends it early but cleanly.

The truer model (``SimConfig`` fields that default to off) joins in here: the world's
materials (``SimConfig.materials`` over the world file's), people walking
(:mod:`hoverfly.sim.people`, moved at the motion-capture rate, checked for collisions),
lost scans, and the scheduled faults (:mod:`hoverfly.sim.faults`), whose starts and ends
go into the log as events.  Their random draws come from generators of their own, spawned
after the five the ideal model uses, so a flight with the defaults is bit-identical to one
before they existed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.flightlog import FlightLogWriter
from hoverfly.messages import AttitudeSample, CollisionEvent, Command, ImuSample, LaserScan
from hoverfly.runtime.columns import Column
from hoverfly.sim.autopilot import CommandScript, WaypointAutopilot
from hoverfly.sim.config import SimConfig
from hoverfly.sim.faults import FaultSchedule, attitude_faults, imu_faults, scan_faults, vehicle_faults
from hoverfly.sim.people import People
from hoverfly.sim.sensors import AttitudeSensor, Imu, Laser, Mocap
from hoverfly.sim.vehicle import Vehicle, VehicleState
from hoverfly.world.model import World
from hoverfly.world.raycast import RaycastIndex, collides

FloatArray = NDArray[np.float64]


class Pilot(Protocol):
    """Anything that turns the truth state into a command."""

    def __call__(self, t: float, state: VehicleState) -> Command: ...


class Onboard(Protocol):
    """An onboard stack: it sees only sensor messages, never the truth, and returns commands."""

    def on_imu(self, s: ImuSample) -> None: ...

    def on_attitude(self, s: AttitudeSample) -> None: ...

    def on_scan(self, s: LaserScan) -> None: ...

    def command(self, t: float) -> Command: ...


class ScriptPilot:
    """Plays a :class:`CommandScript`."""

    def __init__(self, script: CommandScript) -> None:
        self.script = script

    def __call__(self, t: float, state: VehicleState) -> Command:
        return self.script.command_at(t)


class WaypointPilot:
    """Flies waypoints with the truth-state :class:`WaypointAutopilot`."""

    def __init__(self, autopilot: WaypointAutopilot) -> None:
        self.autopilot = autopilot

    def __call__(self, t: float, state: VehicleState) -> Command:
        return self.autopilot.command(t, state.position_m, state.velocity_mps, float(state.rpy_rad[2]))


@dataclass
class FlightResult:
    """What a flight produced: the truth at the motion-capture rate, counts and events."""

    world_name: str
    seed: int
    stamps_s: FloatArray
    positions_m: FloatArray
    velocities_mps: FloatArray
    rpy_rad: FloatArray
    scans: int = 0
    imu_samples: int = 0
    attitude_samples: int = 0
    mocap_samples: int = 0
    collision: CollisionEvent | None = None
    interrupted: bool = False
    wall_s: float = 0.0
    snapshot_scans: list[tuple[LaserScan, FloatArray]] = field(default_factory=list)
    scans_lost: int = 0
    fault_events: list[tuple[float, str, str]] = field(default_factory=list)
    touchdown: tuple[float, float] | None = None  # (t_s, descent speed m/s) of a landing's floor contact
    people_paths_xy_m: list[FloatArray] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return float(self.stamps_s[-1] - self.stamps_s[0]) if len(self.stamps_s) > 1 else 0.0

    @property
    def distance_m(self) -> float:
        if len(self.positions_m) < 2:
            return 0.0
        return float(np.sum(np.linalg.norm(np.diff(self.positions_m, axis=0), axis=1)))


def simulate_flight(
    world: World,
    cfg: SimConfig,
    pilot: Pilot | None,
    duration_s: float,
    seed: int = 0,
    start_xyz_yaw: tuple[float, float, float, float] | None = None,
    log_path: str | Path | None = None,
    log_params: dict[str, str] | None = None,
    index: RaycastIndex | None = None,
    progress: Callable[[float], None] | None = None,
    stop_when: Callable[[], bool] | None = None,
    snapshot_every_s: float = 2.0,
    onboard: Onboard | None = None,
) -> FlightResult:
    """Fly ``pilot`` in ``world`` for ``duration_s`` simulated seconds (or until collision,
    ``stop_when()``, or Ctrl-C).  Deterministic for a given seed.  Writes a flight log to
    ``log_path`` if given; ``progress(t)`` is called about once per simulated second.
    Exactly one of ``pilot`` (flies from the truth, at the motion-capture rate) and
    ``onboard`` (fed every sensor message as it is produced; asked for a command at the
    motion-capture rate; never sees the truth) must be given.

    An ``onboard`` may say it is landing (a true ``landing`` attribute): a floor contact then, no
    faster than ``VehicleConfig.touchdown_speed_max_mps`` downwards, is its touchdown
    (``res.touchdown``, an ``EVENT touchdown``), not a collision; the flight ends there.  An
    ``onboard`` with a ``drain_events()`` method has the events it returns (stamp, kind, text)
    written to the log as ``EVENT`` lines.
    """
    if (pilot is None) == (onboard is None):
        raise ValueError("simulate_flight: give exactly one of pilot (truth) or onboard (sensors only)")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(f"duration_s = {duration_s}: must be a positive number of seconds")
    t_wall = time.perf_counter()
    index = index or RaycastIndex.build(world, cfg.raycast)
    laser_index = index.with_materials(cfg.material_rules)
    start = start_xyz_yaw or world.start_xyz_yaw
    if start is None:
        raise ValueError(f"world {world.name!r} declares no start pose: give start_xyz_yaw")
    # The first five are the ideal model's; the truer model's come after, so they change none of those.
    streams = np.random.SeedSequence(seed).spawn(9)
    rngs = [np.random.default_rng(s) for s in streams]
    vcfg = cfg.vehicle
    vehicle = Vehicle(vcfg, VehicleState.hovering(vcfg, np.array(start[:3]), start[3]), rngs[0], gust_rng=rngs[7])
    people = People.generate(cfg.people, index, (start[0], start[1]), rngs[8]) if cfg.people.count else None
    laser = Laser(cfg.laser, laser_index, rngs[1], effects_rng=rngs[5], people=people)
    imu = Imu(cfg.imu, rngs[2], vcfg.gravity_mps2, effects_rng=rngs[6], hover_thrust_n=vcfg.mass_kg * vcfg.gravity_mps2)
    att = AttitudeSensor(cfg.attitude, rngs[3])
    mocap = Mocap(cfg.mocap, rngs[4])

    dt = 1.0 / vcfg.rate_hz
    n_steps = round(duration_s * vcfg.rate_hz)
    sweep_s = (1.0 / cfg.laser.rate_hz) * (cfg.laser.fov_rad / (2.0 * math.pi))
    p_imu, p_att, p_moc, p_las = (
        1.0 / cfg.imu.rate_hz,
        1.0 / cfg.attitude.rate_hz,
        1.0 / cfg.mocap.rate_hz,
        1.0 / cfg.laser.rate_hz,
    )
    t0 = vehicle.state.stamp_s
    next_imu = next_att = next_moc = next_las = t0
    sweep_start: VehicleState | None = None
    eps = 1e-9

    params = {
        "world": world.name,
        "seed": str(seed),
        "laser_beams": str(cfg.laser.beams),
        "laser_deflected_beams": str(cfg.laser.deflected_beams),
        "laser_range_min_m": f"{cfg.laser.range_min_m}",
        "laser_range_max_m": f"{cfg.laser.range_max_m}",
        "laser_mirror_distance_m": f"{cfg.laser.mirror_distance_m}",
        "laser_offset_body_m": ",".join(f"{v}" for v in cfg.laser.offset_body_m),
        "laser_time_increment_s": f"{sweep_s / max(cfg.laser.beams - 1, 1):.9f}",
        "imu_rate_hz": f"{cfg.imu.rate_hz}",
        **(log_params or {}),
    }
    log = FlightLogWriter(log_path, params) if log_path is not None else None

    # The truth at the motion-capture rate, as columns that spill to disk (hoverfly.runtime.columns).
    ts, ps, vs, rs = Column(), Column((3,)), Column((3,)), Column((3,))
    res = FlightResult(world.name, seed, np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    if people is not None:
        res.people_paths_xy_m = [p.copy() for p in people.paths_xy_m]
    faults = FaultSchedule(cfg.faults, t0)
    drain: Callable[[], list[tuple[float, str, str]]] | None = getattr(onboard, "drain_events", None)
    cmd = vehicle.hover_command()
    next_progress = t0 + 1.0
    next_snapshot = t0
    try:
        for _k in range(n_steps + 1):
            # The truth state is built only on the steps where something samples it.
            t = vehicle.stamp_s
            if faults:
                for ev in faults.transitions(t + eps):
                    res.fault_events.append(ev)
                    if log:
                        log.event(*ev)
                vehicle.set_faults(*vehicle_faults(t, faults))
            if t + eps >= next_moc:
                state = vehicle.state
                next_moc += p_moc
                m = mocap.sample(state)
                res.mocap_samples += 1
                ts.append(t)
                ps.append(state.position_m)
                vs.append(state.velocity_mps)
                rs.append(state.rpy_rad)
                hit = collides(index, state.position_m, vcfg.radius_m, 0.5 * vcfg.height_m)
                if people is not None:
                    people.advance(t, state.position_m, vcfg.radius_m)
                    hit = hit or people.collides(state.position_m, vcfg.radius_m, 0.5 * vcfg.height_m)
                if hit is not None:
                    vz = float(state.velocity_mps[2])
                    if hit == "floor" and getattr(onboard, "landing", False) and -vz <= vcfg.touchdown_speed_max_mps:
                        res.touchdown = (t, -vz)
                        if log:
                            log.event(t, "touchdown", f"landed at {-vz:.2f} m/s")
                        break
                    res.collision = CollisionEvent(t, state.position_m.copy(), hit)
                    if log:
                        log.event(t, "collision", hit)
                    break
                cmd = pilot(t, state) if pilot is not None else onboard.command(t)  # type: ignore[union-attr]
                if log and drain is not None:
                    for ev in drain():
                        log.event(*ev)
                if log:
                    log.mocap(m)
                    log.truth(t, state.position_m, state.velocity_mps, state.rpy_rad)
                    log.command(cmd)
                if stop_when is not None and stop_when():
                    break
            if t + eps >= next_imu:
                next_imu += p_imu
                state = vehicle.state
                s = imu.sample(state)
                if faults:
                    s = imu_faults(s, faults)
                res.imu_samples += 1
                if onboard is not None:
                    onboard.on_imu(s)
                if log:
                    log.imu(s)
            if t + eps >= next_att:
                next_att += p_att
                state = vehicle.state
                a = att.sample(state)
                if faults:
                    a = attitude_faults(a, faults)
                res.attitude_samples += 1
                if onboard is not None:
                    onboard.on_attitude(a)
                if log:
                    log.attitude(a)
            if sweep_start is None and t + eps >= next_las:
                sweep_start = vehicle.state
                next_las += p_las
            if sweep_start is not None and t + eps >= sweep_start.stamp_s + sweep_s:
                scan: LaserScan | None = laser.scan(sweep_start, vehicle.state)
                if scan is not None and faults:
                    scan = scan_faults(scan, faults, sweep_start.stamp_s)
                if scan is not None and not laser.delivered():
                    scan = None
                if scan is None:
                    res.scans_lost += 1
                else:
                    res.scans += 1
                    if onboard is not None:
                        onboard.on_scan(scan)
                    pose = (
                        float(sweep_start.position_m[0]),
                        float(sweep_start.position_m[1]),
                        float(sweep_start.rpy_rad[2]),
                    )
                    if log:
                        log.scan(scan, pose, cfg.laser.noise_std_near_m)
                    if t >= next_snapshot:
                        res.snapshot_scans.append((scan, np.concatenate([sweep_start.position_m, sweep_start.rpy_rad])))
                        next_snapshot += snapshot_every_s
                sweep_start = None
            if progress is not None and t >= next_progress:
                progress(t - t0)
                next_progress += 1.0
            if _k == n_steps:
                break
            vehicle.step(cmd)
    except KeyboardInterrupt:
        res.interrupted = True
        if log:
            log.event(vehicle.stamp_s, "interrupted", "flight stopped by the user")
    finally:
        if log:
            log.close()
    res.stamps_s = np.array(ts)
    res.positions_m = np.array(ps).reshape(-1, 3)
    res.velocities_mps = np.array(vs).reshape(-1, 3)
    res.rpy_rad = np.array(rs).reshape(-1, 3)
    res.wall_s = time.perf_counter() - t_wall
    _ = dt
    return res
