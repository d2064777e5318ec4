"""ROS 1 bags (format 2.0): laser scans and IMU samples, read with numpy and the standard library.

Format (ROS wiki, "Bags/Format/2.0"): the file starts with the line ``#ROSBAG V2.0``, then
a sequence of records, each::

    header_len uint32 | header: fields (field_len uint32, b"name=value") | data_len uint32 | data

All integers are little endian.  The header field ``op`` (one byte) says what a record is:

====  ============  ==========================================================================
op    record        what this reader does with it
====  ============  ==========================================================================
0x03  bag header    must come first; its data is padding
0x05  chunk         ``compression`` ("none" or "bz2"; "lz4" is refused), ``size`` (bytes
                    uncompressed); its data is a run of connection and message records
0x07  connection    ``conn`` (uint32), ``topic``; data: a connection header (fields ``topic``,
                    ``type``, ``md5sum``, ``message_definition``, ...)
0x02  message data  ``conn``, ``time`` (uint32 sec, uint32 nsec: when it was recorded);
                    data: the serialized message
0x04  index data    skipped; its length is taken from ``count`` (12 bytes an entry, version
                    1), not from data_len, as ROS's own reader does: some old writers stored a
                    wrong data_len (the scan_tools demo bag says 5,560 bytes for 278 entries)
0x06  chunk info    skipped
====  ============  ==========================================================================

The reader walks the records in file order and never uses the index, so a bag without
one (or with a wrong one) reads the same.  A truncated file raises at its last, partial
record.  Messages come out in file order (the order they were recorded in).

Message layouts (ROS 1 serialization: fields in order, no padding; a string or a
variable-length array is a uint32 count followed by its elements)::

    std_msgs/Header         uint32 seq, time stamp (uint32 sec, uint32 nsec), string frame_id
    sensor_msgs/LaserScan   Header, float32 angle_min, angle_max, angle_increment,
                            time_increment, scan_time, range_min, range_max,
                            float32[] ranges, float32[] intensities
    sensor_msgs/Imu         Header, float64[4] orientation (x y z w), float64[9] its covariance,
                            float64[3] angular_velocity, float64[9], float64[3]
                            linear_acceleration, float64[9]

A connection's ``md5sum`` must be the one of the definition above, so a bag written with
another definition of the same type name is refused rather than misread.

Any malformed or truncated record raises :class:`RosbagError` (a ValueError) naming the
file and the byte offset of the record (inside a compressed chunk: the chunk's offset and
the offset in its uncompressed data).
"""

from __future__ import annotations

import bz2
import mmap
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.float32 import as_printed
from hoverfly.messages import ImuSample, LaserScan

FloatArray = NDArray[np.float64]

__all__ = [
    "BAG_MAGIC",
    "IMU_MD5",
    "IMU_TYPE",
    "LASERSCAN_MD5",
    "LASERSCAN_TYPE",
    "BagConnection",
    "BagMessage",
    "RosbagError",
    "bag_topics",
    "parse_imu",
    "parse_laserscan",
    "read_bag_messages",
    "read_rosbag_imu",
    "read_rosbag_laserscans",
]

BAG_MAGIC = b"#ROSBAG V2.0\n"
LASERSCAN_TYPE = "sensor_msgs/LaserScan"
LASERSCAN_MD5 = "90c7ef2dc6895d81024acba2ac42f369"
IMU_TYPE = "sensor_msgs/Imu"
IMU_MD5 = "6a62c6daae103f4ff57a132d6f95cec2"

OP_MSG_DATA = 0x02
OP_BAG_HEADER = 0x03
OP_INDEX_DATA = 0x04
OP_CHUNK = 0x05
OP_CHUNK_INFO = 0x06
OP_CONNECTION = 0x07
_OP_NAMES = {
    OP_MSG_DATA: "message data",
    OP_BAG_HEADER: "bag header",
    OP_INDEX_DATA: "index data",
    OP_CHUNK: "chunk",
    OP_CHUNK_INFO: "chunk info",
    OP_CONNECTION: "connection",
}
_COMPRESSIONS = ("none", "bz2")
_INDEX_ENTRY_BYTES = 12  # uint32 sec, uint32 nsec, uint32 offset

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")


class RosbagError(ValueError):
    """A ROS bag that this reader cannot read: malformed, truncated, or not what was asked for."""


