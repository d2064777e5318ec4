"""``hoverfly sysid``: an excitation flight with motion-capture truth, the fit of paper eq. 1
and eq. 2 (Bachrach, He, Roy §4), and a run folder with the model, a fit plot and metrics.

The flight needs no laser: the laser is thinned to 3 beams at 1 Hz so the flight runs
several times faster (it does not touch the dynamics or the mocap).  Mocap noise is
applied to the truth samples with the configured :class:`~hoverfly.config.MocapConfig`
(the same model as :class:`hoverfly.sim.sensors.Mocap`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly import signals
from hoverfly.config import HoverflyConfig, dump_config, with_run
from hoverfly.control.controller import Controller, DelayedTruthPilot
from hoverfly.control.model import AXES, save_model, true_small_angle_model
from hoverfly.control.sysid import (
    Excitation,
    ExcitationPilot,
    SysIdConfig,
    SysIdData,
    SysIdResult,
    gain_errors,
    identify,
    mocap_derivatives,
    model_metrics,
)
from hoverfly.messages import Setpoint
from hoverfly.rundir import write_metrics
from hoverfly.sim.config import SimConfig
from hoverfly.sim.simulate import FlightResult, simulate_flight
from hoverfly.world.model import World

FloatArray = NDArray[np.float64]


def mocap_only(sim: SimConfig) -> SimConfig:
    """``sim`` with the laser thinned to 3 beams at 1 Hz (a mocap flight does not need it)."""
    laser = dataclasses.replace(sim.laser, beams=3, deflected_beams=0, rate_hz=1.0)
    return dataclasses.replace(sim, laser=laser)


def fly_excitation(
    world: World, sim: SimConfig, cfg: SysIdConfig, duration_s: float, seed: int = 0
) -> tuple[SysIdData, FlightResult]:
    """Fly the excitation in ``world`` from its start (x, y) at ``cfg.hover_height_m``;
    return the identification data (noisy mocap, differentiated) and the flight."""
    if world.start_xyz_yaw is None:
        raise ValueError(f"world {world.name!r} declares no start pose")
    x, y, _, yaw = world.start_xyz_yaw
    start = np.array([x, y, cfg.hover_height_m])
    exc = Excitation(cfg, duration_s, seed)
    pilot = ExcitationPilot(cfg, sim.vehicle, start, yaw, exc)
    res = simulate_flight(
        world,
        mocap_only(sim),
        pilot,
        duration_s,
        seed,
        (x, y, cfg.hover_height_m, yaw),
        stop_when=lambda: signals.stop_or(False),
    )
    if res.collision is not None:
        raise RuntimeError(
            f"sysid excitation flight hit {res.collision.what} at t = {res.collision.stamp_s:.1f} s in {world.name!r}; "
            "lower the excitation amplitudes or fly in a larger world"
        )
    n = min(len(res.stamps_s), len(pilot.t_s))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 977]))
    m = sim.mocap
    p = res.positions_m[:n] + m.position_noise_std_m * rng.standard_normal((n, 3))
    rpy = res.rpy_rad[:n] + m.angle_noise_std_rad * rng.standard_normal((n, 3))
    data = mocap_derivatives(res.stamps_s[:n], p, rpy, pilot.u[:n], cfg, pilot.excitation_u[:n])
    return data, res


def sysid_metrics(result: SysIdResult, truth_vehicle: Any) -> dict[str, Any]:
    """Flat metrics of an identification (see docs/control.md for every key)."""
    truth = true_small_angle_model(truth_vehicle)
    m: dict[str, Any] = {}
    m.update(model_metrics(result.model, damping=False))
    # Yaw is an eq. 2 model: its k2 belongs with it.
    m["k2_yaw"] = result.model.yaw.k2
    m["k2_yaw_stderr"] = result.model.yaw.k2_stderr
    eq2 = result.eq2
    for a in AXES:
        ax = eq2.axis(a)
        m[f"k1_{a}"] = ax.k
        m[f"k1_{a}_stderr"] = ax.k_stderr
        m[f"k2_{a}"] = ax.k2
        m[f"k2_{a}_stderr"] = ax.k2_stderr
        m[f"b_{a}_eq2"] = ax.b
    if result.eq2_iv is not None:
        for a in AXES:
            ax = result.eq2_iv.axis(a)
            m[f"k1_{a}_iv"] = ax.k
            m[f"k1_{a}_iv_stderr"] = ax.k_stderr
            m[f"k2_{a}_iv"] = ax.k2
            m[f"k2_{a}_iv_stderr"] = ax.k2_stderr
    for a in AXES:
        raw = result.eq1_raw.axis(a) if a != "yaw" else result.eq2_raw.axis(a)
        m[f"k_{a}_raw"] = raw.k
        m[f"k_{a}_raw_stderr"] = raw.k_stderr
    m["k_yaw_eq1"] = result.eq1.yaw.k
    m["k_yaw_eq1_stderr"] = result.eq1.yaw.k_stderr
    for a in AXES:
        m[f"true_k_{a}"] = truth.axis(a).k
    errs = gain_errors(result.model, truth)
    raw_model = dataclasses.replace(result.eq1_raw, yaw=result.eq2_raw.yaw)
    errs_raw = gain_errors(raw_model, truth)
    for a in AXES:
        m[f"gain_error_rel_{a}"] = errs[a]
        m[f"gain_error_rel_{a}_raw"] = errs_raw[a]
    m["gain_error_max_rel"] = errs["max"]
    m["gain_error_max_rel_raw"] = errs_raw["max"]
    m["true_k2_drag"] = -truth_vehicle.drag_per_s
    m["samples"] = result.samples
    return m


def run_sysid(
    out: Path,
    cfg: HoverflyConfig,
    world: World | None = None,
    quiet: bool = False,
    **run: Any,
) -> dict[str, Any]:
    """Fly the excitation (``cfg.sysid``) for ``run.duration_s`` (default 60 s), fit the model, and write
    ``out``/{config.yaml, model.yaml, sysid_fit.png, metrics.json}; ``world`` defaults to ``cfg.sysid.world``."""
    t_wall = time.perf_counter()
    cfg = with_run(cfg, command="sysid", **run)
    seed, duration_s = cfg.run.seed, cfg.run.duration_s or 60.0
    scfg = cfg.sysid
    out.mkdir(parents=True, exist_ok=True)
    dump_config(cfg, out / "config.yaml")
    if world is None:
        from hoverfly.world.resolve import resolve_world

        world = resolve_world(scfg.world)
    metrics: dict[str, Any] = {"world": world.name, "seed": seed, "ended": "crashed"}
    if not quiet:
        print(f"hoverfly: sysid excitation flight in {world.name!r}, {duration_s:.0f} s (seed {seed}) -> {out}",
              file=sys.stderr)  # fmt: skip
    try:
        data, res = fly_excitation(world, cfg.sim, scfg, duration_s, seed)
        result = identify(data, scfg)
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        write_metrics(out, metrics)
        raise
    save_model(result.model, out / "model.yaml")
    metrics.update(sysid_metrics(result, cfg.sim.vehicle))
    metrics.update(
        {
            "ended": signals.ended() if res.interrupted else "complete",
            "duration_s": res.duration_s,
            "flight_wall_s": res.wall_s,
        }
    )
    plot_sysid_fit(result, data.dt_s, out / "sysid_fit.png")
    metrics["wall_s"] = time.perf_counter() - t_wall
    write_metrics(out, metrics)
    return metrics


_UNITS = {"pitch": "x_b'' (m/s²)", "roll": "y_b'' (m/s²)", "thrust": "z'' (m/s²)", "yaw": "yaw'' (rad/s²)"}


def plot_sysid_fit(result: SysIdResult, dt_s: float, path: Path, window_s: float = 10.0) -> None:
    """Measured against predicted accelerations per axis (a ``window_s`` stretch) and the residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(4, 2, figsize=(12, 10), gridspec_kw={"width_ratios": [3, 1]})
    for i, a in enumerate(AXES):
        f = result.fits[a]
        n = len(f.measured)
        k = min(n, max(2, round(window_s / dt_s)))
        i0 = (n - k) // 2
        t = np.arange(k) * dt_s
        ax = axs[i, 0]
        ax.plot(t, f.measured[i0 : i0 + k], lw=1.0, label="measured (mocap, Savitzky-Golay)")
        ax.plot(t, f.predicted[i0 : i0 + k], lw=1.0, ls="--", label="model")
        ax.plot(t, (f.measured - f.predicted)[i0 : i0 + k], lw=0.6, color="0.5", label="residual")
        m = f.model
        eq = "eq. 2" if f.damping else "eq. 1"
        title = f"{a}: {eq}, k = {m.k:.3f} ± {m.k_stderr:.3f}, b = {m.b:.3f}"
        if f.damping:
            title += f", k2 = {m.k2:.3f}"
        title += f"  (delay {m.delay_s * 1e3:.0f} ms, lag {m.lag_s * 1e3:.0f} ms)"
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(_UNITS[a])
        if i == 0:
            ax.legend(fontsize=7, loc="upper right")
        r = f.measured - f.predicted
        axs[i, 1].hist(r, bins=60, color="0.4")
        axs[i, 1].set_title(f"residual std {np.std(r):.3f}", fontsize=9)
    axs[-1, 0].set_xlabel("time in window (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------- the §3.2 experiment: P against LQR under delay


def open_world(ceiling_m: float = 12.0) -> World:
    """An empty world (floor and ceiling only) for control experiments that may diverge."""
    return World("open", (), 0.0, ceiling_m, (0.0, 0.0, 0.5 * ceiling_m, 0.0), "empty: floor and ceiling only")


@dataclass(frozen=True)
class StepResponse:
    """A step flight: t_s (N,) from the step, the truth position (N, 3), the target (3,), and
    the step metrics along the step axis (x): see :func:`step_metrics`."""

    t_s: FloatArray
    positions_m: FloatArray
    target_m: FloatArray
    metrics: dict[str, float]
    collision: str = ""


def step_metrics(
    t_s: FloatArray, x_m: FloatArray, start_m: float, target_m: float, band_m: float = 0.05
) -> dict[str, float]:
    """Step-response numbers of x (N,) from start to target, over t_s (N,) from the step.

    overshoot_pct: max excursion past the target, in % of the step; settling_s: last time
    |x - target| > band_m (nan if it never settles by the end); rms_error_m over the whole
    record; amplitude_late_m: half the peak-to-peak of x over the last quarter; growth: that
    amplitude over the one of the second quarter (> 1: growing oscillation).
    """
    step = target_m - start_m
    err = x_m - target_m
    past = (x_m - target_m) * np.sign(step)
    overshoot = max(0.0, float(np.max(past))) / abs(step) * 100.0
    out = np.flatnonzero(np.abs(err) > band_m)
    settling = math.nan if len(out) and out[-1] == len(err) - 1 else (float(t_s[out[-1] + 1]) if len(out) else 0.0)
    n = len(x_m)
    q2 = x_m[n // 4 : n // 2]
    q4 = x_m[3 * n // 4 :]
    a2 = 0.5 * float(np.ptp(q2)) if len(q2) else math.nan
    a4 = 0.5 * float(np.ptp(q4)) if len(q4) else math.nan
    return {
        "overshoot_pct": overshoot,
        "settling_s": settling,
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "max_error_late_m": float(np.max(np.abs(err[3 * n // 4 :]))) if n else math.nan,
        "amplitude_late_m": a4,
        "growth": a4 / a2 if a2 > 1e-9 else math.nan,
    }


def fly_step_response(
    controller: Controller,
    sim: SimConfig,
    delay_s: float,
    step_m: float = 1.0,
    duration_s: float = 20.0,
    seed: int = 0,
    world: World | None = None,
    hover_height_m: float = 2.0,
) -> StepResponse:
    """Hover at the world start (at ``hover_height_m``), then fly ``controller`` on the truth
    delayed by ``delay_s`` to a setpoint ``step_m`` ahead in world x, for ``duration_s``.

    The flight starts at rest at the old position, so t = 0 is the step.  A flight that hits
    something ends there (``collision`` names what); the metrics then cover what was flown.
    """
    world = world or open_world()
    if world.start_xyz_yaw is None:
        raise ValueError(f"world {world.name!r} declares no start pose")
    x0, y0, _, yaw0 = world.start_xyz_yaw
    target = np.array([x0 + step_m, y0, hover_height_m])
    pilot = DelayedTruthPilot(controller, Setpoint(0.0, target, yaw0), delay_s)
    res = simulate_flight(world, mocap_only(sim), pilot, duration_s, seed, (x0, y0, hover_height_m, yaw0))
    t = res.stamps_s - res.stamps_s[0]
    m = step_metrics(t, res.positions_m[:, 0], x0, float(target[0]))
    m["height_rms_error_m"] = float(np.sqrt(np.mean((res.positions_m[:, 2] - hover_height_m) ** 2)))
    m["flown_s"] = float(t[-1]) if len(t) else 0.0
    what = res.collision.what if res.collision is not None else ""
    return StepResponse(t, res.positions_m, target, m, what)
