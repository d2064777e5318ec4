"""World files: a :class:`~hoverfly.world.model.World` as YAML.

Schema (documented with an example in docs/worlds.md)::

    name: my_world              # optional, default: the file's stem
    description: free text      # optional
    floor_z_m: 0.0              # optional, default 0.0
    ceiling_z_m: 3.0            # optional, default 3.0
    start: [x, y, z, yaw_deg]   # optional; metres and degrees
    prisms:                     # required, a list (may be empty)
      - kind: wall              # optional, any string, default "wall"
        name: north             # optional string
        material: glass         # optional: opaque (default), glass, mirror or absorber (what the laser sees)
        z: [z_min, z_max]       # required, metres
        # exactly one shape:
        footprint: [[x, y], [x, y], [x, y], ...]   # a simple polygon, >= 3 points
        box: [x_min, y_min, x_max, y_max]          # axis-aligned rectangle
        segment: [x0, y0, x1, y1]                  # straight wall, needs thickness_m
        circle: [cx, cy, r]                        # cylinder, optional sides (default 16)

Every malformed entry is refused with a :class:`WorldError` naming the file, the entry
(``prisms[3] 'desk'``) and the field.  :func:`save_world_file` writes every prism as a
``footprint`` so that loading gives back the same prisms.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hoverfly.world.model import MATERIALS, Prism, World, WorldError

TOP_KEYS = ("name", "description", "floor_z_m", "ceiling_z_m", "start", "prisms")
SHAPE_KEYS = ("footprint", "box", "segment", "circle")
PRISM_KEYS = ("kind", "name", "z", *SHAPE_KEYS, "thickness_m", "sides", "material")


def _number(value: Any, where: str) -> float:
    """A finite float from a YAML scalar, or a WorldError saying where."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = ""
        if isinstance(value, str):
            try:
                float(value)
                hint = " (read as text: YAML 1.1 needs a dot in exponent numbers, e.g. 1.0e-3)"
            except ValueError:
                pass
        raise WorldError(f"{where}: expected a number, got {value!r}{hint}")
    v = float(value)
    if not math.isfinite(v):
        raise WorldError(f"{where}: expected a finite number, got {value!r}")
    return v


def _numbers(value: Any, n: int, where: str, layout: str) -> list[float]:
    """Exactly ``n`` numbers given as a YAML list ``layout``."""
    if not isinstance(value, list) or len(value) != n:
        raise WorldError(f"{where}: expected {layout}, got {value!r}")
    return [_number(v, where) for v in value]


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise WorldError(f"{where}: expected a string, got {value!r}")
    return value


def _prism_from_entry(entry: Any, where: str) -> Prism:
    """One prism from one ``prisms`` list entry; ``where`` is e.g. "world.yaml: prisms[3]"."""
    if not isinstance(entry, dict):
        raise WorldError(f"{where}: expected a mapping with keys {', '.join(PRISM_KEYS)}, got {entry!r}")
    name = entry.get("name", "")
    if not isinstance(name, str):
        raise WorldError(f"{where}: name: expected a string, got {name!r}")
    if name:
        where = f"{where} {name!r}"
    unknown = [k for k in entry if k not in PRISM_KEYS]
    if unknown:
        raise WorldError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(PRISM_KEYS)}")
    kind = _string(entry.get("kind", "wall"), f"{where}: kind")
    material = _string(entry.get("material", "opaque"), f"{where}: material")
    if material not in MATERIALS:
        raise WorldError(f"{where}: material: {material!r} is not one of {', '.join(MATERIALS)}")
    if "z" not in entry:
        raise WorldError(f"{where}: missing required key 'z' ([z_min, z_max] in metres)")
    z_min, z_max = _numbers(entry["z"], 2, f"{where}: z", "[z_min, z_max]")
    if not z_max > z_min:
        raise WorldError(f"{where}: z: z_max ({z_max}) must be > z_min ({z_min})")
    shapes = [k for k in SHAPE_KEYS if k in entry]
    if len(shapes) != 1:
        got = ", ".join(shapes) if shapes else "none"
        raise WorldError(f"{where}: expected exactly one shape key of {', '.join(SHAPE_KEYS)}; got {got}")
    shape = shapes[0]
    value = entry[shape]
    if "thickness_m" in entry and shape != "segment":
        raise WorldError(f"{where}: thickness_m: only allowed with segment, not with {shape}")
    if "sides" in entry and shape != "circle":
        raise WorldError(f"{where}: sides: only allowed with circle, not with {shape}")
    try:
        if shape == "footprint":
            if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 for p in value):
                raise WorldError(f"{where}: footprint: expected a list of [x, y] pairs, got {value!r}")
            if len(value) < 3:
                raise WorldError(f"{where}: footprint: expected at least 3 [x, y] pairs, got {len(value)}")
            xy = np.array([[_number(c, f"{where}: footprint[{i}]") for c in p] for i, p in enumerate(value)])
            return Prism(xy, z_min, z_max, kind, name, material)
        if shape == "box":
            x0, y0, x1, y1 = _numbers(value, 4, f"{where}: box", "[x_min, y_min, x_max, y_max]")
            if not (x1 > x0 and y1 > y0):
                raise WorldError(f"{where}: box: need x_max > x_min and y_max > y_min, got {value!r}")
            return Prism.box(x0, y0, x1, y1, z_min, z_max, kind, name, material)
        if shape == "segment":
            x0, y0, x1, y1 = _numbers(value, 4, f"{where}: segment", "[x0, y0, x1, y1]")
            if "thickness_m" not in entry:
                raise WorldError(f"{where}: segment: missing required key 'thickness_m' (wall thickness in metres)")
            thickness = _number(entry["thickness_m"], f"{where}: thickness_m")
            if thickness <= 0:
                raise WorldError(f"{where}: thickness_m ({thickness}) must be > 0")
            if x0 == x1 and y0 == y1:
                raise WorldError(f"{where}: segment: the two end points are equal, got {value!r}")
            return Prism.segment_wall(x0, y0, x1, y1, thickness, z_min, z_max, kind, name, material)
        cx, cy, r = _numbers(value, 3, f"{where}: circle", "[cx, cy, r]")
        if r <= 0:
            raise WorldError(f"{where}: circle: radius ({r}) must be > 0")
        sides = entry.get("sides", 16)
        if isinstance(sides, bool) or not isinstance(sides, int) or sides < 3:
            raise WorldError(f"{where}: sides: expected an integer >= 3, got {sides!r}")
        return Prism.cylinder(cx, cy, r, z_min, z_max, kind, name, sides=sides, material=material)
    except WorldError as e:
        if str(e).startswith(where):
            raise
        # An error from Prism itself (e.g. zero area): say where it came from.
        raise WorldError(f"{where}: {shape}: {e}") from e


