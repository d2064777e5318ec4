"""The ``hoverfly`` command.  Sub-commands are thin: they parse, then call library functions."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, NoReturn

import typer

from hoverfly.config import ConfigError, HoverflyConfig, load_config, to_dict

app = typer.Typer(
    help="hoverfly: laser + IMU autonomy for quadrotors in unknown indoor spaces.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
world_app = typer.Typer(help="Look at a world.", no_args_is_help=True)
app.add_typer(world_app, name="world")

WorldArg = Annotated[
    str, typer.Argument(help="A built-in world name, a world YAML file, a floor-plan image or a map_server YAML.")
]
ResolutionOpt = Annotated[
    float | None, typer.Option("--resolution", help="Metres per pixel of a plain floor-plan image.")
]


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


def _load_cfg(path: Path | None) -> HoverflyConfig:
    if path is None:
        return HoverflyConfig()
    try:
        return load_config(path)
    except ConfigError as e:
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


@app.command()
def config(
    config_file: Annotated[Path | None, typer.Option("--config", help="YAML to merge over the defaults.")] = None,
) -> None:
    """Print the effective configuration as YAML."""
    import yaml

    typer.echo(yaml.safe_dump(to_dict(_load_cfg(config_file)), sort_keys=False), nl=False)


def _simulate(
    world: str,
    out: Path | None,
    seed: int,
    duration: float | None,
    waypoints: str | None,
    commands: Path | None,
    height: float,
    speed: float,
    config_file: Path | None,
    resolution: float | None,
    command_name: str,
) -> None:
    from hoverfly.commands.simulate import run_scripted_flight
    from hoverfly.io.flightlog import FlightLogError
    from hoverfly.rundir import make_run_dir
    from hoverfly.sim.autopilot import ScriptError
    from hoverfly.sim.route import RouteError

    w = _load_world(world, resolution)
    cfg = _load_cfg(config_file)
    run = make_run_dir(command_name, out)
    try:
        m = run_scripted_flight(w, run, cfg, seed, duration, waypoints, commands, height, speed)
    except (ValueError, ScriptError, RouteError, FlightLogError) as e:
        _fail(str(e))
    keys = ["ended", "duration_s", "distance_m", "scans", "collisions", "reached_waypoints", "realtime_factor"]
    typer.echo(json.dumps({k: m[k] for k in keys if k in m}))
    typer.echo(f"run folder: {run}")
    if m.get("collisions"):
        typer.echo(f"collision: {m.get('collision_what')}", err=True)


@app.command()
def simulate(
    world: Annotated[str, typer.Option("--world", help="World: built-in name, world file or floor plan.")] = "hallways",
    out: Annotated[Path | None, typer.Option("--out", help="Run folder (default runs/simulate-<time>).")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Random seed: same seed, same flight.")] = 0,
    duration: Annotated[float | None, typer.Option("--duration", help="Seconds to fly (default: the route).")] = None,
    waypoints: Annotated[str | None, typer.Option("--waypoints", help='"x,y[,z];x,y[,z];..." in metres.')] = None,
    commands: Annotated[
        Path | None, typer.Option("--commands", help="CSV t_s,pitch_rad,roll_rad,thrust,yaw_rate_radps.")
    ] = None,
    height: Annotated[float, typer.Option("--height", help="Flight height (m).")] = 1.0,
    speed: Annotated[float, typer.Option("--speed", help="Cruise speed (m/s).")] = 0.6,
    config_file: Annotated[Path | None, typer.Option("--config", help="YAML config over the defaults.")] = None,
    resolution: ResolutionOpt = None,
) -> None:
    """Fly a scripted flight (truth-state autopilot or a command script) and log every sensor."""
    _simulate(world, out, seed, duration, waypoints, commands, height, speed, config_file, resolution, "simulate")


@app.command()
def scanmatch(
    log: Annotated[
        Path,
        typer.Argument(help="A CARMEN log (FLASER/ROBOTLASER1, plain or .gz), a hoverfly flight log or a ROS 1 bag."),
    ],
    out: Annotated[Path | None, typer.Option("--out", help="Run folder (default runs/scanmatch-<time>).")] = None,
    config_file: Annotated[Path | None, typer.Option("--config", help="YAML config over the defaults.")] = None,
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
    preset: Annotated[
        str,
        typer.Option(
            "--preset",
            help="default (the config's matcher: 40 Hz logs) or wide (±1.6 m ±80°, for sparse logs such as "
            "GMapping's corrected logs, about one scan per metre).",
        ),
    ] = "default",
) -> None:
    """Laser-only odometry over a log, ignoring every pose in it; scored against the log's reference."""
    from hoverfly.commands.scanmatch import run_scanmatch
    from hoverfly.io.carmen import CarmenFormatError
    from hoverfly.io.flightlog import FlightLogError
    from hoverfly.rundir import make_run_dir

    if strategy is not None and strategy not in ("multires", "exhaustive"):
        _fail(f"--strategy {strategy!r}: must be one of ['multires', 'exhaustive']")
    if preset not in ("default", "wide"):
        _fail(f"--preset {preset!r}: must be 'default' or 'wide'")
    cfg = _load_cfg(config_file)
    if preset == "wide":
        import dataclasses

        from hoverfly.scan_matching.matcher import wide_window_config, wide_window_odometry

        cfg = dataclasses.replace(cfg, match=wide_window_config(cfg.match), odometry=wide_window_odometry(cfg.odometry))
    run = make_run_dir("scanmatch", out)
    try:
        m = run_scanmatch(log, run, cfg, fov_deg=fov_deg, strategy=strategy, max_scans=max_scans)
    except (CarmenFormatError, FlightLogError, FileNotFoundError, ConfigError, ValueError) as e:
        _fail(str(e))
    keys = ["ended", "scans", "failed_scans", "ms_per_scan_median", "rel_trans_error_mean_m", "drift_per_10m_m"]
    written = json.loads((run / "metrics.json").read_text())  # non-finite numbers are null there
    typer.echo(json.dumps({k: written[k] for k in keys if k in written}))
    typer.echo(f"run folder: {run}")
    if m.get("ended") == "interrupted":
        raise typer.Exit(130)


