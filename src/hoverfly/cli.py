"""The ``hoverfly`` command.  Each sub-command parses, builds the config, calls a pipeline and prints a summary."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
import yaml

from hoverfly import cli_generate as _cli_generate
from hoverfly import signals
from hoverfly.campaign.cli import register as register_campaign
from hoverfly.config import HoverflyConfig, build_config, config_yaml, measured_latencies, preset_names
from hoverfly.validation import ConfigError

app = typer.Typer(
    help="hoverfly: laser + IMU autonomy for quadrotors in unknown indoor spaces.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
world_app = typer.Typer(help="Look at a world.", no_args_is_help=True)
app.add_typer(world_app, name="world")

# The preset each command starts from when --preset is not given.
DEFAULT_PRESET = {
    "simulate": "flight",
    "fly": "flight",
    "explore": "flight",
    "demo": "flight",
    "faults": "flight",
    "replay": "replay",
}

WorldArg = Annotated[
    str, typer.Argument(help="A built-in world name, a world YAML file, a floor-plan image or a map_server YAML.")
]
WorldOpt = Annotated[
    str | None,
    typer.Option("--world", help="World: built-in name, world file or floor plan (default: the config's)."),
]
ResolutionOpt = Annotated[
    float | None, typer.Option("--resolution", help="Metres per pixel of a plain floor-plan image.")
]
ConfigOpt = Annotated[
    list[Path] | None,
    typer.Option("--config", help="YAML over the preset (repeatable; a run's config.yaml repeats that run)."),
]
PresetOpt = Annotated[str | None, typer.Option("--preset", help="Preset to start from (see `hoverfly config --list`).")]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override one value: --set slam.rbpf.particles=60 (YAML value; repeatable)."),
]
ScanTopicOpt = Annotated[
    str | None, typer.Option("--scan-topic", help="A ROS bag's sensor_msgs/LaserScan topic (default: its only one).")
]
ImuTopicOpt = Annotated[
    str | None, typer.Option("--imu-topic", help="A ROS bag's sensor_msgs/Imu topic (default: its only one).")
]
OdomTopicOpt = Annotated[
    str | None, typer.Option("--odom-topic", help="A ROS bag's nav_msgs/Odometry topic (default: its only one).")
]
LogArg = Annotated[
    Path,
    typer.Argument(
        help="A log, its format read from its content: CARMEN (plain or .gz), GMapping .gfs, a hoverfly flight log, "
        "a ROS 1 bag, a ROS 2 bag (directory, .mcap or .db3)."
    ),
]
NoLogOpt = Annotated[
    bool, typer.Option("--no-flight-log", help="Do not write the flight log (flight.log.bz2, every sensor stream).")
]
OutOpt = Annotated[Path | None, typer.Option("--out", help="Run folder (default runs/<command>-<time>).")]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Random seed: same seed, same run (default 0).")]


def _fail(msg: str) -> NoReturn:
    typer.echo(f"hoverfly: error: {msg}", err=True)
    raise typer.Exit(2)


def _load_world(spec: str, resolution: float | None = None):  # type: ignore[no-untyped-def]
    from hoverfly.world.model import WorldError
    from hoverfly.world.resolve import resolve_world

    try:
        return resolve_world(spec, resolution_m_per_px=resolution)
    except WorldError as e:
        _fail(str(e))


def _sets(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            _fail(f"--set {item!r}: expected SECTION.FIELD=VALUE, e.g. slam.rbpf.particles=60")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            _fail(f"--set {item!r}: the value is not valid YAML")
    return out


def _config(
    command: str,
    preset: str | None,
    files: list[Path] | None,
    sets: list[str] | None,
    flags: dict[str, Any],
) -> HoverflyConfig:
    """defaults -> preset -> files -> --set -> the command's own flags (those given: not None)."""
    overrides = _sets(sets)
    overrides.update({k: v for k, v in flags.items() if v is not None})
    overrides["run.command"] = command
    try:
        return build_config(preset or DEFAULT_PRESET.get(command), files or (), overrides)
    except ConfigError as e:
        _fail(str(e))


