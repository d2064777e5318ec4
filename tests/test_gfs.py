"""GMapping .gfs logs and the Intel JSON exports."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from hoverfly.io.gfs import GfsFormatError, read_gfs_json, read_gfs_log

REAL = Path("/work/shared/data/real/gfs")
GOOD = (
    "# comment\n"
    "ODOM 0 0 0 0 0 0 1.0\n"
    "LASER_READING 3 1.0 2.0 3.5 0.1 0.2 0.3 1.5 host 1.5\n"
    "SM_UPDATE 1 2 3\n"
    "ODOM 0.5 0 0.1 0.3 0 0 2.0 host 2.0\n"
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
    assert len(log) == 1
    np.testing.assert_allclose(log.ranges_m[0], [1.0, 2.0, 3.5])
    np.testing.assert_allclose(log.laser_pose_xyt[0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(log.laser_stamps_s, [1.5])
    assert log.odometry.shape == (2, 6)
    np.testing.assert_allclose(log.odometry_stamps_s, [1.0, 2.0])
    assert log.skipped_lines == {"SM_UPDATE": 1}


@pytest.mark.parametrize(
    ("line", "why"),
    [
        ("LASER_READING 3 1 2 3 0 0\n", "expects n r1..rn"),
        ("LASER_READING x 1 2\n", "not an integer"),
        ("LASER_READING 2 1 a 0 0 0 1\n", "non-numeric"),
        ("ODOM 1 2 3\n", "ODOM expects"),
        ("ODOM 1 2 3 4 5 6 nan\n", "NaN"),
    ],
)
def test_malformed_gfs_lines_name_file_and_line(tmp_path: Path, line: str, why: str) -> None:
    p = tmp_path / "bad.gfs"
    p.write_text(GOOD + line)
    with pytest.raises(GfsFormatError, match=rf"bad.gfs:6: .*{why}"):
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