@app.command()
def replay(
    log: Annotated[Path, typer.Argument(help="A CARMEN log (FLASER/ROBOTLASER1, plain or .gz).")],
    out: Annotated[Path | None, typer.Option("--out", help="Run folder (default runs/replay-<time>).")] = None,
    odometry: Annotated[
        bool, typer.Option("--odometry/--no-odometry", help="Use the raw wheel odometry (default: laser only).")
    ] = False,
    relations: Annotated[
        Path | None, typer.Option("--relations", help="Kümmerle relations file (default: sampled from the reference).")
    ] = None,
    time_offset: Annotated[
        float, typer.Option("--time-offset", help="Relations (and JSON) time minus log time, s.")
    ] = 0.0,
    gfs_json: Annotated[
        Path | None,
        typer.Option("--gfs-json", help="GMapping JSON export with raw odometry and exact stamps per scan."),
    ] = None,
    particles: Annotated[
        int | None,
        typer.Option(
            "--particles",
            help="Number of particles (default 30; 60 halve the filter's own error on ACES at 0.6-0.7 of the "
            "speed, measured without the pose graph, see docs/results.md).",
        ),
    ] = None,
    max_scans: Annotated[int | None, typer.Option("--max-scans", help="Stop after this many scans.")] = None,
    pose_graph: Annotated[
        bool,
        typer.Option(
            "--pose-graph/--no-pose-graph",
            help="Refine the best trajectory by loop closures and least squares once the filter is done "
            "(hoverfly.mapping.posegraph): ACES laser-only 0.31 -> 0.055 m over 100 seeds, see docs/results.md.",
        ),
    ] = True,
) -> None:
    """Particle-filter SLAM over a log; writes the map, the trajectory and the relation errors."""
    from hoverfly.commands.replay import default_replay_config, run_replay
    from hoverfly.eval.relations import RelationsFormatError
    from hoverfly.io.carmen import CarmenFormatError
    from hoverfly.io.gfs import GfsFormatError
    from hoverfly.mapping.posegraph import PoseGraphConfig
    from hoverfly.rundir import make_run_dir

    try:
        cfg = default_replay_config(particles)
    except ConfigError as e:
        _fail(str(e))
    run = make_run_dir("replay", out)
    try:
        m = run_replay(
            log,
            run,
            cfg,
            odometry=odometry,
            relations_path=relations,
            time_offset_s=time_offset,
            gfs_json=gfs_json,
            max_scans=max_scans,
            pose_graph=PoseGraphConfig() if pose_graph else None,
        )
    except (CarmenFormatError, RelationsFormatError, GfsFormatError, FileNotFoundError, ValueError) as e:
        _fail(str(e))
    keys = ["ended", "scans", "trans_error_mean_m", "rot_error_mean_deg", "relations_used", "realtime_factor"]
    written = json.loads((run / "metrics.json").read_text())
    typer.echo(json.dumps({k: written[k] for k in keys if k in written}))
    typer.echo(f"run folder: {run}")
    if m.get("ended") == "interrupted":
        raise typer.Exit(130)