@dataclass(frozen=True)
class BagConnection:
    """One connection (a publisher on a topic) of a bag: ``conn_id`` as in its message records."""

    conn_id: int
    topic: str
    msg_type: str
    md5sum: str
    message_definition: str


@dataclass(frozen=True)
class BagMessage:
    """One message record: its connection, the time it was recorded (s), its serialized bytes,
    and ``where`` (file and byte offset) for error messages."""

    connection: BagConnection
    record_stamp_s: float
    data: bytes
    where: str


Locator = Callable[[int], str]


def _parse_fields(buf: bytes, where: str, what: str) -> dict[str, bytes]:
    """The ``name=value`` fields of a record header or connection header (values raw)."""
    fields: dict[str, bytes] = {}
    pos = 0
    n = len(buf)
    while pos < n:
        if n - pos < 4:
            raise RosbagError(f"{where}: {what} ends inside a field length ({n - pos} bytes left, need 4)")
        (flen,) = _U32.unpack_from(buf, pos)
        pos += 4
        if flen > n - pos:
            raise RosbagError(f"{where}: {what} field of {flen} bytes overruns the header ({n - pos} bytes left)")
        field = buf[pos : pos + flen]
        pos += flen
        eq = field.find(b"=")
        if eq < 1:
            raise RosbagError(f"{where}: {what} field {field[:40]!r} is not name=value")
        fields[field[:eq].decode("utf-8", errors="replace")] = field[eq + 1 :]
    return fields


def _field(fields: dict[str, bytes], name: str, size: int | None, where: str, what: str) -> bytes:
    if name not in fields:
        raise RosbagError(f"{where}: {what} has no '{name}' field (fields: {sorted(fields)})")
    value = fields[name]
    if size is not None and len(value) != size:
        raise RosbagError(f"{where}: {what} field '{name}' is {len(value)} bytes, expected {size}")
    return value


def _text(fields: dict[str, bytes], name: str, where: str, what: str) -> str:
    return _field(fields, name, None, where, what).decode("utf-8", errors="replace")


def _u32(fields: dict[str, bytes], name: str, where: str, what: str) -> int:
    return int(_U32.unpack(_field(fields, name, 4, where, what))[0])


@dataclass(frozen=True)
class _Record:
    offset: int
    op: int
    fields: dict[str, bytes]
    data_start: int
    data_len: int


def _records(buf: bytes | mmap.mmap, start: int, end: int, locate: Locator) -> list[_Record]:
    """Every record in ``buf[start:end]``, in order; data are left in place."""
    out: list[_Record] = []
    pos = start
    while pos < end:
        where = locate(pos)
        left = end - pos
        if left < 4:
            raise RosbagError(f"{where}: truncated: {left} bytes left where a record header length (4 bytes) starts")
        (hlen,) = _U32.unpack_from(buf, pos)
        if hlen > left - 4:
            raise RosbagError(f"{where}: truncated: record header of {hlen} bytes, only {left - 4} bytes left")
        fields = _parse_fields(bytes(buf[pos + 4 : pos + 4 + hlen]), where, "record header")
        dpos = pos + 4 + hlen
        if end - dpos < 4:
            raise RosbagError(f"{where}: truncated: record ends before its data length ({end - dpos} bytes left)")
        (dlen,) = _U32.unpack_from(buf, dpos)
        op_raw = _field(fields, "op", 1, where, "record header")
        op = op_raw[0]
        if op not in _OP_NAMES:
            raise RosbagError(
                f"{where}: record op 0x{op:02x} is not a ROS bag 2.0 record "
                f"(allowed: {', '.join(f'0x{k:02x} {v}' for k, v in sorted(_OP_NAMES.items()))})"
            )
        if op == OP_INDEX_DATA and _u32(fields, "ver", where, "index data record") == 1:
            # Some old writers stored a wrong data_len here; ROS's own reader ignores it and
            # reads ``count`` entries of 12 bytes (time, offset), so do the same.
            dlen = _INDEX_ENTRY_BYTES * _u32(fields, "count", where, "index data record")
        if dlen > end - dpos - 4:
            raise RosbagError(f"{where}: truncated: record data of {dlen} bytes, only {end - dpos - 4} bytes left")
        out.append(_Record(pos, op, fields, dpos + 4, dlen))
        pos = dpos + 4 + dlen
    return out


