"""The soak (issue 20): a long simulated mission with faults, its memory sampled over time.

A fixed route around the ``hallways`` ring corridor (96 m), flown lap after lap for ``--duration-s``
of simulated time (default 3600 s) by the whole stack (onboard estimate, SLAM in its worker process,
the map, the reactive check, the failsafes), with a cycle of faults every ``CYCLE_S`` (300 s) that
the vehicle should fly through: a short laser dropout (hold, resume), a SLAM latency spike, a gust,
a SLAM stall, a gyro bias jump, a short thrust loss and a burst of no-return scans; the SLAM worker
is crashed at three quarters of the flight (the rest is flown on the onboard estimate).

Every ``--sample-s`` simulated seconds: the resident memory (RSS) of the flight's process and of the
SLAM worker, with the wall time.  Writes ``--out``/soak.csv and soak.png and prints the table:
RSS at the start, the end, the peak, and the growth rate over the second half (MB per simulated
hour), next to how the run ended, its collisions, failsafe events and estimate error.

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/soak.py [--duration-s 3600] [--out runs/soak]``
(1 h simulated; the wall time is in docs/results.md, "Soak").
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
import psutil

from hoverfly.config import preset_config
from hoverfly.eval.estimation import interpolate_truth
from hoverfly.harness import run_mission
from hoverfly.pipelines.fly import default_model
from hoverfly.runtime.mission import Mission
from hoverfly.sim.config import FaultKind, FaultSpec
from hoverfly.world.builtin import HALLWAYS_CORRIDOR_CENTRELINE_XY_M, builtin_world

HEIGHT_M = 1.0
CYCLE_S = 300.0
# (offset in the cycle s, fault): each one the vehicle flies through without landing.  Not in it: the faults
# the failsafes do not catch (docs/failsafes.md): an attitude glitch (0.03 rad for 2 s hit a wall at 223 s in
# the first soak), an accelerometer bias jump, a blocked front sector in a corridor.
CYCLE: tuple[tuple[float, FaultSpec], ...] = (
    (0.0, FaultSpec(FaultKind.LASER_DROPOUT, 0.0, 1.0)),
    (40.0, FaultSpec(FaultKind.SLAM_LATENCY_SPIKE, 0.0, 5.0, latency_s=3.0)),
    (80.0, FaultSpec(FaultKind.GUST, 0.0, 1.5, accel_world_mps2=(0.3, 0.2, 0.0))),
    (120.0, FaultSpec(FaultKind.SLAM_STALL, 0.0, 10.0)),
    (200.0, FaultSpec(FaultKind.IMU_BIAS_JUMP, 0.0, 20.0, gyro_bias_radps=(0.0, 0.0, 0.005))),
    (270.0, FaultSpec(FaultKind.THRUST_LOSS, 0.0, 0.3, thrust_fraction=0.8)),
    (280.0, FaultSpec(FaultKind.LASER_NO_RETURN, 0.0, 0.3)),
)


def schedule(duration_s: float) -> tuple[FaultSpec, ...]:
    """The cycle of faults from 60 s on, every CYCLE_S, and the SLAM crash at three quarters."""
    out = []
    t0 = 60.0
    while t0 < duration_s:
        for off, f in CYCLE:
            if t0 + off + f.duration_s < duration_s:
                out.append(dataclasses.replace(f, start_s=t0 + off))
        t0 += CYCLE_S
    out.append(FaultSpec(FaultKind.SLAM_CRASH, 0.75 * duration_s, 1.0))
    return tuple(out)


def laps(duration_s: float, speed_mps: float) -> np.ndarray:
    """The ring corridor from the world's start, as many laps as ``duration_s`` takes (K, 3)."""
    world = builtin_world("hallways")
    assert world.start_xyz_yaw is not None
    sx, sy = world.start_xyz_yaw[:2]
    c = np.asarray(HALLWAYS_CORRIDOR_CENTRELINE_XY_M, dtype=float)  # SW, SE, NE, NW, SW
    lap = np.array([c[3], c[2], c[1], c[0]])
    n = math.ceil(duration_s * speed_mps / 96.0) + 1
    xy = np.vstack([[sx, sy], *([lap] * n)])
    return np.column_stack([xy, np.full(len(xy), HEIGHT_M)])


class MemorySampler:
    """RSS (MB) of this process and of its children (the SLAM worker) every ``every_s`` simulated seconds, and
    of each its anonymous part (RSS less the file-backed pages: the spilled columns' memory-mapped chunks
    that a process reads count in its RSS while they are resident, but they are the page cache's to drop)."""

    def __init__(self, every_s: float) -> None:
        self.every_s = every_s
        self.proc = psutil.Process()
        # t_s, wall_s, rss_main_mb, rss_children_mb, anon_main_mb, anon_children_mb
        self.rows: list[tuple[float, float, float, float, float, float]] = []
        self._next = 0.0
        self._wall0 = time.perf_counter()

    def __call__(self, t: float, m: Mission) -> None:
        if t + 1e-9 >= self._next:
            self._next = t + self.every_s
            self.take(t)

    def take(self, t: float) -> None:
        mi = self.proc.memory_info()
        main, main_anon = mi.rss / 2**20, (mi.rss - mi.shared) / 2**20
        kids = kids_anon = 0.0
        for c in self.proc.children(recursive=True):
            try:
                ci = c.memory_info()
            except psutil.Error:
                continue
            kids += ci.rss / 2**20
            kids_anon += (ci.rss - ci.shared) / 2**20
        self.rows.append((t, time.perf_counter() - self._wall0, main, kids, main_anon, kids_anon))
        print(
            f"  t {t:7.0f} s  wall {self.rows[-1][1]:7.0f} s  rss {main:7.1f} MB (anonymous {main_anon:6.1f})  "
            f"worker {kids:6.1f} MB (anonymous {kids_anon:6.1f})",
            flush=True,
        )


