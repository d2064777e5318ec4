"""Benchmark: the paper's §5.2 experiment - 60 s of waypoint flight in `room` on onboard
sensors only (scan matcher + IMU in the EKF, LQR control, no SLAM), over several seeds.

Targets (issue 4, the paper's numbers): mean position error <= 1.5 cm, mean velocity
error <= 0.02 m/s, velocity error std <= 0.025 m/s; NEES of (p, v) (6 dof) inside its 95%
chi-square bounds for >= 90% of the run; no collision; the whole loop >= 10x real time.
The NEES mean (6 if consistent) and the fractions below and above the bounds are printed
too: below means the filter claims less than it knows, above more.

Run: `.venv/bin/python benchmarks/ekf_room.py [--seeds 5] [--repeats 3] [--duration 60] [--out runs/ekf_room] [--log]`
(seeds 1..N; `--log` also writes each run's flight.log, whose text output is not part of
the real-time loop but costs ~10% of the wall time).

`--calibrate` instead measures the scan-matcher odometry's error against the laser's true
pose on flights with seeds `--first-seed`.. (default 11..18, never the benchmark's 1..5)
and prints the statistics the EKF's odometry-drift model is calibrated from
(the ``flight`` preset's ``onboard.ekf``, hoverfly/presets/flight.yaml, docs/estimation.md):
the white noise of a match (std of
scan-to-scan changes / sqrt 2) against the matcher's reported std, the semivariogram of
the error's 0.5 s means against the distance moved with a Gauss-Markov fit, the change of
the error across each new keyframe, and the per-axis NEES ratio (mean e^2 / var) of the
filter as configured.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from hoverfly.config import build_config, preset_config
from hoverfly.eval.estimation import interpolate_truth
from hoverfly.eval.flight import flight_metrics
from hoverfly.pipelines.fly import FlyResult, fly_mission, run_fly
from hoverfly.transform import rot_from_rpy, se2_compose, se2_inverse, wrap_angle
from hoverfly.world.builtin import builtin_world

COLS = [
    "pos_error_mean_m",
    "pos_error_max_m",
    "vel_error_mean_mps",
    "vel_error_std_mps",
    "nees_fraction_in_bounds",
    "nees_mean",
    "nees_fraction_below",
    "nees_fraction_above",
    "yaw_error_mean_rad",
    "distance_m",
    "keyframes",
    "poses_gated",
    "collisions",
    "realtime_factor",
]
TARGETS = {
    "pos_error_mean_m": (0.015, max, "<="),
    "vel_error_mean_mps": (0.02, max, "<="),
    "vel_error_std_mps": (0.025, max, "<="),
    "nees_fraction_in_bounds": (0.90, min, ">="),
    "realtime_factor": (10.0, min, ">="),
    "collisions": (0, max, "<="),
}


def benchmark(a: argparse.Namespace) -> int:
    world = builtin_world("room")
    cfg = build_config("flight", overrides={"onboard.controller": a.controller})
    # Warm-up (not timed, not scored): numba loads its cached kernels on first use, inside the first flight.
    fly_mission(world, cfg, seed=0, duration_s=1.0)
    rows = []
    for seed in range(1, a.seeds + 1):
        out = a.out / f"seed{seed}"
        out.mkdir(parents=True, exist_ok=True)
        m = run_fly(world, out, cfg, seed=seed, duration_s=a.duration, quiet=True, write_log=a.log)
        # The flight is deterministic for its seed; only its wall time varies (a shared 2-core VM moves it by
        # +-20 %): the real-time factor is the median over ``--repeats`` runs of the same flight.
        rts = [float(m["realtime_factor"])]
        for _ in range(a.repeats - 1):
            again = run_fly(world, out, cfg, seed=seed, duration_s=a.duration, quiet=True, write_log=a.log)
            if again.get("pos_error_mean_m") != m.get("pos_error_mean_m"):
                raise RuntimeError(f"seed {seed}: a repeated flight differs from the first; flights must be repeatable")
            rts.append(float(again["realtime_factor"]))
        m["realtime_factor"] = statistics.median(rts)
        m["realtime_factor_runs"] = rts
        rows.append(m)
        print(
            f"seed {seed}: " + ", ".join(f"{c}={m.get(c, float('nan')):.4g}" for c in COLS) + f" (runs {rts})",
            flush=True,
        )
    print(
        f"\n§5.2 experiment: {a.duration:.0f} s waypoint flight in room, seeds 1-{a.seeds}, controller {a.controller}"
        f"{', flight.log written' if a.log else ''}"
    )
    print(f"{'metric':26s} {'mean':>9s} {'worst':>9s} {'target':>9s}  met")
    ok_all = True
    for c in COLS:
        vals = [float(r.get(c, float("nan"))) for r in rows]
        mean = statistics.fmean(vals)
        if c in TARGETS:
            tgt, worst_fn, op = TARGETS[c]
            worst = worst_fn(vals)
            ok = worst <= tgt if op == "<=" else worst >= tgt
            ok_all &= ok
            print(f"{c:26s} {mean:9.4f} {worst:9.4f} {op}{tgt:8.3g}  {'yes' if ok else 'NO'}")
        else:
            print(f"{c:26s} {mean:9.4f} {max(vals):9.4f}")
    print(f"all targets met on every seed: {'yes' if ok_all else 'NO'}")
    return 0


def odometry_errors(r: FlyResult) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scan stamps (K,), the matcher's world pose error (K, 3) (its odometry frame anchored at the true
    first scan), the laser's true planar pose (K, 3), the matcher's covariances (K, 3, 3), keyframe flags."""
    res, log = r.flight, r.stack.scan_log
    t = np.array(log.t_s)
    yaw_u = np.unwrap(res.rpy_rad[:, 2])
    p = interpolate_truth(res.stamps_s, res.positions_m, t)
    rp = interpolate_truth(res.stamps_s, res.rpy_rad[:, :2], t)
    yaw = np.interp(t, res.stamps_s, yaw_u)
    off = np.array(r.stack.cfg.sim.laser.offset_body_m)
    truth = np.array(
        [
            [pk[0] + o[0], pk[1] + o[1], yk]
            for pk, yk, o in ((p[k], yaw[k], rot_from_rpy(rp[k, 0], rp[k, 1], yaw[k]) @ off) for k in range(len(t)))
        ]
    )
    z = np.array(log.pose_xyt)
    anchor = se2_compose(truth[0], se2_inverse(z[0]))
    err = se2_compose(anchor, z) - truth
    err[:, 2] = wrap_angle(err[:, 2])
    return t, err, truth, np.array(log.covariance), np.array(log.new_keyframe)