# Exit codes: how a run ended, for scripts and campaign runners.
EXIT_ENDED = {
    "complete": 0,
    "timeout": 0,
    "crashed": 1,
    "collision": 3,
    "lost": 3,
    "landed_failsafe": 5,
    **signals.EXIT_CODES,
}
EXIT_DISK = 4


def _summary(run: Path, keys: list[str]) -> None:
    """Print the run's headline metrics and its folder; exit with the code its ``ended`` calls for."""
    written = json.loads((run / "metrics.json").read_text())  # non-finite numbers are null there
    typer.echo(json.dumps({k: written[k] for k in keys if k in written}))
    typer.echo(f"run folder: {run}")
    ended = str(written.get("ended", "complete"))
    code = EXIT_ENDED.get(ended, 0)
    if code:
        why = written.get("ended_reason") or written.get("collision_what") or ""
        typer.echo(f"hoverfly: the run ended: {ended}{': ' + str(why) if why else ''}", err=True)
        raise typer.Exit(code)


def _run_dir(command: str, out: Path | None) -> Path:
    from hoverfly.rundir import RunDirError, make_run_dir

    try:
        return make_run_dir(command, out)
    except RunDirError as e:
        _fail(str(e))


@app.command()
def worlds() -> None:
    """List the built-in worlds."""
    from hoverfly.world.builtin import BUILTIN_WORLDS, builtin_world

    for name, desc in BUILTIN_WORLDS.items():
        w = builtin_world(name)
        x0, y0, x1, y1 = w.bounds_xy_m()
        typer.echo(f"{name:10s} {x1 - x0:5.1f} x {y1 - y0:4.1f} m, {len(w.prisms):4d} prisms  {desc}")
    typer.echo("\nAny command that takes a world also takes a world YAML file, a floor-plan image (--resolution)")
    typer.echo("or a ROS map_server YAML.")


@world_app.command("show")
def world_show(
    world: WorldArg,
    out: Annotated[Path, typer.Option("--out", help="PNG file to write.")] = Path("world.png"),
    resolution: ResolutionOpt = None,
) -> None:
    """Draw a world from above, coloured by height."""
    from hoverfly.viz.world_plot import save_world_png

    w = _load_world(world, resolution)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_world_png(w, out)
    typer.echo(f"wrote {out}")


_cli_generate.register(world_app, _fail)  # hoverfly world generate (cli_generate.py)


@app.command()
def config(
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
    list_presets: Annotated[bool, typer.Option("--list", help="List the presets and exit.")] = False,
) -> None:
    """Print the effective configuration as YAML: exactly what a run with the same options uses."""
    if list_presets:
        for name in preset_names():
            used = ", ".join(c for c, p in DEFAULT_PRESET.items() if p == name)
            typer.echo(f"{name:10s} {'(default of ' + used + ')' if used else ''}")
        return
    try:
        cfg = build_config(preset, config_file or (), _sets(sets))
    except ConfigError as e:
        _fail(str(e))
    typer.echo(config_yaml(cfg), nl=False)


@app.command()
def simulate(
    world: WorldOpt = None,
    out: OutOpt = None,
    seed: SeedOpt = None,
    duration: Annotated[float | None, typer.Option("--duration", help="Seconds to fly (default: the route).")] = None,
    waypoints: Annotated[str | None, typer.Option("--waypoints", help='"x,y[,z];x,y[,z];..." in metres.')] = None,
    commands: Annotated[
        Path | None, typer.Option("--commands", help="CSV t_s,pitch_rad,roll_rad,thrust,yaw_rate_radps.")
    ] = None,
    height: Annotated[float | None, typer.Option("--height", help="Flight height (m, default 1).")] = None,
    speed: Annotated[float | None, typer.Option("--speed", help="Cruise speed (m/s, default 0.6).")] = None,
    resolution: ResolutionOpt = None,
    no_flight_log: NoLogOpt = False,
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
) -> None:
    """Fly a scripted flight (truth-state autopilot or a command script) and log every sensor."""
    from hoverfly.io.flightlog import FlightLogError
    from hoverfly.pipelines.simulate import run_scripted_flight
    from hoverfly.sim.autopilot import ScriptError
    from hoverfly.sim.route import RouteError

    flags = {
        "run.world": world,
        "run.seed": seed,
        "run.duration_s": duration,
        "run.waypoints": waypoints,
        "run.commands_csv": None if commands is None else str(commands),
        "run.height_m": height,
        "run.speed_mps": speed,
        "run.resolution_m_per_px": resolution,
        "run.write_log": False if no_flight_log else None,
    }
    cfg = _config("simulate", preset, config_file, sets, flags)
    w = _load_world(cfg.run.world or "hallways", cfg.run.resolution_m_per_px)
    run = _run_dir("simulate", out)
    try:
        run_scripted_flight(w, run, cfg)
    except (ValueError, ScriptError, RouteError, FlightLogError) as e:
        _fail(str(e))
    _summary(run, ["ended", "duration_s", "distance_m", "scans", "collisions", "reached_waypoints", "realtime_factor"])


