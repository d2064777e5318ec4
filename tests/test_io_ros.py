"""ROS 2 bags (SQLite and MCAP) and ROS 1 bags through rosbags, format detection by content, topic choice.

Synthetic ROS 2 bags are written here with rosbags; the real data (data/real/README.md) are the four shared
ROS 1 bags, converted to ROS 2 in the test (rosbags' converter, or hoverfly's own ROS 1 reader for the
demo bag that rosbags refuses), and a shared CARMEN log written as ROS 2 bags.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.io.float32 import as_printed
from hoverfly.io.logs import LogFormat, ScanLog, UnknownLogError, detect_log_format, load_scan_log
from hoverfly.io.ros import BagError, read_bag
from hoverfly.messages import LaserScan
from hoverfly.transform import se2_compose

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
BAGS = {
    "scan_tools_laser_scan_matcher_demo.bag": (360, 0, 0),
    "imu_tools_ardrone_imu.bag": (0, 4308, 0),
    "robot_localization_test1_husky_imu_odom_gps.bag": (0, 11865, 3952),
    "robot_localization_test2_jackal_imu_odom.bag": (0, 3061, 3060),
}
ACES = REAL / "carmen_corrected" / "aces-corrected.log.gz"
TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} is missing (see /work/shared/data/real/README.md)")
    return path


# ---------------------------------------------------------------- writing ROS 2 bags with rosbags


def stamp(ns: int) -> Any:
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def header(ns: int, frame: str) -> Any:
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame)


def scan_msg(s: LaserScan, frame: str = "laser") -> Any:
    n = s.n_beams
    return T["sensor_msgs/msg/LaserScan"](
        header=header(round(s.stamp_s * 1e9), frame),
        angle_min=s.angle_min_rad,
        angle_max=s.angle_min_rad + s.angle_increment_rad * (n - 1),
        angle_increment=s.angle_increment_rad,
        time_increment=s.time_increment_s,
        scan_time=0.0,
        range_min=s.range_min_m,
        range_max=s.range_max_m,
        ranges=s.ranges_m.astype(np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )


def quat(yaw: float) -> Any:
    return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def odom_msg(ns: int, xyt: np.ndarray) -> Any:
    g = T
    pose = g["geometry_msgs/msg/Pose"](
        position=g["geometry_msgs/msg/Point"](x=float(xyt[0]), y=float(xyt[1]), z=0.0), orientation=quat(float(xyt[2]))
    )
    zero3 = g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    return g["nav_msgs/msg/Odometry"](
        header=header(ns, "odom"),
        child_frame_id="base_link",
        pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=g["geometry_msgs/msg/TwistWithCovariance"](
            twist=g["geometry_msgs/msg/Twist"](linear=zero3, angular=zero3), covariance=np.zeros(36)
        ),
    )


def imu_msg(ns: int, accel: tuple[float, float, float], gyro: tuple[float, float, float]) -> Any:
    v3 = T["geometry_msgs/msg/Vector3"]
    return T["sensor_msgs/msg/Imu"](
        header=header(ns, "imu"),
        orientation=quat(0.0),
        orientation_covariance=np.zeros(9),
        angular_velocity=v3(x=gyro[0], y=gyro[1], z=gyro[2]),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=v3(x=accel[0], y=accel[1], z=accel[2]),
        linear_acceleration_covariance=np.zeros(9),
    )


def tf_msg(ns: int, parent: str, child: str, xyt: tuple[float, float, float]) -> Any:
    v3 = T["geometry_msgs/msg/Vector3"]
    tr = T["geometry_msgs/msg/TransformStamped"](
        header=header(ns, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](translation=v3(x=xyt[0], y=xyt[1], z=0.2), rotation=quat(xyt[2])),
    )
    return T["tf2_msgs/msg/TFMessage"](transforms=[tr])


def write_ros2(dst: Path, storage: str, messages: list[tuple[str, int, Any]]) -> Path:
    """A ROS 2 bag at ``dst`` (storage "mcap" or "sqlite3") with ``(topic, record ns, message)`` in that order."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(dst, version=9, storage_plugin=plugin) as w:
        conns: dict[str, Any] = {}
        for topic, ns, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=TS)
            w.write(conns[topic], ns, TS.serialize_cdr(msg, msg.__msgtype__))
    return dst


