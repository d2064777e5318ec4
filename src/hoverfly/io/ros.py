"""ROS bags, ROS 1 and ROS 2 (SQLite ``.db3`` or MCAP storage), read through the ``rosbags`` library.

A bag gives hoverfly its laser scans (``sensor_msgs/LaserScan``), and where it has them its IMU
samples (``sensor_msgs/Imu``), its wheel odometry (``nav_msgs/Odometry``) and the laser's mounting
on the vehicle (``tf2_msgs/TFMessage`` on ``/tf_static``, or ``/tf`` for bags that publish static
transforms there, as ROS 1's ``static_transform_publisher`` does).

Topics.  Each stream is taken from the topic named for it (``scan_topic``, ``imu_topic``,
``odom_topic``) or, when none is named, from the bag's only topic of that type; a bag with
several topics of a type and none named raises :class:`BagError` listing them.  Scans are
required (:func:`read_bag` with ``need_scans``); the other streams are empty when the bag has none.

Conversions (REP 103 frames, SI units):

* LaserScan -> :class:`hoverfly.messages.LaserScan`: ``stamp_s`` is the header stamp (time of the
  first beam); a range that is NaN, infinite, <= 0 or outside [range_min, range_max] becomes +inf
  (REP 117); intensities are dropped.  Its float32 fields are read as the decimals they print as
  (:mod:`hoverfly.io.float32`), so a bag made from a text log reads exactly as the log does.
* Imu -> :class:`hoverfly.messages.ImuSample` (header stamp, linear acceleration, angular velocity;
  orientation and covariances dropped).
* Odometry -> planar poses (x, y, yaw) of ``child_frame_id`` in ``header.frame_id`` at the header stamps.
* tf -> the planar transform from the odometry's child frame (else ``base_link``,
  ``base_footprint``) to the scans' ``frame_id``: ``T_base_laser_xyt``, None when the tree does not
  connect them.

A header stamp of zero (some drivers never set it) is replaced by the time the bag recorded the message.

ROS 1 bags that ``rosbags`` refuses (the shared scan_tools demo bag: malformed index records) are read
by :mod:`hoverfly.io.rosbag1`, which decodes LaserScan and Imu only (``reader`` says which read it).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.float32 import as_printed
from hoverfly.messages import ImuSample, LaserScan
from hoverfly.transform import se2_compose

FloatArray = NDArray[np.float64]

__all__ = [
    "IMU",
    "LASERSCAN",
    "ODOMETRY",
    "BagError",
    "BagLog",
    "bag_storage",
    "read_bag",
]

LASERSCAN = "sensor_msgs/msg/LaserScan"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
_BASE_FRAMES = ("base_link", "base_footprint")

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


class BagError(ValueError):
    """A bag that cannot be read as asked: no such topic, several candidates, no scans, unreadable."""


@dataclass(frozen=True)
class BagLog:
    """What a bag holds for hoverfly, each stream in time order.

    ``storage``: "ROS 1 bag", "ROS 2 bag (mcap)" or "ROS 2 bag (sqlite3)"; ``reader`` the library that
    read it; ``topics`` every topic and its type (``pkg/msg/Type``).  ``odom_stamps_s`` (M,),
    ``odom_xyt`` (M, 3): the odometry's child frame in its frame.  ``T_base_laser_xyt`` (3,): the
    laser's planar pose in the vehicle's base frame (None: unknown).
    """

    path: Path
    storage: str
    reader: str
    topics: dict[str, str]
    scan_topic: str | None
    scans: list[LaserScan]
    scan_frame_id: str
    imu_topic: str | None
    imu: list[ImuSample]
    odom_topic: str | None
    odom_stamps_s: FloatArray
    odom_xyt: FloatArray
    odom_frame_id: str = ""
    odom_child_frame_id: str = ""
    T_base_laser_xyt: FloatArray | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)


def normalize_type(msgtype: str) -> str:
    """``sensor_msgs/LaserScan`` (ROS 1) -> ``sensor_msgs/msg/LaserScan`` (the form ``rosbags`` reports)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def _short(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


def _listing(topics: dict[str, str]) -> str:
    return ", ".join(f"{t} ({_short(ty)})" for t, ty in sorted(topics.items())) or "none"


def pick_topic(
    path: Path, topics: dict[str, str], msgtypes: tuple[str, ...], given: str | None, flag: str, required: bool
) -> str | None:
    """The topic to read for ``msgtypes``: ``given``, else the bag's only one of that type (None if it has
    none and it is not ``required``).  A one-line BagError otherwise, naming the candidates and ``flag``."""
    what = _short(msgtypes[0])
    of_type = sorted(t for t, ty in topics.items() if ty in msgtypes)
    if given is not None:
        if given not in topics:
            have = ", ".join(of_type) or "none"
            raise BagError(f"{path}: no topic {given!r} ({flag}); topics of type {what}: {have}")
        if topics[given] not in msgtypes:
            raise BagError(f"{path}: topic {given!r} ({flag}) is {_short(topics[given])}, not {what}")
        return given
    if len(of_type) > 1:
        raise BagError(f"{path}: {len(of_type)} topics of type {what}: {', '.join(of_type)}; choose one with {flag}")
    if not of_type:
        if required:
            raise BagError(f"{path}: no {what} topic in this bag (topics: {_listing(topics)})")
        return None
    return of_type[0]


def bag_storage(path: Path) -> str:
    """ "ROS 1 bag", "ROS 2 bag (mcap)" or "ROS 2 bag (sqlite3)" from the content of ``path`` (a file or a
    ROS 2 bag directory); a BagError if it is none of them."""
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.is_file():
            raise BagError(f"{path}: a directory but no ROS 2 bag (it has no metadata.yaml)")
        text = meta.read_text(errors="replace")
        return "ROS 2 bag (mcap)" if "storage_identifier: mcap" in text else "ROS 2 bag (sqlite3)"
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(b"#ROSBAG"):
        return "ROS 1 bag"
    if head.startswith(MCAP_MAGIC):
        return "ROS 2 bag (mcap)"
    if head.startswith(SQLITE_MAGIC):
        return "ROS 2 bag (sqlite3)"
    raise BagError(f"{path}: not a ROS bag (no ROS 1 bag, MCAP or SQLite header)")


def _stamp(header: Any, record_ns: int) -> float:
    s = header.stamp
    t = int(s.sec) + int(s.nanosec) * 1e-9
    return t if t > 0.0 else record_ns * 1e-9


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def laserscan_from_msg(msg: Any, stamp_s: float) -> LaserScan:
    """A deserialized sensor_msgs/LaserScan (either ROS version) as a hoverfly LaserScan (see the module doc)."""
    r = as_printed(np.asarray(msg.ranges, dtype=np.float32))
    fields = (msg.angle_min, msg.angle_increment, msg.time_increment, msg.range_min, msg.range_max)
    angle_min, angle_increment, time_increment, lo, hi = as_printed(np.array(fields, dtype=np.float32)).tolist()
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(r) | (r <= 0.0) | (r < lo) | (r > hi)
    return LaserScan(
        stamp_s=stamp_s,
        angle_min_rad=angle_min,
        angle_increment_rad=angle_increment,
        range_min_m=lo,
        range_max_m=hi,
        ranges_m=np.where(bad, np.inf, r),
        deflected_mask=np.zeros(r.shape[0], dtype=bool),
        time_increment_s=time_increment,
    )


def mount_from_tf(edges: dict[str, tuple[str, FloatArray]], base: str, laser: str) -> FloatArray | None:
    """The planar pose of frame ``laser`` in frame ``base`` from ``edges`` (child -> (parent, T_parent_child)),
    walking from the laser up the tree; None if the walk never reaches ``base``."""
    if laser == base:
        return np.zeros(3)
    T = np.zeros(3)
    frame = laser
    seen = {frame}
    while frame in edges:
        parent, T_pc = edges[frame]
        T = se2_compose(T_pc, T)
        if parent == base:
            return T
        if parent in seen:
            return None
        seen.add(parent)
        frame = parent
    return None


@contextmanager
def _with_suffix(path: Path, suffix: str) -> Iterator[Path]:
    """``path`` itself when it ends in ``suffix`` (rosbags picks the storage by name), else a link that does."""
    if path.is_dir() or path.suffix == suffix:
        yield path
        return
    with tempfile.TemporaryDirectory() as d:
        link = Path(d) / ("bag" + suffix)
        link.symlink_to(path.resolve())
        yield link


def read_bag(
    path: str | Path,
    scan_topic: str | None = None,
    imu_topic: str | None = None,
    odom_topic: str | None = None,
    need_scans: bool = True,
) -> BagLog:
    """Read the scans, IMU, odometry and laser mounting of a ROS 1 or ROS 2 bag (see the module doc).

    Raises FileNotFoundError if ``path`` does not exist and BagError (a ValueError, one line) for a bag
    that cannot be read as asked.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such bag")
    storage = bag_storage(p)
    if storage == "ROS 1 bag":
        try:
            return _read_rosbags(p, storage, scan_topic, imu_topic, odom_topic, need_scans)
        except BagError:
            raise
        except Exception as e:  # rosbags raises its own errors and bare assertions on malformed bags
            why = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            return _read_fallback(p, scan_topic, imu_topic, odom_topic, need_scans, why)
    try:
        return _read_rosbags(p, storage, scan_topic, imu_topic, odom_topic, need_scans)
    except (BagError, FileNotFoundError):
        raise
    except Exception as e:
        raise BagError(f"{p}: {storage} that rosbags cannot read: {type(e).__name__}: {e}") from None


def _read_rosbags(
    p: Path, storage: str, scan_topic: str | None, imu_topic: str | None, odom_topic: str | None, need_scans: bool
) -> BagLog:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    suffix = ".bag" if storage == "ROS 1 bag" else (".mcap" if "mcap" in storage else ".db3")
    with _with_suffix(p, suffix) as q, AnyReader([q], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        st = pick_topic(p, topics, (LASERSCAN,), scan_topic, "--scan-topic", need_scans)
        it = pick_topic(p, topics, (IMU,), imu_topic, "--imu-topic", False)
        ot = pick_topic(p, topics, (ODOMETRY,), odom_topic, "--odom-topic", False)
        tf_topics = {t for t, ty in topics.items() if ty in TF_TYPES and t in ("/tf", "/tf_static", "tf", "tf_static")}
        wanted = {st, it, ot} | tf_topics
        conns = [c for c in reader.connections if c.topic in wanted]
        scans: list[LaserScan] = []
        imu: list[ImuSample] = []
        odom_t: list[float] = []
        odom: list[list[float]] = []
        frames = {"scan": "", "odom": "", "child": ""}
        edges: dict[str, tuple[str, FloatArray]] = {}
        static: set[str] = set()
        for conn, t_ns, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == st:
                scans.append(laserscan_from_msg(msg, _stamp(msg.header, t_ns)))
                frames["scan"] = frames["scan"] or msg.header.frame_id
            elif conn.topic == it:
                a, w = msg.linear_acceleration, msg.angular_velocity
                imu.append(ImuSample(_stamp(msg.header, t_ns), np.array([a.x, a.y, a.z]), np.array([w.x, w.y, w.z])))
            elif conn.topic == ot:
                pp = msg.pose.pose
                odom_t.append(_stamp(msg.header, t_ns))
                odom.append([pp.position.x, pp.position.y, _yaw(pp.orientation)])
                frames["odom"] = frames["odom"] or msg.header.frame_id
                frames["child"] = frames["child"] or msg.child_frame_id
            else:
                is_static = conn.topic.endswith("tf_static")
                for tr in msg.transforms:
                    child = tr.child_frame_id.lstrip("/")
                    # Static transforms win; of /tf keep the first sample (a mounting does not move).
                    if child in static or (child in edges and not is_static):
                        continue
                    v, q = tr.transform.translation, tr.transform.rotation
                    edges[child] = (tr.header.frame_id.lstrip("/"), np.array([v.x, v.y, _yaw(q)]))
                    if is_static:
                        static.add(child)
    return _assemble(p, storage, "rosbags", topics, st, scans, frames, it, imu, ot, odom_t, odom, edges, ())


def _assemble(
    p: Path,
    storage: str,
    reader: str,
    topics: dict[str, str],
    st: str | None,
    scans: list[LaserScan],
    frames: dict[str, str],
    it: str | None,
    imu: list[ImuSample],
    ot: str | None,
    odom_t: list[float],
    odom: list[list[float]],
    edges: dict[str, tuple[str, FloatArray]],
    notes: tuple[str, ...],
) -> BagLog:
    if st is not None and not scans:
        raise BagError(f"{p}: topic {st!r} holds no message")
    laser = frames["scan"].lstrip("/")
    base = frames["child"].lstrip("/")
    mount = None
    if laser:
        for b in (base, *_BASE_FRAMES) if base else _BASE_FRAMES:
            mount = mount_from_tf(edges, b, laser)
            if mount is not None:
                base = b
                break
    return BagLog(
        path=p,
        storage=storage,
        reader=reader,
        topics=topics,
        scan_topic=st,
        scans=scans,
        scan_frame_id=laser,
        imu_topic=it,
        imu=imu,
        odom_topic=ot,
        odom_stamps_s=np.array(odom_t, dtype=np.float64),
        odom_xyt=np.array(odom, dtype=np.float64).reshape(-1, 3),
        odom_frame_id=frames["odom"].lstrip("/"),
        odom_child_frame_id=base,
        T_base_laser_xyt=mount,
        notes=notes,
    )


def _read_fallback(
    p: Path, scan_topic: str | None, imu_topic: str | None, odom_topic: str | None, need_scans: bool, why: str
) -> BagLog:
    from hoverfly.io.rosbag1 import (
        IMU_MD5,
        IMU_TYPE,
        LASERSCAN_MD5,
        LASERSCAN_TYPE,
        parse_imu,
        parse_laserscan,
        read_bag_messages,
    )

    connections, _ = read_bag_messages(p, lambda c: False)
    topics = {c.topic: normalize_type(c.msg_type) for c in connections.values()}
    st = pick_topic(p, topics, (LASERSCAN,), scan_topic, "--scan-topic", need_scans)
    it = pick_topic(p, topics, (IMU,), imu_topic, "--imu-topic", False)
    ot = pick_topic(p, topics, (ODOMETRY,), odom_topic, "--odom-topic", False)
    md5 = {st: (LASERSCAN_TYPE, LASERSCAN_MD5), it: (IMU_TYPE, IMU_MD5)}
    for c in connections.values():
        if c.topic in md5 and c.topic is not None and c.md5sum != md5[c.topic][1]:
            raise BagError(f"{p}: topic {c.topic!r} has md5sum {c.md5sum}, not that of {md5[c.topic][0]}")
    _, messages = read_bag_messages(p, lambda c: c.topic in (st, it))
    scans = [parse_laserscan(m.data, m.where) for m in messages if m.connection.topic == st]
    imu = [parse_imu(m.data, m.where) for m in messages if m.connection.topic == it]
    notes = [f"rosbags refused the bag ({why}); read by hoverfly's own ROS 1 reader (LaserScan and Imu only)"]
    if ot is not None:
        notes.append(f"odometry topic {ot} not decoded by hoverfly's own ROS 1 reader")
    return _assemble(
        p,
        "ROS 1 bag",
        "hoverfly.io.rosbag1",
        topics,
        st,
        scans,
        {"scan": "", "odom": "", "child": ""},
        it,
        imu,
        None,
        [],
        [],
        {},
        tuple(notes),
    )