def _connection(rec: _Record, buf: bytes | mmap.mmap, where: str) -> BagConnection:
    conn_id = _u32(rec.fields, "conn", where, "connection record")
    topic = _text(rec.fields, "topic", where, "connection record")
    ch = _parse_fields(bytes(buf[rec.data_start : rec.data_start + rec.data_len]), where, "connection header")
    return BagConnection(
        conn_id=conn_id,
        topic=topic,
        msg_type=_text(ch, "type", where, "connection header"),
        md5sum=_text(ch, "md5sum", where, "connection header"),
        message_definition=ch.get("message_definition", b"").decode("utf-8", errors="replace"),
    )


def _decompress_chunk(rec: _Record, buf: bytes | mmap.mmap, path: Path, where: str) -> bytes:
    compression = _text(rec.fields, "compression", where, "chunk record")
    size = _u32(rec.fields, "size", where, "chunk record")
    raw = bytes(buf[rec.data_start : rec.data_start + rec.data_len])
    if compression == "none":
        data = raw
    elif compression == "bz2":
        try:
            data = bz2.decompress(raw)
        except (OSError, ValueError) as e:
            raise RosbagError(f"{where}: bz2 chunk does not decompress: {e}") from None
    elif compression == "lz4":
        raise RosbagError(
            f"{where}: chunk compression 'lz4' is not supported by this reader "
            f"(supported: {list(_COMPRESSIONS)}); decompress the bag first: rosbag decompress {path.name}"
        )
    else:
        raise RosbagError(f"{where}: unknown chunk compression {compression!r} (supported: {list(_COMPRESSIONS)})")
    if len(data) != size:
        raise RosbagError(f"{where}: chunk holds {len(data)} bytes uncompressed, its header says size={size}")
    return data


def read_bag_messages(
    path: str | Path, want: Callable[[BagConnection], bool]
) -> tuple[dict[int, BagConnection], list[BagMessage]]:
    """Every connection of the bag at ``path`` (by id), and the messages of the connections ``want`` accepts.

    Messages are in file order.  Raises FileNotFoundError if there is no such file and
    RosbagError if it is not a ROS bag 2.0 or is malformed.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such ROS bag")
    with open(p, "rb") as f:
        magic = f.read(len(BAG_MAGIC))
        if magic != BAG_MAGIC:
            line = magic.split(b"\n", 1)[0]
            if line.startswith(b"#ROSBAG"):
                raise RosbagError(f"{p}: byte 0: bag version {line.decode(errors='replace')!r}: only V2.0 is supported")
            raise RosbagError(f"{p}: byte 0: not a ROS bag (starts with {magic!r}, expected {BAG_MAGIC!r})")
        size = p.stat().st_size
        if size == len(BAG_MAGIC):
            raise RosbagError(f"{p}: byte {size}: truncated: the bag ends after its magic line")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            return _walk(p, buf, size, want)


def _chunk_locator(p: Path, chunk: _Record, uncompressed: bool) -> Locator:
    """Where byte ``pos`` of a chunk's (uncompressed) data is: a file offset when it is stored as is."""
    if uncompressed:
        return lambda pos: f"{p}: byte {chunk.data_start + pos}"
    return lambda pos: f"{p}: chunk at byte {chunk.offset}, byte {pos} of its uncompressed data"