def ros2_from_scanlog(log: ScanLog, dst: Path, storage: str) -> Path:
    """A log's scans (and odometry, composed from its increments, with the laser at base_link) as a ROS 2 bag.

    Record times follow the log's order (a bag's readers return messages in record-time order), header
    stamps are the scans' own."""
    msgs: list[tuple[str, int, Any]] = [("/tf_static", 1, tf_msg(1, "base_link", "laser", (0.0, 0.0, 0.0)))]
    odo = np.zeros((len(log.scans), 3))
    if log.odometry_increments_xyt is not None:
        for i in range(1, len(log.scans)):
            odo[i] = se2_compose(odo[i - 1], log.odometry_increments_xyt[i])
    last = 1
    for i, s in enumerate(log.scans):
        ns = round(s.stamp_s * 1e9)
        last = max(ns, last + 2)
        if log.odometry_increments_xyt is not None:
            msgs.append(("/odom", last, odom_msg(ns, odo[i])))
        msgs.append(("/scan", last + 1, scan_msg(s)))
    return write_ros2(dst, storage, msgs)


def _laserscan_fields(data: bytes) -> tuple[int, int, int, str, tuple[float, ...], np.ndarray, np.ndarray]:
    """A ROS 1 serialized LaserScan: seq, sec, nsec, frame, the seven float32 fields, ranges, intensities."""
    seq, sec, nsec, n = struct.unpack_from("<IIII", data, 0)
    frame = data[16 : 16 + n].decode()
    pos = 16 + n
    head = struct.unpack_from("<7f", data, pos)
    pos += 28
    (nr,) = struct.unpack_from("<I", data, pos)
    ranges = np.frombuffer(data, "<f4", nr, pos + 4)
    pos += 4 + 4 * nr
    (ni,) = struct.unpack_from("<I", data, pos)
    return seq, sec, nsec, frame, head, ranges, np.frombuffer(data, "<f4", ni, pos + 4)


def ros2_from_ros1(bag: Path, dst: Path, storage: str) -> Path:
    """Convert a ROS 1 bag with rosbags' converter; the scan_tools demo bag, which rosbags refuses, through
    hoverfly's own ROS 1 reader (its LaserScan messages field by field, record times kept)."""
    from rosbags.convert import convert

    try:
        convert([bag], dst, storage, 9, None, "file", None, TS, [], [], [], [])
        return dst
    except Exception:
        shutil.rmtree(dst, ignore_errors=True)
    from hoverfly.io.rosbag1 import LASERSCAN_TYPE, read_bag_messages

    _, messages = read_bag_messages(bag, lambda c: c.msg_type == LASERSCAN_TYPE)
    out = []
    for m in messages:
        _, sec, nsec, frame, f, ranges, intens = _laserscan_fields(m.data)
        msg = T["sensor_msgs/msg/LaserScan"](
            header=T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame
            ),
            angle_min=f[0],
            angle_max=f[1],
            angle_increment=f[2],
            time_increment=f[3],
            scan_time=f[4],
            range_min=f[5],
            range_max=f[6],
            ranges=ranges.copy(),
            intensities=intens.copy(),
        )
        out.append((m.connection.topic, round(m.record_stamp_s * 1e9), msg))
    return write_ros2(dst, storage, out)


def assert_same_scans(a: list[LaserScan], b: list[LaserScan]) -> None:
    assert len(a) == len(b)
    for s, t in zip(a, b, strict=True):
        for f in dataclasses.fields(LaserScan):
            x, y = getattr(s, f.name), getattr(t, f.name)
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=f.name)
            else:
                assert x == y, f.name


# ---------------------------------------------------------------- synthetic bags


