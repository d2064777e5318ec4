"""GMapping's own logs (``.gfs``, plain or gzipped) and the JSON exports of the Intel log.

``.gfs`` lines (GMapping's ``gfs_simplegui`` / ``gfs_dumper`` output; only these two types are
parsed, every other type -- SM_UPDATE, NEFF, BEST_PARTICLE, ... -- is skipped and counted)::

    LASER_READING n r1 .. rn x y theta timestamp [...]   (ranges m, pose x m y m theta rad, time s)
    ODOM x y theta tv rv accel timestamp [...]

A malformed line of either type raises :class:`GfsFormatError` naming file and line.

JSON (``/work/shared/data/real/gfs``: ``intel_gfs.json.gz`` with the raw odometry pose of each
scan, ``intel_corrected_log.json.gz`` with the corrected pose)::

    {"map": {"<unix time s>": {"range": [r1, .., rn], "x": .., "y": .., "theta": ..}, ...}}

:func:`read_gfs_json` returns the entries sorted by time (the keys are the exact stamps).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.text import open_text

FloatArray = NDArray[np.float64]

__all__ = ["GfsFormatError", "GfsJson", "GfsLog", "read_gfs_json", "read_gfs_log"]


class GfsFormatError(ValueError):
    """A malformed .gfs line or JSON entry (the message names file and line or key)."""


@dataclass(frozen=True)
class GfsLog:
    """N laser readings and M odometry lines of a .gfs log, in file order.

    ``ranges_m``: N arrays (n_i,) m; ``laser_pose_xyt`` (N, 3) the pose on each line;
    ``laser_stamps_s`` (N,); ``odometry`` (M, 6) x, y, theta, tv, rv, accel at ``odometry_stamps_s`` (M,);
    ``skipped_lines`` counts the other line types.
    """

    path: Path
    ranges_m: list[FloatArray]
    laser_pose_xyt: FloatArray
    laser_stamps_s: FloatArray
    odometry: FloatArray
    odometry_stamps_s: FloatArray
    skipped_lines: dict[str, int]

    def __len__(self) -> int:
        return len(self.ranges_m)


def _floats(parts: list[str], where: str, what: str) -> list[float]:
    try:
        v = [float(s) for s in parts]
    except ValueError:
        raise GfsFormatError(f"{where}: {what} has a non-numeric value in {' '.join(parts)!r}") from None
    if not all(math.isfinite(x) or math.isinf(x) for x in v) or any(math.isnan(x) for x in v):
        raise GfsFormatError(f"{where}: {what} has a NaN value")
    return v


def read_gfs_log(path: str | Path) -> GfsLog:
    """Read the LASER_READING and ODOM lines of a .gfs log (plain or gzipped).

    Raises FileNotFoundError if there is no such file, GfsFormatError (file:line) on a malformed line.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such .gfs log")
    ranges: list[FloatArray] = []
    poses: list[list[float]] = []
    stamps: list[float] = []
    odo: list[list[float]] = []
    odo_t: list[float] = []
    skipped: dict[str, int] = {}
    with open_text(p) as f:
        for lineno, line in enumerate(f, start=1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            where = f"{p}:{lineno}"
            kind = parts[0]
            if kind == "LASER_READING":
                if len(parts) < 2:
                    raise GfsFormatError(f"{where}: LASER_READING without a beam count")
                try:
                    n = int(parts[1])
                except ValueError:
                    raise GfsFormatError(f"{where}: LASER_READING beam count {parts[1]!r} is not an integer") from None
                if n < 1 or len(parts) < 2 + n + 4:
                    raise GfsFormatError(
                        f"{where}: LASER_READING expects n r1..rn x y theta timestamp with n = {n} >= 1, "
                        f"got {len(parts) - 2} values after n"
                    )
                v = _floats(parts[2 : 2 + n + 4], where, "LASER_READING")
                ranges.append(np.array(v[:n], dtype=np.float64))
                poses.append(v[n : n + 3])
                stamps.append(v[n + 3])
            elif kind == "ODOM":
                if len(parts) < 8:
                    raise GfsFormatError(
                        f"{where}: ODOM expects x y theta tv rv accel timestamp, got {len(parts) - 1} values"
                    )
                v = _floats(parts[1:8], where, "ODOM")
                odo.append(v[:6])
                odo_t.append(v[6])
            else:
                skipped[kind] = skipped.get(kind, 0) + 1
    return GfsLog(
        path=p,
        ranges_m=ranges,
        laser_pose_xyt=np.array(poses, dtype=np.float64).reshape(-1, 3),
        laser_stamps_s=np.array(stamps, dtype=np.float64),
        odometry=np.array(odo, dtype=np.float64).reshape(-1, 6),
        odometry_stamps_s=np.array(odo_t, dtype=np.float64),
        skipped_lines=skipped,
    )


@dataclass(frozen=True)
class GfsJson:
    """N scans sorted by time: ``stamps_s`` (N,) unix s, ``pose_xyt`` (N, 3), ``ranges_m`` (N, B) m."""

    path: Path
    stamps_s: FloatArray
    pose_xyt: FloatArray
    ranges_m: FloatArray

    def __len__(self) -> int:
        return int(self.stamps_s.shape[0])


def read_gfs_json(path: str | Path) -> GfsJson:
    """Read a ``{"map": {stamp: {"range", "x", "y", "theta"}}}`` file (plain or gzipped), sorted by stamp.

    Raises FileNotFoundError if missing, GfsFormatError naming the file and the key of a bad entry.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such JSON file")
    with open_text(p) as f:
        try:
            doc: Any = json.load(f)
        except json.JSONDecodeError as e:
            raise GfsFormatError(f"{p}: not JSON: {e}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("map"), dict):
        raise GfsFormatError(f"{p}: expected an object with a 'map' object of scans keyed by time")
    stamps: list[float] = []
    poses: list[list[float]] = []
    ranges: list[list[float]] = []
    for key, entry in doc["map"].items():
        where = f"{p}: entry {key!r}"
        try:
            t = float(key)
        except ValueError:
            raise GfsFormatError(f"{where}: key is not a time in seconds") from None
        if not isinstance(entry, dict) or not all(k in entry for k in ("range", "x", "y", "theta")):
            raise GfsFormatError(f"{where}: needs fields 'range', 'x', 'y', 'theta'")
        try:
            pose = [float(entry["x"]), float(entry["y"]), float(entry["theta"])]
            r = [float(v) for v in entry["range"]]
        except (TypeError, ValueError):
            raise GfsFormatError(f"{where}: non-numeric pose or range") from None
        if ranges and len(r) != len(ranges[0]):
            raise GfsFormatError(f"{where}: {len(r)} ranges, the first entry has {len(ranges[0])}")
        stamps.append(t)
        poses.append(pose)
        ranges.append(r)
    if not stamps:
        raise GfsFormatError(f"{p}: 'map' holds no scan")
    t_arr = np.array(stamps, dtype=np.float64)
    order = np.argsort(t_arr, kind="stable")
    return GfsJson(
        p,
        t_arr[order],
        np.array(poses, dtype=np.float64)[order],
        np.array(ranges, dtype=np.float64)[order],
    )
