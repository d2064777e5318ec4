"""One way to name a world on the command line: a built-in name or a file.

:func:`resolve_world` is what every CLI command that takes a world calls.
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from hoverfly.world.builtin import BUILTIN_WORLDS, builtin_world
from hoverfly.world.files import load_world_file
from hoverfly.world.floorplan import IMAGE_SUFFIXES, load_floorplan
from hoverfly.world.model import World, WorldError

# The largest world side: the truth grids of evaluation and planning are 5 cm cells over the whole world
# (10,000 x 10,000 cells at this bound, about 1 GB with their distance transform).
MAX_EXTENT_M = 500.0

# A generated building's name: KIND-SEED, KIND one of hoverfly.world.generate.KINDS ("office-3", "lab-901").
GENERATED_NAME = re.compile(r"^(office|lab|atrium|corridor)-([0-9]{1,9})$")


def check_extent(world: World, where: str) -> World:
    """``world``, or a WorldError if it is larger than :data:`MAX_EXTENT_M` on a side."""
    x0, y0, x1, y1 = world.bounds_xy_m()
    w, h = x1 - x0, y1 - y0
    if max(w, h) > MAX_EXTENT_M:
        raise WorldError(
            f"{where}: the world is {w:.0f} x {h:.0f} m, larger than the {MAX_EXTENT_M:.0f} m a side hoverfly "
            "simulates (check a floor plan's resolution, in metres per pixel)"
        )
    return world


def resolve_world(spec: str | Path, *, resolution_m_per_px: float | None = None, wall_height_m: float = 2.8) -> World:
    """The world named by ``spec``.

    ``spec`` is, in this order: a built-in world name (see ``BUILTIN_WORLDS``); a generated
    building's name, ``KIND-SEED`` (``office-3``: ``hoverfly.world.generate.generate_world``,
    the same building as ``hoverfly world generate office --seed 3``); a world
    YAML file (a mapping with a ``prisms`` key); a ROS map_server YAML (with an ``image``
    key); or a floor-plan image (.pgm, .png, ...).  ``resolution_m_per_px`` and
    ``wall_height_m`` apply to floor plans only (see
    :func:`hoverfly.world.floorplan.load_floorplan`).
    """
    text = str(spec)
    if text in BUILTIN_WORLDS:
        return builtin_world(text)
    m = GENERATED_NAME.match(text)
    if m is not None and not Path(text).exists():
        from hoverfly.world.generate import generate_world

        return generate_world(m.group(1), int(m.group(2)))
    return check_extent(_load(text, resolution_m_per_px, wall_height_m), text)


def _load(text: str, resolution_m_per_px: float | None, wall_height_m: float) -> World:
    path = Path(text)
    if not path.is_file():
        raise WorldError(
            f"unknown world {text!r}: not a built-in world ({', '.join(BUILTIN_WORLDS)}), "
            "not a generated building (KIND-SEED, KIND one of office, lab, atrium, corridor) and no such file"
        )
    suffix = path.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return load_floorplan(path, resolution_m_per_px=resolution_m_per_px, wall_height_m=wall_height_m)
    if suffix in (".yaml", ".yml"):
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (yaml.YAMLError, OSError, UnicodeDecodeError):
            return load_world_file(path)  # reports the syntax error with its line
        if isinstance(data, dict) and "image" in data and "prisms" not in data:
            return load_floorplan(path, resolution_m_per_px=resolution_m_per_px, wall_height_m=wall_height_m)
        if isinstance(data, dict) and "prisms" in data:
            return load_world_file(path)
        raise WorldError(
            f"{path}: neither a world file (a mapping with 'prisms') nor a map_server YAML (a mapping with 'image')"
        )
    raise WorldError(
        f"{path}: unsupported world file type {suffix or '(none)'!r}; expected a built-in name "
        f"({', '.join(BUILTIN_WORLDS)}), a .yaml/.yml world or map file, or an image ({', '.join(IMAGE_SUFFIXES)})"
    )
