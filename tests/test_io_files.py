"""Round trips and error paths of hoverfly's own files: flight logs, TUM, CARMEN lines, configs, scripts."""

from pathlib import Path

import numpy as np
import pytest

from hoverfly.config import HoverflyConfig, dump_config, load_config
from hoverfly.io.carmen import CarmenFormatError, format_robotlaser1, parse_flaser, parse_robotlaser1
from hoverfly.io.flightlog import FlightLogError, FlightLogWriter, read_flight_log
from hoverfly.io.tum import Trajectory, TumFormatError, read_tum, write_tum
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan, MocapSample
from hoverfly.rundir import write_metrics
from hoverfly.sim.autopilot import ScriptError, read_command_script
from hoverfly.sim.config import LaserConfig
from hoverfly.validation import ConfigError


def _scan(t: float, rng: np.random.Generator) -> LaserScan:
    r = rng.uniform(0.2, 25.0, 1081)
    r[100:110] = np.inf
    mask = np.zeros(1081, bool)
    mask[:20] = True
    return LaserScan(t, -2.356194, 0.004363323, 0.1, 30.0, r, mask)


def test_flight_log_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    p = tmp_path / "flight.log"
    scans = [_scan(0.025 * k, rng) for k in range(3)]
    with FlightLogWriter(p, {"world": "room", "laser_deflected_beams": "20", "laser_range_min_m": "0.1"}) as w:
        for s in scans:
            w.scan(s, (1.0, 2.0, 0.5))
        w.imu(ImuSample(0.005, np.array([0.1, -0.2, 9.81]), np.array([0.001, 0.002, -0.003])))
        w.attitude(AttitudeSample(0.01, 0.01, -0.02))
        w.mocap(MocapSample(0.01, np.array([1.0, 2.0, 1.0]), np.array([0.0, 0.1, 0.2])))
        w.truth(0.01, np.array([1.0, 2.0, 1.0]), np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.1, 0.2]))
        w.command(Command(0.01, 0.05, -0.05, 0.5, 0.1))
        w.event(0.02, "collision", "prism 'desk-3'  (desk)")
    log = read_flight_log(p)
    assert not log.truncated
    assert log.params["world"] == "room"
    assert len(log.scans) == 3
    for a, b in zip(scans, log.scans, strict=True):
        fin = np.isfinite(a.ranges_m)
        np.testing.assert_array_equal(np.isfinite(b.ranges_m), fin)
        np.testing.assert_allclose(b.ranges_m[fin], a.ranges_m[fin], atol=5e-4)
        assert b.deflected_mask.sum() == 20 and b.deflected_mask[:20].all()
        assert b.angle_increment_rad == pytest.approx(a.angle_increment_rad, rel=1e-6)
        assert b.stamp_s == pytest.approx(a.stamp_s)
    np.testing.assert_allclose(log.scan_true_pose[0], [1.0, 2.0, 0.5])
    assert log.imu[0].accel_mps2[2] == pytest.approx(9.81)
    assert log.attitude[0].pitch_rad == pytest.approx(-0.02)
    assert log.truth.shape == (1, 9)
    assert log.commands[0].thrust == pytest.approx(0.5)
    assert log.events == [(0.02, "collision", "prism 'desk-3' (desk)")]