def synthetic(tmp_path: Path, storage: str, two_scan_topics: bool = False) -> Path:
    scans = [
        LaserScan(100.0 + 0.1 * k, -1.0, 0.5, 0.1, 10.0, np.array([1.0, 2.0, 20.0, 3.0, 0.0]), np.zeros(5, bool))
        for k in range(4)
    ]
    msgs: list[tuple[str, int, Any]] = [("/tf_static", 1, tf_msg(0, "base_link", "laser", (0.3, 0.1, math.pi / 2)))]
    for k, s in enumerate(scans):
        ns = round(s.stamp_s * 1e9)
        msgs.append(("/odom", ns, odom_msg(ns, np.array([0.5 * k, 0.0, 0.1 * k]))))
        msgs.append(("/imu", ns + 1, imu_msg(ns + 1, (0.0, 0.0, 9.81), (0.0, 0.0, 0.1 * k))))
        msgs.append(("/scan", ns + 2, scan_msg(s)))
        if two_scan_topics:
            msgs.append(("/scan_rear", ns + 3, scan_msg(s, "rear")))
    return write_ros2(tmp_path / f"syn_{storage}{'_2' if two_scan_topics else ''}", storage, msgs)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_synthetic_ros2_bag_reads_every_stream(tmp_path: Path, storage: str) -> None:
    bag = synthetic(tmp_path, storage)
    log = load_scan_log(bag)
    assert log.log_format == f"ROS 2 bag ({storage}) /scan (sensor_msgs/LaserScan)"
    assert log.topics == {"scan": "/scan", "imu": "/imu", "odom": "/odom"}
    assert len(log.scans) == 4 and log.stamps_from_log and log.duration_s == pytest.approx(0.3)
    # REP 117: beyond range_max (20 m) and 0 read as no return.
    np.testing.assert_array_equal(log.scans[0].ranges_m, [1.0, 2.0, np.inf, 3.0, np.inf])
    assert len(log.imu) == 4 and log.imu[3].gyro_radps[2] == pytest.approx(0.3)
    assert log.T_base_laser_xyt is not None
    np.testing.assert_allclose(log.T_base_laser_xyt, [0.3, 0.1, math.pi / 2], atol=1e-12)
    # The reference is the laser's odometry pose: base pose (+) mounting.
    assert log.reference_kind == "odometry" and log.reference_xyt is not None
    np.testing.assert_allclose(log.reference_xyt[1], se2_compose([0.5, 0.0, 0.1], [0.3, 0.1, math.pi / 2]), atol=1e-9)
    assert log.odometry_increments_xyt is not None
    np.testing.assert_allclose(log.odometry_increments_xyt[0], 0.0)
    # Every storage form reads the same: the bare storage file, and one under another name.
    inner = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    renamed = tmp_path / f"renamed_{storage}.bin"
    shutil.copy(inner, renamed)
    for other in (inner, renamed):
        assert detect_log_format(other) is LogFormat.ROSBAG2
        assert_same_scans(load_scan_log(other).scans, log.scans)


def test_topic_choice_and_its_errors(tmp_path: Path) -> None:
    bag = synthetic(tmp_path, "mcap", two_scan_topics=True)
    with pytest.raises(
        BagError, match=r"2 topics of type sensor_msgs/LaserScan: /scan, /scan_rear; choose one with --scan-topic"
    ):
        load_scan_log(bag)
    assert load_scan_log(bag, scan_topic="/scan_rear").topics["scan"] == "/scan_rear"
    with pytest.raises(
        BagError, match=r"no topic '/nope' \(--scan-topic\); topics of type sensor_msgs/LaserScan: /scan, /scan_rear"
    ):
        load_scan_log(bag, scan_topic="/nope")
    with pytest.raises(BagError, match=r"topic '/imu' \(--odom-topic\) is sensor_msgs/Imu, not nav_msgs/Odometry"):
        load_scan_log(bag, scan_topic="/scan", odom_topic="/imu")
    with pytest.raises(ValueError, match=r"--scan-topic: a CARMEN log has no topics"):
        load_scan_log(need(ACES), scan_topic="/scan")
    runner = CliRunner()
    res = runner.invoke(app, ["scanmatch", str(bag), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "choose one with --scan-topic" in res.output and len(res.output.splitlines()) == 1
    res = runner.invoke(app, ["scanmatch", str(bag), "--scan-topic", "/scan_rear", "--out", str(tmp_path / "r2")])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "r2" / "metrics.json").read_text())["scan_topic"] == "/scan_rear"


