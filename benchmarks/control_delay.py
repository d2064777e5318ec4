"""Benchmark: paper §3.2, proportional control against LQR under sensor delay.

Fits the model by system identification (a 60 s excitation flight, seed 0, as
`hoverfly sysid` does), then flies a 1 m step in an empty world with each controller fed
the truth state ``delay`` seconds late (as an estimator would deliver it), for 20 s.
Prints overshoot, 5 cm settling time, RMS error, late oscillation amplitude and its
growth; writes docs/img/control_p_vs_lqr.png; times the controllers (median of repeats).

``--sysid-seeds N`` also repeats the identification over N seeds and prints the fitted
gains with their spread against their reported standard errors.

Run: `.venv/bin/python benchmarks/control_delay.py [--sysid-seeds 6]`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from hoverfly.config import HoverflyConfig
from hoverfly.control.controller import PositionController, ProportionalController
from hoverfly.control.model import AXES, LinearModel, true_small_angle_model
from hoverfly.control.sysid import gain_errors, identify
from hoverfly.messages import Setpoint, StateEstimate
from hoverfly.pipelines.sysid import StepResponse, fly_excitation, fly_step_response
from hoverfly.world.builtin import builtin_world

DELAYS_S = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4)
DURATION_S = 20.0
PLOT = Path(__file__).resolve().parents[1] / "docs" / "img" / "control_p_vs_lqr.png"
CFG = HoverflyConfig()  # the defaults, as `hoverfly sysid` runs: cfg.sim, cfg.sysid, cfg.onboard.lqr


def fitted_model(seed: int = 0, duration_s: float = 60.0) -> LinearModel:
    cfg = CFG.sysid
    data, _ = fly_excitation(builtin_world(cfg.world), CFG.sim, cfg, duration_s, seed)
    return identify(data, cfg).model


def controllers(model: LinearModel) -> dict[str, PositionController]:
    return {
        "P": ProportionalController(model, CFG.onboard.lqr),
        "LQR": PositionController(model, CFG.onboard.lqr),
        "LQR+lag": PositionController(model, dataclasses.replace(CFG.onboard.lqr, lag_augmented=True)),
    }


def time_controller(ctl: PositionController, repeats: int = 5, n: int = 20000) -> float:
    est = StateEstimate(
        1.0, np.array([0.1, 0.2, 1.0]), np.array([0.1, 0.0, 0.0]), np.zeros(3), 0.3, 0.0, np.zeros((8, 8))
    )
    sp = Setpoint(1.0, np.array([1.0, 0.0, 1.2]), 0.0)
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            ctl.command(est, sp)
        runs.append((time.perf_counter() - t) / n)
    return statistics.median(runs) * 1e6


def plot(results: dict[tuple[float, str], StepResponse], delays: tuple[float, ...], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, len(delays), figsize=(6 * len(delays), 7), sharex=True)
    styles = {"P": ("tab:red", "-"), "LQR": ("tab:blue", "-"), "LQR+lag": ("tab:green", "--")}
    for j, d in enumerate(delays):
        for row, names in ((0, ("P", "LQR", "LQR+lag")), (1, ("LQR", "LQR+lag"))):
            ax = axs[row, j]
            for name in names:
                r = results[(d, name)]
                c, ls = styles[name]
                ax.plot(r.t_s, r.positions_m[:, 0] - r.positions_m[0, 0], color=c, ls=ls, lw=1.2, label=name)
            ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
            if row == 1:
                ax.axhspan(0.95, 1.05, color="0.9", zorder=0)
                ax.set_ylim(-0.1, 1.3)
            ax.set_ylabel("x from start (m)")
            ax.grid(alpha=0.3)
        axs[0, j].set_title(f"1 m step, state {d * 1e3:.0f} ms late (+ vehicle's own ~160 ms lag)")
        axs[0, j].legend(loc="upper left")
        axs[1, j].set_title("zoom: LQR settles (grey band: 5 cm)", fontsize=9)
        axs[1, j].set_xlabel("time since step (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def sysid_spread(seeds: int) -> None:
    truth = true_small_angle_model(CFG.sim.vehicle)
    cfg = CFG.sysid
    rows = []
    t0 = time.perf_counter()
    for seed in range(seeds):
        data, _ = fly_excitation(builtin_world(cfg.world), CFG.sim, cfg, 60.0, seed)
        r = identify(data, cfg)
        row = [r.model.axis(a).k for a in AXES] + [r.model.axis(a).k_stderr for a in AXES]
        row += [r.eq2.axis(a).k2 for a in AXES[:3]] + [r.eq2.axis(a).k2_stderr for a in AXES[:3]]
        assert r.eq2_iv is not None
        row += [r.eq2_iv.axis(a).k2 for a in AXES[:3]] + [gain_errors(r.model, truth)["max"]]
        rows.append(row)
    a = np.array(rows)
    print(f"\nsysid over {seeds} seeds, 60 s excitation in room each ({time.perf_counter() - t0:.1f} s wall)")
    print(f"{'axis':8s} {'true k':>9s} {'mean k':>9s} {'std k':>8s} {'mean stderr':>12s} {'mean rel err':>13s}")
    for i, ax in enumerate(AXES):
        tk = truth.axis(ax).k
        print(
            f"{ax:8s} {tk:9.3f} {a[:, i].mean():9.3f} {a[:, i].std(ddof=1):8.3f} {a[:, 4 + i].mean():12.3f} "
            f"{abs(a[:, i].mean() - tk) / abs(tk) * 100:12.2f}%"
        )
    print(f"{'axis':8s} {'k2 (LS)':>9s} {'std':>8s} {'mean stderr':>12s} {'k2 (IV)':>9s} {'std':>8s}   truth -0.05")
    for i, ax in enumerate(AXES[:3]):
        print(
            f"{ax:8s} {a[:, 8 + i].mean():9.3f} {a[:, 8 + i].std(ddof=1):8.3f} {a[:, 11 + i].mean():12.3f} "
            f"{a[:, 14 + i].mean():9.3f} {a[:, 14 + i].std(ddof=1):8.3f}"
        )
    print(f"gain_error_max_rel: mean {a[:, -1].mean():.4f}, worst {a[:, -1].max():.4f} (target < 0.05)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sysid-seeds", type=int, default=0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    model = fitted_model()
    print(f"fitted model (60 s sysid, seed 0, {time.perf_counter() - t0:.1f} s):")
    for a in AXES:
        m = model.axis(a)
        print(f"  {a:7s} k = {m.k:8.3f} +- {m.k_stderr:.3f}  b = {m.b:7.3f}  k2 = {m.k2:7.3f}")
    sim = CFG.sim
    results: dict[tuple[float, str], StepResponse] = {}
    print(f"\n1 m step in x, {DURATION_S:.0f} s, truth state delayed; empty world")
    hdr = f"{'delay_ms':>8s} {'controller':10s} {'overshoot%':>10s} {'settle_s':>9s} {'rms_m':>7s}"
    print(hdr + f" {'late_amp_m':>10s} {'growth':>7s}  verdict")
    for d in DELAYS_S:
        for name, ctl in controllers(model).items():
            r = fly_step_response(ctl, sim, d, duration_s=DURATION_S)
            results[(d, name)] = r
            m = r.metrics
            if r.collision:
                verdict = f"crashed ({r.collision})"
            elif math.isnan(m["settling_s"]) and m["growth"] > 1.1:
                verdict = "diverges"
            elif math.isnan(m["settling_s"]) or m["amplitude_late_m"] > 0.05:
                verdict = "oscillates"
            else:
                verdict = "holds"
            print(
                f"{d * 1e3:8.0f} {name:10s} {m['overshoot_pct']:10.1f} {m['settling_s']:9.2f} {m['rms_error_m']:7.3f} "
                f"{m['amplitude_late_m']:10.3f} {m['growth']:7.2f}  {verdict}"
            )
    plot(results, (0.05, 0.1), PLOT)
    print(f"wrote {PLOT}")
    print("\ncontroller cost, median of 5 x 20000 calls:")
    for name, ctl in controllers(model).items():
        print(f"  {name:8s} {time_controller(ctl):6.1f} us per command")
    if args.sysid_seeds > 0:
        sysid_spread(args.sysid_seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