def world_from_dict(data: Any, source: str = "<dict>", default_name: str = "world") -> World:
    """A World from the parsed YAML ``data`` (see the module docstring); errors name ``source``."""
    if not isinstance(data, dict):
        got = "an empty file" if data is None else f"a {type(data).__name__}"
        raise WorldError(f"{source}: top level must be a mapping with keys {', '.join(TOP_KEYS)}; got {got}")
    unknown = [k for k in data if k not in TOP_KEYS]
    if unknown:
        raise WorldError(f"{source}: unknown key {unknown[0]!r}; allowed: {', '.join(TOP_KEYS)}")
    if "prisms" not in data:
        raise WorldError(f"{source}: missing required key 'prisms' (a list of prisms)")
    name = _string(data.get("name", default_name), f"{source}: name")
    description = _string(data.get("description", ""), f"{source}: description")
    floor = _number(data.get("floor_z_m", 0.0), f"{source}: floor_z_m")
    ceiling = _number(data.get("ceiling_z_m", 3.0), f"{source}: ceiling_z_m")
    if not ceiling > floor:
        raise WorldError(f"{source}: ceiling_z_m ({ceiling}) must be > floor_z_m ({floor})")
    start: tuple[float, float, float, float] | None = None
    if data.get("start") is not None:
        x, y, z, yaw_deg = _numbers(data["start"], 4, f"{source}: start", "[x, y, z, yaw_deg]")
        if not floor <= z <= ceiling:
            raise WorldError(
                f"{source}: start: z ({z}) must lie between floor_z_m ({floor}) and ceiling_z_m ({ceiling})"
            )
        start = (x, y, z, math.radians(yaw_deg))
    entries = data["prisms"]
    if entries is None:
        entries = []
    if not isinstance(entries, list):
        raise WorldError(f"{source}: prisms: expected a list of prisms, got {entries!r}")
    prisms = tuple(_prism_from_entry(e, f"{source}: prisms[{i}]") for i, e in enumerate(entries))
    return World(
        name=name,
        prisms=prisms,
        floor_z_m=floor,
        ceiling_z_m=ceiling,
        start_xyz_yaw=start,
        description=description,
        source=source,
    )


def load_world_file(path: str | Path) -> World:
    """Read a world YAML file (schema in the module docstring); raise WorldError naming file, entry and field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as e:
        raise WorldError(f"{p}: world file not found") from e
    except (OSError, UnicodeDecodeError) as e:
        raise WorldError(f"{p}: cannot read world file: {e}") from e
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise WorldError(f"{p}: YAML syntax error{at}: {problem}") from e
    return world_from_dict(data, source=str(p), default_name=p.stem)


class _Flow(list[Any]):
    """A list that the dumper writes on one line: ``[1.0, 2.0]``."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Flow, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))


def world_to_dict(world: World) -> dict[str, Any]:
    """The YAML-ready mapping of ``world``: every prism as a ``footprint`` (floats written exactly)."""
    out: dict[str, Any] = {"name": world.name}
    if world.description:
        out["description"] = world.description
    out["floor_z_m"] = float(world.floor_z_m)
    out["ceiling_z_m"] = float(world.ceiling_z_m)
    if world.start_xyz_yaw is not None:
        x, y, z, yaw = world.start_xyz_yaw
        out["start"] = _Flow([float(x), float(y), float(z), math.degrees(yaw)])
    prisms = []
    for pr in world.prisms:
        entry: dict[str, Any] = {"kind": pr.kind}
        if pr.name:
            entry["name"] = pr.name
        if pr.material != "opaque":
            entry["material"] = pr.material
        entry["footprint"] = _Flow(_Flow([float(a), float(b)]) for a, b in pr.footprint_xy_m)
        entry["z"] = _Flow([pr.z_min_m, pr.z_max_m])
        prisms.append(entry)
    out["prisms"] = prisms
    return out


def save_world_file(world: World, path: str | Path) -> Path:
    """Write ``world`` as a world YAML file at ``path`` (parents created); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.dump(world_to_dict(world), Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=200)
    p.write_text(f"# hoverfly world file (schema: docs/worlds.md)\n{text}", encoding="utf-8")
    return p
