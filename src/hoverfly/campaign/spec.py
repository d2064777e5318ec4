"""Campaign specs: which pipeline, over which axes, summarised by which metrics.

A spec is a YAML mapping::

    pipeline: explore             # replay, explore, fly, scanmatch, simulate, sysid or faults
    preset: flight                # optional; default: the command's (hoverfly.cli.DEFAULT_PRESET)
    set:                          # optional: overrides for every job
      run.duration_s: 600         #   dotted keys of the root config (`hoverfly config`)
      write_log: false            #   a bare name is a run input: run.write_log
    axes:                         # the jobs are their cartesian product, the last axis fastest
      worlds: [hallways, lab]     #   run.world: built-in names, generated buildings (office-3) or files
                                  #   (a mapping name: file also works)
      strategies: [paper, nearest]  # exploration.strategy (scanmatch: onboard.match.strategy)
      seeds: 1..5                 #   run.seed: a list, one integer or "A..B" (inclusive)
    metrics: [time_to_95pct_s, pos_error_mean_m]   # keys of the runs' metrics.json to summarise
    compare: [strategies]         # optional: paired over seeds, each value against the axis's first

The other axes: ``logs`` (run.log: a list of files, or a mapping name: file, or name: a mapping
of run inputs and dotted keys with ``log`` among them, e.g. ``relations``, ``time_offset_s``,
``gfs_json``), ``presets`` (a list of preset names, instead of ``preset``), ``settings`` (a
mapping name: a mapping of overrides, for variants that change several fields at once) and any
dotted key with a list of values (``slam.rbpf.particles: [30, 60]``).  ``compare`` entries are
an axis name or ``{axis: NAME, a: VALUE, b: VALUE}``.  Relative paths are relative to the spec
file's folder.  Every error names the spec file and the field.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hoverfly.validation import ConfigError

PIPELINES = ("replay", "explore", "fly", "scanmatch", "simulate", "sysid", "faults")
# The preset each pipeline starts from when the spec names none: the CLI's (hoverfly.cli.DEFAULT_PRESET).
DEFAULT_PRESET: dict[str, str | None] = {
    "replay": "replay",
    "explore": "flight",
    "fly": "flight",
    "simulate": "flight",
    "scanmatch": None,
    "sysid": None,
    "faults": "flight",
}
STRATEGY_KEY = {"explore": "exploration.strategy", "fly": "exploration.strategy", "scanmatch": "onboard.match.strategy"}
# Axis name in the spec -> the column that names its values in tables and job parameters.
AXIS_COLUMNS = {
    "worlds": "world",
    "logs": "log",
    "seeds": "seed",
    "strategies": "strategy",
    "presets": "preset",
    "settings": "setting",
}
FIELDS = ("name", "description", "pipeline", "preset", "set", "axes", "metrics", "compare")
# Run inputs that are files: relative paths are taken from the spec's folder.
PATH_INPUTS = ("run.log", "run.relations", "run.gfs_json", "run.model", "run.commands_csv", "run.world")


class SpecError(ConfigError):
    """A campaign spec that cannot be run; the message names the spec file and the field."""


@dataclass(frozen=True)
class AxisValue:
    """One value of an axis: its ``label`` (in job names and tables), the config ``overrides`` (dotted keys) it
    sets, and the ``preset`` it selects (``presets`` axis only)."""

    label: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    preset: str | None = None
    seed: int | None = None


@dataclass(frozen=True)
class Axis:
    """``name`` as in the spec (``worlds``, ``seeds``, a dotted key...), ``column`` its name in tables."""

    name: str
    column: str
    values: tuple[AxisValue, ...]

    @property
    def is_seed(self) -> bool:
        return self.name == "seeds"

    def labels(self) -> list[str]:
        return [v.label for v in self.values]


@dataclass(frozen=True)
class Comparison:
    """Paired comparison of value ``b`` against value ``a`` of the axis whose column is ``column``."""

    column: str
    a: str
    b: str


@dataclass(frozen=True)
class CampaignSpec:
    """A validated spec; ``source`` the file it came from (for messages), ``preset`` the preset of every job
    unless a ``presets`` axis chooses, ``overrides`` the ``set`` section (dotted keys), ``raw`` the mapping as
    written."""

    source: str
    name: str
    description: str
    pipeline: str
    preset: str | None
    overrides: Mapping[str, Any]
    axes: tuple[Axis, ...]
    metrics: tuple[str, ...]
    comparisons: tuple[Comparison, ...]
    raw: Mapping[str, Any] = field(default_factory=dict)

    def group_columns(self) -> list[str]:
        """The columns of the non-seed axes: what a summary groups by."""
        return [a.column for a in self.axes if not a.is_seed]


def _err(source: str, where: str, msg: str) -> SpecError:
    return SpecError(f"{source}: {where}: {msg}" if where else f"{source}: {msg}")


def _label(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def _key(key: Any, source: str, where: str) -> str:
    """A dotted config key; a bare name is a run input (``duration_s`` -> ``run.duration_s``)."""
    if not isinstance(key, str) or not key.strip() or any(not p for p in key.split(".")):
        raise _err(source, where, f"{key!r} is not a config key (SECTION.FIELD, or a run input such as duration_s)")
    return key if "." in key else f"run.{key}"


def _resolve_path(key: str, value: Any, base: Path, source: str, where: str) -> Any:
    """Paths of file inputs made absolute from the spec's folder; a missing file is an error (not a world name)."""
    if key not in PATH_INPUTS or value is None:
        return value
    if not isinstance(value, str):
        raise _err(source, where, f"expected a file name, got {value!r}")
    if key == "run.world":
        from hoverfly.world.builtin import BUILTIN_WORLDS
        from hoverfly.world.resolve import GENERATED_NAME

        if value in BUILTIN_WORLDS or (GENERATED_NAME.match(value) and not (base / value).exists()):
            return value
    p = Path(value).expanduser()
    if not p.is_absolute():
        p = base / p
    if not p.exists():
        what = "a built-in world or a world file" if key == "run.world" else "a file"
        raise _err(source, where, f"{value!r}: no such file ({p}); expected {what}")
    return str(p.resolve())