def growth_mb_per_h(t_s: np.ndarray, mb: np.ndarray) -> float:
    """Least-squares slope (MB per simulated hour) over the second half of the samples."""
    h = len(t_s) // 2
    if len(t_s) - h < 3:
        return math.nan
    return float(np.polyfit(t_s[h:] / 3600.0, mb[h:], 1)[0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration-s", type=float, default=3600.0)
    ap.add_argument("--sample-s", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("runs/soak"))
    a = ap.parse_args()
    if not (math.isfinite(a.duration_s) and a.duration_s > 60.0):
        print("soak.py: --duration-s must be a number of seconds > 60", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    cfg = preset_config("flight")
    faults = schedule(a.duration_s)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, faults=faults))
    world = builtin_world("hallways")
    route = laps(a.duration_s, cfg.mission.cruise_speed_mps)
    assert world.start_xyz_yaw is not None
    start = (float(route[0, 0]), float(route[0, 1]), HEIGHT_M, world.start_xyz_yaw[3])
    sampler = MemorySampler(a.sample_s)
    print(f"soak: {a.duration_s:.0f} s in hallways, {len(faults)} faults, sampling every {a.sample_s:g} s", flush=True)
    w0 = time.perf_counter()
    m, res = run_mission(world, cfg, default_model(), start, a.seed, a.duration_s, route_xyz=route, observer=sampler)
    wall = time.perf_counter() - w0
    sampler.take(m.t_s)
    rows = np.array(sampler.rows)
    with (a.out / "soak.csv").open("w") as f:
        f.write("t_s,wall_s,rss_main_mb,rss_worker_mb,anon_main_mb,anon_worker_mb\n")
        for t, w, r1, r2, a1, a2 in rows:
            f.write(f"{t:.1f},{w:.1f},{r1:.2f},{r2:.2f},{a1:.2f},{a2:.2f}\n")
    est = np.array(m.stack.log.position_m).reshape(-1, 3)
    t_est = np.array(m.stack.log.t_s)
    err = np.linalg.norm(est[:, :2] - interpolate_truth(res.stamps_s, res.positions_m, t_est)[:, :2], axis=1)
    kinds = [k for _, k, _ in m.events]
    alive = rows[:, 3] > 0.0
    summary = {
        "simulated_s": m.t_s,
        "wall_s": wall,
        "ended": m.ended,
        "reason": m.reason,
        "collisions": int(res.collision is not None),
        "faults": len(faults),
        "failsafe_events": len(kinds),
        "holds": kinds.count("failsafe_hold"),
        "resumes": kinds.count("failsafe_resume"),
        "lands": kinds.count("failsafe_land"),
        "est_error_mean_m": float(err.mean()),
        "est_error_max_m": float(err.max()),
        "rss_start_mb": float(rows[0, 2]),
        "rss_end_mb": float(rows[-1, 2]),
        "rss_peak_mb": float(rows[:, 2].max()),
        "rss_growth_second_half_mb_per_h": growth_mb_per_h(rows[:, 0], rows[:, 2]),
        "anon_growth_second_half_mb_per_h": growth_mb_per_h(rows[:, 0], rows[:, 4]),
        "worker_rss_peak_mb": float(rows[:, 3].max()),
        # The worker lives until its crash: its growth over the second half of its life.
        "worker_anon_growth_mb_per_h": growth_mb_per_h(rows[alive, 0], rows[alive, 5]),
    }
    print("\n| quantity | value |\n|---|---|")
    for k, v in summary.items():
        print(f"| {k} | {v:.2f} |" if isinstance(v, float) else f"| {k} | {v} |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(rows[:, 0] / 60.0, rows[:, 2], label="flight process")
    ax.plot(rows[:, 0] / 60.0, rows[:, 3], label="SLAM worker")
    ax.plot(rows[:, 0] / 60.0, rows[:, 4], "--", color="C0", label="flight process, anonymous")
    ax.plot(rows[:, 0] / 60.0, rows[:, 5], "--", color="C1", label="SLAM worker, anonymous")
    ax.set_xlabel("simulated time (min)")
    ax.set_ylabel("RSS (MB)")
    ax.set_title(f"soak, hallways: {m.t_s / 60:.0f} min simulated in {wall / 60:.0f} min, {len(faults)} faults")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(a.out / "soak.png", dpi=110)
    print(f"wrote {a.out / 'soak.csv'} and {a.out / 'soak.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
