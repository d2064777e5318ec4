"""Floor-plan import: a 2D occupancy image (PGM/PNG) or a ROS map_server map YAML as a 3D world.

Pixels are classified as ROS map_server does (http://wiki.ros.org/map_server, "trinary"
mode): with the pixel's value v in 0..255 (colour images: the mean of the channels),
the occupancy probability is p = (255 - v) / 255, or p = v / 255 when ``negate`` is set.
A pixel with p > occupied_thresh is occupied, p < free_thresh is free, anything else
unknown.  Image row 0 is the top of the map (largest y); the map origin is the world
(x, y) of the lower-left corner of the bottom-left pixel, and an origin yaw turns the
map about that corner.

Every occupied pixel becomes wall, extruded from the floor (z = 0) to ``wall_height_m``.
To keep the prism count small, occupied pixels are merged into rectangles: each image
row is split into runs of occupied pixels, and a run continues the rectangle above it
when the row above has a run over exactly the same columns.

Start pose: the free pixel with the largest clearance (Euclidean distance to the nearest
pixel that is not free, the image border counting as not free); among pixels within half
a pixel of that clearance, the one nearest the centroid of all free pixels.  The start is
at its centre, at 1.0 m height (or half the wall height if lower), facing the map's +x.
A map YAML may name its own start instead, ``start: [x, y, yaw_deg]`` (metres in the map
frame, degrees; a key of this project's that map_server readers skip), at the same height.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from hoverfly.transform import se2_transform_points
from hoverfly.world.model import Prism, World, WorldError

IMAGE_SUFFIXES = (".pgm", ".png", ".ppm", ".pbm", ".bmp", ".tif", ".tiff", ".jpg", ".jpeg")
MAP_YAML_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")
DEFAULT_FREE_THRESH = 0.196
START_HEIGHT_M = 1.0


def _read_gray(path: Path, where: str) -> NDArray[np.float64]:
    """Pixel values (H, W) on a 0..255 scale; colour images averaged over their colour channels."""
    if not path.is_file():
        raise WorldError(f"{where}: image file not found: {path}")
    try:
        with Image.open(path) as img:
            img.load()
            if img.mode in ("I", "I;16", "I;16B", "I;16L", "F"):
                raw = np.asarray(img, dtype=np.float64)
                top = 65535.0 if raw.max(initial=0.0) > 255.0 else 255.0
                return raw * (255.0 / top)
            rgb = np.asarray(img.convert("RGB"), dtype=np.float64)
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise WorldError(f"{where}: not a readable image ({path}): {e}") from e
    return np.asarray(rgb.mean(axis=2), dtype=np.float64)


def _rectangles(occupied: NDArray[np.bool_]) -> list[tuple[int, int, int, int]]:
    """Cover the True pixels of an (H, W) mask by rectangles (row_top, row_bottom, col_start, col_end).

    Rows are inclusive, columns half-open.  Row runs are merged downwards while the run
    below covers exactly the same columns.
    """
    h, w = occupied.shape
    rects: list[tuple[int, int, int, int]] = []
    active: dict[tuple[int, int], int] = {}
    padded = np.zeros(w + 2, dtype=np.int8)
    for r in range(h):
        padded[1:-1] = occupied[r]
        edges = np.flatnonzero(np.diff(padded))
        runs = set(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))
        for key in [k for k in active if k not in runs]:
            rects.append((active.pop(key), r - 1, key[0], key[1]))
        for run in runs:
            active.setdefault(run, r)
    for key, r0 in active.items():
        rects.append((r0, h - 1, key[0], key[1]))
    return rects


def _start_pixel(free: NDArray[np.bool_]) -> tuple[int, int] | None:
    """(row, col) of the start pixel (see the module docstring), or None with no free pixel."""
    if not free.any():
        return None
    from scipy import ndimage  # deferred: only floor-plan import needs scipy

    clearance = ndimage.distance_transform_edt(np.pad(free, 1, constant_values=False))[1:-1, 1:-1]
    rows, cols = np.nonzero(free)
    best = clearance[rows, cols].max()
    near = clearance[rows, cols] >= best - 0.5
    cr, cc = rows.mean(), cols.mean()
    d2 = (rows[near] - cr) ** 2 + (cols[near] - cc) ** 2
    k = int(np.argmin(d2))
    return int(rows[near][k]), int(cols[near][k])


def floorplan_world(
    values: NDArray[np.float64],
    resolution_m_per_px: float,
    *,
    name: str = "floorplan",
    wall_height_m: float = 2.8,
    origin_xyyaw: tuple[float, float, float] = (0.0, 0.0, 0.0),
    occupied_threshold: float = 0.65,
    free_threshold: float = DEFAULT_FREE_THRESH,
    negate: bool = False,
    source: str = "",
    start_xyyaw: tuple[float, float, float] | None = None,
) -> World:
    """A World from pixel values (H, W) on a 0..255 scale, row 0 at the top (largest y).

    ``origin_xyyaw`` = (x m, y m, yaw rad) of the lower-left image corner in the world;
    ``start_xyyaw`` (x m, y m, yaw rad), when given, is the start instead of the one found.
    """
    where = source or name
    if not (math.isfinite(resolution_m_per_px) and resolution_m_per_px > 0):
        raise WorldError(f"{where}: resolution ({resolution_m_per_px}) must be a finite number > 0 (metres per pixel)")
    if not (math.isfinite(wall_height_m) and wall_height_m > 0):
        raise WorldError(f"{where}: wall_height_m ({wall_height_m}) must be a finite number > 0")
    if not 0.0 <= free_threshold <= occupied_threshold <= 1.0:
        raise WorldError(
            f"{where}: thresholds must satisfy 0 <= free_thresh ({free_threshold}) <= "
            f"occupied_thresh ({occupied_threshold}) <= 1"
        )
    p_occ = values / 255.0 if negate else (255.0 - values) / 255.0
    occupied = p_occ > occupied_threshold
    free = p_occ < free_threshold
    if not occupied.any():
        raise WorldError(
            f"{where}: no occupied pixels (none with p > occupied_thresh = {occupied_threshold}, p = "
            f"{'v' if negate else '(255 - v)'} / 255); check negate and the thresholds"
        )
    h, _w = occupied.shape
    res = float(resolution_m_per_px)
    origin = np.array([float(v) for v in origin_xyyaw])
    prisms = []
    for i, (r0, r1, c0, c1) in enumerate(_rectangles(occupied)):
        x0, x1 = c0 * res, c1 * res
        y0, y1 = (h - 1 - r1) * res, (h - r0) * res
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        prisms.append(Prism(se2_transform_points(origin, corners), 0.0, wall_height_m, "wall", f"px_rect_{i}"))
    start: tuple[float, float, float, float] | None = None
    pix = None if start_xyyaw is not None else _start_pixel(free)
    if start_xyyaw is not None:
        start = (
            float(start_xyyaw[0]),
            float(start_xyyaw[1]),
            min(START_HEIGHT_M, 0.5 * wall_height_m),
            float(start_xyyaw[2]),
        )
    elif pix is not None:
        r, col = pix
        sx, sy = se2_transform_points(origin, np.array([[(col + 0.5) * res, (h - 1 - r + 0.5) * res]]))[0]
        start = (float(sx), float(sy), min(START_HEIGHT_M, 0.5 * wall_height_m), float(origin[2]))
    return World(
        name=name,
        prisms=tuple(prisms),
        floor_z_m=0.0,
        ceiling_z_m=float(wall_height_m),
        start_xyz_yaw=start,
        description=f"floor plan {values.shape[1]} x {values.shape[0]} px at {res} m/px, walls {wall_height_m} m",
        source=source,
    )


def _yaml_number(data: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in data:
        if default is None:
            raise WorldError(f"{where}: missing required key {key!r}")
        return default
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise WorldError(f"{where}: {key}: expected a finite number, got {v!r}")
    return float(v)


def _load_map_yaml(path: Path, resolution_m_per_px: float | None, wall_height_m: float) -> World:
    where = str(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise WorldError(f"{where}: YAML syntax error{at}: {getattr(e, 'problem', None) or e}") from e
    except (OSError, UnicodeDecodeError) as e:
        raise WorldError(f"{where}: cannot read map YAML: {e}") from e
    if not isinstance(data, dict):
        raise WorldError(f"{where}: a map YAML must be a mapping with keys {', '.join(MAP_YAML_KEYS)}")
    if "image" not in data:
        raise WorldError(f"{where}: missing required key 'image' (the map image, relative to the YAML)")
    if not isinstance(data["image"], str) or not data["image"]:
        raise WorldError(f"{where}: image: expected a file name, got {data['image']!r}")
    mode = data.get("mode", "trinary")
    if mode not in ("trinary", "scale"):
        raise WorldError(f"{where}: mode: {mode!r} is not supported; allowed: trinary, scale")
    resolution = _yaml_number(data, "resolution", where)
    if resolution_m_per_px is not None:
        resolution = resolution_m_per_px
    origin = data.get("origin", [0.0, 0.0, 0.0])
    if not isinstance(origin, list) or len(origin) not in (2, 3):
        raise WorldError(f"{where}: origin: expected [x, y, yaw], got {origin!r}")
    for v in origin:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise WorldError(f"{where}: origin: expected [x, y, yaw] numbers, got {origin!r}")
    ox, oy = float(origin[0]), float(origin[1])
    oyaw = float(origin[2]) if len(origin) == 3 else 0.0
    negate = data.get("negate", 0)
    if negate not in (0, 1):  # also admits False/True
        raise WorldError(f"{where}: negate: expected 0 or 1, got {negate!r}")
    occ = _yaml_number(data, "occupied_thresh", where, 0.65)
    free = _yaml_number(data, "free_thresh", where, DEFAULT_FREE_THRESH)
    start: tuple[float, float, float] | None = None
    if data.get("start") is not None:
        st = data["start"]
        if (
            not isinstance(st, list)
            or len(st) != 3
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in st)
        ):
            raise WorldError(f"{where}: start: expected [x, y, yaw_deg] numbers, got {st!r}")
        start = (float(st[0]), float(st[1]), math.radians(float(st[2])))
    image_path = Path(data["image"])
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    values = _read_gray(image_path, f"{where}: image")
    return floorplan_world(
        values,
        resolution,
        name=path.stem,
        wall_height_m=wall_height_m,
        origin_xyyaw=(ox, oy, oyaw),
        occupied_threshold=occ,
        free_threshold=free,
        negate=bool(negate),
        source=where,
        start_xyyaw=start,
    )


def load_floorplan(
    path: str | Path,
    resolution_m_per_px: float | None = None,
    wall_height_m: float = 2.8,
    origin_xy_m: tuple[float, float] = (0.0, 0.0),
    occupied_threshold: float = 0.65,
    negate: bool = False,
) -> World:
    """A World from a floor-plan image (PGM/PNG/...) or a ROS map_server YAML (``.yaml``/``.yml``).

    For a plain image, ``resolution_m_per_px`` (metres per pixel) is required and
    ``origin_xy_m`` is the world position of the image's lower-left corner.  For a map
    YAML, ``resolution``, ``origin``, ``negate``, ``occupied_thresh`` and ``free_thresh``
    come from the YAML (the keyword arguments for them are not used), except that a given
    ``resolution_m_per_px`` overrides the YAML's resolution.  Walls rise from z = 0 to
    ``wall_height_m``, which is also the ceiling.
    """
    p = Path(path)
    if not p.exists():
        raise WorldError(f"{p}: floor-plan file not found")
    if p.suffix.lower() in (".yaml", ".yml"):
        return _load_map_yaml(p, resolution_m_per_px, wall_height_m)
    if resolution_m_per_px is None:
        raise WorldError(
            f"{p}: a plain image needs resolution_m_per_px (metres per pixel); "
            "or give a map_server YAML that has 'resolution'"
        )
    values = _read_gray(p, str(p))
    return floorplan_world(
        values,
        resolution_m_per_px,
        name=p.stem,
        wall_height_m=wall_height_m,
        origin_xyyaw=(float(origin_xy_m[0]), float(origin_xy_m[1]), 0.0),
        occupied_threshold=occupied_threshold,
        free_threshold=min(DEFAULT_FREE_THRESH, occupied_threshold),
        negate=negate,
        source=str(p),
    )
