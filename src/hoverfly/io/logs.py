"""Reading any supported log for the scan matcher and SLAM, its format detected from its content.

Formats (:class:`LogFormat`), told apart by their bytes, never their names:

=====================  ===========================================================================
format                 how it is recognised
=====================  ===========================================================================
ROS 2 bag              a directory with ``metadata.yaml``; an MCAP file (magic ``\\x89MCAP0\\r\\n``);
                       an SQLite file (``SQLite format 3``): the ``.db3`` of a bag
ROS 1 bag              first line ``#ROSBAG V2.0``
hoverfly flight log    first line ``# hoverfly flight log`` (plain, gzip or bz2)
GMapping ``.gfs`` log  GMapping's records (LASER_READING, ODO_UPDATE, SM_UPDATE, FRAME, RESAMPLE) and no
                       CARMEN laser line in the first 64 KB (plain, gzip or bz2)
CARMEN log             a CARMEN message type (FLASER, ROBOTLASER1, ODOM, PARAM, ...) or a comment
=====================  ===========================================================================

Anything else, and a directory that is no bag, raises :class:`UnknownLogError` in one line.

A log gives its laser scans and, where it has them, the poses to score against (never shown to the
matcher): corrected poses (a GMapping-corrected CARMEN log, a .gfs log's best particle), the
simulator's truth (a hoverfly flight log) or wheel odometry; and, where it has them, raw odometry
increments between scans (``hoverfly replay --odometry``), IMU samples and the laser's mounting.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.carmen_log import KNOWN_SKIPPED_TYPES, infer_no_return_m, odometry_increments, read_carmen_log
from hoverfly.io.flightlog import FLIGHT_LOG_MAGIC, read_flight_log
from hoverfly.io.text import head_bytes
from hoverfly.messages import ImuSample, LaserScan
from hoverfly.transform import se2_compose, se2_relative

FloatArray = NDArray[np.float64]

__all__ = ["LogFormat", "ScanLog", "UnknownLogError", "detect_log_format", "load_scan_log"]

_GFS_ONLY = frozenset({"LASER_READING", "ODO_UPDATE", "SM_UPDATE", "RESAMPLE", "FRAME"})
_CARMEN_TYPES = KNOWN_SKIPPED_TYPES | {"FLASER", "ROBOTLASER1", "ODOM", "PARAM"}
_HEAD_BYTES = 1 << 16
FORMATS_READ = "CARMEN, GMapping .gfs, hoverfly flight log, ROS 1 bag, ROS 2 bag (directory, .mcap or .db3)"


class UnknownLogError(ValueError):
    """A file or directory that is none of the log formats hoverfly reads."""


@dataclass(frozen=True)
class ScanLog:
    """The scans of a log, the poses to score them against (never shown to the matcher), and what else it has.

    ``reference_xyt`` (N, 3) or None; ``reference_kind`` is "corrected", "truth", "odometry" or "none";
    ``duration_s`` is NaN when the log's stamps are not usable.  ``raw_stamps_s`` (N,) the log's own
    stamps (NaN where it has none; the scans' ``stamp_s`` fall back to index / 1 Hz when these are not
    usable).  ``odometry_increments_xyt`` (N, 3): the laser's raw odometry motion from scan i - 1 to
    scan i in scan i - 1's frame (row 0 zero), None when the log has no odometry (``odometry_note``
    says why).  ``imu`` the IMU samples (bags); ``T_base_laser_xyt`` the laser's mounting (bags with
    tf); ``topics`` the bag topics read, by stream.
    """

    path: Path
    log_format: str
    scans: list[LaserScan]
    reference_xyt: FloatArray | None
    reference_kind: str
    stamps_from_log: bool
    duration_s: float
    raw_stamps_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    odometry_increments_xyt: FloatArray | None = None
    odometry_note: str = ""
    imu: list[ImuSample] = field(default_factory=list)
    T_base_laser_xyt: FloatArray | None = None
    topics: dict[str, str] = field(default_factory=dict)
    notes: tuple[str, ...] = ()


class LogFormat(enum.Enum):
    """The log formats hoverfly reads, as detected from a file's content (never its name)."""

    ROSBAG1 = "ROS 1 bag"
    ROSBAG2 = "ROS 2 bag"
    FLIGHT_LOG = "hoverfly flight log"
    GFS = "GMapping .gfs log"
    CARMEN = "CARMEN log"


