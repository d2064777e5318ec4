"""Whole CARMEN logs: synthetic lines for every path, and every real log in ../shared/data/real."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from hoverfly.io.carmen import format_robotlaser1
from hoverfly.io.carmen_log import CarmenFormatError, infer_no_return_m, read_carmen_log

REAL = Path("/work/shared/data/real")
# file, scans, beams (counted in the files; the README gives Intel 910, ACES 440, laserazos 778)
REAL_LOGS = [
    ("carmen_corrected/acapulco-corrected.log.gz", 861, 181),
    ("carmen_corrected/aces-corrected.log.gz", 440, 180),
    ("carmen_corrected/belgioioso-corrected.log.gz", 395, 361),
    ("carmen_corrected/edmonton-corrected.log.gz", 340, 180),
    ("carmen_corrected/fhw-corrected.log.gz", 488, 180),
    ("carmen_corrected/freiburg-101-corrected.log.gz", 292, 360),
    ("carmen_corrected/freiburg-campus-corrected.log.gz", 2008, 360),
    ("carmen_corrected/intel-corrected.log.gz", 910, 180),
    ("carmen_corrected/orebro-corrected.log.gz", 237, 181),
    ("carmen_corrected/seattle-corrected.log.gz", 241, 361),
    ("scanmatch/laserazosSM3.log.gz", 778, 361),
]


def flaser(ranges: list[float], pose: tuple[float, float, float], stamp: float | None) -> str:
    body = " ".join(f"{r:g}" for r in ranges)
    p = " ".join(f"{v:g}" for v in pose)
    tail = f" {stamp:g} host {stamp:g}" if stamp is not None else ""
    return f"FLASER {len(ranges)} {body} {p} {p}{tail}"


def write(tmp_path: Path, lines: list[str], name: str = "x.log", gz: bool = False) -> Path:
    p = tmp_path / name
    text = "\n".join(lines) + "\n"
    if gz:
        with gzip.open(p, "wt") as f:
            f.write(text)
    else:
        p.write_text(text)
    return p


def small_log(n_scans: int = 6, beams: int = 181, stamps: bool = True) -> list[str]:
    lines = ["# message formats defined: PARAM SYNC ODOM FLASER", "PARAM robot_use_laser on nohost 0"]
    rng = np.random.default_rng(0)
    for k in range(n_scans):
        r = list(rng.uniform(1.0, 9.0, beams))
        r[3] = 81.83  # no-return marker, once per scan
        lines.append(f"ODOM {0.1 * k} 0 0 0.2 0 0 {10.0 + k - 0.5} host {10.0 + k - 0.5}")
        lines.append(flaser(r, (0.1 * k, 0.0, 0.01 * k), 10.0 + k if stamps else None))
        lines.append(f"NEFF {30 - k}")
    return lines


def test_reads_flaser_odom_and_geometry(tmp_path: Path) -> None:
    p = write(tmp_path, [*small_log(), "WEIRDTYPE 1 2 3", "SYNC x"])
    log = read_carmen_log(p)
    assert len(log) == 6 and log.beam_counts == (181,)
    s = log.scans[0]
    assert s.angle_min_rad == pytest.approx(-math.pi / 2)
    assert s.angles_rad()[-1] == pytest.approx(math.pi / 2)
    assert math.isinf(s.ranges_m[3]) and not s.valid_mask()[3]
    assert s.valid_mask().sum() == 180
    assert log.corrected  # NEFF lines: written by GMapping
    assert log.stamps_from_log and s.stamp_s == pytest.approx(10.0)
    assert log.duration_s == pytest.approx(5.0)
    assert np.allclose(log.laser_pose_xyt[:, 0], 0.1 * np.arange(6))
    assert log.odometry.shape == (6, 6) and log.odometry[2, 3] == pytest.approx(0.2)
    assert log.odometry_stamps_s[0] == pytest.approx(9.5)
    assert log.params == {"robot_use_laser": "on"}
    assert log.unknown_lines == {"WEIRDTYPE": 1}
    assert log.skipped_lines == {"NEFF": 6, "SYNC": 1}
    assert log.line_numbers[0] == 4


def test_flaser_beams_are_a_sick_lms_apart(tmp_path: Path) -> None:
    """180 and 181 beams are 1° apart, 360 and 361 beams 0.5° apart, centred on the laser's x axis."""
    for n, spacing_deg in ((180, 1.0), (181, 1.0), (360, 0.5), (361, 0.5)):
        s = read_carmen_log(write(tmp_path, small_log(beams=n), name=f"b{n}.log")).scans[0]
        assert s.angle_increment_rad == pytest.approx(math.radians(spacing_deg))
        assert s.angle_min_rad == pytest.approx(-math.radians(spacing_deg) * (n - 1) / 2)
        assert s.angles_rad()[-1] == pytest.approx(-s.angle_min_rad)