def _walk(
    p: Path, buf: mmap.mmap, size: int, want: Callable[[BagConnection], bool]
) -> tuple[dict[int, BagConnection], list[BagMessage]]:
    connections: dict[int, BagConnection] = {}
    wanted: set[int] = set()
    messages: list[BagMessage] = []

    def handle(rec: _Record, data: bytes | mmap.mmap, where: str) -> None:
        if rec.op == OP_CONNECTION:
            conn = _connection(rec, data, where)
            if conn.conn_id not in connections:  # the index section repeats every connection
                connections[conn.conn_id] = conn
                if want(conn):
                    wanted.add(conn.conn_id)
        elif rec.op == OP_MSG_DATA:
            conn_id = _u32(rec.fields, "conn", where, "message data record")
            sec, nsec = _TIME.unpack(_field(rec.fields, "time", 8, where, "message data record"))
            if conn_id not in connections:
                raise RosbagError(
                    f"{where}: message on connection {conn_id}, which no earlier connection record defines"
                )
            if conn_id in wanted:
                body = bytes(data[rec.data_start : rec.data_start + rec.data_len])
                messages.append(BagMessage(connections[conn_id], sec + nsec * 1e-9, body, where))

    top = _records(buf, len(BAG_MAGIC), size, lambda pos: f"{p}: byte {pos}")
    if top[0].op != OP_BAG_HEADER:
        raise RosbagError(
            f"{p}: byte {top[0].offset}: the first record is a {_OP_NAMES[top[0].op]} record, expected the bag header"
        )
    for rec in top:
        where = f"{p}: byte {rec.offset}"
        if rec.op == OP_CHUNK:
            chunk = _decompress_chunk(rec, buf, p, where)
            locate = _chunk_locator(p, rec, _text(rec.fields, "compression", where, "chunk record") == "none")
            for inner in _records(chunk, 0, len(chunk), locate):
                if inner.op not in (OP_CONNECTION, OP_MSG_DATA):
                    raise RosbagError(
                        f"{locate(inner.offset)}: a {_OP_NAMES[inner.op]} record inside a chunk "
                        "(a chunk holds only connection and message data records)"
                    )
                handle(inner, chunk, locate(inner.offset))
        elif rec.op == OP_BAG_HEADER:
            if rec is not top[0]:
                raise RosbagError(f"{where}: a second bag header record")
        else:
            handle(rec, buf, where)
    return connections, messages


def bag_topics(path: str | Path) -> dict[str, str]:
    """Every topic of the ROS bag at ``path`` and its message type, e.g. {"/scan": "sensor_msgs/LaserScan"}."""
    connections, _ = read_bag_messages(path, lambda c: False)
    return {c.topic: c.msg_type for c in sorted(connections.values(), key=lambda c: c.topic)}


class _Cursor:
    """Reads ROS 1 serialized fields from ``data`` in order, little endian, with bounds checks."""

    def __init__(self, data: bytes, where: str, what: str) -> None:
        self.data = data
        self.pos = 0
        self.where = where
        self.what = what

    def _take(self, n: int, field: str) -> int:
        start = self.pos
        if n > len(self.data) - start:
            raise RosbagError(
                f"{self.where}: {self.what} ends inside '{field}' (byte {start} of {len(self.data)}, needs {n} more)"
            )
        self.pos = start + n
        return start

    def u32(self, field: str) -> int:
        return int(_U32.unpack_from(self.data, self._take(4, field))[0])

    def time_s(self, field: str) -> float:
        sec, nsec = _TIME.unpack_from(self.data, self._take(8, field))
        return sec + nsec * 1e-9

    def string(self, field: str) -> str:
        n = self.u32(field)
        start = self._take(n, field)
        return self.data[start : start + n].decode("utf-8", errors="replace")

    def f32(self, field: str) -> float:
        return float(np.frombuffer(self.data, dtype="<f4", count=1, offset=self._take(4, field))[0])

    def f32_array(self, field: str) -> FloatArray:
        n = self.u32(field)
        start = self._take(4 * n, field)
        return np.frombuffer(self.data, dtype="<f4", count=n, offset=start).astype(np.float64)

    def f64_fixed(self, n: int, field: str) -> FloatArray:
        start = self._take(8 * n, field)
        return np.frombuffer(self.data, dtype="<f8", count=n, offset=start).astype(np.float64)

    def done(self) -> None:
        if self.pos != len(self.data):
            raise RosbagError(
                f"{self.where}: {self.what} has {len(self.data) - self.pos} bytes left over after its last field"
            )


def _header_stamp_s(c: _Cursor) -> float:
    c.u32("header.seq")
    stamp = c.time_s("header.stamp")
    c.string("header.frame_id")
    return stamp