def detect_log_format(path: str | Path) -> LogFormat:
    """The format of ``path`` from its content (see the module doc).

    Raises FileNotFoundError naming the path, UnknownLogError (one line) for anything else.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such log")
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return LogFormat.ROSBAG2
        raise UnknownLogError(f"{p}: a directory with no metadata.yaml is no ROS 2 bag (logs read: {FORMATS_READ})")
    with open(p, "rb") as f:
        raw = f.read(16)
    from hoverfly.io.ros import MCAP_MAGIC, SQLITE_MAGIC

    if raw.startswith((MCAP_MAGIC, SQLITE_MAGIC)):
        return LogFormat.ROSBAG2
    head = head_bytes(p, _HEAD_BYTES)
    if head.startswith(b"#ROSBAG"):  # the bag readers take "#ROSBAG V2.0" and name any other version
        return LogFormat.ROSBAG1
    if head.startswith(FLIGHT_LOG_MAGIC.encode()):
        return LogFormat.FLIGHT_LOG
    if b"\0" not in head:
        lines = head.decode("utf-8", errors="replace").split("\n")
        if len(head) == _HEAD_BYTES:
            lines = lines[:-1]  # the last line may be cut
        kinds = {ln.split(maxsplit=1)[0] for ln in lines if ln.strip()}
        carmen_laser = bool(kinds & {"FLASER", "ROBOTLASER1"})
        if kinds & _GFS_ONLY and not carmen_laser:
            return LogFormat.GFS
        if carmen_laser or kinds & _CARMEN_TYPES or any(k.startswith("#") for k in kinds):
            return LogFormat.CARMEN
    raise UnknownLogError(f"{p}: not a log hoverfly reads (logs read: {FORMATS_READ})")


def _usable(t: FloatArray) -> bool:
    return bool(t.size and np.all(np.isfinite(t)) and np.all(t > 0.0) and np.unique(t).size >= 0.9 * t.size)


def load_scan_log(
    path: str | Path,
    fov_deg: float | None = None,
    scan_topic: str | None = None,
    imu_topic: str | None = None,
    odom_topic: str | None = None,
) -> ScanLog:
    """Any log hoverfly reads (see the module doc), as scans, reference, odometry and IMU.

    ``fov_deg`` sets the field of view of scans that carry none (CARMEN FLASER, .gfs); bags carry their
    own geometry, so it must then be None.  ``*_topic`` choose a bag's topics (see :mod:`hoverfly.io.ros`).
    Raises FileNotFoundError, UnknownLogError, or the format reader's ValueError, each in one line.
    """
    p = Path(path)
    fmt = detect_log_format(p)
    if fmt in (LogFormat.ROSBAG1, LogFormat.ROSBAG2):
        if fov_deg is not None:
            raise ValueError(f"{p}: fov_deg = {fov_deg}: a ROS bag's scans carry their own geometry; leave it unset")
        return _bag_log(p, scan_topic, imu_topic, odom_topic)
    given = {"--scan-topic": scan_topic, "--imu-topic": imu_topic, "--odom-topic": odom_topic}
    named = [k for k, v in given.items() if v is not None]
    if named:
        raise ValueError(f"{p}: {', '.join(named)}: a {fmt.value} has no topics; those flags are for ROS bags")
    if fmt is LogFormat.FLIGHT_LOG:
        fl = read_flight_log(p)
        if not fl.scans:
            raise ValueError(f"{p}: flight log holds no laser scan")
        t = np.array([s.stamp_s for s in fl.scans])
        return ScanLog(
            p,
            "hoverfly flight log",
            fl.scans,
            np.array(fl.scan_true_pose, dtype=np.float64).reshape(-1, 3),
            "truth",
            True,
            float(t.max() - t.min()),
            raw_stamps_s=t,
            odometry_note="a hoverfly flight log has no wheel odometry (the flying case)",
            imu=fl.imu,
        )
    if fmt is LogFormat.GFS:
        return _gfs_log(p, fov_deg)
    log = read_carmen_log(p, fov_deg=fov_deg)
    kind = "corrected" if log.corrected else "odometry"
    try:
        inc: FloatArray | None = odometry_increments(log)
        note = ""
    except ValueError as e:
        inc, note = None, str(e)
    return ScanLog(
        p,
        "CARMEN " + "+".join(log.laser_types),
        log.scans,
        log.laser_pose_xyt,
        kind,
        log.stamps_from_log,
        log.duration_s,
        raw_stamps_s=log.raw_stamps_s,
        odometry_increments_xyt=inc,
        odometry_note=note,
    )


def _gfs_log(p: Path, fov_deg: float | None) -> ScanLog:
    from hoverfly.io.carmen_log import _fov_for
    from hoverfly.io.gfs import read_gfs_log

    g = read_gfs_log(p)
    if len(g) == 0:
        raise ValueError(f"{p}: .gfs log holds no LASER_READING")
    if fov_deg is not None and not 0.0 < fov_deg <= 360.0:
        raise ValueError(f"fov_deg = {fov_deg}: must be in (0, 360]")
    readings = np.concatenate(g.ranges_m)
    no_return = infer_no_return_m(readings[np.isfinite(readings)])
    top = float(np.max(readings[np.isfinite(readings)])) if np.isfinite(readings).any() else 1.0
    t = g.laser_stamps_s
    usable = _usable(t)
    stamps = t if usable else np.arange(len(g), dtype=np.float64)
    scans = []
    for i, r in enumerate(g.ranges_m):
        n = r.shape[0]
        fov = _fov_for(n, fov_deg, f"{p}: LASER_READING {i + 1}")
        r_out = np.where((r <= 0.0) | (r >= no_return), np.inf, r)
        scans.append(
            LaserScan(
                stamp_s=float(stamps[i]),
                angle_min_rad=-fov / 2.0,
                angle_increment_rad=fov / (n - 1) if n > 1 else 0.0,
                range_min_m=0.0,
                range_max_m=no_return if math.isfinite(no_return) else top,
                ranges_m=r_out,
                deflected_mask=np.zeros(n, dtype=bool),
            )
        )
    inc = np.zeros((len(g), 3))
    inc[1:] = se2_relative(g.laser_pose_xyt[:-1], g.laser_pose_xyt[1:])
    ref, kind = (g.corrected_xyt, "corrected") if g.corrected_xyt is not None else (g.laser_pose_xyt, "odometry")
    return ScanLog(
        p,
        "GMapping .gfs",
        scans,
        ref,
        kind,
        usable,
        float(t.max() - t.min()) if usable else math.nan,
        raw_stamps_s=t,
        odometry_increments_xyt=inc,
    )


def odometry_at(stamps_s: FloatArray, odom_stamps_s: FloatArray, odom_xyt: FloatArray) -> FloatArray:
    """Odometry poses (M, 3) interpolated at ``stamps_s`` (N,): x and y linearly, yaw linearly unwrapped;
    stamps outside the odometry's span take its first or last pose."""
    order = np.argsort(odom_stamps_s, kind="stable")
    ts, xyt = odom_stamps_s[order], odom_xyt[order]
    yaw = np.unwrap(xyt[:, 2])
    out = np.column_stack([np.interp(stamps_s, ts, v) for v in (xyt[:, 0], xyt[:, 1], yaw)])
    out[:, 2] = np.arctan2(np.sin(out[:, 2]), np.cos(out[:, 2]))
    return out