def test_what_is_no_log_gets_one_line(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    with pytest.raises(UnknownLogError, match=r"d: a directory with no metadata.yaml is no ROS 2 bag"):
        detect_log_format(tmp_path / "d")
    junk = tmp_path / "x.mcap"
    junk.write_bytes(b"\x00\x01binary junk\xff" * 10)
    with pytest.raises(UnknownLogError, match=r"x.mcap: not a log hoverfly reads"):
        load_scan_log(junk)
    text = tmp_path / "notes.txt"
    text.write_text("hello world\nnothing here\n")
    with pytest.raises(UnknownLogError, match="not a log hoverfly reads"):
        detect_log_format(text)
    runner = CliRunner()
    for p in (tmp_path / "d", junk):
        for cmd in ("scanmatch", "replay"):
            res = runner.invoke(app, [cmd, str(p), "--out", str(tmp_path / f"r_{cmd}")])
            assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output


# ---------------------------------------------------------------- the shared ROS 1 bags and their ROS 2 conversions


@pytest.mark.parametrize("name", list(BAGS))
def test_shared_ros1_bags_and_their_ros2_conversions(tmp_path: Path, name: str) -> None:
    bag = need(REAL / "rosbags" / name)
    n_scans, n_imu, n_odom = BAGS[name]
    ros1 = read_bag(bag, need_scans=False)
    assert (len(ros1.scans), len(ros1.imu), ros1.odom_xyt.shape[0]) == (n_scans, n_imu, n_odom)
    assert ros1.reader == ("hoverfly.io.rosbag1" if n_scans else "rosbags")
    for storage in ("sqlite3", "mcap"):
        ros2 = read_bag(ros2_from_ros1(bag, tmp_path / storage, storage), need_scans=False)
        assert ros2.storage == f"ROS 2 bag ({storage})" and ros2.reader == "rosbags"
        assert_same_scans(ros2.scans, ros1.scans)
        assert [s.stamp_s for s in ros2.imu] == [s.stamp_s for s in ros1.imu]
        for a, b in zip(ros1.imu, ros2.imu, strict=True):
            np.testing.assert_array_equal(a.accel_mps2, b.accel_mps2)
            np.testing.assert_array_equal(a.gyro_radps, b.gyro_radps)
        np.testing.assert_array_equal(ros2.odom_stamps_s, ros1.odom_stamps_s)
        np.testing.assert_array_equal(ros2.odom_xyt, ros1.odom_xyt)
        assert ros2.odom_child_frame_id == ros1.odom_child_frame_id
    if n_scans:
        # The scan_tools demo: a Hokuyo, 681 beams over 240 degrees, 36 s.
        assert ros1.scans[0].n_beams == 681
        assert math.degrees(ros1.scans[0].angle_increment_rad * 680) == pytest.approx(239.06, abs=0.05)
        assert ros1.scans[-1].stamp_s - ros1.scans[0].stamp_s == pytest.approx(36.0, abs=1.0)
    if n_imu:
        acc = np.array([s.accel_mps2 for s in ros1.imu])
        assert float(np.median(np.linalg.norm(acc, axis=1))) == pytest.approx(9.8, abs=0.5)


# ---------------------------------------------------------------- a shared CARMEN log as ROS 2 bags


@pytest.fixture(scope="module")
def aces_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    log = load_scan_log(need(ACES))
    d = tmp_path_factory.mktemp("aces")
    out = {"carmen": ACES}
    for storage in ("mcap", "sqlite3"):
        out[storage] = ros2_from_scanlog(log, d / storage, storage)
    return out


def at_float32(log: ScanLog) -> ScanLog:
    """A log's scans as a sensor_msgs/LaserScan stores them and the bag readers read them back: every
    float field narrowed to float32, then taken as the decimal it prints as."""

    def f32(v: float) -> float:
        return float(as_printed(np.float32(v)))

    scans = [
        dataclasses.replace(
            s,
            angle_min_rad=f32(s.angle_min_rad),
            angle_increment_rad=f32(s.angle_increment_rad),
            range_min_m=f32(s.range_min_m),
            range_max_m=f32(s.range_max_m),
            ranges_m=as_printed(s.ranges_m.astype(np.float32)),
            time_increment_s=f32(s.time_increment_s),
        )
        for s in log.scans
    ]
    return dataclasses.replace(log, scans=scans)


def test_bags_of_a_carmen_log_hold_its_scans(aces_bags: dict[str, Path]) -> None:
    carmen = load_scan_log(aces_bags["carmen"])
    mcap = load_scan_log(aces_bags["mcap"])
    sqlite = load_scan_log(aces_bags["sqlite3"])
    assert_same_scans(mcap.scans, sqlite.scans)
    # Bit for bit the CARMEN scans once stored at the message's float32 ...
    assert_same_scans(mcap.scans, at_float32(carmen).scans)
    # ... which are the CARMEN log's own ranges and stamps (its decimals survive float32), and its beam
    # angles within float32's half step (a few 1e-8 rad).
    for a, b in zip(carmen.scans, mcap.scans, strict=True):
        assert a.stamp_s == b.stamp_s
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
        assert a.range_max_m == b.range_max_m
        assert abs(a.angle_min_rad - b.angle_min_rad) < 1e-7
        assert abs(a.angle_increment_rad - b.angle_increment_rad) < 1e-9
    assert mcap.odometry_increments_xyt is not None and carmen.odometry_increments_xyt is not None
    np.testing.assert_allclose(mcap.odometry_increments_xyt, carmen.odometry_increments_xyt, atol=1e-6)


def test_float32_fields_read_as_printed() -> None:
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(0.02, 80.0, 5000), rng.normal(0.0, 3.0, 5000)]).astype(np.float32)
    x = np.concatenate([x, np.float32([np.inf, -np.inf, 0.0, 3e10, 1e-3])])
    got = as_printed(x)
    want = np.array([float(np.format_float_positional(v, unique=True)) if np.isfinite(v) else float(v) for v in x])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got.astype(np.float32), x)  # nothing the float32 held is lost
    assert np.isnan(as_printed(np.float32([np.nan]))[0])
    # A text log's decimals (millimetres, centimetres) come back exactly as its reader parses them.
    mm = np.round(rng.uniform(0.02, 80.0, 5000), 3)
    np.testing.assert_array_equal(as_printed(mm.astype(np.float32)), mm)
    assert as_printed(np.float32(1.138)) == 1.138 and float(np.float32(1.138)) != 1.138


