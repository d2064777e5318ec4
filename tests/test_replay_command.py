"""``hoverfly replay`` on a small synthetic GMapping-style corrected log."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.config import HoverflyConfig
from hoverfly.io.carmen_log import read_carmen_log
from hoverfly.mapping.rbpf import Rbpf, RbpfConfig
from hoverfly.pipelines.replay import odometry_increments, run_replay
from hoverfly.transform import se2_compose, se2_relative
from test_rbpf import _ray_ranges


def _segments() -> np.ndarray:
    def box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
        return [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]]

    segs = box(-6, -6, 6, 6) + box(-2, -2, 2, 2) + box(3.5, 3.5, 4.0, 5.0) + [[-6, 0.5, -5, 1.5], [5, -1, 6, 0]]
    return np.array(segs, dtype=float)


def _ranges(pose: np.ndarray, segs: np.ndarray, n: int = 180) -> np.ndarray:
    return np.minimum(_ray_ranges(pose, segs, pose[2] + np.linspace(-math.pi / 2, math.pi / 2, n)), 81.91)


def _poses(n: int = 14) -> np.ndarray:
    s = np.arange(n) * 0.6
    return np.column_stack([-4.0 + s, np.full(n, -4.0) + 0.05 * np.sin(s), 0.03 * np.sin(s)])


def _write_log(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A corrected log: FLASER with the true pose, ODOM reset after each scan, raw odometry steps between."""
    segs = _segments()
    truth = _poses()
    raw_steps = []
    lines = ["# synthetic", "PARAM robot_frontlaser_offset 0.0 nohost 0"]
    for i, pose in enumerate(truth):
        t = 10.0 + 2.0 * i
        if i > 0:
            d = se2_relative(truth[i - 1], pose)
            d_raw = np.array([d[0] * 1.05, d[1], d[2] + 0.02])
            raw_steps.append(d_raw)
            for a in (0.5, 1.0):  # ODOM advancing from the previous corrected pose
                q = se2_compose(truth[i - 1], d_raw * a)
                lines.append(f"ODOM {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} 0 0 0 {t - 2 + 2 * a:.3f} nohost 0")
        r = " ".join(f"{v:.3f}" for v in _ranges(pose, segs))
        p = f"{pose[0]:.6f} {pose[1]:.6f} {pose[2]:.6f}"
        lines.append(f"FLASER 180 {r} {p} {p} {t:.3f} nohost {t:.3f}")
        lines.append(f"ODOM {p} 0 0 0 0 nohost 0")
        lines.append("NEFF 10")
    path.write_text("\n".join(lines) + "\n")
    return truth, np.array(raw_steps)


def _cfg(odometry: bool = False, pose_graph: bool = False) -> HoverflyConfig:
    cfg = HoverflyConfig()
    return dataclasses.replace(
        cfg,
        slam=dataclasses.replace(cfg.slam, rbpf=RbpfConfig(particles=4, linear_update_m=0.0, angular_update_rad=0.0)),
        replay=dataclasses.replace(cfg.replay, odometry=odometry, pose_graph=pose_graph),
    )


def test_odometry_increments_of_a_corrected_log(tmp_path: Path) -> None:
    p = tmp_path / "syn-corrected.log"
    _, raw = _write_log(p)
    log = read_carmen_log(p)
    assert log.corrected
    d = odometry_increments(log)
    np.testing.assert_allclose(d[1:], raw, atol=2e-5)
    np.testing.assert_array_equal(d[0], 0.0)


@pytest.mark.parametrize("odometry", [False, True])
def test_replay_writes_a_consistent_run_folder(tmp_path: Path, odometry: bool) -> None:
    p = tmp_path / "syn-corrected.log"
    _write_log(p)
    out = tmp_path / "run"
    m = run_replay(p, out, _cfg(odometry=odometry), quiet=True)
    for name in ("config.yaml", "metrics.json", "trajectory.tum", "reference.tum", "map.pgm", "map.yaml", "map.png"):
        assert (out / name).exists(), name
    written = json.loads((out / "metrics.json").read_text())
    assert written["ended"] == "complete" and written["scans"] == 14
    assert written["relations_kind"] == "sampled from the reference"
    for key in (
        "trans_error_mean_m",
        "trans_error_std_m",
        "rot_error_mean_deg",
        "rot_error_std_deg",
        "relations_used",
        "log_duration_s",
        "wall_s",
        "realtime_factor",
        "peak_memory_mb",
    ):
        assert key in written, key
    assert m["trans_error_mean_m"] < 0.1
    assert written["mode"] == ("odometry" if odometry else "laser-only")
    assert written["trans_error_short_mean_m"] <= written["trans_error_mean_m"] + 0.05


def test_cli_replay_with_the_pose_graph(tmp_path: Path) -> None:
    """The pose graph, on by default: the refined trajectory is the run's (trajectory.tum, the map and the metrics),
    the filter's is kept beside it, the pose graph's settings are in config.yaml and its time is counted in wall_s;
    ``--no-pose-graph`` gives the filter alone."""
    p = tmp_path / "syn-corrected.log"
    _write_log(p)
    off = tmp_path / "off"
    res = CliRunner().invoke(app, ["replay", str(p), "--out", str(off), "--particles", "2", "--no-pose-graph"])
    assert res.exit_code == 0, res.output
    cfg_off = yaml.safe_load((off / "config.yaml").read_text())
    assert not (off / "trajectory_filter.tum").exists()
    assert cfg_off["replay"]["pose_graph"] is False
    assert "pose_graph_wall_s" not in json.loads((off / "metrics.json").read_text())
    out = tmp_path / "r"
    res = CliRunner().invoke(app, ["replay", str(p), "--out", str(out), "--particles", "2"])
    assert res.exit_code == 0, res.output
    written = json.loads((out / "metrics.json").read_text())
    assert written["ended"] == "complete" and written["scans"] == 14
    assert written["pose_graph_loop_edges"] >= 0 and written["pose_graph_wall_s"] > 0.0
    # Every step of the synthetic log is matched again against the scan before it (the chain's edges).
    assert written["pose_graph_local_edges"] == 13
    assert written["wall_s"] >= written["filter_wall_s"] + written["pose_graph_wall_s"] - 1e-9
    assert written["trans_error_mean_m"] < 0.1
    assert (out / "trajectory_filter.tum").exists() and (out / "map.pgm").exists()
    cfg_on = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg_on["replay"]["pose_graph"] is True and cfg_on["slam"]["pose_graph"]["rounds"] == 4
    assert cfg_on["slam"]["pose_graph"]["local_edges"] is True
    assert cfg_on["slam"]["pose_graph"]["local_matcher"]["window_theta_rad"] == pytest.approx(math.radians(15.0))


