"""ROS 1 bag reader: synthetic bags written here (plain and bz2 chunks) round-trip, every error
path names the file and offset, and the real bags of data/real/rosbags read as their README says."""

from __future__ import annotations

import bz2
import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.io.logs import load_scan_log
from hoverfly.io.rosbag1 import (
    IMU_MD5,
    IMU_TYPE,
    LASERSCAN_MD5,
    LASERSCAN_TYPE,
    RosbagError,
    bag_topics,
    parse_laserscan,
    read_rosbag_imu,
    read_rosbag_laserscans,
)

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "rosbags"
DEMO_BAG = REAL / "scan_tools_laser_scan_matcher_demo.bag"
ARDRONE_BAG = REAL / "imu_tools_ardrone_imu.bag"

# ---------------------------------------------------------------- a tiny bag writer


def u32(v: int) -> bytes:
    return struct.pack("<I", v)


def stamp(t_s: float) -> bytes:
    sec = math.floor(t_s)
    return struct.pack("<II", sec, round((t_s - sec) * 1e9))


def record(fields: dict[str, bytes], data: bytes, data_len: int | None = None) -> bytes:
    header = b"".join(u32(len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in fields.items())
    return u32(len(header)) + header + u32(len(data) if data_len is None else data_len) + data


def ros_header(seq: int, t_s: float, frame: str) -> bytes:
    return u32(seq) + stamp(t_s) + u32(len(frame)) + frame.encode()


def laserscan_msg(seq: int, t_s: float, ranges: list[float], angle_min: float = -1.0, inc: float = 0.01) -> bytes:
    n = len(ranges)
    head = struct.pack("<7f", angle_min, angle_min + inc * (n - 1), inc, 1e-4, 0.1, 0.1, 20.0)
    return (
        ros_header(seq, t_s, "laser")
        + head
        + u32(n)
        + struct.pack(f"<{n}f", *ranges)
        + u32(n)
        + struct.pack(f"<{n}f", *([7.0] * n))
    )


def imu_msg(seq: int, t_s: float, gyro: tuple[float, ...], accel: tuple[float, ...]) -> bytes:
    cov = struct.pack("<9d", *([0.01] * 9))
    return (
        ros_header(seq, t_s, "imu")
        + struct.pack("<4d", 0.0, 0.0, 0.0, 1.0)
        + cov
        + struct.pack("<3d", *gyro)
        + cov
        + struct.pack("<3d", *accel)
        + cov
    )


def conn_record(conn: int, topic: str, msg_type: str, md5: str) -> bytes:
    ch = {"topic": topic.encode(), "type": msg_type.encode(), "md5sum": md5.encode(), "message_definition": b"..."}
    data = b"".join(u32(len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in ch.items())
    return record({"op": b"\x07", "conn": u32(conn), "topic": topic.encode()}, data)


def msg_record(conn: int, t_s: float, data: bytes) -> bytes:
    return record({"op": b"\x02", "conn": u32(conn), "time": stamp(t_s)}, data)


def write_bag(
    path: Path,
    connections: list[tuple[str, str, str]],
    messages: list[tuple[int, float, bytes]],
    compression: str = "none",
    bad_index_len: bool = False,
) -> Path:
    """A bag with every connection and message in one chunk, then index data, connections and
    chunk info as rosbag writes them.  ``bad_index_len`` stores the index data_len wrong, as old
    writers did (the demo bag)."""
    conns = b"".join(conn_record(i, t, ty, md5) for i, (t, ty, md5) in enumerate(connections))
    inner = conns + b"".join(msg_record(c, t, d) for c, t, d in messages)
    packed = bz2.compress(inner) if compression == "bz2" else inner
    chunk = record({"op": b"\x05", "compression": compression.encode(), "size": u32(len(inner))}, packed)
    index = b""
    for i in range(len(connections)):
        entries = [(t, 0) for c, t, _ in messages if c == i]
        body = b"".join(stamp(t) + u32(off) for t, off in entries)
        fields = {"op": b"\x04", "ver": u32(1), "conn": u32(i), "count": u32(len(entries))}
        index += record(fields, body, data_len=20 * len(entries) if bad_index_len else None)
    info_fields = {"op": b"\x06", "ver": u32(1), "chunk_pos": struct.pack("<Q", 4117), "count": u32(len(connections))}
    info = record(info_fields, b"".join(u32(i) + u32(1) for i in range(len(connections))))
    bag_header = record(
        {"op": b"\x03", "index_pos": struct.pack("<Q", 0), "conn_count": u32(len(connections)), "chunk_count": u32(1)},
        b" " * 4027,  # the first chunk starts at byte 4117, as in rosbag's bags
    )
    path.write_bytes(b"#ROSBAG V2.0\n" + bag_header + chunk + index + conns + info)
    return path


SCAN = ("/scan", LASERSCAN_TYPE, LASERSCAN_MD5)
IMU = ("/imu", IMU_TYPE, IMU_MD5)
OTHER = ("/chatter", "std_msgs/String", "992ce8a1687cec8c8bd883ec73ca41d1")
# A beam of each kind: valid, NaN, +inf, 0, below range_min (0.1), above range_max (20), valid.
RANGES = [1.5, math.nan, math.inf, 0.0, 0.05, 25.0, 19.75]
RANGES_OUT = [1.5, math.inf, math.inf, math.inf, math.inf, math.inf, 19.75]


def sample_bag(path: Path, compression: str = "none", bad_index_len: bool = False) -> Path:
    messages = []
    for k in range(5):
        t = 1000.0 + 0.025 * k
        messages.append((0, t + 0.001, laserscan_msg(k, t, RANGES)))
        messages.append((1, t + 0.002, imu_msg(k, t + 0.01, (0.1 * k, -0.2, 0.3), (0.5, 0.0, 9.81 + k))))
        messages.append((2, t + 0.003, u32(2) + b"hi"))
    return write_bag(path, [SCAN, IMU, OTHER], messages, compression, bad_index_len)


# ---------------------------------------------------------------- synthetic bags


@pytest.mark.parametrize("compression", ["none", "bz2"])
def test_synthetic_bag_round_trips(tmp_path: Path, compression: str) -> None:
    bag = sample_bag(tmp_path / "s.bag", compression)
    assert bag_topics(bag) == {"/chatter": "std_msgs/String", "/imu": IMU_TYPE, "/scan": LASERSCAN_TYPE}
    scans = read_rosbag_laserscans(bag)
    assert len(scans) == 5
    for k, s in enumerate(scans):
        assert s.stamp_s == pytest.approx(1000.0 + 0.025 * k, abs=1e-6)  # header stamp, not record time
        assert s.angle_min_rad == pytest.approx(-1.0) and s.angle_increment_rad == pytest.approx(0.01)
        assert s.range_min_m == pytest.approx(0.1) and s.range_max_m == pytest.approx(20.0)
        assert s.time_increment_s == pytest.approx(1e-4)
        np.testing.assert_array_equal(s.ranges_m, np.array(RANGES_OUT))
        assert s.ranges_m.dtype == np.float64 and not s.deflected_mask.any() and s.deflected_mask.shape == (7,)
        np.testing.assert_array_equal(s.valid_mask(), np.isfinite(RANGES_OUT))
    imu = read_rosbag_imu(bag, "/imu")
    assert [round(m.stamp_s, 6) for m in imu] == [round(1000.01 + 0.025 * k, 6) for k in range(5)]
    np.testing.assert_array_equal(imu[3].gyro_radps, [0.1 * 3, -0.2, 0.3])
    np.testing.assert_array_equal(imu[3].accel_mps2, [0.5, 0.0, 9.81 + 3])


def test_wrong_index_data_length_is_read_as_ros_does(tmp_path: Path) -> None:
    bag = sample_bag(tmp_path / "old_writer.bag", bad_index_len=True)
    assert len(read_rosbag_laserscans(bag)) == 5
    assert set(bag_topics(bag)) == {"/scan", "/imu", "/chatter"}


def test_topic_selection_errors(tmp_path: Path) -> None:
    bag = sample_bag(tmp_path / "s.bag")
    with pytest.raises(RosbagError, match=r"no topic '/nope' \(topics: /chatter \(std_msgs/String\), /imu"):
        read_rosbag_laserscans(bag, "/nope")
    with pytest.raises(RosbagError, match=r"topic '/imu' is sensor_msgs/Imu, not sensor_msgs/LaserScan"):
        read_rosbag_laserscans(bag, "/imu")
    two = write_bag(tmp_path / "two.bag", [SCAN, ("/scan2", LASERSCAN_TYPE, LASERSCAN_MD5)], [])
    with pytest.raises(RosbagError, match=r"2 topics of type sensor_msgs/LaserScan; pass the topic .*/scan2"):
        read_rosbag_laserscans(two)
    none = write_bag(tmp_path / "none.bag", [OTHER], [])
    with pytest.raises(RosbagError, match=r"0 topics of type sensor_msgs/Imu; pass the topic \(topics: /chatter"):
        read_rosbag_imu(none)


def test_other_definition_of_the_type_is_refused(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "md5.bag", [("/scan", LASERSCAN_TYPE, "0" * 32)], [(0, 1.0, b"")])
    with pytest.raises(RosbagError, match=r"md5\.bag: topic '/scan' .* md5sum 0{32}, expected 90c7ef2d"):
        read_rosbag_laserscans(bag)


@pytest.mark.parametrize("cut", [14, 60, 4150, -300, -3])
def test_truncated_bag_names_file_and_offset(tmp_path: Path, cut: int) -> None:
    full = sample_bag(tmp_path / "full.bag").read_bytes()
    bag = tmp_path / "cut.bag"
    bag.write_bytes(full[:cut])
    with pytest.raises(RosbagError, match=r"cut\.bag: byte \d+: truncated"):
        read_rosbag_laserscans(bag)


def test_magic_only_and_wrong_version(tmp_path: Path) -> None:
    (tmp_path / "magic.bag").write_bytes(b"#ROSBAG V2.0\n")
    with pytest.raises(RosbagError, match=r"magic\.bag: byte 13: truncated"):
        bag_topics(tmp_path / "magic.bag")
    (tmp_path / "old.bag").write_bytes(b"#ROSBAG V1.2\n" + b"\0" * 40)
    with pytest.raises(RosbagError, match=r"old\.bag: byte 0: bag version '#ROSBAG V1.2': only V2.0"):
        bag_topics(tmp_path / "old.bag")
    (tmp_path / "text.bag").write_text("hello world, not a bag\n")
    with pytest.raises(RosbagError, match=r"text\.bag: byte 0: not a ROS bag"):
        bag_topics(tmp_path / "text.bag")
    with pytest.raises(FileNotFoundError, match="no such ROS bag"):
        bag_topics(tmp_path / "missing.bag")


@pytest.mark.parametrize(
    ("compression", "message"),
    [
        ("lz4", r"lz4\.bag: byte 4117: chunk compression 'lz4' is not supported .*\['none', 'bz2'\]"),
        ("zstd", r"zstd\.bag: byte 4117: unknown chunk compression 'zstd' \(supported: \['none', 'bz2'\]\)"),
    ],
)
def test_unsupported_compression(tmp_path: Path, compression: str, message: str) -> None:
    bag = write_bag(tmp_path / f"{compression}.bag", [SCAN], [(0, 1.0, laserscan_msg(0, 1.0, RANGES))], compression)
    with pytest.raises(RosbagError, match=message):
        read_rosbag_laserscans(bag)


def test_malformed_records(tmp_path: Path) -> None:
    good = sample_bag(tmp_path / "good.bag").read_bytes()
    bad_op = tmp_path / "op.bag"
    bad_op.write_bytes(good.replace(b"op=\x03", b"op=\x09", 1))
    with pytest.raises(
        RosbagError, match=r"op\.bag: byte 13: record op 0x09 is not a ROS bag 2.0 record \(allowed: 0x02"
    ):
        bag_topics(bad_op)
    bz = sample_bag(tmp_path / "bz.bag", "bz2").read_bytes()
    (tmp_path / "bzbad.bag").write_bytes(bz.replace(b"BZh9", b"BZh0", 1))
    with pytest.raises(RosbagError, match=r"bzbad\.bag: byte 4117: bz2 chunk does not decompress"):
        bag_topics(tmp_path / "bzbad.bag")
    orphan = write_bag(tmp_path / "orphan.bag", [SCAN], [(3, 1.0, b"")])
    with pytest.raises(RosbagError, match=r"orphan\.bag: byte \d+: message on connection 3, which no earlier"):
        bag_topics(orphan)
    inner = conn_record(0, *SCAN) + msg_record(0, 1.0, laserscan_msg(0, 1.0, RANGES))
    chunk = record({"op": b"\x05", "compression": b"bz2", "size": u32(len(inner) + 1)}, bz2.compress(inner))
    head = record({"op": b"\x03"}, b"")
    (tmp_path / "size.bag").write_bytes(b"#ROSBAG V2.0\n" + head + chunk)
    with pytest.raises(RosbagError, match=r"size\.bag: byte \d+: chunk holds \d+ bytes uncompressed, .* size=\d+"):
        bag_topics(tmp_path / "size.bag")
    chunk = record({"op": b"\x05", "compression": b"none", "size": u32(len(head))}, head)
    (tmp_path / "nested.bag").write_bytes(b"#ROSBAG V2.0\n" + head + chunk)
    with pytest.raises(RosbagError, match=r"nested\.bag: byte \d+: a bag header record inside a chunk"):
        bag_topics(tmp_path / "nested.bag")
    (tmp_path / "first.bag").write_bytes(b"#ROSBAG V2.0\n" + conn_record(0, *SCAN))
    with pytest.raises(RosbagError, match=r"first\.bag: byte 13: the first record is a connection record"):
        bag_topics(tmp_path / "first.bag")
    (tmp_path / "field.bag").write_bytes(b"#ROSBAG V2.0\n" + u32(8) + u32(100) + b"op=\x03" + u32(0))
    with pytest.raises(RosbagError, match=r"field\.bag: byte 13: record header field of 100 bytes overruns"):
        bag_topics(tmp_path / "field.bag")


@pytest.mark.parametrize(
    ("compression", "where"),
    [("none", r"byte 4\d\d\d"), ("bz2", r"chunk at byte 4117, byte \d+ of its uncompressed data")],
)
def test_truncated_record_inside_a_chunk(tmp_path: Path, compression: str, where: str) -> None:
    inner = (conn_record(0, *SCAN) + msg_record(0, 1.0, laserscan_msg(0, 1.0, RANGES)))[:-10]
    packed = bz2.compress(inner) if compression == "bz2" else inner
    chunk = record({"op": b"\x05", "compression": compression.encode(), "size": u32(len(inner))}, packed)
    head = record({"op": b"\x03"}, b" " * (4117 - 13 - 4 - 8 - 4))
    bag = tmp_path / "inner.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + head + chunk)
    with pytest.raises(RosbagError, match=rf"inner\.bag: {where}: truncated: record data of \d+ bytes"):
        read_rosbag_laserscans(bag)


def test_short_or_long_message_body(tmp_path: Path) -> None:
    data = laserscan_msg(0, 1.0, RANGES)
    with pytest.raises(RosbagError, match=r"here: sensor_msgs/LaserScan ends inside 'intensities'"):
        parse_laserscan(data[:-4], "here")
    with pytest.raises(RosbagError, match=r"here: sensor_msgs/LaserScan has 2 bytes left over"):
        parse_laserscan(data + b"\0\0", "here")
    bag = write_bag(tmp_path / "short.bag", [IMU], [(0, 1.0, imu_msg(0, 1.0, (0, 0, 0), (0, 0, 9.8))[:140])])
    with pytest.raises(RosbagError, match=r"short\.bag: byte \d+: sensor_msgs/Imu ends inside 'angular_velocity'"):
        read_rosbag_imu(bag)


def test_load_scan_log_reads_a_bag(tmp_path: Path) -> None:
    bag = sample_bag(tmp_path / "s.bag", "bz2")
    log = load_scan_log(bag)
    assert log.log_format == "ROS 1 bag /scan (sensor_msgs/LaserScan)"
    assert (log.reference_xyt, log.reference_kind, log.stamps_from_log) == (None, "none", True)
    assert len(log.scans) == 5 and log.duration_s == pytest.approx(0.1, abs=1e-6)
    with pytest.raises(ValueError, match=r"s\.bag: fov_deg = 180.0: a ROS bag's scans carry their own geometry"):
        load_scan_log(bag, fov_deg=180.0)
    empty = write_bag(tmp_path / "empty.bag", [SCAN], [])
    with pytest.raises(ValueError, match=r"empty\.bag: topic '/scan' holds no message"):
        load_scan_log(empty)


# ---------------------------------------------------------------- the real bags


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} is missing (see data/real/README.md)")
    return path


def test_demo_bag_hokuyo_scans() -> None:
    bag = need(DEMO_BAG)
    assert bag_topics(bag) == {"/scan": LASERSCAN_TYPE}
    scans = read_rosbag_laserscans(bag)
    assert len(scans) == 360
    assert {s.n_beams for s in scans} == {681}
    s0 = scans[0]
    fov = s0.angle_increment_rad * (s0.n_beams - 1)  # angle_max - angle_min
    assert fov == pytest.approx(math.radians(240.0), abs=0.03)
    assert s0.angle_min_rad == pytest.approx(-fov / 2.0, abs=0.02)
    t = np.array([s.stamp_s for s in scans])
    assert np.all(np.diff(t) > 0.0) and t[-1] - t[0] == pytest.approx(36.0, abs=0.5)
    r = np.concatenate([s.ranges_m for s in scans])
    finite = r[np.isfinite(r)]
    assert finite.min() >= s0.range_min_m and finite.max() <= s0.range_max_m
    assert 0.5 < finite.size / r.size <= 1.0


def test_ardrone_bag_imu_rate_and_gravity() -> None:
    bag = need(ARDRONE_BAG)
    assert bag_topics(bag)["/ardrone/imu"] == IMU_TYPE
    imu = read_rosbag_imu(bag)
    t = np.array([m.stamp_s for m in imu])
    assert np.all(np.diff(t) > 0.0)
    assert (len(imu) - 1) / (t[-1] - t[0]) == pytest.approx(46.6, abs=0.5)
    assert t[-1] - t[0] == pytest.approx(92.0, abs=1.0)
    first_s = np.array([m.accel_mps2 for m in imu if m.stamp_s < t[0] + 1.0])  # on the ground at the start
    gyro = np.array([m.gyro_radps for m in imu if m.stamp_s < t[0] + 1.0])
    assert np.median(np.linalg.norm(first_s, axis=1)) == pytest.approx(9.8, abs=0.3)
    assert np.abs(gyro).max() < 0.05


def test_cli_scanmatch_on_demo_bag(tmp_path: Path) -> None:
    bag = need(DEMO_BAG)
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["scanmatch", str(bag), "--max-scans", "40", "--out", str(out)])
    assert result.exit_code == 0, result.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["scans"] == 40 and m["ended"] == "complete" and m["reference_kind"] == "none"
    assert m["beams"] == 681 and "rel_trans_error_mean_m" not in m
    assert (out / "map.png").exists() and (out / "trajectory.tum").exists()
