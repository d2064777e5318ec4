"""``hoverfly faults``: every injectable fault flown in a short mission, one run folder per run, and the table.

Each run is a mission (:func:`hoverfly.pipelines.explore.run_explore`) with one fault of
:data:`DEFAULT_FAULTS` in ``sim.faults``: a fixed route (``route``: SLAM, the map, the reactive check
and the failsafes run, no planning) or an exploration (``explore``).  The default set flies every
fault kind in ``room`` (a route out and back) and in ``hallways`` (an exploration).  The folder ``DIR``:

* ``config.yaml``: the configuration every run starts from (written first);
* ``<world>-<mission>-<fault>/``: each run's own folder (config.yaml with its fault, metrics.json,
  flight.log.bz2, estimate.tum, truth.tum, failsafe_events.csv, the map);
* ``faults.csv`` and ``faults.md``: one row per run: fault, world, mission, what the vehicle did
  (its failsafe events), how it ended, collisions, the estimate's error (mean and max, m), whether
  its folder is intact (:func:`check_run_folder`), wall time;
* ``metrics.json``: the summary (runs, collisions, failsafe landings, folders intact, ``ended``).

A Ctrl-C or SIGTERM stops after the run in progress (which writes its folder) and writes the rows
so far.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from hoverfly import signals
from hoverfly.config import HoverflyConfig, dump_config, load_config, with_run
from hoverfly.control.model import LinearModel
from hoverfly.io.flightlog import FLIGHT_LOG_NAME, FlightLogError, read_flight_log
from hoverfly.io.tum import TumFormatError, read_tum
from hoverfly.pipelines.explore import run_explore
from hoverfly.pipelines.fly import default_model, default_pattern
from hoverfly.progress import Progress
from hoverfly.rundir import write_metrics
from hoverfly.sim.config import FaultKind, FaultSpec
from hoverfly.validation import ConfigError
from hoverfly.world.model import World

FAULT_START_S = 8.0  # into the flight: the vehicle is on its way, SLAM has answered

# One fault per kind, sized as something that happens in a building (docs/failsafes.md), plus a laser
# dropout long enough to land on.  Angles in rad, accelerations in m/s^2.
DEFAULT_FAULTS: dict[str, FaultSpec] = {
    "laser_dropout": FaultSpec(FaultKind.LASER_DROPOUT, FAULT_START_S, 1.5),
    "laser_dropout_long": FaultSpec(FaultKind.LASER_DROPOUT, FAULT_START_S, math.inf),
    "laser_no_return": FaultSpec(FaultKind.LASER_NO_RETURN, FAULT_START_S, 8.0),
    "laser_blocked_sector": FaultSpec(
        FaultKind.LASER_BLOCKED_SECTOR, FAULT_START_S, 10.0, sector_min_rad=-0.8, sector_max_rad=0.8
    ),
    "imu_bias_jump": FaultSpec(
        FaultKind.IMU_BIAS_JUMP, FAULT_START_S, math.inf, accel_bias_mps2=(0.2, -0.1, 0.0), gyro_bias_radps=(0, 0, 0.01)
    ),
    "attitude_glitch": FaultSpec(FaultKind.ATTITUDE_GLITCH, FAULT_START_S, 2.0, roll_offset_rad=0.05),
    "gust": FaultSpec(FaultKind.GUST, FAULT_START_S, 1.5, accel_world_mps2=(0.8, 0.6, 0.0)),
    "thrust_loss": FaultSpec(FaultKind.THRUST_LOSS, FAULT_START_S, 0.5, thrust_fraction=0.7),
    "slam_stall": FaultSpec(FaultKind.SLAM_STALL, FAULT_START_S, 8.0),
    "slam_crash": FaultSpec(FaultKind.SLAM_CRASH, FAULT_START_S, 1.0),
    "slam_latency_spike": FaultSpec(FaultKind.SLAM_LATENCY_SPIKE, FAULT_START_S, 5.0, latency_s=4.0),
}
DEFAULT_WORLDS = (("room", "route"), ("hallways", "explore"))
MISSIONS = ("route", "explore")
COLUMNS = (
    "fault",
    "world",
    "mission",
    "vehicle_did",
    "ended",
    "collisions",
    "collision_what",
    "est_error_mean_m",
    "est_error_max_m",
    "duration_s",
    "log_intact",
    "run",
    "wall_s",
)


@dataclass(frozen=True)
class FaultRun:
    """One run of the suite: a named fault in a world, flown as a route or an exploration."""

    name: str
    fault: FaultSpec
    world: str
    mission: str

    @property
    def folder(self) -> str:
        return f"{self.world}-{self.mission}-{self.name}"


def parse_worlds(text: str | None) -> tuple[tuple[str, str], ...]:
    """``"room:route,hallways:explore"`` (the mission defaults to ``route``) to (world, mission) pairs."""
    if not text:
        return DEFAULT_WORLDS
    out = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        world, _, mission = part.partition(":")
        mission = mission or "route"
        if mission not in MISSIONS:
            raise ValueError(f"--worlds {part!r}: the mission after ':' must be one of {list(MISSIONS)}")
        out.append((world, mission))
    if not out:
        raise ValueError("--worlds: no world given (expected e.g. 'room:route,hallways:explore')")
    return tuple(out)


def parse_kinds(text: str | None) -> tuple[str, ...]:
    """``"laser_dropout,gust"`` to fault names of :data:`DEFAULT_FAULTS` (None: all of them)."""
    if not text:
        return tuple(DEFAULT_FAULTS)
    names = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [n for n in names if n not in DEFAULT_FAULTS]
    if bad or not names:
        raise ValueError(f"--faults {text!r}: unknown fault(s) {bad}; known: {', '.join(DEFAULT_FAULTS)}")
    return names


def plan_runs(worlds: tuple[tuple[str, str], ...], names: tuple[str, ...]) -> list[FaultRun]:
    return [FaultRun(n, DEFAULT_FAULTS[n], w, m) for w, m in worlds for n in names]


def check_run_folder(run: Path) -> str:
    """ "" when ``run`` holds a readable run (metrics.json with ``ended``, a config.yaml that loads, both
    trajectories with rows, and the flight log if one was written), else what is wrong."""
    try:
        metrics = json.loads((run / "metrics.json").read_text())
    except (OSError, ValueError) as e:
        return f"metrics.json: {e}"
    if not metrics.get("ended"):
        return "metrics.json has no 'ended'"
    try:
        load_config(run / "config.yaml")
    except (OSError, ConfigError, yaml.YAMLError) as e:
        return f"config.yaml: {e}"
    for name in ("estimate.tum", "truth.tum"):
        try:
            if read_tum(run / name).stamps_s.size == 0:
                return f"{name} is empty"
        except TumFormatError as e:
            return str(e)
    log = run / FLIGHT_LOG_NAME
    if log.exists():
        try:
            fl = read_flight_log(log)
        except (FlightLogError, OSError, EOFError) as e:
            return f"{FLIGHT_LOG_NAME}: {e}"
        if fl.truncated or (not fl.scans and not fl.imu):
            return f"{FLIGHT_LOG_NAME} is truncated or empty"
    return ""


def _row(r: FaultRun, metrics: dict[str, Any], intact: str, wall_s: float) -> dict[str, Any]:
    did = metrics.get("failsafe_events") or ""
    return {
        "fault": r.name,
        "world": r.world,
        "mission": r.mission,
        "vehicle_did": did if did else "flew on",
        "ended": metrics.get("ended", ""),
        "collisions": metrics.get("collisions", ""),
        "collision_what": metrics.get("collision_what", ""),
        "est_error_mean_m": metrics.get("pos_error_mean_m", math.nan),
        "est_error_max_m": metrics.get("pos_error_max_m", math.nan),
        "duration_s": metrics.get("duration_s", math.nan),
        "log_intact": "yes" if not intact else f"no: {intact}",
        "run": r.folder,
        "wall_s": wall_s,
    }


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.3f}"
    return str(v)


def write_tables(out: Path, rows: list[dict[str, Any]]) -> None:
    """``faults.csv`` and ``faults.md`` (atomically: a stop mid-write leaves the previous table)."""
    tmp = out / "faults.csv.tmp"
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for row in rows:
            w.writerow({k: _fmt(row[k]) for k in COLUMNS})
    tmp.replace(out / "faults.csv")
    cols = [c for c in COLUMNS if c not in ("run",)]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row[c]).replace("|", "/") for c in cols) + " |")
    tmp = out / "faults.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out / "faults.md")


def _route(world: World, cfg: HoverflyConfig, duration_s: float) -> Any:
    if world.start_xyz_yaw is None:
        raise ValueError(f"world {world.name!r} declares no start pose (a route starts there)")
    sx, sy = world.start_xyz_yaw[:2]
    m = cfg.mission
    return default_pattern(world, (sx, sy), m.height_m, duration_s, m.cruise_speed_mps, cfg.sim.vehicle.radius_m + 0.45)


def run_faults(
    out: Path,
    cfg: HoverflyConfig,
    worlds: tuple[tuple[str, str], ...] = DEFAULT_WORLDS,
    names: tuple[str, ...] = tuple(DEFAULT_FAULTS),
    duration_s: float = 30.0,
    model: LinearModel | None = None,
    quiet: bool = False,
    load_world: Any = None,
) -> dict[str, Any]:
    """Fly every fault of ``names`` in every (world, mission) of ``worlds`` for up to ``duration_s`` each;
    write ``out`` (module docstring) and return the summary metrics.  ``cfg.sim.faults`` must be empty (each
    run gets its own); ``load_world(name)`` resolves a world (default :func:`hoverfly.world.resolve.resolve_world`)."""
    if cfg.sim.faults:
        raise ValueError("hoverfly faults: the config already schedules faults (sim.faults); each run gets its own")
    if not (math.isfinite(duration_s) and duration_s > FAULT_START_S):
        raise ValueError(f"--duration {duration_s}: must exceed the faults' start, {FAULT_START_S:g} s")
    if load_world is None:
        from hoverfly.world.resolve import resolve_world as load_world
    runs = plan_runs(worlds, names)
    cfg = with_run(cfg, command="faults", duration_s=duration_s)
    out.mkdir(parents=True, exist_ok=True)
    dump_config(cfg, out / "config.yaml")
    summary: dict[str, Any] = {"runs_planned": len(runs), "duration_s_per_run": duration_s, "ended": "crashed"}
    rows: list[dict[str, Any]] = []
    bar = Progress(len(runs) * duration_s, "s simulated", quiet=quiet)
    t0 = time.perf_counter()
    loaded: dict[str, World] = {}
    mdl = model or default_model()
    try:
        for i, r in enumerate(runs):
            if signals.requested():
                break
            world = loaded.get(r.world) or loaded.setdefault(r.world, load_world(r.world))
            run_cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, faults=(r.fault,)))
            route = _route(world, run_cfg, duration_s) if r.mission == "route" else None
            bar.update(i * duration_s, f"run {i + 1}/{len(runs)}: {r.folder}")
            w = time.perf_counter()
            try:
                m = run_explore(world, out / r.folder, run_cfg, mdl, quiet=True, route_xyz=route, duration_s=duration_s)
            except Exception as e:  # one run's crash is a row of the table (its folder has error.txt), not the end
                m = {"ended": "crashed", "ended_reason": f"{type(e).__name__}: {e}"}
                try:
                    m = {**json.loads((out / r.folder / "metrics.json").read_text()), **m}
                except (OSError, ValueError):
                    pass
            rows.append(_row(r, m, check_run_folder(out / r.folder), time.perf_counter() - w))
            write_tables(out, rows)
            if m.get("ended") in (signals.INTERRUPTED, signals.TERMINATED):
                break
        bar.update(len(rows) * duration_s)
        bar.close(f"{len(rows)} runs")
    finally:
        stopped = signals.requested()
        summary.update(_summary(rows, time.perf_counter() - t0))
        summary["ended"] = signals.ended() if stopped else ("complete" if len(rows) == len(runs) else summary["ended"])
        if rows:
            write_tables(out, rows)
        write_metrics(out, summary)
    if not quiet:
        print(f"hoverfly: {len(rows)} fault runs -> {out / 'faults.csv'}", file=sys.stderr)
    return summary


def run_faults_job(out: Path, cfg: HoverflyConfig) -> dict[str, Any]:
    """A campaign job (``pipeline: faults``): every default fault in ``run.world`` (default room; flown as
    :data:`DEFAULT_WORLDS` says, else as a route) for ``run.duration_s`` each (default 30 s), quiet."""
    from hoverfly.control.model import load_model
    from hoverfly.world.resolve import resolve_world

    r = cfg.run
    world = r.world or "room"
    mission = dict(DEFAULT_WORLDS).get(world, "route")
    return run_faults(
        out,
        cfg,
        ((world, mission),),
        duration_s=r.duration_s or 30.0,
        model=load_model(r.model) if r.model is not None else None,
        quiet=True,
        load_world=lambda w: resolve_world(w, resolution_m_per_px=r.resolution_m_per_px),
    )


def _summary(rows: list[dict[str, Any]], wall_s: float) -> dict[str, Any]:
    def count(pred: Any) -> int:
        return sum(1 for r in rows if pred(r))

    err = [float(r["est_error_max_m"]) for r in rows if isinstance(r["est_error_max_m"], (int, float))]
    err = [e for e in err if math.isfinite(e)]
    return {
        "runs": len(rows),
        "collisions": count(lambda r: r["collisions"] not in ("", 0)),
        "landed_failsafe": count(lambda r: r["ended"] == "landed_failsafe"),
        "runs_with_failsafe_events": count(lambda r: r["vehicle_did"] != "flew on"),
        "logs_intact": count(lambda r: r["log_intact"] == "yes"),
        "est_error_max_m": max(err) if err else math.nan,
        "wall_s": wall_s,
    }
