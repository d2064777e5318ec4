"""GMapping's own logs (``.gfs``, plain or gzipped) and the JSON exports of the Intel log.

``.gfs`` is what GMapping's ``GridSlamProcessor`` writes to its output stream as it runs
(``gridslamprocessor.cpp`` and ``.hxx`` of openslam_gmapping), and what its ``GFSReader`` reads
back.  One record a line, in this order for every laser reading it is given::

    ODOM x y theta timestamp                        the odometry pose of the reading (m, m, rad, s)
    ODO_UPDATE k (x y theta weight)*k timestamp     every particle after the motion model

and, for each reading it processes (the robot moved far enough; not the first one, which only
registers the map)::

    FRAME reading_index linear_distance angular_distance
    LASER_READING n r1 .. rn x y theta timestamp    ranges (m, 2 decimals), the reading's odometry pose
    SM_UPDATE k (x y theta weight)*k                every particle after scan matching
    NEFF neff
    RESAMPLE k i1 .. ik                             only when it resampled: particle j came from i_j

Other record types (SIMULATOR_POS, ENTROPY, COMMENT, ...) are skipped and counted.  The reader
also takes the CARMEN-style ``ODOM x y theta tv rv accel timestamp host timestamp`` that GMapping's
log tools write.  :func:`write_gfs_log` writes the same records, one particle (the trajectory given
as the particle's poses).

The corrected trajectory (``corrected_xyt``) is GMapping's best particle traced back through the
RESAMPLE records, as ``GFSReader::RecordList::computePath`` does; we take as best the particle of
largest weight in the last SM_UPDATE (GMapping's ``getBestParticleIndex``; its log tools sum the
weights over the ancestry instead, which ranks the same way within a resampling generation).

A malformed line raises :class:`GfsFormatError` naming file and line.

JSON (``/work/shared/data/real/gfs``: ``intel_gfs.json.gz`` with the raw odometry pose of each
scan, ``intel_corrected_log.json.gz`` with the corrected pose)::

    {"map": {"<unix time s>": {"range": [r1, .., rn], "x": .., "y": .., "theta": ..}, ...}}

:func:`read_gfs_json` returns the entries sorted by time (the keys are the exact stamps).
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.text import open_text

FloatArray = NDArray[np.float64]

__all__ = ["GFS_RECORDS", "GfsFormatError", "GfsJson", "GfsLog", "read_gfs_json", "read_gfs_log", "write_gfs_log"]

# The record types GMapping writes or its reader knows; a line starting with one marks a .gfs log.
GFS_RECORDS = frozenset(
    {"LASER_READING", "ODO_UPDATE", "SM_UPDATE", "RESAMPLE", "FRAME", "NEFF", "ODOM", "SIMULATOR_POS", "ENTROPY"}
)


class GfsFormatError(ValueError):
    """A malformed .gfs line or JSON entry (the message names file and line or key)."""


@dataclass(frozen=True)
class GfsLog:
    """N laser readings and M odometry records of a .gfs log, in file order.

    ``ranges_m``: N arrays (n_i,) m; ``laser_pose_xyt`` (N, 3) the odometry pose on each
    LASER_READING; ``laser_stamps_s`` (N,); ``corrected_xyt`` (N, 3) the best particle's pose per
    reading, None without SM_UPDATE records; ``odometry`` (M, 3) x, y, theta of the ODOM records
    at ``odometry_stamps_s`` (M,); ``skipped_lines`` counts the other record types.
    """

    path: Path
    ranges_m: list[FloatArray]
    laser_pose_xyt: FloatArray
    laser_stamps_s: FloatArray
    corrected_xyt: FloatArray | None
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
    if any(math.isnan(x) for x in v):
        raise GfsFormatError(f"{where}: {what} has a NaN value")
    return v


def _count(parts: list[str], where: str, what: str) -> int:
    if len(parts) < 2:
        raise GfsFormatError(f"{where}: {what} without a count")
    try:
        n = int(parts[1])
    except ValueError:
        raise GfsFormatError(f"{where}: {what} count {parts[1]!r} is not an integer") from None
    if n < 1:
        raise GfsFormatError(f"{where}: {what} count {n} must be >= 1")
    return n


def _best_path(
    sm_poses: list[FloatArray], sm_weights: list[FloatArray], resample_after: list[NDArray[np.int64] | None]
) -> FloatArray:
    """The best final particle's pose at every SM_UPDATE, traced back through the resampling indexes."""
    n = len(sm_poses)
    out = np.zeros((n, 3))
    if n == 0:
        return out
    # SM_UPDATE i indexes the particles as they were before reading i's resampling; RESAMPLE i maps each
    # particle after it to the one it was copied from.
    current = int(np.argmax(sm_weights[-1]))
    for i in range(n - 1, -1, -1):
        out[i] = sm_poses[i][current]
        idx = resample_after[i - 1] if i > 0 else None
        if idx is not None:
            current = int(idx[current])
    return out