def calibrate(a: argparse.Namespace) -> int:
    world = builtin_world("room")
    cfg = preset_config("flight")
    lags = np.array([0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0])
    white, reported, nwhite, jumps, ratios = [], [], [], [], []
    vg: list[list[np.ndarray]] = [[] for _ in lags]
    k_avg = 20  # scans in a "slow" mean (0.5 s)
    seeds = list(range(a.first_seed, a.first_seed + a.seeds))
    for seed in seeds:
        r = fly_mission(world, cfg, seed=seed, duration_s=a.duration)
        m = flight_metrics(r.flight, r.stack, len(r.waypoints_m), r.reference.reached)
        _, err, truth, cov, kf = odometry_errors(r)
        e, c = err[1:], cov[1:]
        d = np.diff(e, axis=0)
        white.append(np.std(d, axis=0) / math.sqrt(2.0))
        var = np.array([np.diag(ck) for ck in c])
        reported.append(np.sqrt(np.median(var, axis=0)))
        nwhite.append(np.mean(d**2 / (2.0 * var[1:]), axis=0))
        slow = np.array([np.convolve(e[:, i], np.ones(k_avg) / k_avg, mode="same") for i in range(3)]).T[k_avg:-k_avg]
        tr = truth[1:][k_avg:-k_avg]
        dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(tr[:, :2], axis=0).T))])
        for j, lag in enumerate(lags):
            idx = np.searchsorted(dist, dist + lag)
            i0 = np.flatnonzero(idx < len(dist))[::3]
            vg[j].append(slow[idx[i0]] - slow[i0])
        for i in np.flatnonzero(kf[1:]) + 1:
            if k_avg < i < len(e) - k_avg - 1:
                jumps.append(e[i : i + k_avg].mean(axis=0) - e[i - k_avg - 1 : i - 1].mean(axis=0))
        log = r.stack.log
        tl = np.array(log.t_s)
        k0 = int(np.searchsorted(tl, 0.1))
        ep = np.array(log.position_m)[k0:] - interpolate_truth(r.flight.stamps_s, r.flight.positions_m, tl[k0:])
        ev = np.array(log.velocity_mps)[k0:] - interpolate_truth(r.flight.stamps_s, r.flight.velocities_mps, tl[k0:])
        cv = np.diagonal(np.array(log.cov_posvel)[k0:], axis1=1, axis2=2)
        ratio = np.mean(np.hstack([ep, ev]) ** 2 / cv, axis=0)
        ratios.append(ratio)
        print(
            f"seed {seed}: odometry |e_xy| mean {np.hypot(e[:, 0], e[:, 1]).mean() * 1e3:.2f} mm, "
            f"|e_yaw| mean {math.degrees(np.abs(e[:, 2]).mean()):.3f} deg, keyframes {int(kf.sum()) + 1}; "
            f"EKF NEES in bounds {m['nees_fraction_in_bounds']:.3f}, mean {m['nees_mean']:.2f}, "
            f"e^2/var (x y z vx vy vz) {np.round(ratio, 2).tolist()}",
            flush=True,
        )
    w, rep, nw = np.mean(white, axis=0), np.mean(reported, axis=0), np.mean(nwhite, axis=0)
    print(f"\nodometry calibration, {a.duration:.0f} s flights in room, seeds {seeds[0]}-{seeds[-1]}")
    print(f"white noise of a match:  x {w[0] * 1e3:.2f} mm, y {w[1] * 1e3:.2f} mm, yaw {math.degrees(w[2]):.4f} deg")
    print(
        f"matcher's reported std:  x {rep[0] * 1e3:.2f} mm, y {rep[1] * 1e3:.2f} mm, yaw {math.degrees(rep[2]):.4f} deg"
    )
    print(f"white variance / reported: {np.round(nw, 3).tolist()} (mean {nw.mean():.3f}: pose_covariance_scale)")
    g = np.array([0.5 * np.mean(np.vstack(v) ** 2, axis=0) for v in vg])
    resid = w**2 / k_avg
    print("semivariogram of the 0.5 s means:  lag m | x mm^2 | y mm^2 | yaw (1e-4 deg^2)")
    for j, lag in enumerate(lags):
        print(
            f"  {lag:5.2f} | {g[j, 0] * 1e6:6.3f} | {g[j, 1] * 1e6:6.3f} | "
            f"{math.degrees(math.sqrt(g[j, 2])) ** 2 * 1e4:6.3f}"
        )
    for ax, name, unit, f in ((0, "x", "mm", 1e3), (1, "y", "mm", 1e3), (2, "yaw", "deg", 180.0 / math.pi)):
        scale = g[-1, ax]

        def res(p: np.ndarray, ax: int = ax, scale: float = scale) -> np.ndarray:
            return np.asarray((g[:, ax] - (resid[ax] + p[0] * (1.0 - np.exp(-lags / p[1])))) / scale)

        fit = least_squares(res, [scale, 2.0], bounds=([0.0, 0.05], [1.0, 100.0])).x
        print(f"Gauss-Markov fit {name}: stationary std {math.sqrt(fit[0]) * f:.4f} {unit}, length {fit[1]:.2f} m")
    jm = np.array(jumps)
    if len(jm):
        rms = np.sqrt(np.mean(jm**2, axis=0))
        print(
            f"error change across {len(jm)} keyframes (rms of 0.5 s means after minus before): "
            f"x {rms[0] * 1e3:.2f} mm, "
            f"y {rms[1] * 1e3:.2f} mm, yaw {math.degrees(rms[2]):.4f} deg"
        )
    print(f"EKF e^2/var per axis (x y z vx vy vz), mean over seeds: {np.round(np.mean(ratios, axis=0), 2).tolist()}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="number of seeds (benchmark: 1..N)")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=Path("runs/ekf_room"))
    ap.add_argument("--controller", choices=["lqr", "proportional"], default="lqr")
    ap.add_argument("--log", action="store_true", help="also write each run's flight.log")
    ap.add_argument("--repeats", type=int, default=3, help="runs per seed; the real-time factor is their median")
    ap.add_argument("--calibrate", action="store_true", help="measure the odometry's drift statistics instead")
    ap.add_argument("--first-seed", type=int, default=11, help="first calibration seed (never 1..5)")
    a = ap.parse_args()
    if a.calibrate:
        if a.first_seed <= 5:
            ap.error("--first-seed must be > 5: seeds 1-5 are the benchmark's, not for calibration")
        return calibrate(a)
    return benchmark(a)


if __name__ == "__main__":
    sys.exit(main())
