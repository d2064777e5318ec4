"""Speed of the 3D ray caster: one full UTM-30LX scan per call, numba kernel vs numpy reference.

A scan is 1081 beams over 270 degrees in the horizontal plane at 1.0 m, from a set of
free poses around each world's start pose; the first 20 beams point straight down (as
the mirror-deflected beams do).  Prints, per world, the median microseconds per scan of
the numba kernel (after compile and warm-up) and of the plain-numpy reference, their
ratio, whether the two agree (same +inf pattern, max |difference| <= 1e-9 m), and the
median microseconds of one ``collides`` call (vehicle-sized cylinder) at the same poses.

Run:  .venv/bin/python benchmarks/raycast.py   (the headline is single-threaded; the kernel is serial)
"""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from hoverfly.sim.config import LaserConfig, RaycastConfig
from hoverfly.world.model import Prism, World
from hoverfly.world.raycast import (
    RaycastIndex,
    cast_rays,
    cast_rays_reference,
    collides,
)

WORLDS = ("hallways", "lobby")
N_POSES = 12
KERNEL_ROUNDS = 25
REFERENCE_ROUNDS = 2
SCAN_HEIGHT_M = 1.0
MAX_RANGE_M = 30.0


def _stand_in(name: str) -> World:
    """A generated office-like world, used only if hoverfly.world.builtin is not importable."""
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    prisms: list[Prism] = []
    size = 40.0
    for i, (x0, y0, x1, y1) in enumerate(
        [(0, 0, size, 0), (size, 0, size, size), (size, size, 0, size), (0, size, 0, 0)]
    ):
        prisms.append(Prism.segment_wall(x0, y0, x1, y1, 0.2, 0.0, 3.0, name=f"outer-{i}"))
    for k in range(1, 4):
        prisms.append(Prism.segment_wall(0.0, k * 10.0, size - 6.0, k * 10.0, 0.15, 0.0, 3.0, name=f"wall-{k}"))
    for k in range(60):
        cx, cy = rng.uniform(2, size - 2, 2)
        prisms.append(Prism.box(cx - 0.7, cy - 0.4, cx + 0.7, cy + 0.4, 0.72, 0.75, kind="desk", name=f"desk-{k}"))
    for k in range(20):
        cx, cy = rng.uniform(2, size - 2, 2)
        prisms.append(Prism.cylinder(cx, cy, 0.25, 0.0, 3.0, name=f"column-{k}"))
    return World(f"{name} (stand-in)", tuple(prisms), 0.0, 3.0, (5.0, 5.0, 1.0, 0.0))


def _load(name: str) -> tuple[World, bool]:
    try:
        from hoverfly.world.builtin import builtin_world
    except ImportError:
        return _stand_in(name), False
    return builtin_world(name), True


def _poses(index: RaycastIndex, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """(x, y, yaw): the start pose and random free poses within 3 m of it."""
    w = index.world
    x0, y0, _, yaw0 = w.start_xyz_yaw if w.start_xyz_yaw is not None else (0.0, 0.0, SCAN_HEIGHT_M, 0.0)
    poses = [(x0, y0, yaw0)]
    while len(poses) < N_POSES:
        x = x0 + rng.uniform(-3.0, 3.0)
        y = y0 + rng.uniform(-3.0, 3.0)
        if collides(index, np.array([x, y, SCAN_HEIGHT_M]), 0.3, 0.1) is None:
            poses.append((x, y, rng.uniform(-math.pi, math.pi)))
    return poses


def _scan_directions(yaw: float, laser: LaserConfig) -> np.ndarray:
    a = yaw + laser.angle_min_rad + laser.angle_increment_rad * np.arange(laser.beams)
    d = np.column_stack([np.cos(a), np.sin(a), np.zeros(laser.beams)])
    d[: laser.deflected_beams] = (0.0, 0.0, -1.0)
    return d


def main() -> None:
    laser = LaserConfig()
    rng = np.random.default_rng(3)
    rows = []
    for name in WORLDS:
        world, real = _load(name)
        t = time.perf_counter()
        index = RaycastIndex.build(world)
        build_ms = 1e3 * (time.perf_counter() - t)
        scans = [(np.array([x, y, SCAN_HEIGHT_M]), _scan_directions(yaw, laser)) for x, y, yaw in _poses(index, rng)]
        for o, d in scans:  # compile (or load the cache) and warm up
            cast_rays(index, o, d, MAX_RANGE_M)
        kernel_s = []
        for _ in range(KERNEL_ROUNDS):
            for o, d in scans:
                t = time.perf_counter()
                cast_rays(index, o, d, MAX_RANGE_M)
                kernel_s.append(time.perf_counter() - t)
        reference_s = []
        equal = True
        max_diff = 0.0
        for r in range(REFERENCE_ROUNDS):
            for o, d in scans:
                t = time.perf_counter()
                ref = cast_rays_reference(world, o, d, MAX_RANGE_M)
                reference_s.append(time.perf_counter() - t)
                if r == 0:
                    got = cast_rays(index, o, d, MAX_RANGE_M)
                    fin = np.isfinite(ref)
                    equal &= bool(np.array_equal(fin, np.isfinite(got)))
                    if fin.any():
                        max_diff = max(max_diff, float(np.max(np.abs(got[fin] - ref[fin]))))
        collide_s = []
        for _ in range(KERNEL_ROUNDS):
            for o, _d in scans:
                t = time.perf_counter()
                collides(index, o, 0.28, 0.075)
                collide_s.append(time.perf_counter() - t)
        c_us = 1e6 * float(np.median(collide_s))
        k_us = 1e6 * float(np.median(kernel_s))
        r_us = 1e6 * float(np.median(reference_s))
        rows.append(
            (
                world.name,
                index.flat.edge_geom.shape[0],
                f"{index.grid_shape[0]}x{index.grid_shape[1]}",
                build_ms,
                k_us,
                r_us,
                r_us / k_us,
                equal and max_diff <= 1e-9,
                max_diff,
                c_us,
            )
        )
        if not real:
            print(f"note: hoverfly.world.builtin not importable; {name!r} is a generated stand-in")

    print(
        f"\n{laser.beams}-beam scans ({laser.deflected_beams} down) at {SCAN_HEIGHT_M} m, {N_POSES} poses per world, "
        f"cell {RaycastConfig().cell_size_m} m, NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}"
    )
    head = (
        f"{'world':<22} {'faces':>6} {'grid':>7} {'build ms':>9} {'kernel us/scan':>15} "
        f"{'numpy us/scan':>14} {'speed-up':>9}  {'equal (max |diff| m)':<21} {'collides us':>11}"
    )
    print(head)
    print("-" * len(head))
    for name, faces, grid, b_ms, k_us, r_us, ratio, ok, diff, c_us in rows:
        eq = f"{'yes' if ok else 'NO'} ({diff:.1e})"
        print(
            f"{name:<22} {faces:>6} {grid:>7} {b_ms:>9.1f} {k_us:>15.1f} {r_us:>14.0f} {ratio:>8.0f}x  "
            f"{eq:<21} {c_us:>11.2f}"
        )
    print("targets: kernel <= 300 us/scan, speed-up >= 50x")


if __name__ == "__main__":
    main()