def _bag_log(p: Path, scan_topic: str | None, imu_topic: str | None, odom_topic: str | None) -> ScanLog:
    from hoverfly.io.ros import read_bag

    bag = read_bag(p, scan_topic, imu_topic, odom_topic)
    assert bag.scan_topic is not None
    t = np.array([s.stamp_s for s in bag.scans], dtype=np.float64)
    usable = _usable(t)
    topics = {"scan": bag.scan_topic}
    if bag.imu_topic:
        topics["imu"] = bag.imu_topic
    notes = list(bag.notes)
    ref: FloatArray | None = None
    inc: FloatArray | None = None
    note = ""
    if bag.odom_topic and bag.odom_xyt.shape[0] >= 2:
        topics["odom"] = bag.odom_topic
        mount = bag.T_base_laser_xyt if bag.T_base_laser_xyt is not None else np.zeros(3)
        if bag.T_base_laser_xyt is None:
            notes.append("no tf from the odometry's frame to the laser's: the laser taken at the base's origin")
        base = odometry_at(t, bag.odom_stamps_s, bag.odom_xyt)
        ref = se2_compose(base, np.broadcast_to(mount, base.shape))
        inc = np.zeros_like(ref)
        inc[1:] = se2_relative(ref[:-1], ref[1:])
        outside = int(np.sum((t < bag.odom_stamps_s.min()) | (t > bag.odom_stamps_s.max())))
        if outside:
            notes.append(f"{outside} scans outside the odometry's time span take its first or last pose")
    else:
        why = "no nav_msgs/Odometry topic in this bag" if not bag.odom_topic else f"{bag.odom_topic} holds < 2 messages"
        note = f"{p}: {why}"
        note = "; ".join([note, *(n for n in bag.notes if "odometry" in n)])
    label = f"{bag.storage} {bag.scan_topic} (sensor_msgs/LaserScan)"
    return ScanLog(
        p,
        label,
        bag.scans,
        ref,
        "odometry" if ref is not None else "none",
        usable,
        float(t.max() - t.min()) if usable else math.nan,
        raw_stamps_s=t,
        odometry_increments_xyt=inc,
        odometry_note=note,
        imu=bag.imu,
        T_base_laser_xyt=bag.T_base_laser_xyt,
        topics=topics,
        notes=tuple(notes),
    )