def parse_laserscan(data: bytes, where: str = "message") -> LaserScan:
    """A serialized sensor_msgs/LaserScan as a hoverfly LaserScan (sensor frame, SI units).

    ``stamp_s`` is the header stamp (time of the first beam).  Beams whose range is NaN,
    infinite, 0 or outside [range_min, range_max] become +inf (REP 117).  ``deflected_mask``
    is all False; intensities and scan_time are dropped.
    """
    c = _Cursor(data, where, LASERSCAN_TYPE)
    stamp = _header_stamp_s(c)
    angle_min = c.f32("angle_min")
    c.f32("angle_max")
    angle_increment = c.f32("angle_increment")
    time_increment = c.f32("time_increment")
    c.f32("scan_time")
    range_min = c.f32("range_min")
    range_max = c.f32("range_max")
    r = c.f32_array("ranges")
    c.f32_array("intensities")
    c.done()
    r = as_printed(r)
    fields = (angle_min, angle_increment, time_increment, range_min, range_max)
    angle_min, angle_increment, time_increment, range_min, range_max = as_printed(
        np.array(fields, dtype=np.float32)
    ).tolist()
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(r) | (r <= 0.0) | (r < range_min) | (r > range_max)
    return LaserScan(
        stamp_s=stamp,
        angle_min_rad=angle_min,
        angle_increment_rad=angle_increment,
        range_min_m=range_min,
        range_max_m=range_max,
        ranges_m=np.where(bad, np.inf, r),
        deflected_mask=np.zeros(r.shape[0], dtype=bool),
        time_increment_s=time_increment,
    )


def parse_imu(data: bytes, where: str = "message") -> ImuSample:
    """A serialized sensor_msgs/Imu as a hoverfly ImuSample: header stamp, linear acceleration
    (m/s^2) and angular velocity (rad/s) in the IMU's frame; orientation and covariances dropped."""
    c = _Cursor(data, where, IMU_TYPE)
    stamp = _header_stamp_s(c)
    c.f64_fixed(4, "orientation")
    c.f64_fixed(9, "orientation_covariance")
    gyro = c.f64_fixed(3, "angular_velocity")
    c.f64_fixed(9, "angular_velocity_covariance")
    accel = c.f64_fixed(3, "linear_acceleration")
    c.f64_fixed(9, "linear_acceleration_covariance")
    c.done()
    return ImuSample(stamp_s=stamp, accel_mps2=accel, gyro_radps=gyro)


def _topic_messages(path: str | Path, topic: str | None, msg_type: str, md5: str) -> list[BagMessage]:
    """The messages of ``topic`` (or of the bag's only topic of ``msg_type``), checked to be ``msg_type``."""
    connections, messages = read_bag_messages(path, lambda c: c.msg_type == msg_type)
    topics = {c.topic: c.msg_type for c in connections.values()}
    listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items())) or "none"
    if topic is None:
        of_type = sorted({t for t, ty in topics.items() if ty == msg_type})
        if len(of_type) != 1:
            raise RosbagError(f"{path}: {len(of_type)} topics of type {msg_type}; pass the topic (topics: {listing})")
        topic = of_type[0]
    elif topic not in topics:
        raise RosbagError(f"{path}: no topic {topic!r} (topics: {listing})")
    elif topics[topic] != msg_type:
        raise RosbagError(f"{path}: topic {topic!r} is {topics[topic]}, not {msg_type} (topics: {listing})")
    for c in connections.values():
        if c.topic == topic and c.md5sum != md5:
            raise RosbagError(
                f"{path}: topic {topic!r} ({msg_type}) has md5sum {c.md5sum}, expected {md5}: "
                "a different message definition, which this reader cannot decode"
            )
    return [m for m in messages if m.connection.topic == topic]


def read_rosbag_laserscans(path: str | Path, topic: str | None = None) -> list[LaserScan]:
    """Every sensor_msgs/LaserScan on ``topic`` of the ROS bag at ``path``, in file order.

    ``topic`` None picks the bag's only LaserScan topic (RosbagError listing the topics
    if there are none or several).  See :func:`parse_laserscan` for the conversion.
    """
    return [parse_laserscan(m.data, m.where) for m in _topic_messages(path, topic, LASERSCAN_TYPE, LASERSCAN_MD5)]


def read_rosbag_imu(path: str | Path, topic: str | None = None) -> list[ImuSample]:
    """Every sensor_msgs/Imu on ``topic`` of the ROS bag at ``path``, in file order (see :func:`parse_imu`).

    ``topic`` None picks the bag's only Imu topic (RosbagError listing the topics if
    there are none or several).
    """
    return [parse_imu(m.data, m.where) for m in _topic_messages(path, topic, IMU_TYPE, IMU_MD5)]
