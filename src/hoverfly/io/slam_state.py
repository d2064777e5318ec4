"""The SLAM state file, ``slam_state.npz``: a :class:`~hoverfly.mapping.state.SlamState` in one compressed file.

A numpy ``.npz`` archive (zip, deflate), written whole or not at all (:mod:`hoverfly.io.atomic`), read with
``allow_pickle=False``.  It describes itself: the array ``header`` holds UTF-8 JSON with

* ``format`` "hoverfly-slam-state" and ``version`` (:data:`STATE_VERSION`; a reader refuses other versions);
* ``frame`` (what the poses are in), ``resolution_m``, ``origin_xy_m`` (the world x, y of the lower-left
  corner of the dense map, as ``map.yaml``'s origin), ``shape`` (ny, nx), ``anchor_xy_m`` and ``cell_bounds``
  (the grid's global cell indices), ``grid`` (every :class:`~hoverfly.mapping.grid.GridConfig` field);
* ``nodes``, ``edges``, ``loop_edges``, ``source_log``, ``mode`` and whatever the writer adds (``extra``).

Arrays: the grid's touched tiles ``grid_tile_keys`` (T, 2) int64 and ``grid_tiles`` (T, c, c) float32 log-odds
(so a reload gives the same cells bit for bit); the nodes ``node_poses_xyt`` (K, 3), ``node_stamps_s``,
``node_scan_index``; the edges ``edge_pairs`` (E, 2), ``edge_relative_xyt``, ``edge_std_xyt``, ``edge_loop``;
the keyframes' beams concatenated, ``scan_ranges_m`` (sum of beams,) float64 and ``scan_deflected``, split by
``scan_offsets`` (K + 1,), with per scan ``scan_stamp_s``, ``scan_angle_min_rad``,
``scan_angle_increment_rad``, ``scan_range_min_m``, ``scan_range_max_m``, ``scan_time_increment_s`` and
``scan_roll_pitch_rad`` (K, 2).  Only the scans at the nodes are kept, which is what makes the file small.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.atomic import atomic_path
from hoverfly.mapping.grid import GridConfig, OccupancyGrid
from hoverfly.mapping.state import SlamState
from hoverfly.messages import LaserScan

STATE_FORMAT = "hoverfly-slam-state"
STATE_VERSION = 1
STATE_FILE = "slam_state.npz"
FRAME = "map: the SLAM map frame (x-y plane, m, rad); the run's first processed scan at the filter's initial pose"

_ARRAYS = (
    "grid_tile_keys",
    "grid_tiles",
    "node_poses_xyt",
    "node_stamps_s",
    "node_scan_index",
    "edge_pairs",
    "edge_relative_xyt",
    "edge_std_xyt",
    "edge_loop",
    "scan_offsets",
    "scan_ranges_m",
    "scan_deflected",
    "scan_stamp_s",
    "scan_angle_min_rad",
    "scan_angle_increment_rad",
    "scan_range_min_m",
    "scan_range_max_m",
    "scan_time_increment_s",
    "scan_roll_pitch_rad",
)
# Arrays a state of an earlier hoverfly may lack: the keyframes' de-skewing twists (absent: not de-skewed).
_OPTIONAL = ("scan_twist_xyt_per_s",)


class SlamStateError(ValueError):
    """A SLAM state that cannot be found, read or used; the message names the file and what is wrong."""


def state_path(run_or_file: str | Path) -> Path:
    """The state file of a run folder (``RUN/slam_state.npz``), or the file itself; a SlamStateError if absent."""
    p = Path(run_or_file)
    f = p / STATE_FILE if p.is_dir() else p
    if not f.is_file():
        where = (
            f"{p}: no {STATE_FILE} in this folder" if p.is_dir() else f"{p}: no such SLAM state (file or run folder)"
        )
        raise SlamStateError(f"{where}; `hoverfly replay LOG --out RUN` writes one")
    return f


def write_slam_state(path: str | Path, state: SlamState, extra: dict[str, Any] | None = None) -> Path:
    """Write ``state`` to ``path`` (compressed, atomically); ``extra`` (JSON-safe) goes into the header."""
    g = state.grid
    keys = sorted(g.tiles())
    c = g.cfg.chunk_cells
    tiles = np.stack([g.tiles()[k] for k in keys]) if keys else np.zeros((0, c, c), dtype=np.float32)
    scans = state.keyframes
    offsets = np.zeros(len(scans) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([s.n_beams for s in scans])
    header = {
        "format": STATE_FORMAT,
        "version": STATE_VERSION,
        "frame": FRAME,
        "resolution_m": g.resolution_m,
        "origin_xy_m": list(g.origin_xy_m),
        "shape": list(g.shape),
        "anchor_xy_m": list(g.anchor_xy_m),
        "cell_bounds": None if g.cell_bounds is None else list(g.cell_bounds),
        "grid_scans": g.n_scans,
        "grid": dataclasses.asdict(g.cfg),
        "nodes": state.n_nodes,
        "edges": state.n_edges,
        "loop_edges": int(np.count_nonzero(state.edge_loop)),
        "source_log": state.source_log,
        "mode": state.mode,
        "extra": extra or {},
    }
    arrays: dict[str, NDArray[Any]] = {
        "header": np.frombuffer(json.dumps(header, allow_nan=True).encode("utf-8"), dtype=np.uint8),
        "grid_tile_keys": np.array(keys, dtype=np.int64).reshape(-1, 2),
        "grid_tiles": tiles,
        "node_poses_xyt": np.asarray(state.node_poses_xyt, dtype=np.float64),
        "node_stamps_s": np.asarray(state.node_stamps_s, dtype=np.float64),
        "node_scan_index": np.asarray(state.node_scan_index, dtype=np.int64),
        "edge_pairs": np.asarray(state.edge_pairs, dtype=np.int64).reshape(-1, 2),
        "edge_relative_xyt": np.asarray(state.edge_relative_xyt, dtype=np.float64).reshape(-1, 3),
        "edge_std_xyt": np.asarray(state.edge_std_xyt, dtype=np.float64).reshape(-1, 3),
        "edge_loop": np.asarray(state.edge_loop, dtype=np.bool_),
        "scan_offsets": offsets,
        "scan_ranges_m": np.concatenate([s.ranges_m for s in scans]).astype(np.float64),
        "scan_deflected": np.concatenate([s.deflected_mask for s in scans]).astype(np.bool_),
        "scan_stamp_s": np.array([s.stamp_s for s in scans], dtype=np.float64),
        "scan_angle_min_rad": np.array([s.angle_min_rad for s in scans], dtype=np.float64),
        "scan_angle_increment_rad": np.array([s.angle_increment_rad for s in scans], dtype=np.float64),
        "scan_range_min_m": np.array([s.range_min_m for s in scans], dtype=np.float64),
        "scan_range_max_m": np.array([s.range_max_m for s in scans], dtype=np.float64),
        "scan_time_increment_s": np.array([s.time_increment_s for s in scans], dtype=np.float64),
        "scan_roll_pitch_rad": np.asarray(state.keyframe_roll_pitch_rad, dtype=np.float64).reshape(-1, 2),
    }
    if state.keyframe_twist_xyt_per_s is not None:
        arrays["scan_twist_xyt_per_s"] = np.asarray(state.keyframe_twist_xyt_per_s, dtype=np.float64).reshape(-1, 3)
    p = Path(path)
    with atomic_path(p) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)  # type: ignore[arg-type]
    return p


def read_header(path: str | Path) -> dict[str, Any]:
    """The header of a state file (checked: format and version), without reading its arrays."""
    return _read(state_path(path), header_only=True)[0]


def read_slam_state(path: str | Path) -> SlamState:
    """The state in ``path`` (a state file or a run folder holding one); a one-line SlamStateError if it is not
    a hoverfly SLAM state, is of another version, or lacks an array."""
    f = state_path(path)
    header, data = _read(f)
    try:
        cfg = GridConfig(**header["grid"])
        bounds = header["cell_bounds"]
        tile_keys = data["grid_tile_keys"]
        tiles = data["grid_tiles"]
        grid = OccupancyGrid.from_tiles(
            cfg,
            (float(header["anchor_xy_m"][0]), float(header["anchor_xy_m"][1])),
            {(int(k[0]), int(k[1])): tiles[i] for i, k in enumerate(tile_keys)},
            None if bounds is None else (int(bounds[0]), int(bounds[1]), int(bounds[2]), int(bounds[3])),
            int(header.get("grid_scans", 0)),
        )
        off = data["scan_offsets"]
        ranges, deflected = data["scan_ranges_m"], data["scan_deflected"]
        scans = tuple(
            LaserScan(
                stamp_s=float(data["scan_stamp_s"][i]),
                angle_min_rad=float(data["scan_angle_min_rad"][i]),
                angle_increment_rad=float(data["scan_angle_increment_rad"][i]),
                range_min_m=float(data["scan_range_min_m"][i]),
                range_max_m=float(data["scan_range_max_m"][i]),
                ranges_m=ranges[off[i] : off[i + 1]].copy(),
                deflected_mask=deflected[off[i] : off[i + 1]].copy(),
                time_increment_s=float(data["scan_time_increment_s"][i]),
            )
            for i in range(off.shape[0] - 1)
        )
        return SlamState(
            grid=grid,
            node_poses_xyt=data["node_poses_xyt"],
            node_stamps_s=data["node_stamps_s"],
            node_scan_index=data["node_scan_index"],
            keyframes=scans,
            keyframe_roll_pitch_rad=data["scan_roll_pitch_rad"],
            edge_pairs=data["edge_pairs"],
            edge_relative_xyt=data["edge_relative_xyt"],
            edge_std_xyt=data["edge_std_xyt"],
            edge_loop=data["edge_loop"],
            source_log=str(header.get("source_log", "")),
            mode=str(header.get("mode", "")),
            keyframe_twist_xyt_per_s=data.get("scan_twist_xyt_per_s"),
        )
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise SlamStateError(f"{f}: a damaged SLAM state ({' '.join(str(e).split())})") from None


def _read(f: Path, header_only: bool = False) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    if not zipfile.is_zipfile(f):
        raise SlamStateError(f"{f}: not a hoverfly SLAM state (not an .npz archive)")
    try:
        with np.load(f, allow_pickle=False) as z:
            if "header" not in z.files:
                raise SlamStateError(f"{f}: not a hoverfly SLAM state (no header)")
            try:
                header = json.loads(z["header"].tobytes().decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError):
                raise SlamStateError(f"{f}: not a hoverfly SLAM state (its header is not JSON)") from None
            if not isinstance(header, dict):
                raise SlamStateError(f"{f}: not a hoverfly SLAM state (its header is not a JSON object)")
            if header.get("format") != STATE_FORMAT:
                raise SlamStateError(f"{f}: not a hoverfly SLAM state (format {header.get('format')!r})")
            if header.get("version") != STATE_VERSION:
                raise SlamStateError(
                    f"{f}: SLAM state version {header.get('version')!r}; this hoverfly reads version {STATE_VERSION}"
                )
            if header_only:
                return header, {}
            missing = [k for k in _ARRAYS if k not in z.files]
            if missing:
                raise SlamStateError(f"{f}: a damaged SLAM state (missing {', '.join(missing)})")
            return header, {k: z[k] for k in (*_ARRAYS, *_OPTIONAL) if k in z.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        if isinstance(e, SlamStateError):
            raise
        raise SlamStateError(
            f"{f}: not a hoverfly SLAM state (not a readable .npz: {' '.join(str(e).split())})"
        ) from None
