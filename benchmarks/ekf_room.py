"""Benchmark: the paper's §5.2 experiment - 60 s of waypoint flight in `room` on onboard
sensors only (scan matcher + IMU in the EKF, LQR control, no SLAM), over several seeds.

Targets (issue 4, the paper's numbers): mean position error <= 1.5 cm, mean velocity
error <= 0.02 m/s, velocity error std <= 0.025 m/s; NEES inside its 95% bounds for >= 90%
of the run; the whole loop >= 10x real time.
Run: `.venv/bin/python benchmarks/ekf_room.py [--seeds 5] [--duration 60] [--out runs/ekf_room]`.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from hoverfly.commands.fly import run_fly
from hoverfly.config import HoverflyConfig
from hoverfly.world.builtin import builtin_world


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=Path("runs/ekf_room"))
    ap.add_argument("--controller", default="lqr")
    a = ap.parse_args()
    world = builtin_world("room")
    cfg = HoverflyConfig()
    cols = [
        "pos_error_mean_m",
        "pos_error_max_m",
        "vel_error_mean_mps",
        "vel_error_std_mps",
        "nees_fraction_in_bounds",
        "distance_m",
        "collisions",
        "realtime_factor",
    ]
    rows = []
    for seed in range(1, a.seeds + 1):
        out = a.out / f"seed{seed}"
        out.mkdir(parents=True, exist_ok=True)
        m = run_fly(world, out, cfg, seed=seed, duration_s=a.duration, controller=a.controller, quiet=True)
        rows.append(m)
        print(f"seed {seed}: " + ", ".join(f"{c}={m.get(c, float('nan')):.4g}" for c in cols), flush=True)
    print(f"\n§5.2 experiment: {a.duration:.0f} s waypoint flight in room, {a.seeds} seeds, controller {a.controller}")
    print(f"{'metric':26s} {'mean':>9s} {'worst':>9s} {'target':>9s}  met")
    targets = {
        "pos_error_mean_m": (0.015, max, "<="),
        "vel_error_mean_mps": (0.02, max, "<="),
        "vel_error_std_mps": (0.025, max, "<="),
        "nees_fraction_in_bounds": (0.90, min, ">="),
        "realtime_factor": (10.0, min, ">="),
        "collisions": (0, max, "<="),
    }
    ok_all = True
    for c in cols:
        vals = [float(r.get(c, float("nan"))) for r in rows]
        mean = statistics.fmean(vals)
        if c in targets:
            tgt, worst_fn, op = targets[c]
            worst = worst_fn(vals)
            ok = worst <= tgt if op == "<=" else worst >= tgt
            ok_all &= ok
            print(f"{c:26s} {mean:9.4f} {worst:9.4f} {op}{tgt:8.3g}  {'yes' if ok else 'NO'}")
        else:
            print(f"{c:26s} {mean:9.4f} {max(vals):9.4f}")
    print(f"all targets met on every seed: {'yes' if ok_all else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