def test_replay_with_a_relations_file_and_offset(tmp_path: Path) -> None:
    p = tmp_path / "syn-corrected.log"
    truth, _ = _write_log(p)
    rel = tmp_path / "syn.relations"
    offset = 1000.0
    rows = []
    for i, j in ((0, 3), (2, 7), (5, 13), (1, 40)):
        if j >= len(truth):
            rows.append(f"{offset + 10 + 2 * i} {offset + 10 + 2 * j} 0 0 0 0 0 0")
            continue
        d = se2_relative(truth[i], truth[j])
        rows.append(f"{offset + 10 + 2 * i}  {offset + 10 + 2 * j} {d[0]} {d[1]} 0 0 0 {d[2]}")
    rel.write_text("\n".join(rows) + "\n")
    m = run_replay(p, tmp_path / "run", _cfg(), relations=str(rel), time_offset_s=offset, quiet=True)
    assert m["relations_kind"] == "file"
    assert m["relations_used"] == 3 and m["relations_skipped"] == 1
    assert m["trans_error_mean_m"] < 0.1
    assert m["reference_trans_error_mean_m"] < 1e-3


def test_ctrl_c_leaves_a_consistent_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "syn-corrected.log"
    _write_log(p)
    original = Rbpf.process

    def interrupting(self: Rbpf, *args: object, **kwargs: object) -> bool:
        if self.scans_seen >= 5:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Rbpf, "process", interrupting)
    out = tmp_path / "run"
    m = run_replay(p, out, _cfg(), quiet=True)
    assert m["ended"] == "interrupted" and m["scans"] == 5
    assert json.loads((out / "metrics.json").read_text())["scans"] == 5
    assert (out / "map.pgm").exists() and (out / "trajectory.tum").exists()


def test_ctrl_c_in_the_pose_graph_keeps_the_filter_trajectory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "syn-corrected.log"
    _write_log(p)

    def interrupting(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("hoverfly.pipelines.replay.refine_trajectory", interrupting)
    out = tmp_path / "run"
    m = run_replay(p, out, _cfg(pose_graph=True), quiet=True)
    assert m["ended"] == "interrupted" and m["scans"] == 14 and "pose_graph_wall_s" not in m
    assert (out / "map.pgm").exists() and (out / "trajectory.tum").exists()
    assert (out / "trajectory.tum").read_text() == (out / "trajectory_filter.tum").read_text()


def test_cli_replay_smoke_and_errors(tmp_path: Path) -> None:
    p = tmp_path / "syn-corrected.log"
    _write_log(p)
    runner = CliRunner()
    res = runner.invoke(app, ["replay", str(p), "--out", str(tmp_path / "r"), "--particles", "2", "--max-scans", "6"])
    assert res.exit_code == 0, res.output
    assert '"scans": 6' in res.output
    res = runner.invoke(app, ["replay", str(tmp_path / "missing.log"), "--out", str(tmp_path / "r2")])
    assert res.exit_code == 2 and "missing.log: no such log" in res.output
    res = runner.invoke(app, ["replay", str(p), "--out", str(tmp_path / "r3"), "--particles", "0"])
    assert res.exit_code == 2 and "particles" in res.output
    with pytest.raises(ValueError, match="max_scans"):
        run_replay(p, tmp_path / "r4", _cfg(), max_scans=0, quiet=True)


def test_a_scan_with_no_returns_is_skipped_and_counted(tmp_path: Path) -> None:
    p = tmp_path / "syn-corrected.log"
    _write_log(p)
    lines = p.read_text().splitlines()
    k = [i for i, ln in enumerate(lines) if ln.startswith("FLASER")][6]
    parts = lines[k].split()
    n = int(parts[1])
    parts[2 : 2 + n] = ["0.0"] * n  # every beam without a return
    lines[k] = " ".join(parts)
    p.write_text("\n".join(lines) + "\n")
    m = run_replay(p, tmp_path / "run", _cfg(), quiet=True)
    assert m["scans_skipped_no_returns"] == 1 and m["scans"] == 13 and m["failed_matches"] == 0
    assert m["trans_error_mean_m"] < 0.1


def test_relations_that_match_no_scan_are_reported_not_scored(tmp_path: Path) -> None:
    p = tmp_path / "syn-corrected.log"
    _write_log(p)
    rel = tmp_path / "r.relations"
    rel.write_text("5000 5002 0.6 0 0 0 0 0.03\n5002 5004 0.6 0 0 0 0 0.0\n")  # a forgotten --time-offset
    m = run_replay(p, tmp_path / "run", _cfg(), relations=str(rel), quiet=True)
    assert m["relations_used"] == 0 and math.isnan(m["trans_error_mean_m"])
    assert "none of the 2 relations joins two processed scans" in m["scoring_problem"]
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["trans_error_mean_m"] is None
