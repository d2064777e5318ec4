"""Map files: the ROS map_server format (trinary PGM + YAML) and a PNG picture.

map_server format (https://wiki.ros.org/map_server): a YAML file names an image and
gives ``resolution`` (m per pixel), ``origin`` [x, y, yaw] (world pose of the image's
*lower-left* pixel), ``negate``, ``occupied_thresh``, ``free_thresh`` and ``mode``.
Image row 0 is the *top* of the map (largest y), so the rows are flipped against our
arrays, whose row index grows with y.  A pixel value v reads as p = (255 - v) / 255
(``negate: 0``); p > occupied_thresh is occupied, p < free_thresh free, otherwise
unknown (mode trinary) or p itself (mode scale).

We write what ``map_saver`` writes: occupied 0, free 254, unknown 205, with
``occupied_thresh: 0.65`` and ``free_thresh: 0.196`` (205 reads p = 0.196078..., just
above 0.196, so unknown stays unknown).  Those thresholds describe the image's pixels;
which cells are occupied or free is decided at export by the grid's own thresholds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from PIL import Image, ImageDraw

from hoverfly.io.atomic import atomic_path
from hoverfly.mapping.grid import OccupancyGrid

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

PIXEL_OCCUPIED = 0
PIXEL_FREE = 254
PIXEL_UNKNOWN = 205
YAML_OCCUPIED_THRESH = 0.65
YAML_FREE_THRESH = 0.196
MODES = ("trinary", "scale")


class MapFileError(ValueError):
    """A map file that cannot be read or written; names the file and the field."""


@dataclass(frozen=True)
class MapServerMap:
    """A map read from a map_server YAML + image.

    ``occupancy`` (ny, nx) int8 is 100 occupied, 0 free, -1 unknown (nav_msgs/OccupancyGrid
    values); ``probability`` (ny, nx) float64 is p = (255 - v) / 255 of each pixel (after
    ``negate``), NaN where unknown.  Row index grows with world y (flipped from the
    image); ``origin_xy_m`` is the world (x, y) of the lower-left corner of cell [0, 0].
    """

    occupancy: NDArray[np.int8]
    probability: FloatArray
    origin_xy_m: tuple[float, float]
    origin_yaw_rad: float
    resolution_m: float
    occupied_thresh: float
    free_thresh: float
    negate: bool
    mode: str
    image_path: Path

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.occupancy.shape[0]), int(self.occupancy.shape[1]))

    def occupied_mask(self) -> BoolArray:
        return np.asarray(self.occupancy == 100, dtype=np.bool_)

    def free_mask(self) -> BoolArray:
        return np.asarray(self.occupancy == 0, dtype=np.bool_)

    def unknown_mask(self) -> BoolArray:
        return np.asarray(self.occupancy == -1, dtype=np.bool_)

    def occupied_points_xy(self) -> FloatArray:
        """(K, 2) world x, y m of occupied cell centres (row-major)."""
        rows, cols = np.nonzero(self.occupied_mask())
        x0, y0 = self.origin_xy_m
        res = self.resolution_m
        return np.column_stack([x0 + (cols + 0.5) * res, y0 + (rows + 0.5) * res]).astype(np.float64)


def trinary_image(occupied: ArrayLike, free: ArrayLike) -> NDArray[np.uint8]:
    """Image (ny, nx) uint8 in map_server convention (row 0 = largest y) from masks (ny, nx) with row ~ y."""
    occ = np.asarray(occupied, dtype=np.bool_)
    fr = np.asarray(free, dtype=np.bool_)
    if occ.ndim != 2 or occ.shape != fr.shape:
        raise ValueError(f"trinary_image: occupied {occ.shape} and free {fr.shape} must be 2-D of the same shape")
    img = np.full(occ.shape, PIXEL_UNKNOWN, dtype=np.uint8)
    img[fr] = PIXEL_FREE
    img[occ] = PIXEL_OCCUPIED
    return np.ascontiguousarray(img[::-1])


def _paths(path: str | Path) -> tuple[Path, Path]:
    p = Path(path)
    if p.suffix.lower() in (".yaml", ".yml"):
        return p, p.with_suffix(".pgm")
    if p.suffix.lower() == ".pgm":
        return p.with_suffix(".yaml"), p
    return p.with_name(p.name + ".yaml"), p.with_name(p.name + ".pgm")


def write_pgm(path: str | Path, image: NDArray[np.uint8]) -> None:
    """Binary (P5) 8-bit PGM of ``image`` (H, W), row 0 written first."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 2 or img.size == 0:
        raise MapFileError(f"{path}: image must be a non-empty 2-D array, got shape {img.shape}")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(f"P5\n# hoverfly map\n{img.shape[1]} {img.shape[0]}\n255\n".encode("ascii"))
        f.write(img.tobytes())