def _overrides(data: Any, base: Path, source: str, where: str) -> dict[str, Any]:
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise _err(source, where, f"expected a mapping of config keys to values, got {type(data).__name__}")
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = _key(k, source, f"{where}.{k}")
        if isinstance(v, Mapping):
            raise _err(source, f"{where}.{k}", "expected a value; write nested fields as dotted keys (a.b.c: 1)")
        out[key] = _resolve_path(key, v, base, source, f"{where}.{k}")
    return out


def parse_seeds(value: Any, source: str = "spec", where: str = "axes.seeds") -> list[int]:
    """A list of seeds, one seed or ``"A..B"`` (inclusive), as distinct integers >= 0 in the order given."""
    bad = _err(source, where, f"{value!r}: expected a list of integers >= 0, one integer or a range 'A..B'")
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+)\s*\.\.\s*(\d+)\s*", value)
        if not m or int(m.group(1)) > int(m.group(2)):
            raise bad
        seeds = list(range(int(m.group(1)), int(m.group(2)) + 1))
    elif isinstance(value, int) and not isinstance(value, bool):
        seeds = [value]
    elif isinstance(value, list) and value:
        seeds = value
    else:
        raise bad
    if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise bad
    if len(set(seeds)) != len(seeds):
        raise _err(source, where, f"{value!r}: a seed appears twice")
    return list(seeds)


def _named(data: Any, source: str, where: str) -> list[tuple[str, Any]]:
    """A list (labels from the values) or a mapping (labels its keys) as (label, value) pairs, non-empty."""
    if isinstance(data, Mapping):
        items = [(str(k), v) for k, v in data.items()]
    elif isinstance(data, list):
        items = [(_label(v) if not isinstance(v, str) else v, v) for v in data]
    else:
        raise _err(source, where, f"expected a list or a mapping, got {type(data).__name__}")
    if not items:
        raise _err(source, where, "no value given")
    labels = [k for k, _ in items]
    dup = sorted({k for k in labels if labels.count(k) > 1})
    if dup:
        raise _err(source, where, f"the value(s) {dup} appear twice")
    return items


