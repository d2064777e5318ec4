"""Floor plans of real buildings from real laser logs: an occupancy map, closed and cleaned, as a map_server map.

A log's corrected poses (a GMapping-corrected CARMEN log, docs: /work/shared/data/real/README.md) and its
scans make an occupancy grid (:class:`hoverfly.mapping.grid.OccupancyGrid`).  That map is not yet a
building to fly in: people walking by leave specks, beams through doors and windows leave free space
that ends in unknown, and a floor plan's walls are only its occupied pixels
(:mod:`hoverfly.world.floorplan`), so an unknown border would be open to the outside.  So
(:func:`plan_from_scans`):

1. **clean**: occupied components smaller than ``min_speck_cells`` that stand in free space are freed
   (people, a chair leg seen once); holes of unknown enclosed by free space smaller than
   ``max_hole_m2`` become free (under tables, between diverging beams);
2. **keep the building**: the free component (8-connected) holding the first pose of the log;
3. **close it**: every pixel that is not in that component but lies within ``wall_px`` pixels of it
   becomes wall, so the free space is enclosed by walls at least ``wall_px`` thick: what was a
   wall stays one, a frontier or a gap through a wall is closed where the robot stopped seeing.

The result keeps the log's own irregular pixel walls and clutter (what the issue asks a user's plan to
be); :func:`write_plan` saves it as a trinary map_server map (PNG, which compresses such maps to tens of
kilobytes, and YAML) whose origin puts the log's frame at the world's, so ``--start 0,0`` starts near
where the robot did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from PIL import Image
from scipy import ndimage

from hoverfly.io.mapfiles import PIXEL_FREE, PIXEL_OCCUPIED, PIXEL_UNKNOWN, YAML_FREE_THRESH, YAML_OCCUPIED_THRESH
from hoverfly.mapping.grid import GridConfig, OccupancyGrid
from hoverfly.messages import LaserScan

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class LogPlan:
    """A closed floor plan: ``occupied`` and ``free`` (ny, nx) masks, row index growing with y; cell [0, 0] has
    its lower-left corner at ``origin_xy_m``; ``start_xyt`` the first pose of the log (x m, y m, yaw rad)."""

    occupied: BoolArray
    free: BoolArray
    origin_xy_m: tuple[float, float]
    resolution_m: float
    start_xyt: tuple[float, float, float]
    specks_removed: int
    holes_filled: int

    @property
    def free_m2(self) -> float:
        return float(self.free.sum()) * self.resolution_m**2


def plan_from_scans(
    scans: list[LaserScan],
    poses_xyt: FloatArray,
    resolution_m: float = 0.05,
    max_range_m: float = 20.0,
    min_speck_cells: int = 4,
    max_hole_m2: float = 1.0,
    wall_px: int = 2,
) -> LogPlan:
    """The closed, cleaned plan (module docstring) of ``scans`` taken at laser poses ``poses_xyt`` (N, 3)."""
    poses = np.asarray(poses_xyt, dtype=np.float64).reshape(-1, 3)
    if len(scans) != poses.shape[0] or not scans:
        raise ValueError(f"plan_from_scans: {len(scans)} scans and {poses.shape[0]} poses; need as many, >= 1")
    grid = OccupancyGrid(GridConfig(resolution_m=resolution_m, max_range_m=max_range_m), (0.0, 0.0))
    for scan, pose in zip(scans, poses, strict=True):
        grid.insert_laser_scan(pose, scan)
    occ = grid.occupied_mask()
    free = grid.free_mask()
    ox, oy = grid.origin_xy_m
    # Pad so that the closing shell never touches the array's edge.
    pad = wall_px + 2
    occ = np.pad(occ, pad)
    free = np.pad(free, pad)
    ox, oy = ox - pad * resolution_m, oy - pad * resolution_m
    # 1. Specks: small occupied components with free space all around them.
    labels, n = ndimage.label(occ, structure=_EIGHT)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    touch = ndimage.binary_dilation(~free & ~occ, structure=_EIGHT) & occ  # occupied cells next to unknown
    unknown_near = ndimage.maximum(touch, labels, index=np.arange(1, n + 1)) if n else np.zeros(0)
    small = [k + 1 for k in range(n) if sizes[k + 1] < min_speck_cells and not unknown_near[k]]
    speck = np.isin(labels, small)
    occ &= ~speck
    free |= speck
    # 2. The building: the free component holding the first pose.
    r0 = math.floor((poses[0, 1] - oy) / resolution_m)
    c0 = math.floor((poses[0, 0] - ox) / resolution_m)
    flabels, _ = ndimage.label(free, structure=_EIGHT)
    lab = flabels[r0, c0]
    if lab == 0:
        raise ValueError("plan_from_scans: the first pose of the log is not in free space of its own map")
    main = flabels == lab
    #    Holes of unknown (or occupied) enclosed by it, smaller than max_hole_m2, become free.
    holes = ndimage.binary_fill_holes(main) & ~main
    hlabels, nh = ndimage.label(holes, structure=_EIGHT)
    hsizes = np.bincount(hlabels.ravel(), minlength=nh + 1)
    fill = [k for k in range(1, nh + 1) if hsizes[k] * resolution_m**2 <= max_hole_m2 and not occ[hlabels == k].any()]
    main |= np.isin(hlabels, fill)
    # 3. Close it: everything else within wall_px of it is wall.
    shell = ndimage.binary_dilation(main, structure=_EIGHT, iterations=wall_px) & ~main
    occupied = shell | (occ & ~main & ndimage.binary_dilation(main, structure=_EIGHT, iterations=wall_px + 3))
    # Crop to the plan.
    rows = np.flatnonzero((occupied | main).any(axis=1))
    cols = np.flatnonzero((occupied | main).any(axis=0))
    ra, rb, ca, cb = rows[0] - 1, rows[-1] + 2, cols[0] - 1, cols[-1] + 2
    return LogPlan(
        occupied=np.ascontiguousarray(occupied[ra:rb, ca:cb]),
        free=np.ascontiguousarray(main[ra:rb, ca:cb]),
        origin_xy_m=(ox + ca * resolution_m, oy + ra * resolution_m),
        resolution_m=resolution_m,
        start_xyt=(float(poses[0, 0]), float(poses[0, 1]), float(poses[0, 2])),
        specks_removed=len(small),
        holes_filled=len(fill),
    )


def write_plan(plan: LogPlan, path: str | Path) -> tuple[Path, Path]:
    """Write ``plan`` as a trinary map_server map: ``path`` (.yaml) and the PNG beside it; returns both."""
    yaml_path = Path(path).with_suffix(".yaml")
    png_path = yaml_path.with_suffix(".png")
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full(plan.occupied.shape, PIXEL_UNKNOWN, dtype=np.uint8)
    img[plan.free] = PIXEL_FREE
    img[plan.occupied] = PIXEL_OCCUPIED
    Image.fromarray(img[::-1]).save(png_path, optimize=True)
    meta = {
        "image": png_path.name,
        "resolution": float(plan.resolution_m),
        "origin": [float(plan.origin_xy_m[0]), float(plan.origin_xy_m[1]), 0.0],
        "negate": 0,
        "occupied_thresh": YAML_OCCUPIED_THRESH,
        "free_thresh": YAML_FREE_THRESH,
        "mode": "trinary",
        # The log's first corrected pose (where the robot was, so free): the world's start.
        "start": [
            round(float(plan.start_xyt[0]), 3),
            round(float(plan.start_xyt[1]), 3),
            round(math.degrees(float(plan.start_xyt[2])), 2),
        ],
    }
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path, png_path