def write_map_server_masks(
    path: str | Path,
    occupied: ArrayLike,
    free: ArrayLike,
    origin_xy_m: tuple[float, float],
    resolution_m: float,
) -> tuple[Path, Path]:
    """Write a trinary map_server map from masks (ny, nx) (row ~ y); returns (yaml path, pgm path).

    ``path`` names the YAML (``.yaml``) or the image (``.pgm``) or the stem; the YAML
    names the image by its file name, relative to the YAML's folder.
    """
    yaml_path, pgm_path = _paths(path)
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise MapFileError(f"{yaml_path}: resolution_m = {resolution_m}: must be a finite number > 0")
    if len(origin_xy_m) != 2 or not all(math.isfinite(float(v)) for v in origin_xy_m):
        raise MapFileError(f"{yaml_path}: origin_xy_m must be 2 finite numbers, got {origin_xy_m!r}")
    write_pgm(pgm_path, trinary_image(occupied, free))
    meta = {
        "image": pgm_path.name,
        "resolution": float(resolution_m),
        "origin": [float(origin_xy_m[0]), float(origin_xy_m[1]), 0.0],
        "negate": 0,
        "occupied_thresh": YAML_OCCUPIED_THRESH,
        "free_thresh": YAML_FREE_THRESH,
        "mode": "trinary",
    }
    with atomic_path(yaml_path) as tmp:
        tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path, pgm_path


def write_map_server(path: str | Path, grid: OccupancyGrid) -> tuple[Path, Path]:
    """Write ``grid`` (its occupied / free masks over its current bounds) as map_server YAML + PGM."""
    if grid.shape == (0, 0):
        raise MapFileError(f"{path}: the grid is empty (no scan inserted); nothing to write")
    return write_map_server_masks(path, grid.occupied_mask(), grid.free_mask(), grid.origin_xy_m, grid.resolution_m)


def _field(meta: dict[str, Any], name: str, yaml_path: Path) -> Any:
    if name not in meta:
        raise MapFileError(f"{yaml_path}: missing field {name!r}")
    return meta[name]


def _number(meta: dict[str, Any], name: str, yaml_path: Path, lo: float, hi: float) -> float:
    v = _field(meta, name, yaml_path)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
        raise MapFileError(f"{yaml_path}: field {name!r} = {v!r}: must be a number in [{lo}, {hi}]")
    return float(v)


def read_map_server(path: str | Path) -> MapServerMap:
    """Read a map_server YAML and its image (PGM, PNG, anything Pillow reads, as grey)."""
    yaml_path = Path(path)
    try:
        meta = yaml.safe_load(yaml_path.read_text())
    except FileNotFoundError as e:
        raise MapFileError(f"{yaml_path}: no such map file") from e
    except yaml.YAMLError as e:
        raise MapFileError(f"{yaml_path}: not valid YAML: {e}") from e
    if not isinstance(meta, dict):
        raise MapFileError(f"{yaml_path}: expected a mapping of fields (image, resolution, origin, ...)")
    image = _field(meta, "image", yaml_path)
    if not isinstance(image, str) or not image:
        raise MapFileError(f"{yaml_path}: field 'image' = {image!r}: must be a file name")
    resolution = _number(meta, "resolution", yaml_path, 1e-9, 1e6)
    origin = _field(meta, "origin", yaml_path)
    if (
        not isinstance(origin, list)
        or len(origin) != 3
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in origin)
    ):
        raise MapFileError(f"{yaml_path}: field 'origin' = {origin!r}: must be [x, y, yaw] of finite numbers")
    occ_t = _number(meta, "occupied_thresh", yaml_path, 0.0, 1.0)
    free_t = _number(meta, "free_thresh", yaml_path, 0.0, 1.0)
    if free_t > occ_t:
        raise MapFileError(f"{yaml_path}: free_thresh ({free_t}) must be <= occupied_thresh ({occ_t})")
    negate = meta.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapFileError(f"{yaml_path}: field 'negate' = {negate!r}: must be 0 or 1")
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise MapFileError(f"{yaml_path}: field 'mode' = {mode!r}: must be one of {', '.join(MODES)}")
    image_path = Path(image) if Path(image).is_absolute() else yaml_path.parent / image
    try:
        with Image.open(image_path) as im:
            pixels = np.asarray(im.convert("L"), dtype=np.float64)
    except FileNotFoundError as e:
        raise MapFileError(f"{yaml_path}: field 'image' names {image_path}, which does not exist") from e
    except OSError as e:
        raise MapFileError(f"{yaml_path}: field 'image' names {image_path}, which is not a readable image: {e}") from e
    p = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    p = p[::-1]
    occupancy = np.full(p.shape, -1, dtype=np.int8)
    occupancy[p > occ_t] = 100
    occupancy[p < free_t] = 0
    prob = p.copy()
    prob[occupancy == -1] = np.nan
    if mode == "scale":
        # Between the thresholds the value is kept as a probability (nav_msgs scale 0..100).
        mid = occupancy == -1
        occupancy[mid] = np.round(99.0 * (p[mid] - free_t) / max(occ_t - free_t, 1e-12)).astype(np.int8)
        prob[mid] = p[mid]
    return MapServerMap(
        occupancy=np.ascontiguousarray(occupancy),
        probability=np.ascontiguousarray(prob),
        origin_xy_m=(float(origin[0]), float(origin[1])),
        origin_yaw_rad=float(origin[2]),
        resolution_m=resolution,
        occupied_thresh=occ_t,
        free_thresh=free_t,
        negate=bool(negate),
        mode=str(mode),
        image_path=image_path,
    )


