"""``hoverfly export RUN --mcap``: the MCAP file of a mission and of a log run, read back and decoded with the
mcap libraries (what Foxglove reads): every topic, its ROS 2 type, and the content of the run folder."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.config import preset_config
from hoverfly.io.flightlog import read_flight_log
from hoverfly.io.logs import load_scan_log
from hoverfly.io.mapfiles import read_map_server
from hoverfly.io.mcap_export import frontier_cells
from hoverfly.io.tum import read_tum
from hoverfly.pipelines.explore import run_explore
from hoverfly.world.builtin import builtin_world

mcap_ros2 = pytest.importorskip("mcap_ros2")

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def decode(path: Path) -> dict[str, list[Any]]:
    """Every message of an MCAP file by topic, decoded by mcap_ros2 from the file's own schemas."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[Any]] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema, channel, message, ros in reader.iter_decoded_messages():
            assert schema is not None and channel.message_encoding == "cdr"
            out[channel.topic].append((schema.name, message.log_time, ros))
    return out


def test_a_mission_exports_everything_foxglove_shows(tmp_path: Path) -> None:
    run = tmp_path / "explore"
    run.mkdir()
    run_explore(builtin_world("room"), run, preset_config("flight"), seed=2, duration_s=15.0, quiet=True)
    res = CliRunner().invoke(app, ["export", str(run), "--mcap"])
    assert res.exit_code == 0, res.output
    msgs = decode(run / "run.mcap")
    types = {t: {m[0] for m in v} for t, v in msgs.items()}
    assert types == {
        "/scan": {"sensor_msgs/msg/LaserScan"},
        "/tf": {"tf2_msgs/msg/TFMessage"},
        "/tf_static": {"tf2_msgs/msg/TFMessage"},
        "/trajectory": {"nav_msgs/msg/Path"},
        "/reference": {"nav_msgs/msg/Path"},
        "/map": {"nav_msgs/msg/OccupancyGrid"},
        "/plan": {"nav_msgs/msg/Path"},
        "/goals": {"visualization_msgs/msg/Marker"},
        "/frontiers": {"visualization_msgs/msg/Marker"},
    }
    # Messages are in time order, as a player needs them.
    times = sorted((m[1], t) for t, v in msgs.items() for m in v)
    assert [t for t, _ in times] == sorted(t for t, _ in times)
    # The scans are the flight log's, at float32; deflected beams are NaN (no planar return).
    flight = read_flight_log(run / "flight.log.bz2")
    scans = [m[2] for m in msgs["/scan"]]
    assert len(scans) == len(flight.scans)
    s, f = scans[5], flight.scans[5]
    r = np.array(s.ranges)
    assert np.all(np.isnan(r[f.deflected_mask]))
    np.testing.assert_array_equal(r[~f.deflected_mask], f.ranges_m[~f.deflected_mask].astype(np.float32))
    assert s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 == pytest.approx(f.stamp_s, abs=1e-9)
    # tf: one map -> base_link per estimate row; the static mounting of the laser.
    est = read_tum(run / "estimate.tum")
    tfs = [m[2].transforms[0] for m in msgs["/tf"]]
    assert len(tfs) == len(est) and (tfs[0].header.frame_id, tfs[0].child_frame_id) == ("map", "base_link")
    np.testing.assert_allclose(
        [tfs[-1].transform.translation.x, tfs[-1].transform.translation.y], est.positions_m[-1, :2], atol=1e-9
    )
    q = tfs[-1].transform.rotation
    assert math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)) == pytest.approx(est.rpy_rad[-1, 2])
    static = msgs["/tf_static"][0][2].transforms[0]
    assert (static.header.frame_id, static.child_frame_id) == ("base_link", "laser")
    # The map is map.yaml's, row-major from its lower-left cell; the frontiers its free cells next to unknown.
    grid = msgs["/map"][0][2]
    m = read_map_server(run / "map.yaml")
    assert (grid.info.height, grid.info.width) == m.shape
    np.testing.assert_array_equal(np.array(grid.data, dtype=np.int8).reshape(m.shape), m.occupancy)
    assert len(msgs["/frontiers"][0][2].points) == frontier_cells(m.occupancy).shape[0]
    # The plans and goals of plans.csv and goals.csv, at the times they were made.
    goals = np.loadtxt(run / "goals.csv", delimiter=",", skiprows=1, ndmin=2)
    assert len(msgs["/goals"]) == goals.shape[0] and len(msgs["/goals"][-1][2].points) == goals.shape[0]
    assert len(msgs["/plan"]) == len(set(np.loadtxt(run / "plans.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0]))
    # Without the flight log the rest is still exported.
    (run / "flight.log.bz2").unlink()
    res = CliRunner().invoke(app, ["export", str(run), "--mcap", "--out", str(tmp_path / "nolog.mcap")])
    assert res.exit_code == 0 and "/scan" not in decode(tmp_path / "nolog.mcap")


def test_a_log_run_exports_its_scans_and_trajectory(tmp_path: Path) -> None:
    log = REAL / "rosbags" / "scan_tools_laser_scan_matcher_demo.bag"
    if not log.exists():
        pytest.skip(f"{log} is missing (see /work/shared/data/real/README.md)")
    runner = CliRunner()
    res = runner.invoke(app, ["scanmatch", str(log), "--max-scans", "30", "--out", str(tmp_path / "sm")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["export", str(tmp_path / "sm"), "--mcap", "--out", str(tmp_path / "sm.mcap")])
    assert res.exit_code == 0, res.output
    msgs = decode(tmp_path / "sm.mcap")
    assert set(msgs) == {"/scan", "/tf", "/trajectory"}
    scans = load_scan_log(log).scans[:30]
    got = [m[2] for m in msgs["/scan"]]
    assert len(got) == 30
    for a, b in zip(got, scans, strict=True):
        # The bag's own float32 ranges go out unchanged (they are read as the decimals they print as).
        np.testing.assert_array_equal(np.array(a.ranges, dtype=np.float32), b.ranges_m.astype(np.float32))
        assert a.angle_increment == pytest.approx(b.angle_increment_rad, rel=1e-7)
    traj = read_tum(tmp_path / "sm" / "trajectory.tum")
    path = msgs["/trajectory"][0][2]
    assert len(path.poses) == len(traj) and path.poses[-1].pose.position.x == pytest.approx(traj.positions_m[-1, 0])
    assert msgs["/tf"][0][2].transforms[0].child_frame_id == "laser"


def test_export_errors_are_one_line(tmp_path: Path) -> None:
    runner = CliRunner()
    for args, why in (
        (["export", str(tmp_path / "none"), "--mcap"], "no such run folder"),
        (["export", str(tmp_path), "--mcap"], "no config.yaml: not a hoverfly run folder"),
        (["export", str(tmp_path)], "choose a format: --mcap"),
    ):
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and why in res.output and len(res.output.strip().splitlines()) == 1, res.output
