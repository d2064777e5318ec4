"""Whole CARMEN logs: laser scans, their poses and the odometry stream, plain or gzipped.

Line formats (CARMEN toolkit logger; see :mod:`hoverfly.io.carmen` for the laser lines)::

    FLASER n r1 .. rn x y theta odom_x odom_y odom_theta [ipc_timestamp hostname logger_timestamp]
    ROBOTLASER1 ...                       (new-style laser line with its own geometry)
    ODOM x y theta tv rv accel [ipc_timestamp hostname logger_timestamp]
    PARAM name value ...                  (kept in ``CarmenLog.params``)
    # comment

Other known message types (SYNC, NEFF, RLASER, TRUEPOS, RAWLASERn, ...) are skipped and
counted in ``skipped_lines``; unknown ones are skipped and counted in ``unknown_lines``.
A malformed line of a type this reader parses raises :class:`CarmenFormatError` naming
the file and the line number.

Geometry of old-style FLASER lines, which carry none: the n beams span the field of
view evenly from right to left, the first at -fov/2, the last at +fov/2.  A SICK LMS
measures at 1 deg or 0.5 deg: 180 or 181 beams are 1 deg apart, 360 or 361 beams 0.5 deg
apart (as GMapping's CARMEN reader has it), so the field of view is (n - 1) times that
spacing: 179, 180, 179.5 or 180 deg, unless ``fov_deg`` says otherwise.  Spreading 180
beams over 180 deg instead (1.0056 deg apart) makes scan matching over-rotate on every such
log (the scale errors measured against the corrected poses are in docs/results.md).

No return: SICK logs mark a beam without return by a fixed reading at the top of the
scale (81.83 or 81.91 m at 80 m range, 51.05-51.16 or 50.0 m for other settings, 32.767 m
for 32 m).  Unless ``range_max_m`` is given, the reader finds that marker as a spike in
the distribution of readings at the very top (see :func:`infer_no_return_m`); readings at
or above it become +inf.  A log without such a spike keeps every reading.

Time: FLASER stamps are printed with 6 significant digits, some logs hold the same stamp
(or 0) on every line, and neighbouring lines can be out of time order.  The reader keeps
file order, keeps the printed stamps in ``raw_stamps_s``, and uses them as
``LaserScan.stamp_s`` only when they are usable (finite and at least 90 % distinct);
otherwise a scan's stamp is its index / ``scan_rate_hz`` and ``stamps_from_log`` is False.

Poses: in a log written by GMapping (it has NEFF lines: the ``*-corrected`` logs) both
pose fields hold the corrected pose, a reference trajectory (``corrected`` is True);
otherwise they are the robot's odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.carmen import CarmenFormatError, parse_flaser, parse_robotlaser1
from hoverfly.io.text import open_text
from hoverfly.messages import LaserScan
from hoverfly.transform import se2_relative

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = [
    "KNOWN_SKIPPED_TYPES",
    "CarmenFormatError",
    "CarmenLog",
    "infer_no_return_m",
    "odom_before_scans",
    "odometry_increments",
    "read_carmen_log",
]

KNOWN_SKIPPED_TYPES = frozenset(
    {
        "SYNC",
        "NEFF",
        "RLASER",
        "TRUEPOS",
        "RAWLASER1",
        "RAWLASER2",
        "RAWLASER3",
        "RAWLASER4",
        "ROBOTLASER2",
        "LASER1",
        "LASER2",
        "LASER3",
        "LASER4",
        "SONAR",
        "BUMPER",
        "GPSNMEA",
        "GPSNMEAGGA",
        "GPSNMEARMC",
        "IMU",
        "VECTORMOVE",
        "ROBOTVELOCITY",
        "FOLLOWTRAJECTORY",
        "BASEVELOCITY",
        "ARM",
    }
)
# Beam spacing (deg) of the SICK LMS beam counts FLASER lines come with: the default field of view is
# (n - 1) times it.
_DEFAULT_SPACING_DEG = {180: 1.0, 181: 1.0, 360: 0.5, 361: 0.5}
# A no-return marker sits at the top of the readings; its cluster spans this much (m).
_MARKER_BAND_M = 0.2


@dataclass(frozen=True)
class CarmenLog:
    """A CARMEN log read into arrays; N laser scans and M odometry lines, both in file order.

    ``laser_pose_xyt`` (N, 3): the pose field of each laser line (x m, y m, theta rad; the
    laser's pose; for corrected logs the reference).  ``odom_pose_xyt`` (N, 3): the
    odometry pose field (FLASER) or robot pose (ROBOTLASER1).  ``raw_stamps_s`` (N,): the
    printed ipc timestamp, NaN when the line has none.  ``line_numbers`` (N,): 1-based.
    ``odometry`` (M, 6): x, y, theta, tv, rv, accel of the ODOM lines at
    ``odometry_stamps_s`` (M,).  ``no_return_m``: readings at or above it were made +inf
    (inf if no marker).
    """

    path: Path
    scans: list[LaserScan]
    laser_pose_xyt: FloatArray
    odom_pose_xyt: FloatArray
    raw_stamps_s: FloatArray
    line_numbers: IntArray
    stamps_from_log: bool
    laser_types: tuple[str, ...]
    no_return_m: float
    corrected: bool
    odometry_stamps_s: FloatArray
    odometry: FloatArray
    params: dict[str, str]
    skipped_lines: dict[str, int]
    unknown_lines: dict[str, int]

    def __len__(self) -> int:
        return len(self.scans)

    @property
    def beam_counts(self) -> tuple[int, ...]:
        """The distinct numbers of beams per scan, sorted."""
        return tuple(sorted({s.n_beams for s in self.scans}))

    @property
    def duration_s(self) -> float:
        """Time spanned by the scans (s), NaN when the log's stamps are not usable."""
        if not self.stamps_from_log or len(self.scans) < 2:
            return math.nan
        t = self.raw_stamps_s
        return float(np.max(t) - np.min(t))


def infer_no_return_m(ranges_m: FloatArray, min_count: int = 5, spike_ratio: float = 5.0) -> float:
    """The reading (m) at and above which a beam means "no return", or +inf if there is none.

    ``ranges_m`` (K,): every finite reading of a log.  Let r_top be the largest; the top
    band is [r_top - 0.2 m, r_top].  It holds a no-return marker when it has at least
    ``min_count`` readings and ``spike_ratio`` times more readings than the band of twice
    its width just below it (real ranges thin out smoothly at the top of a log, a marker
    is a spike).  The threshold is then the lowest reading in the top band.
    """
    r = np.asarray(ranges_m, dtype=np.float64)
    r = r[np.isfinite(r) & (r > 0.0)]
    if r.size == 0:
        return math.inf
    top = float(r.max())
    lo = top - _MARKER_BAND_M
    in_band = r >= lo
    n_band = int(in_band.sum())
    n_below = int(((r >= lo - 2.0 * _MARKER_BAND_M) & ~in_band).sum())
    if n_band < min_count or n_band < spike_ratio * max(n_below, 1):
        return math.inf
    return float(r[in_band].min())


def _fov_for(n_beams: int, fov_deg: float | None, where: str) -> float:
    if fov_deg is not None:
        return math.radians(fov_deg)
    if n_beams in _DEFAULT_SPACING_DEG:
        return math.radians((n_beams - 1) * _DEFAULT_SPACING_DEG[n_beams])
    raise CarmenFormatError(
        f"{where}: FLASER line with {n_beams} beams: no default field of view "
        f"(known only for {list(_DEFAULT_SPACING_DEG)} beams); pass fov_deg"
    )


def _parse_odom(parts: list[str], where: str) -> tuple[float, list[float]]:
    if len(parts) < 7:
        raise CarmenFormatError(
            f"{where}: ODOM expects x y theta tv rv accel [timestamp host timestamp], got {parts!r}"
        )
    try:
        vals = [float(v) for v in parts[1:7]]
        stamp = float(parts[7]) if len(parts) > 7 else math.nan
    except ValueError:
        raise CarmenFormatError(f"{where}: ODOM has a non-numeric value in {' '.join(parts[:8])!r}") from None
    return stamp, vals


def read_carmen_log(
    path: str | Path,
    fov_deg: float | None = None,
    range_max_m: float | None = None,
    scan_rate_hz: float = 1.0,
) -> CarmenLog:
    """Read a CARMEN log (plain or gzipped) with FLASER and/or ROBOTLASER1 scans.

    ``fov_deg`` overrides the field of view of FLASER lines (ROBOTLASER1 lines carry
    their own).  ``range_max_m`` overrides the inferred no-return marker: readings at or
    above it become +inf.  ``scan_rate_hz`` is the nominal scan rate used for stamps when
    the log's own are not usable.  Raises CarmenFormatError (file and line) on a malformed
    line, FileNotFoundError if there is no such file, and CarmenFormatError if the log
    holds no laser scan.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such CARMEN log")
    if fov_deg is not None and not 0.0 < fov_deg <= 360.0:
        raise ValueError(f"fov_deg = {fov_deg}: must be in (0, 360]")
    if range_max_m is not None and not range_max_m > 0.0:
        raise ValueError(f"range_max_m = {range_max_m}: must be > 0")
    if not (math.isfinite(scan_rate_hz) and scan_rate_hz > 0.0):
        raise ValueError(f"scan_rate_hz = {scan_rate_hz}: must be a finite number > 0")

    ranges: list[FloatArray] = []
    geometry: list[tuple[float, float, float]] = []  # angle_min, increment, own range_max (inf for FLASER)
    laser_pose: list[FloatArray] = []
    odom_pose: list[FloatArray] = []
    stamps: list[float] = []
    line_numbers: list[int] = []
    types: set[str] = set()
    odom_t: list[float] = []
    odom_v: list[list[float]] = []
    params: dict[str, str] = {}
    skipped: dict[str, int] = {}
    unknown: dict[str, int] = {}
    with open_text(p) as f:
        for lineno, line in enumerate(f, start=1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            kind = parts[0]
            where = f"{p}:{lineno}"
            if kind == "FLASER":
                c = parse_flaser(parts, where, fov_rad=math.pi, range_max_m=math.inf)
                n = c.ranges_m.shape[0]
                fov = _fov_for(n, fov_deg, where)
                geometry.append((-fov / 2.0, fov / (n - 1) if n > 1 else 0.0, math.inf))
            elif kind == "ROBOTLASER1":
                c = parse_robotlaser1(parts, where)
                geometry.append((c.angle_min_rad, c.angle_increment_rad, c.range_max_m))
            elif kind == "ODOM":
                t, v = _parse_odom(parts, where)
                odom_t.append(t)
                odom_v.append(v)
                continue
            elif kind == "PARAM":
                if len(parts) >= 3:
                    params[parts[1]] = parts[2]
                continue
            else:
                table = skipped if kind in KNOWN_SKIPPED_TYPES else unknown
                table[kind] = table.get(kind, 0) + 1
                continue
            types.add(kind)
            ranges.append(c.ranges_m)
            laser_pose.append(c.laser_pose)
            odom_pose.append(c.robot_pose)
            stamps.append(c.stamp_s)
            line_numbers.append(lineno)
    if not ranges:
        raise CarmenFormatError(f"{p}: no FLASER or ROBOTLASER1 line in this log")

    if range_max_m is not None:
        no_return = float(range_max_m)
    else:
        flaser_readings = [r for r, g in zip(ranges, geometry, strict=True) if math.isinf(g[2])]
        no_return = infer_no_return_m(np.concatenate(flaser_readings)) if flaser_readings else math.inf

    raw = np.array(stamps, dtype=np.float64)
    n_scans = len(ranges)
    usable = bool(np.all(np.isfinite(raw))) and (n_scans < 2 or np.unique(raw).size >= 0.9 * n_scans)
    stamp_s = raw if usable else np.arange(n_scans) / scan_rate_hz

    scans: list[LaserScan] = []
    all_finite = np.concatenate(ranges)
    all_finite = all_finite[np.isfinite(all_finite)]
    top_reading = float(all_finite.max()) if all_finite.size else 1.0
    for i, (r, (a0, inc, own_max)) in enumerate(zip(ranges, geometry, strict=True)):
        limit = min(no_return, own_max)
        r_out = np.where(r >= limit, np.inf, r) if math.isfinite(limit) else r.copy()
        scans.append(
            LaserScan(
                stamp_s=float(stamp_s[i]),
                angle_min_rad=a0,
                angle_increment_rad=inc,
                range_min_m=0.0,
                range_max_m=limit if math.isfinite(limit) else top_reading,
                ranges_m=r_out,
                deflected_mask=np.zeros(r.shape[0], dtype=bool),
            )
        )
    return CarmenLog(
        path=p,
        scans=scans,
        laser_pose_xyt=np.array(laser_pose, dtype=np.float64).reshape(-1, 3),
        odom_pose_xyt=np.array(odom_pose, dtype=np.float64).reshape(-1, 3),
        raw_stamps_s=raw,
        line_numbers=np.array(line_numbers, dtype=np.int64),
        stamps_from_log=usable,
        laser_types=tuple(sorted(types)),
        no_return_m=no_return,
        corrected="NEFF" in skipped,
        odometry_stamps_s=np.array(odom_t, dtype=np.float64),
        odometry=np.array(odom_v, dtype=np.float64).reshape(-1, 6),
        params=params,
        skipped_lines=skipped,
        unknown_lines=unknown,
    )


def odom_before_scans(path: str | Path) -> FloatArray:
    """(N, 3) the pose of the last ODOM line before each laser line (NaN where there is none), file order."""
    out: list[list[float]] = []
    last = [math.nan, math.nan, math.nan]
    with open_text(Path(path)) as f:
        for line in f:
            if line.startswith("ODOM"):
                parts = line.split()
                try:
                    last = [float(parts[1]), float(parts[2]), float(parts[3])]
                except (IndexError, ValueError):
                    last = [math.nan, math.nan, math.nan]
            elif line.startswith(("FLASER", "ROBOTLASER1")):
                out.append(list(last))
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def odometry_increments(log: CarmenLog) -> FloatArray:
    """Raw odometry motion (N, 3) from scan i - 1 to scan i in scan i - 1's frame (row 0 zero).

    For an ordinary log: the steps of the laser lines' odometry fields.  For a log GMapping corrected
    (``log.corrected``) the laser lines' poses are corrected ones, but its ODOM lines restart from the
    corrected pose right after each scan and then advance: the motion from scan i to scan i + 1 is
    corrected_i^-1 (+) odom_before_(i+1), the raw odometry increment (checked on Intel against the JSON
    export of its raw odometry: identical).  Raises ValueError when a corrected log lacks those lines.
    """
    n = len(log)
    d = np.zeros((n, 3))
    if n < 2:
        return d
    if log.corrected:
        before = odom_before_scans(log.path)
        if before.shape[0] != n or not np.all(np.isfinite(before[1:])):
            raise ValueError(f"{log.path}: corrected log without an ODOM line before every scan: no raw odometry")
        d[1:] = se2_relative(log.laser_pose_xyt[:-1], before[1:])
    else:
        d[1:] = se2_relative(log.odom_pose_xyt[:-1], log.odom_pose_xyt[1:])
    return d