def test_gzip_detected_by_content(tmp_path: Path) -> None:
    p = write(tmp_path, small_log(), name="plain-name.log", gz=True)
    assert len(read_carmen_log(p)) == 6


def test_fov_override_and_unknown_beam_count(tmp_path: Path) -> None:
    p = write(tmp_path, small_log(beams=91))
    with pytest.raises(CarmenFormatError, match=r"x\.log:4: FLASER line with 91 beams: no default field of view"):
        read_carmen_log(p)
    log = read_carmen_log(p, fov_deg=90.0)
    assert log.scans[0].angle_min_rad == pytest.approx(-math.pi / 4)
    assert log.scans[0].angle_increment_rad == pytest.approx(math.radians(1.0))


def test_range_max_override(tmp_path: Path) -> None:
    log = read_carmen_log(write(tmp_path, small_log()), range_max_m=5.0)
    r = log.scans[0].ranges_m
    assert log.no_return_m == 5.0 and log.scans[0].range_max_m == 5.0
    assert r[np.isfinite(r)].max() < 5.0 and np.isinf(r).sum() > 10


def test_useless_stamps_fall_back_to_index_over_rate(tmp_path: Path) -> None:
    lines = [" ".join([*ln.split()[:-3], "0", "host", "0"]) if ln.startswith("FLASER") else ln for ln in small_log()]
    log = read_carmen_log(write(tmp_path, lines), scan_rate_hz=4.0)
    assert not log.stamps_from_log
    assert [s.stamp_s for s in log.scans] == pytest.approx([0.0, 0.25, 0.5, 0.75, 1.0, 1.25])
    assert np.all(log.raw_stamps_s == 0.0)
    assert math.isnan(log.duration_s)
    nostamp = read_carmen_log(write(tmp_path, small_log(stamps=False), name="n.log"))
    assert not nostamp.stamps_from_log and np.all(np.isnan(nostamp.raw_stamps_s))


def test_out_of_order_stamps_keep_file_order(tmp_path: Path) -> None:
    lines = small_log()
    i, j = [k for k, ln in enumerate(lines) if ln.startswith("FLASER")][1:3]
    a, b = lines[i].split(), lines[j].split()
    a[-3], a[-1], b[-3], b[-1] = b[-3], b[-1], a[-3], a[-1]
    lines[i], lines[j] = " ".join(a), " ".join(b)
    log = read_carmen_log(write(tmp_path, lines))
    assert np.allclose(log.laser_pose_xyt[:, 0], 0.1 * np.arange(6))  # poses stay in file order
    assert np.sum(np.diff(log.raw_stamps_s) < 0) == 1


def test_robotlaser1_lines(tmp_path: Path) -> None:
    r = np.full(11, 2.0)
    r[5] = np.inf
    line = format_robotlaser1(r, -0.5, 1.0, 20.0, 0.01, (1.0, 2.0, 0.3), (1.1, 2.0, 0.3), 5.0, "h")
    log = read_carmen_log(write(tmp_path, [line, line.replace(" 5.000000 h 5.000000", " 6.000000 h 6.000000")]))
    s = log.scans[0]
    assert log.laser_types == ("ROBOTLASER1",)
    assert s.angle_min_rad == pytest.approx(-0.5) and s.angle_increment_rad == pytest.approx(0.1)
    assert math.isinf(s.ranges_m[5]) and s.range_max_m == pytest.approx(20.0)
    assert np.allclose(log.laser_pose_xyt[0], [1.0, 2.0, 0.3])
    assert np.allclose(log.odom_pose_xyt[0], [1.1, 2.0, 0.3])
    assert not log.corrected


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("FLASER 5 1 2 3", r"bad\.log:3: expected 5 ranges and two poses"),
        ("FLASER five 1 2 3 4 5 0 0 0 0 0 0", r"bad\.log:3: beam count 'five' is not an integer"),
        ("FLASER 3 1 2 x 0 0 0 0 0 0 1 h 1", r"bad\.log:3: non-numeric value 'x'"),
        ("ODOM 1 2", r"bad\.log:3: ODOM expects x y theta tv rv accel"),
        ("ODOM 1 2 3 a 0 0 1 h 1", r"bad\.log:3: ODOM has a non-numeric value"),
        ("ROBOTLASER1 0 -1 2 0.1 20", r"bad\.log:3: not a ROBOTLASER1 line"),
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path: Path, bad: str, match: str) -> None:
    lines = small_log(1)
    lines.insert(2, bad)
    with pytest.raises(CarmenFormatError, match=match):
        read_carmen_log(write(tmp_path, lines, name="bad.log"))


