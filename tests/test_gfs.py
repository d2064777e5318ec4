"""GMapping .gfs logs and the Intel JSON exports."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from hoverfly.io.gfs import GfsFormatError, read_gfs_json, read_gfs_log, write_gfs_log

REAL = Path("/work/shared/data/real/gfs")
# Two particles, three readings, as GridSlamProcessor writes them: the first reading only registers the map
# (no LASER_READING), the second is matched, the third is matched and resampled (both from particle 0; the
# best particle is picked before that resampling, so it stays particle 1).
GOOD = (
    "ODOM 0.000 0.000 0.000000 1.000000\n"
    "ODO_UPDATE 2 0.000 0.000 0.000000 0.000000 0.000 0.000 0.000000 0.000000 1.000000\n"
    "FRAME 0 0.000000 0.000000\n"
    "ODOM 0.500 0.000 0.100000 2.000000\n"
    "ODO_UPDATE 2 0.510 0.000 0.100000 0.000000 0.490 0.010 0.090000 0.000000 2.000000\n"
    "FRAME 1 0.500000 0.100000\n"
    "LASER_READING 3 1.00 2.00 3.50 0.500000 0.000000 0.100000 2.000000\n"
    "SM_UPDATE 2 0.520 0.010 0.110000 -5.000000 0.480 0.000 0.090000 -2.000000 \n"
    "NEFF 1.500000\n"
    "ODOM 1.000 0.000 0.200000 3.000000\n"
    "ODO_UPDATE 2 1.020 0.010 0.210000 -5.000000 0.980 0.000 0.190000 -2.000000 3.000000\n"
    "FRAME 2 0.500000 0.100000\n"
    "LASER_READING 3 1.10 2.10 3.60 1.000000 0.000000 0.200000 3.000000\n"
    "SM_UPDATE 2 1.030 0.020 0.220000 -9.000000 0.990 0.000 0.200000 -3.000000 \n"
    "NEFF 1.100000\n"
    "RESAMPLE 2 0 0 \n"
)


@pytest.mark.parametrize("gz", [False, True])
def test_read_gfs_log(tmp_path: Path, gz: bool) -> None:
    p = tmp_path / ("a.gfs.gz" if gz else "a.gfs")
    if gz:
        with gzip.open(p, "wt") as f:
            f.write(GOOD)
    else:
        p.write_text(GOOD)
    log = read_gfs_log(p)
    assert len(log) == 2
    np.testing.assert_allclose(log.ranges_m[1], [1.1, 2.1, 3.6])
    np.testing.assert_allclose(log.laser_pose_xyt, [[0.5, 0, 0.1], [1.0, 0, 0.2]])
    np.testing.assert_allclose(log.laser_stamps_s, [2.0, 3.0])
    np.testing.assert_allclose(log.odometry, [[0, 0, 0], [0.5, 0, 0.1], [1.0, 0, 0.2]])
    np.testing.assert_allclose(log.odometry_stamps_s, [1.0, 2.0, 3.0])
    # The best final particle (weight -3 of the last SM_UPDATE) is particle 1 there; it came from particle 1.
    assert log.corrected_xyt is not None
    np.testing.assert_allclose(log.corrected_xyt, [[0.48, 0.0, 0.09], [0.99, 0.0, 0.2]])
    assert log.skipped_lines == {"ODO_UPDATE": 3, "FRAME": 3, "NEFF": 2}


def test_resampling_is_traced_back(tmp_path: Path) -> None:
    # Resampled after the first match so that both particles of the second generation come from particle 0.
    text = GOOD.replace("RESAMPLE 2 0 0 \n", "").replace("NEFF 1.500000\n", "NEFF 1.500000\nRESAMPLE 2 0 0 \n")
    p = tmp_path / "r.gfs"
    p.write_text(text)
    log = read_gfs_log(p)
    assert log.corrected_xyt is not None
    np.testing.assert_allclose(log.corrected_xyt, [[0.52, 0.01, 0.11], [0.99, 0.0, 0.2]])


def test_write_gfs_log_round_trips(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    ranges = [np.round(rng.uniform(0.5, 9.0, 5), 2) for _ in range(4)]
    ranges[2][1] = np.inf
    odo = np.cumsum(rng.normal(0, 0.3, (4, 3)), axis=0)
    odo = np.round(odo, 3)
    t = 100.0 + np.arange(4) * 0.5
    for name in ("w.gfs", "w.gfs.gz"):
        p = write_gfs_log(tmp_path / name, ranges, odo, t, no_return_m=81.83)
        log = read_gfs_log(p)
        assert len(log) == 3  # the first reading only registers the map, as in GMapping
        for a, b in zip(log.ranges_m, ranges[1:], strict=True):
            np.testing.assert_array_equal(a, np.where(np.isfinite(b), b, 81.83))
        np.testing.assert_allclose(log.laser_pose_xyt, odo[1:], atol=1e-6)
        np.testing.assert_allclose(log.laser_stamps_s, t[1:])
        np.testing.assert_allclose(log.odometry, odo, atol=1e-6)
        assert log.corrected_xyt is not None
        np.testing.assert_allclose(log.corrected_xyt, odo[1:], atol=1e-6)
    with pytest.raises(ValueError, match="must be equal"):
        write_gfs_log(tmp_path / "x.gfs", ranges, odo[:2], t)


@pytest.mark.parametrize(
    ("line", "why"),
    [
        ("LASER_READING 3 1 2 3 0 0\n", "expects n r1..rn"),
        ("LASER_READING x 1 2\n", "not an integer"),
        ("LASER_READING 2 1 a 0 0 0 1\n", "non-numeric"),
        ("ODOM 1 2 3\n", "ODOM expects"),
        ("ODOM 1 2 3 nan\n", "NaN"),
        ("SM_UPDATE 2 1 2 3\n", "SM_UPDATE with 2 particles"),
        ("RESAMPLE 2 0 5\n", "RESAMPLE needs 2 particle indexes in range"),
    ],
)
def test_malformed_gfs_lines_name_file_and_line(tmp_path: Path, line: str, why: str) -> None:
    p = tmp_path / "bad.gfs"
    p.write_text(GOOD + line)
    with pytest.raises(GfsFormatError, match=rf"bad.gfs:17: .*{why}"):
        read_gfs_log(p)


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"no such \.gfs log"):
        read_gfs_log(tmp_path / "x.gfs")
    with pytest.raises(FileNotFoundError, match="no such JSON"):
        read_gfs_json(tmp_path / "x.json")


def test_read_gfs_json_sorted(tmp_path: Path) -> None:
    p = tmp_path / "a.json"
    d = {
        "map": {
            "2.5": {"range": [1, 2], "x": 1, "y": 2, "theta": 3},
            "1.5": {"range": [3, 4], "x": 0, "y": 0, "theta": 0},
        }
    }
    p.write_text(json.dumps(d))
    j = read_gfs_json(p)
    np.testing.assert_allclose(j.stamps_s, [1.5, 2.5])
    np.testing.assert_allclose(j.pose_xyt[1], [1, 2, 3])
    np.testing.assert_allclose(j.ranges_m[0], [3, 4])


@pytest.mark.parametrize(
    ("doc", "why"),
    [
        ({"x": 1}, "'map' object"),
        ({"map": {"t": {"range": [1], "x": 0, "y": 0, "theta": 0}}}, "entry 't': key is not a time"),
        ({"map": {"1": {"range": [1], "x": 0}}}, "needs fields"),
        ({"map": {"1": {"range": ["a"], "x": 0, "y": 0, "theta": 0}}}, "non-numeric"),
        ({"map": {}}, "holds no scan"),
    ],
)
def test_bad_json(tmp_path: Path, doc: dict[str, object], why: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(GfsFormatError, match=why):
        read_gfs_json(p)


@pytest.mark.skipif(not (REAL / "intel_gfs.json.gz").exists(), reason="Intel JSON files missing")
def test_intel_json_files() -> None:
    raw = read_gfs_json(REAL / "intel_gfs.json.gz")
    cor = read_gfs_json(REAL / "intel_corrected_log.json.gz")
    assert len(raw) == len(cor) == 910
    assert raw.ranges_m.shape == (910, 180)
    np.testing.assert_array_equal(raw.stamps_s, cor.stamps_s)
    assert np.all(np.diff(raw.stamps_s) > 0)
    # Same scans, different poses: raw odometry drifts away from the corrected trajectory.
    np.testing.assert_array_equal(raw.ranges_m, cor.ranges_m)
    assert float(np.max(np.hypot(*(raw.pose_xyt - cor.pose_xyt)[:, :2].T))) > 1.0


INTEL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "carmen_corrected" / "intel-corrected.log.gz"


def test_a_gfs_log_of_a_shared_log_reads_back_as_it(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hoverfly.cli import app
    from hoverfly.io.logs import LogFormat, detect_log_format, load_scan_log
    from hoverfly.transform import se2_compose

    if not INTEL.exists():
        pytest.skip(f"{INTEL} is missing (see /work/shared/data/real/README.md)")
    carmen = load_scan_log(INTEL)
    assert carmen.odometry_increments_xyt is not None
    odo = np.zeros((len(carmen.scans), 3))
    for i in range(1, odo.shape[0]):
        odo[i] = se2_compose(odo[i - 1], carmen.odometry_increments_xyt[i])
    gfs = write_gfs_log(
        tmp_path / "intel.gfs.gz",
        [s.ranges_m for s in carmen.scans],
        odo,
        carmen.raw_stamps_s,
        carmen.reference_xyt,
        no_return_m=carmen.scans[0].range_max_m,
    )
    assert detect_log_format(gfs) is LogFormat.GFS
    log = load_scan_log(gfs)
    assert log.log_format == "GMapping .gfs" and log.reference_kind == "corrected"
    # GMapping writes no LASER_READING for the first reading (it only registers the map).
    assert len(log.scans) == len(carmen.scans) - 1
    for a, b in zip(log.scans, carmen.scans[1:], strict=True):
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
        assert (a.stamp_s, a.angle_min_rad, a.angle_increment_rad) == (
            b.stamp_s,
            b.angle_min_rad,
            b.angle_increment_rad,
        )
    assert log.reference_xyt is not None and carmen.reference_xyt is not None
    np.testing.assert_allclose(log.reference_xyt, carmen.reference_xyt[1:], atol=1e-3)
    assert log.odometry_increments_xyt is not None
    np.testing.assert_allclose(log.odometry_increments_xyt[1:], carmen.odometry_increments_xyt[2:], atol=2e-3)
    res = CliRunner().invoke(
        app, ["scanmatch", str(gfs), "--preset", "wide", "--max-scans", "20", "--out", str(tmp_path / "sm")]
    )
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "sm" / "metrics.json").read_text())
    assert m["log_format"] == "GMapping .gfs" and m["scans"] == 20 and m["reference_kind"] == "corrected"