def _axis(name: Any, data: Any, pipeline: str, base: Path, source: str) -> Axis:
    where = f"axes.{name}"
    if not isinstance(name, str):
        raise _err(source, where, "axis names are strings")
    if name == "seeds":
        return Axis(name, "seed", tuple(AxisValue(str(s), {"run.seed": s}, seed=s) for s in parse_seeds(data, source)))
    if name in ("worlds", "logs"):
        key = "run.world" if name == "worlds" else "run.log"
        values = []
        for label, v in _named(data, source, where):
            w = f"{where}.{label}"
            if isinstance(v, Mapping):
                over = _overrides(v, base, source, w)
                if key not in over:
                    raise _err(source, w, f"a mapping of inputs needs {key.split('.')[1]!r} (the file)")
            else:
                over = {key: _resolve_path(key, v, base, source, w)}
            if isinstance(data, list) and isinstance(v, str) and over[key] != v:
                label = Path(v).name.split(".")[0]  # a file given by path is labelled by its name
            values.append(AxisValue(label, over))
        labels = [v.label for v in values]
        if len(set(labels)) != len(labels):
            raise _err(source, where, f"two files have the same name {labels}; give them names (a mapping)")
        return Axis(name, AXIS_COLUMNS[name], tuple(values))
    if name == "strategies":
        if pipeline not in STRATEGY_KEY:
            raise _err(source, where, f"pipeline {pipeline!r} has no strategy (only {sorted(STRATEGY_KEY)})")
        return Axis(
            name,
            "strategy",
            tuple(AxisValue(label, {STRATEGY_KEY[pipeline]: v}) for label, v in _named(data, source, where)),
        )
    if name == "presets":
        from hoverfly.config import preset_names

        values = []
        for label, v in _named(data, source, where):
            if v is not None and v not in preset_names():
                raise _err(source, f"{where}.{label}", f"{v!r}: no such preset; available: {preset_names()}")
            values.append(AxisValue("defaults" if v is None else label, preset=v))
        return Axis(name, "preset", tuple(values))
    if name == "settings":
        if not isinstance(data, Mapping):
            raise _err(source, where, "expected a mapping of names to overrides (name: {slam.rbpf.particles: 60})")
        items = _named(data, source, where)
        return Axis(name, "setting", tuple(AxisValue(k, _overrides(v, base, source, f"{where}.{k}")) for k, v in items))
    if "." in name:
        key = _key(name, source, where)
        if not isinstance(data, list):
            raise _err(source, where, "expected a list of values for this config key")
        return Axis(
            name,
            key,
            tuple(
                AxisValue(label, {key: _resolve_path(key, v, base, source, where)})
                for label, v in _named(data, source, where)
            ),
        )
    allowed = [*AXIS_COLUMNS, "a dotted config key such as slam.rbpf.particles"]
    raise _err(source, where, f"unknown axis {name!r}; allowed: {allowed}")


def _comparisons(data: Any, axes: tuple[Axis, ...], source: str) -> tuple[Comparison, ...]:
    if data is None:
        return ()
    if not isinstance(data, list):
        raise _err(source, "compare", "expected a list of axis names or {axis, a, b} mappings")
    if not any(a.is_seed for a in axes):
        raise _err(source, "compare", "paired comparisons pair jobs by seed: add a seeds axis")
    by_name = {a.name: a for a in axes} | {a.column: a for a in axes}
    out = []
    for i, entry in enumerate(data):
        where = f"compare[{i}]"
        name, a, b = (entry, None, None) if isinstance(entry, str) else (None, None, None)
        if isinstance(entry, Mapping):
            unknown = sorted(set(entry) - {"axis", "a", "b"})
            if unknown or "axis" not in entry:
                raise _err(source, where, f"expected keys axis, a and b, got {sorted(entry)}")
            name, a, b = entry["axis"], entry.get("a"), entry.get("b")
        axis = by_name.get(name) if isinstance(name, str) else None
        if axis is None or axis.is_seed:
            raise _err(
                source,
                where,
                f"{name!r} is not a non-seed axis of this spec ({[x.name for x in axes if not x.is_seed]})",
            )
        labels = axis.labels()
        if a is None and b is None:
            if len(labels) < 2:
                raise _err(source, where, f"axis {axis.name} has one value: nothing to compare")
            out += [Comparison(axis.column, labels[0], other) for other in labels[1:]]
            continue
        for which, v in (("a", a), ("b", b)):
            if _label(v) not in labels:
                raise _err(source, f"{where}.{which}", f"{v!r} is not a value of axis {axis.name} ({labels})")
        if _label(a) == _label(b):
            raise _err(source, where, "a and b are the same value")
        out.append(Comparison(axis.column, _label(a), _label(b)))
    return tuple(out)