def test_other_bad_inputs(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no such CARMEN log"):
        read_carmen_log(tmp_path / "missing.log")
    with pytest.raises(CarmenFormatError, match="no FLASER or ROBOTLASER1 line"):
        read_carmen_log(write(tmp_path, ["# nothing", "ODOM 0 0 0 0 0 0 1 h 1"]))
    p = write(tmp_path, small_log(), name="ok.log")
    with pytest.raises(ValueError, match=r"fov_deg = 0.0: must be in \(0, 360\]"):
        read_carmen_log(p, fov_deg=0.0)
    with pytest.raises(ValueError, match=r"range_max_m = -1\.0: must be > 0"):
        read_carmen_log(p, range_max_m=-1.0)
    with pytest.raises(ValueError, match=r"scan_rate_hz = 0\.0: must be a finite number > 0"):
        read_carmen_log(p, scan_rate_hz=0.0)


def test_no_return_marker_is_a_spike_at_the_top() -> None:
    rng = np.random.default_rng(3)
    real = rng.uniform(0.3, 7.0, 20000)
    assert math.isinf(infer_no_return_m(real))  # smooth top: no marker, keep every reading
    marked = np.concatenate([real, np.full(300, 81.83), [81.8]])
    assert infer_no_return_m(marked) == pytest.approx(81.8)
    assert math.isinf(infer_no_return_m(np.array([1.0, 2.0, 50.0])))  # too few to be a marker
    assert math.isinf(infer_no_return_m(np.zeros(0)))


@pytest.mark.parametrize(("rel", "n_scans", "beams"), REAL_LOGS)
def test_real_logs_read(rel: str, n_scans: int, beams: int) -> None:
    path = REAL / rel
    if not path.exists():
        pytest.skip(f"real log {path} is missing (see /work/shared/data/real/README.md)")
    log = read_carmen_log(path)
    assert len(log) == n_scans and log.beam_counts == (beams,)
    assert log.unknown_lines == {}
    assert log.laser_pose_xyt.shape == (n_scans, 3) and np.all(np.isfinite(log.laser_pose_xyt))
    valid = np.array([s.valid_mask().sum() for s in log.scans])
    assert np.median(valid) > 0.5 * beams
    finite = np.concatenate([s.ranges_m[np.isfinite(s.ranges_m)] for s in log.scans])
    assert finite.max() < 80.0 or "freiburg" in rel or "belgioioso" in rel  # no-return markers are gone
    assert log.corrected == ("corrected" in rel)
    if "intel" in rel:
        assert log.stamps_from_log and log.duration_s == pytest.approx(2651.0, abs=1.0)
        assert np.sum(np.diff(log.raw_stamps_s) < 0) == 4  # the README's out-of-order pairs, kept as they are
    if "laserazos" in rel:
        assert not log.stamps_from_log and log.odometry.shape == (0, 6)


def test_robotlaser1_ranges_are_written_to_the_millimetre() -> None:
    from hoverfly.io.carmen import format_robotlaser1

    rng = np.random.default_rng(0)
    r = rng.uniform(0.02, 29.9, 541)
    r[3], r[7], r[11] = np.inf, 31.0, 1.0005
    line = format_robotlaser1(r, -2.35, 4.7, 30.0, 0.01, (1.0, 2.0, 0.3), (1.0, 2.0, 0.3), 5.0, "sim")
    tok = line.split()
    assert tok[0] == "ROBOTLASER1" and int(tok[8]) == 541
    written = np.array([float(v) for v in tok[9 : 9 + 541]])
    assert all(len(v.split(".")[1]) == 3 for v in tok[9 : 9 + 541])
    expected = np.where(np.isfinite(r), np.minimum(r, 30.0), 30.0)
    assert np.max(np.abs(written - expected)) <= 0.0005 + 1e-12
    assert tok[9 : 9 + 541] == ["%.3f" % (k / 1000.0) for k in np.rint(expected * 1000.0)]
    far = format_robotlaser1(np.array([70.0, 80.1234, 0.0]), 0.0, 1.0, 100.0, 0.01, (0, 0, 0), (0, 0, 0), 1.0, "sim")
    assert " 70.000 80.123 0.000 " in far
