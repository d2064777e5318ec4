"""Reading any supported log for the scan matcher and SLAM, its format detected from its content.

A log gives its laser scans and, where it has them, the poses to score against (never shown
to the matcher): corrected poses (a GMapping-corrected CARMEN log), the simulator's truth (a
hoverfly flight log) or wheel odometry.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.carmen_log import read_carmen_log
from hoverfly.io.flightlog import FLIGHT_LOG_MAGIC, read_flight_log
from hoverfly.io.text import head_bytes
from hoverfly.messages import LaserScan

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ScanLog:
    """The scans of a log and the poses to score them against (never shown to the matcher).

    ``reference_xyt`` (N, 3) or None; ``reference_kind`` is "corrected", "truth",
    "odometry" or "none"; ``duration_s`` is NaN when the log's stamps are not usable.
    """

    path: Path
    log_format: str
    scans: list[LaserScan]
    reference_xyt: FloatArray | None
    reference_kind: str
    stamps_from_log: bool
    duration_s: float


class LogFormat(enum.Enum):
    """The log formats hoverfly reads, as detected from a file's content (never its name)."""

    ROSBAG1 = "ROS 1 bag"
    FLIGHT_LOG = "hoverfly flight log"
    CARMEN = "CARMEN log"


def detect_log_format(path: str | Path) -> LogFormat:
    """The format of ``path`` from its first line (plain or gzipped); CARMEN if nothing else matches.

    Raises FileNotFoundError / IsADirectoryError with the path named.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such log")
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a directory, not a log file")
    first = head_bytes(p).split(b"\n", 1)[0].decode("utf-8", errors="replace")
    if first.startswith("#ROSBAG"):  # the bag reader takes "#ROSBAG V2.0" and names any other version
        return LogFormat.ROSBAG1
    if first.startswith(FLIGHT_LOG_MAGIC):
        return LogFormat.FLIGHT_LOG
    return LogFormat.CARMEN


def load_scan_log(path: str | Path, fov_deg: float | None = None) -> ScanLog:
    """A hoverfly flight log or a ROS 1 bag (both detected by their first line), or a CARMEN log (FLASER / ROBOTLASER1).

    A ROS bag gives the scans of its only sensor_msgs/LaserScan topic and has no reference
    (``reference_kind`` "none"); it carries its own scan geometry, so ``fov_deg`` must be None.
    """
    p = Path(path)
    fmt = detect_log_format(p)
    if fmt is LogFormat.ROSBAG1:
        from hoverfly.io.rosbag1 import bag_topics, read_rosbag_laserscans

        if fov_deg is not None:
            raise ValueError(f"{p}: fov_deg = {fov_deg}: a ROS bag's scans carry their own geometry; leave it unset")
        bag_scans = read_rosbag_laserscans(p)
        if not bag_scans:
            raise ValueError(f"{p}: ROS bag holds no laser scan")
        topic = next(t for t, ty in bag_topics(p).items() if ty == "sensor_msgs/LaserScan")
        t = np.array([s.stamp_s for s in bag_scans])
        usable = bool(np.all(np.isfinite(t)) and np.all(t > 0.0) and np.unique(t).size >= 0.9 * t.size)
        return ScanLog(
            p,
            f"ROS bag {topic} (sensor_msgs/LaserScan)",
            bag_scans,
            None,
            "none",
            usable,
            float(t.max() - t.min()) if usable else math.nan,
        )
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
        )
    log = read_carmen_log(p, fov_deg=fov_deg)
    kind = "corrected" if log.corrected else "odometry"
    return ScanLog(
        p,
        "CARMEN " + "+".join(log.laser_types),
        log.scans,
        log.laser_pose_xyt,
        kind,
        log.stamps_from_log,
        log.duration_s,
    )
