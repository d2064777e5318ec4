"""The root configuration: every component's config, nested; presets; YAML in and out.

Component configs live in their own modules, each a frozen dataclass that validates itself
(:mod:`hoverfly.validation`).  Only the nesting lives here.  A run's effective config is
built in layers, each merged over the one before::

    defaults  ->  preset (YAML shipped in hoverfly/presets/)  ->  user file (--config)  ->  flags

and written whole as the run folder's ``config.yaml``, so ``--config RUN/config.yaml``
repeats the run.  An error names the layer (the file), the section and the field.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hoverfly.control.lqr import LqrConfig  # noqa: F401  (re-exported for users of the root config)
from hoverfly.control.sysid import SysIdConfig
from hoverfly.mapping.grid import GridConfig  # noqa: F401
from hoverfly.mapping.posegraph import PoseGraphConfig  # noqa: F401
from hoverfly.mapping.rbpf import RbpfConfig  # noqa: F401
from hoverfly.pipelines.replay_config import ReplayConfig
from hoverfly.planning.exploration import ExplorerConfig
from hoverfly.runtime.mission import MissionConfig
from hoverfly.runtime.onboard import OnboardConfig
from hoverfly.runtime.slam import SlamConfig
from hoverfly.scan_matching.config import MatchConfig, OdometryConfig  # noqa: F401
from hoverfly.sim.config import SimConfig
from hoverfly.validation import ConfigError, check_number, choices

COMMANDS = ("simulate", "fly", "explore", "scanmatch", "replay", "sysid", "demo", "faults")


def parse_start_in_map(text: str, where: str = "--start") -> tuple[float, float, float]:
    """ "x,y,yaw_deg" -> (x m, y m, yaw rad); a ConfigError naming ``where`` unless three finite numbers."""
    parts = str(text).split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"{where} = {text!r}: expected x,y,yaw_deg (three numbers: m, m, degrees)")
    return vals[0], vals[1], math.radians(vals[2])


@dataclass(frozen=True)
class RunConfig:
    """What a run was given besides the components' settings: its inputs.

    ``command`` the pipeline; ``preset`` the preset the config was built on (for the record:
    its values are already in the other sections); ``world`` a built-in name, a world file or
    a floor plan (``resolution_m_per_px`` for a plain image); ``log`` a recorded log (any
    supported format); ``adapt`` lets ``scanmatch`` fit its search to the log (the choice is then
    written into the other sections and ``adapt`` turned off, so the written config repeats the run);
    ``scan_topic``, ``imu_topic``, ``odom_topic`` a ROS bag's topics (None: the bag's only topic of the
    type); ``write_log`` writes the flight log (``flight.log.bz2``) of a simulated run; ``start_scan`` the first
    scan of the log that ``replay`` processes (``max_scans`` counts from it); ``continue_from`` a run folder (or
    state file) whose saved SLAM state ``replay`` continues; ``localize_on`` one that ``replay`` localizes on
    without mapping, from ``start_in_map`` "x,y,yaw_deg" (m, m, degrees, the saved map's frame; None: its first
    node); the rest as the command's flags of the same name say.  None: the command's default.
    """

    command: str = ""
    preset: str = ""
    seed: int = 0
    world: str | None = None
    resolution_m_per_px: float | None = None
    log: str | None = None
    duration_s: float | None = None
    waypoints: str | None = None
    goals: str | None = None
    start: str | None = None
    commands_csv: str | None = None
    model: str | None = None
    height_m: float | None = None
    speed_mps: float | None = None
    relations: str | None = None
    time_offset_s: float = 0.0
    gfs_json: str | None = None
    max_scans: int | None = None
    start_scan: int = 0
    continue_from: str | None = None
    localize_on: str | None = None
    start_in_map: str | None = None
    fov_deg: float | None = None
    scan_topic: str | None = None
    imu_topic: str | None = None
    odom_topic: str | None = None
    write_log: bool = True
    adapt: bool = True

    def __post_init__(self) -> None:
        n = type(self).__name__
        if self.command and self.command not in COMMANDS:
            raise ConfigError(f"{n}.command = {self.command!r}: must be one of {list(COMMANDS)}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"{n}.seed = {self.seed!r}: must be an integer >= 0")
        if self.duration_s is not None:
            check_number(n, "duration_s", self.duration_s, 0.0, 1e6, lo_open=True)
        if self.max_scans is not None and (not isinstance(self.max_scans, int) or self.max_scans < 1):
            raise ConfigError(f"{n}.max_scans = {self.max_scans!r}: must be an integer >= 1")
        if not isinstance(self.start_scan, int) or isinstance(self.start_scan, bool) or self.start_scan < 0:
            raise ConfigError(f"{n}.start_scan = {self.start_scan!r}: must be an integer >= 0")
        if self.continue_from is not None and self.localize_on is not None:
            raise ConfigError(f"{n}: continue_from and localize_on exclude each other (continue mapping, or localize)")
        if self.start_in_map is not None:
            parse_start_in_map(self.start_in_map, f"{n}.start_in_map")
        check_number(n, "time_offset_s", self.time_offset_s)
        for name in ("height_m", "speed_mps", "resolution_m_per_px", "fov_deg"):
            v = getattr(self, name)
            if v is not None:
                check_number(n, name, v, 0.0, lo_open=True)


@dataclass(frozen=True)
class HoverflyConfig:
    """Every setting of hoverfly, one section per level of the system.

    ``sim`` the simulated vehicle and sensors; ``onboard`` the real-time level (match, laser
    odometry, EKF, history, height, controller); ``slam`` the RBPF, its grid and the pose graph;
    ``exploration`` the explorer (its cost map, planner and frontiers); ``mission`` the high
    level's rates, speeds and goals; ``sysid`` the excitation flight and fit; ``replay`` SLAM
    over a recorded log; ``run`` the run's inputs.
    """

    sim: SimConfig = field(default_factory=SimConfig)
    onboard: OnboardConfig = field(default_factory=OnboardConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    exploration: ExplorerConfig = field(default_factory=ExplorerConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    sysid: SysIdConfig = field(default_factory=SysIdConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    run: RunConfig = field(default_factory=RunConfig)


T = TypeVar("T")


# --- dicts <-> dataclasses ------------------------------------------------------------------


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, YAML-safe dict of a config dataclass (tuples become lists, enums their values)."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        if isinstance(v, enum.Enum):
            return v.value
        return v

    out = conv(cfg)
    assert isinstance(out, dict)
    return out


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _convert(hint: Any, value: Any, where: str) -> Any:
    """``value`` read from YAML as the type ``hint`` asks, or a ConfigError naming ``where``."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return _convert(rest[0], value, where)
        return value
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return from_dict(hint, value, where)
    allowed = choices(hint)
    if allowed is not None:
        if value not in allowed:
            raise ConfigError(f"{where} = {value!r}: must be one of {list(allowed)}")
        return hint(value) if isinstance(hint, type) and issubclass(hint, enum.Enum) else value
    if hint is float:
        if not _number(value):
            if isinstance(value, str) and value.strip().lower() in ("inf", ".inf", "+inf"):
                return math.inf
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        item = args[0] if len(args) == 2 and args[1] is Ellipsis else None
        if isinstance(item, type) and dataclasses.is_dataclass(item):
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"{where}: expected a list of mappings, got {value!r}")
            return tuple(from_dict(item, v, f"{where}[{i}]") for i, v in enumerate(value))
        if item is str:
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{where}: expected a list of strings, got {value!r}")
            return tuple(value)
        if not isinstance(value, (list, tuple)) or not all(_number(v) for v in value):
            raise ConfigError(f"{where}: expected a list of numbers, got {value!r}")
        return tuple(float(v) for v in value)
    return value