def read_gfs_log(path: str | Path) -> GfsLog:
    """Read a .gfs log as GMapping writes it (plain or gzipped); see the module doc.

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
    sm_poses: list[FloatArray] = []
    sm_weights: list[FloatArray] = []
    sm_scan: list[int] = []
    resample_after: list[NDArray[np.int64] | None] = []
    skipped: dict[str, int] = {}
    with open_text(p) as f:
        for lineno, line in enumerate(f, start=1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            where = f"{p}:{lineno}"
            kind = parts[0]
            if kind == "LASER_READING":
                n = _count(parts, where, "LASER_READING beam")
                if len(parts) < 2 + n + 4:
                    raise GfsFormatError(
                        f"{where}: LASER_READING expects n r1..rn x y theta timestamp with n = {n}, "
                        f"got {len(parts) - 2} values after n"
                    )
                v = _floats(parts[2 : 2 + n + 4], where, "LASER_READING")
                ranges.append(np.array(v[:n], dtype=np.float64))
                poses.append(v[n : n + 3])
                stamps.append(v[n + 3])
            elif kind == "ODOM":
                # GMapping: ODOM x y theta timestamp; its CARMEN-style tools: x y theta tv rv accel timestamp ...
                if len(parts) == 5:
                    v = _floats(parts[1:5], where, "ODOM")
                elif len(parts) >= 8:
                    v = _floats([*parts[1:4], parts[7]], where, "ODOM")
                else:
                    raise GfsFormatError(
                        f"{where}: ODOM expects x y theta timestamp (or x y theta tv rv accel timestamp host "
                        f"timestamp), got {len(parts) - 1} values"
                    )
                odo.append(v[:3])
                odo_t.append(v[3])
            elif kind == "SM_UPDATE":
                k = _count(parts, where, "SM_UPDATE particle")
                if len(parts) < 2 + 4 * k:
                    raise GfsFormatError(f"{where}: SM_UPDATE with {k} particles needs {4 * k} values")
                v4 = np.array(_floats(parts[2 : 2 + 4 * k], where, "SM_UPDATE")).reshape(k, 4)
                if not ranges:
                    raise GfsFormatError(f"{where}: SM_UPDATE before any LASER_READING")
                sm_poses.append(v4[:, :3])
                sm_weights.append(v4[:, 3])
                sm_scan.append(len(ranges) - 1)
                resample_after.append(None)
            elif kind == "RESAMPLE":
                k = _count(parts, where, "RESAMPLE index")
                try:
                    idx = np.array([int(s) for s in parts[2 : 2 + k]], dtype=np.int64)
                except ValueError:
                    raise GfsFormatError(f"{where}: RESAMPLE indexes must be integers") from None
                if idx.size != k or (sm_weights and (idx.min() < 0 or idx.max() >= sm_weights[-1].size)):
                    raise GfsFormatError(f"{where}: RESAMPLE needs {k} particle indexes in range")
                if resample_after:
                    resample_after[-1] = idx
            else:
                skipped[kind] = skipped.get(kind, 0) + 1
    corrected = None
    if sm_poses:
        if sm_scan != list(range(len(ranges))):
            raise GfsFormatError(f"{p}: {len(sm_poses)} SM_UPDATE records for {len(ranges)} LASER_READING records")
        corrected = _best_path(sm_poses, sm_weights, resample_after)
    return GfsLog(
        path=p,
        ranges_m=ranges,
        laser_pose_xyt=np.array(poses, dtype=np.float64).reshape(-1, 3),
        laser_stamps_s=np.array(stamps, dtype=np.float64),
        corrected_xyt=corrected,
        odometry=np.array(odo, dtype=np.float64).reshape(-1, 3),
        odometry_stamps_s=np.array(odo_t, dtype=np.float64),
        skipped_lines=skipped,
    )


def write_gfs_log(
    path: str | Path,
    ranges_m: list[FloatArray],
    odometry_xyt: FloatArray,
    stamps_s: FloatArray,
    corrected_xyt: FloatArray | None = None,
    no_return_m: float = 0.0,
) -> Path:
    """Write N readings as GMapping writes a run over them (one particle), gzipped if ``path`` ends in .gz.

    ``ranges_m`` N arrays (m; +inf, no return, is written as ``no_return_m``: GMapping writes the
    sensor's own no-return reading, e.g. a SICK's 81.83 m); ``odometry_xyt`` (N, 3) the odometry pose of each reading;
    ``corrected_xyt`` (N, 3) the particle's pose after matching (default the odometry).  Every reading is
    "processed": reading 0 only registers the map, so it gets ODOM and ODO_UPDATE lines but, as in
    GMapping, no LASER_READING; readings 1..N-1 get the whole block.
    """
    p = Path(path)
    odo = np.asarray(odometry_xyt, dtype=np.float64).reshape(-1, 3)
    cor = odo if corrected_xyt is None else np.asarray(corrected_xyt, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(stamps_s, dtype=np.float64)
    if not (len(ranges_m) == odo.shape[0] == cor.shape[0] == t.shape[0]):
        raise ValueError(
            f"write_gfs_log: {len(ranges_m)} readings, {odo.shape[0]} odometry poses, {cor.shape[0]} corrected "
            f"poses and {t.shape[0]} stamps: must be equal"
        )
    f: IO[str] = gzip.open(p, "wt") if p.name.endswith(".gz") else open(p, "w")
    with f:
        last = odo[0] if odo.shape[0] else np.zeros(3)
        for i in range(odo.shape[0]):
            x, y, th = odo[i]
            cx, cy, cth = cor[i]
            f.write(f"ODOM {x:.3f} {y:.3f} {th:.6f} {t[i]:.6f}\n")
            f.write(f"ODO_UPDATE 1 {cx:.3f} {cy:.3f} {cth:.6f} 0.000000 {t[i]:.6f}\n")
            d = odo[i] - last
            lin = math.hypot(d[0], d[1])
            ang = abs(math.atan2(math.sin(d[2]), math.cos(d[2])))
            last = odo[i]
            f.write(f"FRAME {i} {lin:.6f} {ang:.6f}\n")
            if i == 0:
                continue
            r = np.where(np.isfinite(ranges_m[i]), ranges_m[i], no_return_m)
            beams = " ".join(f"{v:.2f}" for v in r)
            f.write(f"LASER_READING {r.size} {beams} {x:.6f} {y:.6f} {th:.6f} {t[i]:.6f}\n")
            f.write(f"SM_UPDATE 1 {cx:.3f} {cy:.3f} {cth:.6f} 0.000000 \n")
            f.write("NEFF 1.000000\n")
    return p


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