@app.command()
def scanmatch(
    log: LogArg,
    out: OutOpt = None,
    scan_topic: ScanTopicOpt = None,
    imu_topic: ImuTopicOpt = None,
    odom_topic: OdomTopicOpt = None,
    fov_deg: Annotated[
        float | None,
        typer.Option(
            "--fov-deg", help="Field of view of FLASER scans (default: beams - 1 times a SICK LMS's 1° or 0.5° step)."
        ),
    ] = None,
    strategy: Annotated[
        str | None, typer.Option("--strategy", help="Search: multires or exhaustive (default: the config's).")
    ] = None,
    max_scans: Annotated[int | None, typer.Option("--max-scans", help="Stop after this many scans.")] = None,
    config_file: ConfigOpt = None,
    preset: Annotated[
        str | None,
        typer.Option(
            "--preset",
            help="None (the matcher's defaults: 40 Hz logs) or wide (±1.6 m ±80°, for sparse logs such as "
            "GMapping's corrected logs, about one scan per metre).",
        ),
    ] = None,
    sets: SetOpt = None,
    adapt: Annotated[
        bool | None,
        typer.Option(
            "--adapt/--no-adapt",
            help="Fit the search window to the log's motion, probed on a sample of scan pairs (default: on "
            "unless --preset or --config is given).",
        ),
    ] = None,
) -> None:
    """Laser-only odometry over a log, ignoring every pose in it; scored against the log's reference."""
    from hoverfly.io.carmen import CarmenFormatError
    from hoverfly.io.flightlog import FlightLogError
    from hoverfly.pipelines.scanmatch import run_scanmatch

    if adapt is None and (preset is not None or config_file):
        adapt = False
    flags = {
        "onboard.match.strategy": strategy,
        "run.max_scans": max_scans,
        "run.fov_deg": fov_deg,
        "run.adapt": adapt,
        "run.scan_topic": scan_topic,
        "run.imu_topic": imu_topic,
        "run.odom_topic": odom_topic,
    }
    cfg = _config("scanmatch", preset, config_file, sets, flags)
    run = _run_dir("scanmatch", out)
    try:
        run_scanmatch(log, run, cfg)
    except (CarmenFormatError, FlightLogError, FileNotFoundError, IsADirectoryError, ConfigError, ValueError) as e:
        _fail(str(e))
    except EOFError:
        _fail(f"{log}: the compressed file ends early (truncated?)")
    _summary(run, ["ended", "scans", "failed_scans", "ms_per_scan_median", "rel_trans_error_mean_m", "drift_per_10m_m"])