def from_dict(cls: type[T], data: Any, where: str = "") -> T:
    """Build a config dataclass from a dict, refusing unknown keys and wrong types; missing keys take defaults."""
    prefix = where or cls.__name__
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix}: expected a mapping, got {type(data).__name__}")
    assert dataclasses.is_dataclass(cls)
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"{prefix}: unknown field(s) {unknown}; allowed: {names}")
    required = [
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and f.name not in data
    ]
    if required:
        raise ConfigError(f"{prefix}: missing required field(s) {required}")
    kwargs = {k: _convert(hints[k], v, f"{where}.{k}" if where else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as e:
        raise ConfigError(f"{where + ': ' if where else ''}{e}") from None


# --- presets and layers ---------------------------------------------------------------------


def preset_names() -> list[str]:
    """The presets shipped with hoverfly (``hoverfly/presets/*.yaml``)."""
    folder = resources.files("hoverfly").joinpath("presets")
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def preset_data(name: str, _within: tuple[str, ...] = ()) -> dict[str, Any]:
    """The raw mapping of preset ``name``; a ConfigError listing the presets if there is none such.

    A preset may start from another: a top-level ``base: OTHER`` merges preset OTHER first, and this
    preset's values over it (``realistic`` is ``flight`` plus the truer simulator).
    """
    if name not in preset_names():
        raise ConfigError(f"preset {name!r}: no such preset; available: {preset_names()}")
    text = resources.files("hoverfly").joinpath("presets", f"{name}.yaml").read_text()
    data = yaml.safe_load(text) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"preset {name!r}: expected a mapping")
    base = data.pop("base", None)
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(f"preset {name!r}: base: expected a preset name, got {base!r}")
        if base == name or base in _within:
            raise ConfigError(f"preset {name!r}: base {base!r} makes a cycle")
        data = _merge(preset_data(base, (*_within, name)), data)
    return data


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_yaml_file(path: str | Path) -> dict[str, Any]:
    """A YAML mapping from ``path``, with one-line errors for a missing, unreadable or non-YAML file."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a config file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file (expected YAML)") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: not valid YAML: {' '.join(str(e).split())}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping of sections, got {type(data).__name__}")
    return data


def overrides_from_dotted(items: dict[str, Any]) -> dict[str, Any]:
    """``{"slam.rbpf.particles": 60}`` -> ``{"slam": {"rbpf": {"particles": 60}}}``."""
    out: dict[str, Any] = {}
    for key, value in items.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def build_config(
    preset: str | None = None,
    files: typing.Sequence[str | Path] = (),
    overrides: dict[str, Any] | None = None,
) -> HoverflyConfig:
    """The effective config: defaults, then ``preset``, then each file, then ``overrides`` (nested or dotted keys).

    Each layer is checked as it is merged, so an error names the layer it comes from.
    """
    data = to_dict(HoverflyConfig())
    layers: list[tuple[str, dict[str, Any]]] = []
    if preset:
        # The preset's name goes into its own layer, so a later file (a run's config.yaml) keeps its record.
        layers.append((f"preset {preset!r}", _merge(preset_data(preset), {"run": {"preset": preset}})))
    for f in files:
        layers.append((str(f), read_yaml_file(f)))
    if overrides:
        flat = {k: v for k, v in overrides.items() if "." in k}
        nested = {k: v for k, v in overrides.items() if "." not in k}
        layers.append(("command line", _merge(nested, overrides_from_dotted(flat))))
    cfg = HoverflyConfig()
    for name, layer in layers:
        data = _merge(data, layer)
        try:
            cfg = from_dict(HoverflyConfig, data, "")
        except ConfigError as e:
            raise ConfigError(f"{name}: {e}") from None
    return cfg


def preset_config(name: str) -> HoverflyConfig:
    """The defaults with preset ``name`` over them (what a library user starts from)."""
    return build_config(preset=name)


def load_config(path: str | Path) -> HoverflyConfig:
    """Read a root config from YAML over the defaults (no preset)."""
    return build_config(files=[path])


def dump_config(cfg: Any, path: str | Path) -> None:
    """Write the effective config as YAML (atomically: a crash never leaves half a file)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    tmp.replace(p)


def config_yaml(cfg: HoverflyConfig) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def with_run(cfg: HoverflyConfig, **inputs: Any) -> HoverflyConfig:
    """``cfg`` with the run inputs ``inputs`` (fields of :class:`RunConfig`; None leaves a field as it is)."""
    given = {k: v for k, v in inputs.items() if v is not None}
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, **given)) if given else cfg


def measured_latencies(cfg: HoverflyConfig, onboard: bool = True, high_level: bool = True) -> HoverflyConfig:
    """``cfg`` with latencies set to the compute time they measure: the scan matcher's (``onboard``), SLAM's and
    planning's (``high_level``; SLAM then runs inline, since the delay is its own compute time)."""
    from hoverfly.runtime.scheduler import LatencyConfig

    measured = LatencyConfig("measured", 0.0)
    if onboard:
        cfg = dataclasses.replace(cfg, onboard=dataclasses.replace(cfg.onboard, scan_match_latency=measured))
    if high_level:
        cfg = dataclasses.replace(
            cfg,
            slam=dataclasses.replace(cfg.slam, latency=measured, run_in="inline"),
            mission=dataclasses.replace(cfg.mission, planning_latency=measured),
        )
    return cfg