@app.command()
def sysid(
    out: Annotated[Path | None, typer.Option("--out", help="Run folder (default runs/sysid-<time>).")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Random seed: same seed, same flight.")] = 0,
    duration: Annotated[float, typer.Option("--duration", help="Seconds of excitation flight.")] = 60.0,
    config_file: Annotated[Path | None, typer.Option("--config", help="YAML config over the defaults.")] = None,
) -> None:
    """System identification (paper §4): excitation flight with motion capture, least-squares fit of eq. 1-2."""
    from hoverfly.commands.sysid import run_sysid
    from hoverfly.rundir import make_run_dir

    cfg = _load_cfg(config_file)
    run = make_run_dir("sysid", out)
    try:
        m = run_sysid(run, cfg, seed=seed, duration_s=duration)
    except ValueError as e:
        _fail(str(e))
    keys = ["k_pitch", "k_roll", "k_thrust", "b_thrust", "k_yaw", "k2_pitch", "gain_error_max_rel"]
    typer.echo(json.dumps({k: m[k] for k in keys if k in m}))
    typer.echo(f"run folder: {run}  (model: {run / 'model.yaml'})")


@app.command()
def fly(
    world: Annotated[str, typer.Option("--world", help="World: built-in name, world file or floor plan.")] = "room",
    waypoints: Annotated[str | None, typer.Option("--waypoints", help='"x,y[,z];x,y[,z];..." in metres.')] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Run folder (default runs/fly-<time>).")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Random seed: same seed, same flight.")] = 0,
    duration: Annotated[float | None, typer.Option("--duration", help="Seconds to fly at most (default 60).")] = None,
    height: Annotated[float, typer.Option("--height", help="Flight height (m).")] = 1.0,
    speed: Annotated[float, typer.Option("--speed", help="Cruise speed (m/s).")] = 0.5,
    controller: Annotated[str, typer.Option("--controller", help="lqr or proportional.")] = "lqr",
    model: Annotated[
        Path | None, typer.Option("--model", help="Fitted model YAML (hoverfly sysid); default: the shipped fit.")
    ] = None,
    latency: Annotated[
        str, typer.Option("--latency", help="Scan-matcher latency: fixed (5 ms) or measured (its compute time).")
    ] = "fixed",
    config_file: Annotated[Path | None, typer.Option("--config", help="YAML config over the defaults.")] = None,
    resolution: ResolutionOpt = None,
    goals: Annotated[
        str | None,
        typer.Option(
            "--goals", help='Operator goals "x,y;x,y;..." (m): SLAM + planner fly to each in turn (paper §6.1).'
        ),
    ] = None,
) -> None:
    """Fly a mission on onboard sensors only: scan matcher + IMU in the EKF, LQR control (paper §5.2).

    With --goals, every level flies: SLAM with late corrections and the planner on its map."""
    from hoverfly.commands.fly import run_fly
    from hoverfly.control.model import ModelError, load_model
    from hoverfly.rundir import make_run_dir
    from hoverfly.sim.route import RouteError

    if goals is not None:
        if waypoints is not None:
            _fail("--goals and --waypoints: give one (goals are planned around obstacles, waypoints are not)")
        _explore_run(
            world, out, seed, "paper", None, duration or 600.0, goals, height, latency, config_file, resolution
        )
        return
    if controller not in ("lqr", "proportional"):
        _fail(f"--controller {controller!r}: must be 'lqr' or 'proportional'")
    if latency not in ("fixed", "measured"):
        _fail(f"--latency {latency!r}: must be 'fixed' or 'measured'")
    w = _load_world(world, resolution)
    cfg = _load_cfg(config_file)
    try:
        mdl = load_model(model) if model is not None else None
    except ModelError as e:
        _fail(str(e))
    run = make_run_dir("fly", out)
    try:
        run_fly(w, run, cfg, seed, duration, waypoints, height, speed, controller, mdl, latency)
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
    written = json.loads((run / "metrics.json").read_text())
    typer.echo(json.dumps({k: written[k] for k in keys if k in written}))
    typer.echo(f"run folder: {run}")