def map_picture(
    occupied: ArrayLike,
    free: ArrayLike,
    origin_xy_m: tuple[float, float] = (0.0, 0.0),
    resolution_m: float = 1.0,
    trajectory_xy_m: ArrayLike | None = None,
    scale: int = 1,
    marks_xy_m: Sequence[tuple[ArrayLike, tuple[int, int, int]]] = (),
) -> Image.Image:
    """RGB picture: grey unknown, white free, black occupied, top = largest y; optional red trajectory (K, 2) m
    and ``marks_xy_m``, dots at points (M, 2) m in an RGB colour each."""
    if not isinstance(scale, int) or scale < 1:
        raise ValueError(f"map_picture: scale = {scale!r}: must be an integer >= 1")
    img = trinary_image(occupied, free)
    grey = np.where(img == PIXEL_FREE, 255, np.where(img == PIXEL_OCCUPIED, 0, 190)).astype(np.uint8)
    pic = Image.fromarray(np.repeat(grey[:, :, None], 3, axis=2), mode="RGB")
    if scale > 1:
        pic = pic.resize((pic.width * scale, pic.height * scale), Image.Resampling.NEAREST)
    if trajectory_xy_m is not None:
        t = np.asarray(trajectory_xy_m, dtype=np.float64)
        if t.ndim != 2 or t.shape[1] != 2:
            raise ValueError(f"map_picture: trajectory_xy_m must have shape (K, 2), got {t.shape}")
        ny = img.shape[0]
        u = (t[:, 0] - origin_xy_m[0]) / resolution_m * scale
        v = (ny - (t[:, 1] - origin_xy_m[1]) / resolution_m) * scale
        pts = [(float(a), float(b)) for a, b in zip(u, v, strict=True) if math.isfinite(a) and math.isfinite(b)]
        draw = ImageDraw.Draw(pic)
        if len(pts) >= 2:
            draw.line(pts, fill=(220, 30, 30), width=max(1, scale // 2 + 1))
        if pts:
            x, y = pts[-1]
            r = max(2, scale)
            draw.ellipse((x - r, y - r, x + r, y + r), outline=(30, 60, 220), width=max(1, scale // 2))
    if marks_xy_m:
        draw = ImageDraw.Draw(pic)
        ny = img.shape[0]
        r = max(2, scale)
        for pts_xy, colour in marks_xy_m:
            m = np.asarray(pts_xy, dtype=np.float64).reshape(-1, 2)
            for x, y in m:
                u = (x - origin_xy_m[0]) / resolution_m * scale
                v = (ny - (y - origin_xy_m[1]) / resolution_m) * scale
                if math.isfinite(u) and math.isfinite(v):
                    draw.ellipse((u - r, v - r, u + r, v + r), fill=colour)
    return pic


def write_map_png(
    path: str | Path,
    grid: OccupancyGrid,
    trajectory_xy_m: ArrayLike | None = None,
    scale: int = 1,
    marks_xy_m: Sequence[tuple[ArrayLike, tuple[int, int, int]]] = (),
) -> Path:
    """Write a PNG picture of ``grid`` (see :func:`map_picture`); returns the path."""
    if grid.shape == (0, 0):
        raise MapFileError(f"{path}: the grid is empty (no scan inserted); nothing to draw")
    pic = map_picture(
        grid.occupied_mask(), grid.free_mask(), grid.origin_xy_m, grid.resolution_m, trajectory_xy_m, scale, marks_xy_m
    )
    p = Path(path)
    with atomic_path(p) as tmp:
        pic.save(tmp, format="PNG")
    return p