@app.command()
def replay(
    log: LogArg,
    out: OutOpt = None,
    scan_topic: ScanTopicOpt = None,
    imu_topic: ImuTopicOpt = None,
    odom_topic: OdomTopicOpt = None,
    seed: SeedOpt = None,
    odometry: Annotated[
        bool | None,
        typer.Option("--odometry/--no-odometry", help="Use the raw wheel odometry (default: laser only)."),
    ] = None,
    relations: Annotated[
        Path | None, typer.Option("--relations", help="Kümmerle relations file (default: sampled from the reference).")
    ] = None,
    time_offset: Annotated[
        float | None, typer.Option("--time-offset", help="Relations (and JSON) time minus log time, s.")
    ] = None,
    gfs_json: Annotated[
        Path | None,
        typer.Option("--gfs-json", help="GMapping JSON export with raw odometry and exact stamps per scan."),
    ] = None,
    particles: Annotated[
        int | None, typer.Option("--particles", help="Number of particles (default: slam.rbpf.particles, 30).")
    ] = None,
    max_scans: Annotated[int | None, typer.Option("--max-scans", help="Stop after this many scans.")] = None,
    start_scan: Annotated[
        int | None, typer.Option("--start-scan", help="Start at this scan of the log (0-based; default 0).")
    ] = None,
    save_state: Annotated[
        bool | None,
        typer.Option(
            "--save-state/--no-save-state",
            help="Write the SLAM state (map, pose graph, keyframes) as slam_state.npz (default on).",
        ),
    ] = None,
    continue_from: Annotated[
        Path | None,
        typer.Option("--continue-from", help="Continue mapping from the SLAM state saved in this run folder."),
    ] = None,
    localize_on: Annotated[
        Path | None,
        typer.Option("--localize-on", help="Localize on the map saved in this run folder, without mapping."),
    ] = None,
    start: Annotated[
        str | None,
        typer.Option(
            "--start", help="With --localize-on: x,y,yaw_deg in the saved map's frame (default its first node)."
        ),
    ] = None,
    pose_graph: Annotated[
        bool | None,
        typer.Option(
            "--pose-graph/--no-pose-graph",
            help="Refine the best trajectory by loop closures and least squares once the filter is done (default on).",
        ),
    ] = None,
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
) -> None:
    """Particle-filter SLAM over a log; writes the map, the trajectory, the relation errors and the SLAM state.

    With --localize-on RUN, localization on RUN's saved map instead (no mapping); with --continue-from RUN,
    SLAM that continues RUN's saved map."""
    from hoverfly.eval.relations import RelationsFormatError
    from hoverfly.io.carmen import CarmenFormatError
    from hoverfly.io.gfs import GfsFormatError
    from hoverfly.pipelines.replay import run_replay

    flags = {
        "run.seed": seed,
        "replay.odometry": odometry,
        "run.relations": None if relations is None else str(relations),
        "run.time_offset_s": time_offset,
        "run.gfs_json": None if gfs_json is None else str(gfs_json),
        "slam.rbpf.particles": particles,
        "run.max_scans": max_scans,
        "run.start_scan": start_scan,
        "replay.save_state": save_state,
        "run.continue_from": None if continue_from is None else str(continue_from),
        "run.localize_on": None if localize_on is None else str(localize_on),
        "run.start_in_map": start,
        "replay.pose_graph": pose_graph,
        "run.scan_topic": scan_topic,
        "run.imu_topic": imu_topic,
        "run.odom_topic": odom_topic,
    }
    cfg = _config("replay", preset, config_file, sets, flags)
    if start is not None and cfg.run.localize_on is None:
        _fail("--start: only with --localize-on (the start pose in the saved map)")
    run = _run_dir("replay", out)
    try:
        run_replay(log, run, cfg)
    except (
        CarmenFormatError,
        RelationsFormatError,
        GfsFormatError,
        FileNotFoundError,
        IsADirectoryError,
        ValueError,
    ) as e:
        _fail(str(e))
    except EOFError:
        _fail(f"{log}: the compressed file ends early (truncated?)")
    if cfg.run.localize_on is not None:
        keys = ["ended", "scans", "localization_lost_fraction", "converged_after_scans", "converged_after_s"]
        _summary(run, [*keys, "map_trajectory_error_mean_m", "trans_error_mean_m", "time_per_scan_ms_mean"])
    else:
        keys = ["ended", "scans", "trans_error_mean_m", "rot_error_mean_deg", "relations_used", "realtime_factor"]
        _summary(run, keys)


@app.command()
def sysid(
    out: OutOpt = None,
    seed: SeedOpt = None,
    duration: Annotated[
        float | None, typer.Option("--duration", help="Seconds of excitation flight (default 60).")
    ] = None,
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
) -> None:
    """System identification (paper §4): excitation flight with motion capture, least-squares fit of eq. 1-2."""
    from hoverfly.pipelines.sysid import run_sysid

    cfg = _config("sysid", preset, config_file, sets, {"run.seed": seed, "run.duration_s": duration})
    run = _run_dir("sysid", out)
    try:
        m = run_sysid(run, cfg)
    except ValueError as e:
        _fail(str(e))
    keys = ["k_pitch", "k_roll", "k_thrust", "b_thrust", "k_yaw", "k2_pitch", "gain_error_max_rel"]
    typer.echo(json.dumps({k: m[k] for k in keys if k in m}))
    typer.echo(f"run folder: {run}  (model: {run / 'model.yaml'})")


