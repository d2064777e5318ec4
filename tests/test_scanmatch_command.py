"""``hoverfly scanmatch``: one CLI smoke test on a small synthetic CARMEN log, plus the folder's edge cases."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.config import HoverflyConfig
from hoverfly.io.flightlog import FlightLogWriter
from hoverfly.io.logs import load_scan_log
from hoverfly.io.tum import read_tum
from hoverfly.messages import LaserScan
from hoverfly.pipelines.scanmatch import run_scanmatch
from hoverfly.transform import se2_compose

# A 10 m x 6 m room with a pillar: segments (x0, y0, x1, y1).
WALLS = np.array(
    [
        [0, 0, 10, 0],
        [10, 0, 10, 6],
        [10, 6, 0, 6],
        [0, 6, 0, 0],
        [6, 2, 7, 2],
        [7, 2, 7, 3.5],
        [7, 3.5, 6, 3.5],
        [6, 3.5, 6, 2],
    ],
    dtype=float,
)


def cast(pose: np.ndarray, n_beams: int = 361) -> np.ndarray:
    """Ranges (n_beams,) of a 180 deg scan from pose (x, y, theta) against WALLS (exact, no noise)."""
    a = pose[2] + np.linspace(-np.pi / 2, np.pi / 2, n_beams)
    d = np.column_stack([np.cos(a), np.sin(a)])
    p0, p1 = WALLS[:, :2], WALLS[:, 2:]
    e = p1 - p0
    w = p0 - pose[:2]
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / den
        u = (w[None, :, 0] * d[:, None, 1] - w[None, :, 1] * d[:, None, 0]) / den
    t = np.where((t > 1e-9) & (u >= 0) & (u <= 1) & np.isfinite(t), t, np.inf)
    return np.asarray(t.min(axis=1))


def true_poses(n: int) -> np.ndarray:
    poses = [np.array([2.0, 1.5, 0.3])]
    for k in range(n - 1):
        poses.append(se2_compose(poses[-1], np.array([0.06, 0.005, 0.02 * math.sin(k / 4.0)])))
    return np.array(poses)


def write_carmen(path: Path, n: int) -> np.ndarray:
    poses = true_poses(n)
    with open(path, "w") as f:
        f.write("# synthetic corrected log\n")
        for k, p in enumerate(poses):
            r = np.round(np.minimum(cast(p), 81.83), 3)
            body = " ".join(f"{v:g}" for v in r)
            ps = f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}"
            f.write(f"FLASER {r.size} {body} {ps} {ps} {10 + 0.1 * k:.6f} synth {10 + 0.1 * k:.6f}\nNEFF 30\n")
    return poses


def test_cli_scanmatch_smoke(tmp_path: Path) -> None:
    log = tmp_path / "room-corrected.log"
    write_carmen(log, 30)
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["scanmatch", str(log), "--out", str(out), "--strategy", "multires"])
    assert res.exit_code == 0, res.output
    assert (
        "run folder" in res.output
        and json.loads(next(ln for ln in res.output.splitlines() if ln.startswith("{")))["scans"] == 30
    )
    for name in ("config.yaml", "trajectory.tum", "reference.tum", "map.png", "metrics.json", "scans.csv"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "complete" and m["scans"] == 30 and m["beams"] == 361
    assert m["reference_kind"] == "corrected"
    for key in ("ms_per_scan_median", "ms_per_scan_p95", "rel_rot_error_mean_deg", "rel_trans_error_std_m"):
        assert m[key] is not None and m[key] >= 0.0, key
    assert m["failed_scans"] <= 1
    assert m["rel_trans_error_mean_m"] < 0.01 and m["rel_rot_error_mean_deg"] < 0.2
    assert m["realtime_factor"] > 0 and m["log_duration_s"] == pytest.approx(2.9)
    traj = read_tum(out / "trajectory.tum")
    assert len(traj) == 30 and np.allclose(traj.positions_m[0], 0.0)
    bad = CliRunner().invoke(app, ["scanmatch", str(log), "--out", str(out), "--strategy", "greedy"])
    assert bad.exit_code == 2 and "must be one of ['multires', 'exhaustive']" in bad.output
    wide = CliRunner().invoke(app, ["scanmatch", str(log), "--out", str(tmp_path / "wide"), "--preset", "wide"])
    assert wide.exit_code == 0, wide.output
    cfg = (tmp_path / "wide" / "config.yaml").read_text()
    assert "window_theta_rad: 1.39" in cfg  # the wide preset's +-80 degrees reached the matcher
    assert json.loads((tmp_path / "wide" / "metrics.json").read_text())["failed_scans"] <= 1
    bad = CliRunner().invoke(app, ["scanmatch", str(log), "--out", str(out), "--preset", "huge"])
    assert bad.exit_code == 2 and "preset 'huge': no such preset" in bad.output


def test_malformed_log_fails_cleanly(tmp_path: Path) -> None:
    log = tmp_path / "bad.log"
    log.write_text("FLASER 3 1 2\n")
    res = CliRunner().invoke(app, ["scanmatch", str(log), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "bad.log:1" in res.output
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["ended"] == "crashed"


def test_interrupt_leaves_a_consistent_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from hoverfly.scan_matching import matcher

    log = tmp_path / "room-corrected.log"
    write_carmen(log, 12)
    calls = {"n": 0}
    real = matcher.ScanMatcher.process

    def process(self: matcher.ScanMatcher, scan: LaserScan, prediction_delta_xyt: object = None) -> object:
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt
        return real(self, scan)

    monkeypatch.setattr(matcher.ScanMatcher, "process", process)
    m = run_scanmatch(log, tmp_path / "run", HoverflyConfig(), quiet=True, plot=False)
    assert m["ended"] == "interrupted" and m["scans"] == 7
    assert len(read_tum(tmp_path / "run" / "trajectory.tum")) == 7
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["ended"] == "interrupted"


def test_flight_logs_use_truth_and_deflected_beams(tmp_path: Path) -> None:
    poses = true_poses(5)
    path = tmp_path / "flight.log"
    with FlightLogWriter(path, {"laser_deflected_beams": "4"}) as w:
        for k, p in enumerate(poses):
            r = cast(p)
            scan = LaserScan(0.025 * k, -np.pi / 2, np.pi / 360, 0.1, 30.0, r, np.zeros(r.size, dtype=bool))
            w.scan(scan, (float(p[0]), float(p[1]), float(p[2])))
    log = load_scan_log(path)
    assert log.reference_kind == "truth" and log.log_format == "hoverfly flight log"
    assert log.reference_xyt is not None and np.allclose(log.reference_xyt, poses, atol=1e-4)
    assert int(log.scans[0].deflected_mask.sum()) == 4
    with pytest.raises(FileNotFoundError, match="no such log"):
        load_scan_log(tmp_path / "nope.log")
    with pytest.raises(ValueError, match=r"RunConfig\.max_scans = 0: must be an integer >= 1"):
        run_scanmatch(path, tmp_path / "r", HoverflyConfig(), max_scans=0, quiet=True)
