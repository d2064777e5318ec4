"""Benchmark: 60 s of scripted flight with every sensor in `hallways`.

Target (issue 2): <= 3 s wall time for 60 s of flight (>= 20x real time) on one core.
Prints the median of repeats with and without writing the flight log, and the share
of the time spent in 3D ray casting.  Run: `.venv/bin/python benchmarks/simulate.py`.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import hoverfly.sim.simulate as simmod
from hoverfly.sim.autopilot import WaypointAutopilot
from hoverfly.sim.config import SimConfig
from hoverfly.sim.route import default_route
from hoverfly.sim.simulate import WaypointPilot, simulate_flight
from hoverfly.world.builtin import builtin_world
from hoverfly.world.raycast import RaycastIndex

DURATION_S = 60.0
REPEATS = 3


def one_run(world, cfg, index, log_dir: Path | None, seed: int) -> tuple[float, int, float]:  # type: ignore[no-untyped-def]
    start = world.start_xyz_yaw
    xy = default_route(world, (start[0], start[1]), 1.0, clearance_m=0.75)
    wp = np.column_stack([xy, np.full(len(xy), 1.0)])
    v = cfg.vehicle
    pilot = WaypointPilot(WaypointAutopilot(wp, v.hover_thrust, v.gravity_mps2, v.max_tilt_rad))
    t = time.perf_counter()
    res = simulate_flight(
        world,
        cfg,
        pilot,
        DURATION_S,
        seed,
        (xy[0, 0], xy[0, 1], 1.0, start[3]),
        log_path=None if log_dir is None else log_dir / "flight.log",
        index=index,
    )
    wall = time.perf_counter() - t
    assert res.collision is None, f"benchmark flight collided: {res.collision}"
    return wall, res.scans, res.duration_s


def main() -> int:
    world = builtin_world("hallways")
    cfg = SimConfig()
    index = RaycastIndex.build(world, cfg.raycast)
    one_run(world, cfg, index, None, 0)  # warm-up: numba compile / cache load

    # Time spent inside ray casting, measured by wrapping the cast in the laser.
    import hoverfly.sim.sensors as sensors

    cast_time = [0.0]
    orig = sensors.cast_rays

    def timed(*a, **k):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        r = orig(*a, **k)
        cast_time[0] += time.perf_counter() - t
        return r

    rows = []
    with tempfile.TemporaryDirectory() as d:
        for label, log_dir in (("with flight log", Path(d)), ("no log", None)):
            walls = []
            casts = []
            for rep in range(REPEATS):
                cast_time[0] = 0.0
                sensors.cast_rays = timed  # type: ignore[assignment]
                try:
                    wall, scans, dur = one_run(world, cfg, index, log_dir, rep + 1)
                finally:
                    sensors.cast_rays = orig  # type: ignore[assignment]
                walls.append(wall)
                casts.append(cast_time[0])
            med = statistics.median(walls)
            rows.append((label, med, dur / med, statistics.median(casts) / med, scans))
    _ = simmod
    print(
        f"60 s flight in hallways, all sensors (laser 40 Hz x 1081 beams, IMU 200 Hz, attitude and mocap 100 Hz), "
        f"vehicle at {cfg.vehicle.rate_hz:.0f} Hz; median of {REPEATS}"
    )
    print(f"{'case':18s} {'wall_s':>8s} {'x real time':>12s} {'ray-cast share':>15s} {'scans':>6s}")
    for label, med, rt, share, scans in rows:
        print(f"{label:18s} {med:8.3f} {rt:12.1f} {share * 100:14.1f}% {scans:6d}")
    target = rows[0][1] <= 3.0
    print(f"target <= 3.0 s with log: {'met' if target else 'MISSED'} ({rows[0][1]:.3f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