def _explore_run(
    world: str,
    out: Path | None,
    seed: int,
    strategy: str,
    start: str | None,
    max_duration: float,
    goals: str | None,
    height: float,
    latency: str,
    config_file: Path | None,
    resolution: float | None,
) -> None:
    from hoverfly.commands.explore import run_explore
    from hoverfly.rundir import make_run_dir

    if strategy not in ("paper", "nearest"):
        _fail(f"--strategy {strategy!r}: must be 'paper' or 'nearest'")
    if latency not in ("fixed", "measured"):
        _fail(f"--latency {latency!r}: must be 'fixed' or 'measured'")
    if not (max_duration > 0 and math.isfinite(max_duration)):
        _fail(f"--max-duration {max_duration}: must be a positive number of seconds")
    w = _load_world(world, resolution)
    cfg = _load_cfg(config_file)
    run = make_run_dir("explore" if goals is None else "fly", out)
    try:
        m = run_explore(w, run, cfg, seed, strategy, start, max_duration, goals, height, latency)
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
    typer.echo(json.dumps({k: m[k] for k in keys if k in m}))
    typer.echo(f"run folder: {run}")


@app.command()
def explore(
    world: Annotated[str, typer.Option("--world", help="World: built-in name, world file or floor plan.")] = "hallways",
    strategy: Annotated[
        str, typer.Option("--strategy", help="paper (frontiers by I_UR + I_SU) or nearest (Yamauchi 1997).")
    ] = "paper",
    seed: Annotated[int, typer.Option("--seed", help="Random seed: same seed, same flight.")] = 0,
    start: Annotated[str | None, typer.Option("--start", help="x,y[,yaw] (m, rad); default the world's start.")] = None,
    max_duration: Annotated[float, typer.Option("--max-duration", help="Seconds to fly at most.")] = 600.0,
    out: Annotated[Path | None, typer.Option("--out", help="Run folder (default runs/explore-<time>).")] = None,
    height: Annotated[float, typer.Option("--height", help="Flight height (m).")] = 1.0,
    latency: Annotated[
        str, typer.Option("--latency", help="SLAM and planning latency: fixed (1 s, 0.2 s) or measured.")
    ] = "fixed",
    config_file: Annotated[Path | None, typer.Option("--config", help="YAML config over the defaults.")] = None,
    resolution: ResolutionOpt = None,
) -> None:
    """Explore an unknown world autonomously: every level of the paper's Figure 3 (paper §5.4, §6.3)."""
    _explore_run(world, out, seed, strategy, start, max_duration, None, height, latency, config_file, resolution)


@app.command()
def demo(
    out: Annotated[Path | None, typer.Option("--out", help="Run folder.")] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
) -> None:
    """What a newcomer should see first: the vehicle exploring `hallways` on its own (every level flying)."""
    _explore_run("hallways", out, seed, "paper", None, 600.0, None, 1.0, "fixed", None, None)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