LatencyOpt = Annotated[
    str | None, typer.Option("--latency", help="fixed (the config's delays) or measured (the compute times).")
]


def _latency(cfg: HoverflyConfig, latency: str | None, onboard: bool, high_level: bool) -> HoverflyConfig:
    if latency is None or latency == "fixed":
        return cfg
    if latency != "measured":
        _fail(f"--latency {latency!r}: must be 'fixed' or 'measured'")
    return measured_latencies(cfg, onboard=onboard, high_level=high_level)


@app.command()
def fly(
    world: WorldOpt = None,
    waypoints: Annotated[str | None, typer.Option("--waypoints", help='"x,y[,z];x,y[,z];..." in metres.')] = None,
    out: OutOpt = None,
    seed: SeedOpt = None,
    duration: Annotated[
        float | None, typer.Option("--duration", help="Seconds to fly at most (default 60; 600 with --goals).")
    ] = None,
    height: Annotated[float | None, typer.Option("--height", help="Flight height (m, default 1).")] = None,
    speed: Annotated[float | None, typer.Option("--speed", help="Cruise speed (m/s, default 0.5).")] = None,
    controller: Annotated[
        str | None, typer.Option("--controller", help="lqr or proportional (default: the config's, lqr).")
    ] = None,
    model: Annotated[
        Path | None, typer.Option("--model", help="Fitted model YAML (hoverfly sysid); default: the shipped fit.")
    ] = None,
    latency: LatencyOpt = None,
    resolution: ResolutionOpt = None,
    goals: Annotated[
        str | None,
        typer.Option(
            "--goals", help='Operator goals "x,y;x,y;..." (m): SLAM + planner fly to each in turn (paper §6.1).'
        ),
    ] = None,
    no_flight_log: NoLogOpt = False,
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
) -> None:
    """Fly a mission on onboard sensors only: scan matcher + IMU in the EKF, LQR control (paper §5.2).

    With --goals, every level flies: SLAM with late corrections and the planner on its map."""
    from hoverfly.control.model import ModelError, load_model
    from hoverfly.pipelines.fly import run_fly
    from hoverfly.sim.route import RouteError

    if goals is not None and waypoints is not None:
        _fail("--goals and --waypoints: give one (goals are planned around obstacles, waypoints are not)")
    flags = {
        "run.world": world,
        "run.seed": seed,
        "run.duration_s": duration,
        "run.waypoints": waypoints,
        "run.goals": goals,
        "run.height_m": height,
        "run.speed_mps": speed,
        "run.resolution_m_per_px": resolution,
        "run.model": None if model is None else str(model),
        "onboard.controller": controller,
        "run.write_log": False if no_flight_log else None,
    }
    if goals is not None and height is not None:
        flags["mission.height_m"] = height
    cfg = _config("fly", preset, config_file, sets, flags)
    if cfg.run.goals:
        cfg = _latency(cfg, latency, onboard=False, high_level=True)
        _explore(cfg, out, "fly")
        return
    cfg = _latency(cfg, latency, onboard=True, high_level=False)
    w = _load_world(cfg.run.world or "room", cfg.run.resolution_m_per_px)
    try:
        mdl = load_model(cfg.run.model) if cfg.run.model is not None else None
    except ModelError as e:
        _fail(str(e))
    run = _run_dir("fly", out)
    try:
        run_fly(w, run, cfg, model=mdl)
    except (ValueError, RouteError) as e:
        _fail(str(e))
    keys = [
        "ended",
        "duration_s",
        "distance_m",
        "pos_error_mean_m",
        "vel_error_mean_mps",
        "vel_error_std_mps",
        "nees_fraction_in_bounds",
        "collisions",
        "reached_waypoints",
        "realtime_factor",
    ]
    _summary(run, keys)