def _trajectory(run: Path) -> np.ndarray:
    return np.loadtxt(run / "trajectory.tum")


@pytest.mark.parametrize("command", ["scanmatch", "replay"])
def test_commands_on_bags_of_a_carmen_log_give_its_trajectory(
    tmp_path: Path, aces_bags: dict[str, Path], command: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    args = ["--max-scans", "40"] + (["--preset", "wide"] if command == "scanmatch" else ["--particles", "5"])
    runner = CliRunner()
    for name, path in aces_bags.items():
        res = runner.invoke(app, [command, str(path), "--out", str(tmp_path / name), *args])
        assert res.exit_code == 0, res.output
    # MCAP and SQLite: the same run, byte for byte.
    assert (tmp_path / "mcap" / "trajectory.tum").read_bytes() == (tmp_path / "sqlite3" / "trajectory.tum").read_bytes()
    # And the CARMEN log's own run when its scans are stored as the messages store them (float32) ...
    import hoverfly.io.logs as logs

    real = logs.load_scan_log
    monkeypatch.setattr(logs, "load_scan_log", lambda *a, **k: at_float32(real(*a, **k)))
    module = "hoverfly.pipelines.scanmatch" if command == "scanmatch" else "hoverfly.pipelines.replay"
    monkeypatch.setattr(f"{module}.load_scan_log", logs.load_scan_log)
    res = runner.invoke(app, [command, str(aces_bags["carmen"]), "--out", str(tmp_path / "carmen32"), *args])
    assert res.exit_code == 0, res.output
    np.testing.assert_array_equal(_trajectory(tmp_path / "carmen32"), _trajectory(tmp_path / "mcap"))
    # ... and the CARMEN log itself: the same ranges and stamps, beam angles a few 1e-8 rad apart, which is
    # enough to flip the correlative search's best grid cell on a near tie (on ACES first at scan 8, by
    # 7 mm); the runs then go on a few millimetres to centimetres apart.  For the 5-particle filter such a
    # flip is as a different seed is (over these 40 scans seeds 0, 1 and 2 end 0.20-0.30 m apart), so the
    # bound is checked on the deterministic scan matcher only.
    a, b = _trajectory(tmp_path / "carmen"), _trajectory(tmp_path / "mcap")
    np.testing.assert_array_equal(a[:, 0], b[:, 0])
    if command == "scanmatch":
        assert float(np.max(np.hypot(*(a[:, 1:3] - b[:, 1:3]).T))) < 0.3