def spec_from_dict(data: Any, source: str = "spec", base: Path | None = None) -> CampaignSpec:
    """Validate a spec mapping (as read from YAML); ``source`` names it in errors, ``base`` is the folder
    relative paths start from (default: the current one)."""
    base = base or Path.cwd()
    if not isinstance(data, Mapping):
        raise _err(source, "", f"expected a mapping with pipeline, axes and metrics, got {type(data).__name__}")
    unknown = sorted(set(map(str, data)) - set(FIELDS))
    if unknown:
        raise _err(source, str(unknown[0]), f"unknown field; allowed: {list(FIELDS)}")
    pipeline = data.get("pipeline")
    if pipeline not in PIPELINES:
        raise _err(source, "pipeline", f"{pipeline!r}: must be one of {list(PIPELINES)}")
    for text_field in ("name", "description"):
        if text_field in data and not isinstance(data[text_field], str):
            raise _err(source, text_field, "expected a string")
    axes_data = data.get("axes")
    if axes_data is None:
        axes_data = {}
    if not isinstance(axes_data, Mapping):
        raise _err(source, "axes", f"expected a mapping of axis names to values, got {type(axes_data).__name__}")
    axes = tuple(_axis(k, v, pipeline, base, source) for k, v in axes_data.items())
    columns = [a.column for a in axes]
    if len(set(columns)) != len(columns):
        raise _err(source, "axes", f"two axes set the same thing: {columns}")
    if "presets" in axes_data and "preset" in data:
        raise _err(source, "preset", "give either preset or a presets axis, not both")
    preset = None if "presets" in axes_data else data.get("preset", DEFAULT_PRESET[pipeline])
    if preset is not None:
        from hoverfly.config import preset_names

        if not isinstance(preset, str) or preset not in preset_names():
            raise _err(source, "preset", f"{preset!r}: no such preset; available: {preset_names()}")
    metrics = data.get("metrics")
    if (
        not isinstance(metrics, list)
        or not metrics
        or not all(isinstance(m, str) and re.fullmatch(r"[A-Za-z0-9_.+-]+", m) for m in metrics)
    ):
        raise _err(source, "metrics", f"{metrics!r}: expected a non-empty list of metric names (keys of metrics.json)")
    if len(set(metrics)) != len(metrics):
        raise _err(source, "metrics", "a metric appears twice")
    spec = CampaignSpec(
        source=source,
        name=str(data.get("name") or Path(source).stem),
        description=str(data.get("description", "")),
        pipeline=pipeline,
        preset=preset,
        overrides=_overrides(data.get("set"), base, source, "set"),
        axes=axes,
        metrics=tuple(metrics),
        comparisons=_comparisons(data.get("compare"), axes, source),
        raw=dict(data),
    )
    _check_configs(spec)
    return spec


def _check_configs(spec: CampaignSpec) -> None:
    """Build the config of ``set`` alone and of each axis value over it, so a bad key or value is named where
    it is written, before any job runs."""
    from hoverfly.config import build_config

    def build(preset: str | None, over: Mapping[str, Any], where: str) -> None:
        try:
            build_config(preset, (), dict(over))
        except ConfigError as e:
            msg = str(e).removeprefix("command line: ")
            raise _err(spec.source, where, msg) from None

    build(spec.preset, spec.overrides, "set")
    for axis in spec.axes:
        for v in axis.values[:1] if axis.is_seed else axis.values:  # seeds are checked by parse_seeds
            where = f"axes.{axis.name}" + ("" if axis.is_seed else f".{v.label}")
            build(v.preset if axis.name == "presets" else spec.preset, {**spec.overrides, **v.overrides}, where)


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate the spec file ``path`` (see the module docstring); a :class:`SpecError` names the field."""
    from hoverfly.config import read_yaml_file

    p = Path(path)
    try:
        data = read_yaml_file(p)
    except ConfigError as e:
        raise SpecError(str(e).replace("config file", "campaign spec")) from None
    return spec_from_dict(data, str(p), p.resolve().parent)