def test_flight_log_cut_short_is_still_readable(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    p = tmp_path / "flight.log"
    with FlightLogWriter(p, {"laser_deflected_beams": "20"}) as w:
        w.scan(_scan(0.0, rng), (0.0, 0.0, 0.0))
        w.scan(_scan(0.025, rng), (0.0, 0.0, 0.0))
    text = p.read_text()
    p.write_text(text[: len(text) - 500])  # a kill in the middle of the last line
    log = read_flight_log(p)
    assert log.truncated
    assert len(log.scans) == 1


@pytest.mark.parametrize(("name", "ratio"), [("flight.log.gz", 2.0), ("flight.log.bz2", 3.0)])
def test_compressed_flight_log_reads_as_the_plain_one_even_cut_short(tmp_path: Path, name: str, ratio: float) -> None:
    from hoverfly.io.logs import LogFormat, detect_log_format, load_scan_log

    rng = np.random.default_rng(3)
    scans = [_scan(0.025 * k, rng) for k in range(40)]
    logs = {}
    for n in ("flight.log", name):
        with FlightLogWriter(tmp_path / n, {"laser_deflected_beams": "20"}, flush_every_s=0.2) as w:
            for s in scans:
                w.scan(s, (0.0, 0.0, 0.0))
                w.imu(ImuSample(s.stamp_s, np.array([0.0, 0.0, 9.81]), np.zeros(3)))
        logs[n] = read_flight_log(tmp_path / n)
        assert detect_log_format(tmp_path / n) is LogFormat.FLIGHT_LOG
        assert len(load_scan_log(tmp_path / n).scans) == 40
    plain, packed = logs["flight.log"], logs[name]
    # zlib level 1: about 2.2x on this short flight, 2.6x on longer ones; bz2 level 9 with a stream ended
    # at every flush (here every 0.2 s of scans): about 3.6x here, 5.1x on a flight flushed every second.
    assert (tmp_path / name).stat().st_size < (tmp_path / "flight.log").stat().st_size / ratio
    assert len(packed.scans) == len(plain.scans) == 40 and not packed.truncated
    for a, b in zip(plain.scans, packed.scans, strict=True):
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
    # A run killed mid-write leaves a stream without its end: it reads up to the last sync point.
    data = (tmp_path / name).read_bytes()
    cut = tmp_path / ("cut" + name[len("flight") :])
    cut.write_bytes(data[: len(data) * 2 // 3])
    short = read_flight_log(cut)
    assert short.truncated and 0 < len(short.scans) < 40
    for a, b in zip(short.scans, plain.scans, strict=False):
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("RAWIMU 1 2 3 t 0 0 0.1 h 0.1", r"flight\.log:2: RAWIMU has a non-numeric value"),
        ("RAWIMU 1 2 3 0.1 h 0.1", r"flight\.log:2: RAWIMU expects 6 values"),
        ("BOGUS 1 2", r"flight\.log:2: unknown line type 'BOGUS'"),
        ("ROBOTLASER1 0 -1 3 0.01 30 0.01 0 5 1 2", r"flight\.log:2: line ends inside its 5 range readings"),
        ("EVENT x", r"flight\.log:2: EVENT needs a kind"),
    ],
)
def test_flight_log_malformed_lines_name_file_and_line(tmp_path: Path, line: str, match: str) -> None:
    p = tmp_path / "flight.log"
    p.write_text("# hoverfly flight log v1\n" + line + "\n")
    with pytest.raises(FlightLogError, match=match):
        read_flight_log(p)


def test_flight_log_refuses_other_files(tmp_path: Path) -> None:
    p = tmp_path / "x.log"
    p.write_text("FLASER 1 2 3\n")
    with pytest.raises(FlightLogError, match="not a hoverfly flight log"):
        read_flight_log(p)
    with pytest.raises(FlightLogError, match="no such flight log"):
        read_flight_log(tmp_path / "missing.log")


def test_robotlaser1_round_trip_and_flaser() -> None:
    r = np.array([1.0, np.inf, 29.9999, 31.0, 5.5])
    line = format_robotlaser1(r, -1.0, 2.0, 30.0, 0.01, (1, 2, 3), (4, 5, 0.5), 12.5, "h")
    c = parse_robotlaser1(line.split(), "x:1")
    np.testing.assert_allclose(c.ranges_m[[0, 4]], [1.0, 5.5], atol=1e-3)
    assert np.isfinite(c.ranges_m).tolist() == [True, False, False, False, True]
    assert c.stamp_s == 12.5 and c.fov_rad == pytest.approx(2.0)
    np.testing.assert_allclose(c.robot_pose, [4, 5, 0.5])
    f = parse_flaser("FLASER 3 1.0 2.0 3.0 0.5 0.6 0.7 0.5 0.6 0.7 100.25 host 100.3".split(), "y:7")
    assert f.ranges_m.tolist() == [1.0, 2.0, 3.0] and f.stamp_s == 100.25
    with pytest.raises(CarmenFormatError, match="y:7: expected 3 ranges"):
        parse_flaser("FLASER 3 1.0 2.0".split(), "y:7")
    with pytest.raises(CarmenFormatError, match="y:7: non-numeric value 'abc'"):
        parse_flaser("FLASER 1 abc 0 0 0 0 0 0 1 h 1".split(), "y:7")


def test_tum_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    tr = Trajectory(np.arange(10) * 0.1, rng.normal(size=(10, 3)), rng.uniform(-1, 1, (10, 3)))
    write_tum(tmp_path / "t.tum", tr)
    back = read_tum(tmp_path / "t.tum")
    np.testing.assert_allclose(back.positions_m, tr.positions_m, atol=1e-6)
    np.testing.assert_allclose(back.rpy_rad, tr.rpy_rad, atol=1e-6)
    (tmp_path / "bad.tum").write_text("0 1 2 3\n")
    with pytest.raises(TumFormatError, match=r"bad\.tum:1: expected 8 values"):
        read_tum(tmp_path / "bad.tum")


def test_config_round_trip_and_errors(tmp_path: Path) -> None:
    cfg = HoverflyConfig()
    dump_config(cfg, tmp_path / "c.yaml")
    assert load_config(tmp_path / "c.yaml") == cfg
    (tmp_path / "bad.yaml").write_text("sim:\n  laser:\n    beams: 0\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: sim\.laser: LaserConfig\.beams = 0: must be an integer >= 2"):
        load_config(tmp_path / "bad.yaml")
    (tmp_path / "unk.yaml").write_text("sim:\n  lazer: {}\n")
    with pytest.raises(ConfigError, match=r"sim: unknown field\(s\) \['lazer'\]"):
        load_config(tmp_path / "unk.yaml")
    (tmp_path / "typ.yaml").write_text("sim:\n  imu:\n    rate_hz: fast\n")
    with pytest.raises(ConfigError, match=r"sim\.imu\.rate_hz: expected a number, got 'fast'"):
        load_config(tmp_path / "typ.yaml")
    with pytest.raises(ConfigError, match="range_max_m"):
        LaserConfig(range_max_m=0.05)


def test_command_script_reading_and_errors(tmp_path: Path) -> None:
    p = tmp_path / "c.csv"
    p.write_text("t_s,pitch_rad,roll_rad,thrust,yaw_rate_radps\n0,0,0,0.5,0\n1.0,0.1,0,0.5,0\n2,0,0,0.5,0\n")
    s = read_command_script(p)
    assert s.command_at(1.5).pitch_rad == pytest.approx(0.1)
    assert s.command_at(0.5).pitch_rad == 0.0 and s.duration_s == 2.0
    for body, match in [
        ("0,0,0,0.5\n", r"c\.csv:2: expected 5 columns"),
        ("0,0,x,0.5,0\n", r"c\.csv:2: column roll_rad: 'x' is not a number"),
        ("1,0,0,0.5,0\n0.5,0,0,0.5,0\n", r"c\.csv:3: column t_s: times must increase"),
        ("0,0,0,1.5,0\n", r"c\.csv:2: column thrust: 1.5 is outside"),
    ]:
        p.write_text("t_s,pitch_rad,roll_rad,thrust,yaw_rate_radps\n" + body)
        with pytest.raises(ScriptError, match=match):
            read_command_script(p)
    p.write_text("time,pitch\n")
    with pytest.raises(ScriptError, match="header must be"):
        read_command_script(p)


def test_metrics_are_flat_and_finite_or_null(tmp_path: Path) -> None:
    import json

    write_metrics(tmp_path, {"a_m": 1.5, "b_s": float("nan"), "n": np.int64(3)})
    assert json.loads((tmp_path / "metrics.json").read_text()) == {"a_m": 1.5, "b_s": None, "n": 3}
    with pytest.raises(ValueError, match="must be flat"):
        write_metrics(tmp_path, {"nested": {"x": 1}})