def _explore(cfg: HoverflyConfig, out: Path | None, command: str) -> None:
    from hoverfly.control.model import ModelError, load_model
    from hoverfly.pipelines.explore import run_explore

    d = cfg.run.duration_s
    if d is not None and not (d > 0 and math.isfinite(d)):
        _fail(f"--max-duration {d}: must be a positive number of seconds")
    w = _load_world(cfg.run.world or "hallways", cfg.run.resolution_m_per_px)
    try:
        mdl = load_model(cfg.run.model) if cfg.run.model is not None else None
    except ModelError as e:
        _fail(str(e))
    run = _run_dir(command, out)
    try:
        run_explore(w, run, cfg, model=mdl)
    except ValueError as e:
        _fail(str(e))
    keys = [
        "ended",
        "ended_reason",
        "duration_s",
        "distance_m",
        "explored_fraction",
        "collisions",
        "pos_error_mean_m",
        "map_precision",
        "map_recall",
        "realtime_factor",
    ]
    _summary(run, keys)


@app.command()
def explore(
    world: WorldOpt = None,
    strategy: Annotated[
        str | None,
        typer.Option("--strategy", help="paper (frontiers by I_UR + I_SU, default) or nearest (Yamauchi 1997)."),
    ] = None,
    seed: SeedOpt = None,
    start: Annotated[str | None, typer.Option("--start", help="x,y[,yaw] (m, rad); default the world's start.")] = None,
    max_duration: Annotated[
        float | None, typer.Option("--max-duration", help="Seconds to fly at most (default 600).")
    ] = None,
    out: OutOpt = None,
    height: Annotated[float | None, typer.Option("--height", help="Flight height (m, default 1).")] = None,
    latency: Annotated[
        str | None, typer.Option("--latency", help="SLAM and planning latency: fixed (1 s, 0.2 s) or measured.")
    ] = None,
    resolution: ResolutionOpt = None,
    no_flight_log: NoLogOpt = False,
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
) -> None:
    """Explore an unknown world autonomously: every level of the paper's Figure 3 (paper §5.4, §6.3)."""
    flags = {
        "run.world": world,
        "run.seed": seed,
        "run.start": start,
        "run.duration_s": max_duration,
        "run.resolution_m_per_px": resolution,
        "exploration.strategy": strategy,
        "mission.height_m": height,
        "run.write_log": False if no_flight_log else None,
    }
    cfg = _config("explore", preset, config_file, sets, flags)
    _explore(_latency(cfg, latency, onboard=False, high_level=True), out, "explore")


@app.command()
def faults(
    out: OutOpt = None,
    worlds: Annotated[
        str | None,
        typer.Option(
            "--worlds", help="WORLD[:route|explore],... (default room:route,hallways:explore; the mission is route)."
        ),
    ] = None,
    names: Annotated[
        str | None, typer.Option("--faults", help="Comma-separated faults of the default set (default: all).")
    ] = None,
    duration: Annotated[float, typer.Option("--duration", help="Seconds each run flies at most (default 30).")] = 30.0,
    seed: SeedOpt = None,
    no_flight_log: NoLogOpt = False,
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
) -> None:
    """Fly every injectable fault in short missions in two worlds; write DIR/faults.csv (one row per run)."""
    from hoverfly.pipelines.faults import parse_kinds, parse_worlds, run_faults

    flags = {"run.seed": seed, "run.write_log": False if no_flight_log else None}
    cfg = _config("faults", preset, config_file, sets, flags)
    try:
        pairs, kinds = parse_worlds(worlds), parse_kinds(names)
    except ValueError as e:
        _fail(str(e))
    for w, _ in pairs:
        _load_world(w)  # a bad world fails here, before any run
    run = _run_dir("faults", out)
    try:
        run_faults(run, cfg, pairs, kinds, duration, load_world=_load_world)
    except ValueError as e:
        _fail(str(e))
    keys = ["ended", "runs", "collisions", "landed_failsafe", "runs_with_failsafe_events", "logs_intact", "wall_s"]
    _summary(run, keys)
    typer.echo(f"table: {run / 'faults.md'}")


@app.command()
def demo(
    out: OutOpt = None,
    seed: SeedOpt = None,
    no_flight_log: NoLogOpt = False,
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
) -> None:
    """What a newcomer should see first: the vehicle exploring `hallways` on its own (every level flying)."""
    flags = {"run.world": "hallways", "run.seed": seed, "run.write_log": False if no_flight_log else None}
    cfg = _config("demo", preset, config_file, sets, flags)
    _explore(cfg, out, "explore")


@app.command()
def station(
    world: WorldOpt = None,
    port: Annotated[int, typer.Option("--port", help="TCP port (0: any free one).")] = 8765,
    host: Annotated[
        str, typer.Option("--host", help="Address to listen on (default this machine only; another exposes the page).")
    ] = "127.0.0.1",
    seed: SeedOpt = None,
    speed: Annotated[
        float, typer.Option("--speed", help="Simulated seconds per wall second (0: as fast as it flies).")
    ] = 1.0,
    explore: Annotated[
        bool, typer.Option("--explore/--no-explore", help="Start exploring on its own, or hover for goals.")
    ] = True,
    max_duration: Annotated[
        float | None, typer.Option("--max-duration", help="Seconds a mission may fly (default 3600).")
    ] = None,
    start: Annotated[str | None, typer.Option("--start", help="x,y[,yaw] (m, rad); default the world's start.")] = None,
    token: Annotated[
        str | None, typer.Option("--token", help="Session token controls need (default: a new random one).")
    ] = None,
    rerun: Annotated[bool, typer.Option("--rerun", help="Also show the flight in a Rerun viewer (3D).")] = False,
    rerun_save: Annotated[
        Path | None, typer.Option("--rerun-save", help="Also record the flight for Rerun into this .rrd file.")
    ] = None,
    resolution: ResolutionOpt = None,
    config_file: ConfigOpt = None,
    preset: PresetOpt = None,
    sets: SetOpt = None,
) -> None:
    """The ground station: a web page with the map as it grows, the vehicle, its plan, and operator control."""
    try:
        from hoverfly.station.app import run_station
        from hoverfly.station.link import LinkConfig
    except ImportError as e:
        _fail(f"hoverfly station needs the station extra (pip install 'hoverfly[station]'): {e}")
    flags = {"run.world": world, "run.seed": seed, "run.resolution_m_per_px": resolution}
    cfg = _config("explore", preset, config_file, sets, flags)
    name = cfg.run.world or "hallways"
    _load_world(name, cfg.run.resolution_m_per_px)  # a bad world fails here, before the server starts
    if max_duration is not None and not (max_duration > 0 and math.isfinite(max_duration)):
        _fail(f"--max-duration {max_duration}: must be a positive number of seconds")
    if rerun and rerun_save is not None:
        _fail("--rerun and --rerun-save: give one")
    try:
        link_cfg = LinkConfig(speed=speed)
    except ConfigError as e:
        _fail(str(e))
    from hoverfly.pipelines.fly import default_model

    run_station(
        cfg,
        default_model(),
        name,
        lambda w: _load_world(w, cfg.run.resolution_m_per_px if w == name else None),
        host=host,
        port=port,
        link_cfg=link_cfg,
        explore=explore,
        max_duration_s=max_duration or 3600.0,
        token=token,
        rerun="spawn" if rerun else (None if rerun_save is None else str(rerun_save)),
        start=start,
    )


from hoverfly.cli_export import register as _register_export  # noqa: E402  (after the commands above)

_register_export(app)
register_campaign(app)  # hoverfly campaign: hoverfly/campaign/cli.py


def main() -> None:
    """The ``hoverfly`` entry point: Ctrl-C and SIGTERM stop at the next safe point, errors are one line."""
    import errno
    import os

    signals.install()
    try:
        app()
    except KeyboardInterrupt:
        print("hoverfly: interrupted", file=sys.stderr)
        sys.exit(130)
    except OSError as e:
        if e.errno in (errno.ENOSPC, errno.EDQUOT):
            print(
                f"hoverfly: error: no space left on the device writing {e.filename or 'the run folder'}",
                file=sys.stderr,
            )
            sys.exit(EXIT_DISK)
        if os.environ.get("HOVERFLY_DEBUG"):
            raise
        print(f"hoverfly: error: {e}", file=sys.stderr)
        sys.exit(1)
    except Exception as e:
        if os.environ.get("HOVERFLY_DEBUG"):
            raise
        print(f"hoverfly: crashed: {type(e).__name__}: {e} (HOVERFLY_DEBUG=1 shows the traceback)", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
