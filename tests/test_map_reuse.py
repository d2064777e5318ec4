"""Reusing a map (issue 19, item 5): the saved SLAM state, localization on it, and mapping continued from it."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.config import HoverflyConfig, RunConfig
from hoverfly.eval.maps import grid_agreement
from hoverfly.io.mapfiles import read_map_server
from hoverfly.io.slam_state import STATE_FILE, SlamStateError, read_header, read_slam_state, write_slam_state
from hoverfly.mapping.grid import GridConfig, OccupancyGrid
from hoverfly.mapping.localization import LocalizationConfig, MapLocalizer
from hoverfly.mapping.rbpf import Rbpf, RbpfConfig
from hoverfly.mapping.state import SlamState
from hoverfly.messages import LaserScan
from hoverfly.pipelines.replay import run_replay
from hoverfly.transform import se2_compose, se2_relative, wrap_angle
from hoverfly.validation import ConfigError
from test_rbpf import _ray_ranges, _swept_scans

N_BEAMS = 180


def _box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]]


def _world() -> np.ndarray:
    """A 12 m room around a 4 m block, with a few asymmetric features (segments (S, 4) m)."""
    segs = _box(-6, -6, 6, 6) + _box(-2, -2, 2, 2) + _box(3.5, 3.5, 4.0, 5.0) + _box(-4.6, 1.0, -4.2, 1.6)
    segs += [[-6, 0.5, -5, 1.5], [5, -1, 6, 0], [1.0, -6.0, 1.5, -5.0]]
    return np.array(segs, dtype=float)


def _other_world() -> np.ndarray:
    """Another building: a long corridor with doors."""
    segs = [*_box(-10, -1.2, 10, 1.2), [-3, 1.2, -3, 4], [3, -1.2, 3, -4], [0.0, 0.5, 0.5, 0.5]]
    return np.array(segs, dtype=float)


def _ranges(pose: np.ndarray, segs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    r = _ray_ranges(pose, segs, pose[2] + np.linspace(-math.pi / 2, math.pi / 2, N_BEAMS))
    if rng is not None:
        r = r + rng.normal(0.0, 0.01, r.shape)
    return np.minimum(r, 81.91)


def _scan(stamp_s: float, ranges: np.ndarray) -> LaserScan:
    return LaserScan(
        stamp_s=stamp_s,
        angle_min_rad=-math.pi / 2,
        angle_increment_rad=math.pi / (N_BEAMS - 1),
        range_min_m=0.0,
        range_max_m=81.9,
        ranges_m=np.where(ranges >= 81.9, np.inf, ranges),
        deflected_mask=np.zeros(N_BEAMS, dtype=bool),
    )


def _loop(step_m: float = 0.5, laps: float = 1.0) -> np.ndarray:
    """Poses (K, 3) around the block, 3 m from the room's centre, facing along the path (corners split in two)."""
    corners = np.array([[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]])
    poses: list[list[float]] = []
    for leg in range(int(4 * laps)):
        a, b = corners[leg % 4], corners[(leg + 1) % 4]
        yaw = math.atan2(b[1] - a[1], b[0] - a[0])
        k = round(float(np.hypot(*(b - a))) / step_m)
        for s in range(k):
            p = a + (b - a) * s / k
            poses.append([p[0], p[1], yaw if s else yaw - math.pi / 4])
    return np.array(poses)


def _write_log(path: Path, truth: np.ndarray, segs: np.ndarray) -> None:
    """A GMapping-style corrected CARMEN log of scans at ``truth`` (the poses are the reference, not an input)."""
    rng = np.random.default_rng(3)
    lines = ["# synthetic"]
    for i, pose in enumerate(truth):
        t = 10.0 + 2.0 * i
        r = " ".join(f"{v:.3f}" for v in _ranges(pose, segs, rng))
        p = f"{pose[0]:.6f} {pose[1]:.6f} {pose[2]:.6f}"
        lines.append(f"FLASER {N_BEAMS} {r} {p} {p} {t:.3f} nohost {t:.3f}")
        lines.append("NEFF 4")  # GMapping wrote it: the poses are corrected ones
    path.write_text("\n".join(lines) + "\n")


def _map_of(truth: np.ndarray, segs: np.ndarray) -> OccupancyGrid:
    grid = OccupancyGrid(GridConfig())
    for i, pose in enumerate(truth):
        sc = _scan(float(i), _ranges(pose, segs))
        grid.insert_ranges(pose, sc.ranges_m, sc.angles_rad(), sc.range_max_m * 0.99)
    return grid


def _cfg(pose_graph: bool = False) -> HoverflyConfig:
    cfg = HoverflyConfig()
    return dataclasses.replace(
        cfg,
        slam=dataclasses.replace(cfg.slam, rbpf=RbpfConfig(particles=4, threads=1)),
        replay=dataclasses.replace(cfg.replay, pose_graph=pose_graph),
    )


# --------------------------------------------------------------------------- the saved state


def test_a_saved_state_reloads_to_the_same_map(tmp_path: Path) -> None:
    truth = _loop()
    log = tmp_path / "room.log"
    _write_log(log, truth, _world())
    m = run_replay(log, tmp_path / "run", _cfg(pose_graph=True), quiet=True)
    assert m["ended"] == "complete" and m["slam_state_mb"] > 0
    state = read_slam_state(tmp_path / "run")
    # The reloaded grid is the map the run wrote, cell for cell.
    mp = read_map_server(tmp_path / "run" / "map.yaml")
    assert np.array_equal(state.grid.occupied_mask(), mp.occupied_mask())
    assert np.array_equal(state.grid.free_mask(), mp.free_mask())
    assert state.n_nodes == m["scans"] and state.n_edges >= state.n_nodes - 1
    # Written again and read back: bit for bit.
    write_slam_state(tmp_path / "again.npz", state)
    again = read_slam_state(tmp_path / "again.npz")
    lo, lo2 = state.grid.log_odds(), again.grid.log_odds()
    assert lo.dtype == lo2.dtype == np.float32 and lo.tobytes() == lo2.tobytes()
    assert again.grid.origin_xy_m == state.grid.origin_xy_m and again.grid.anchor_xy_m == state.grid.anchor_xy_m
    assert sorted(again.grid.tiles()) == sorted(state.grid.tiles())
    for name in ("node_poses_xyt", "node_stamps_s", "node_scan_index", "edge_pairs", "edge_relative_xyt", "edge_loop"):
        assert np.array_equal(getattr(again, name), getattr(state, name)), name
    for a, b in zip(again.keyframes, state.keyframes, strict=True):
        assert a.stamp_s == b.stamp_s and np.array_equal(a.ranges_m, b.ranges_m)
    h = read_header(tmp_path / "again.npz")
    assert h["version"] == 1 and h["resolution_m"] == 0.05 and h["origin_xy_m"] == list(state.grid.origin_xy_m)


def test_a_saved_state_keeps_the_twists_its_keyframes_were_deskewed_with(tmp_path: Path) -> None:
    """Scans swept while the sensor moved are de-skewed when processed; the saved state keeps each keyframe's
    twist, so a filter started from it holds the same points as the one that saved it (a state written before
    de-skewing, without them, reads as not de-skewed)."""
    scans, truth = _swept_scans(0.05, 8)
    f = Rbpf(RbpfConfig(particles=1, linear_update_m=0.0, angular_update_rad=0.0, threads=1), truth[0])
    prev = truth[0]
    for sc, pose in zip(scans, truth, strict=True):
        f.process(sc, se2_relative(prev, pose), np.diag([0.02**2, 0.02**2, 0.01**2]))
        prev = pose
    tw = f.keyframe_twists()
    assert tw.shape == (8, 3) and np.all(tw[0] == 0.0) and np.all(np.abs(tw[2:, 0]) > 0.1)
    kf, rp = f.keyframes()
    _, poses = f.best_trajectory()
    base = dict(
        grid=OccupancyGrid(GridConfig()),
        node_poses_xyt=np.asarray(poses),
        node_stamps_s=np.array([s.stamp_s for s in kf]),
        node_scan_index=np.arange(8, dtype=np.int64),
        keyframes=kf,
        keyframe_roll_pitch_rad=rp,
        edge_pairs=np.zeros((0, 2), dtype=np.int64),
        edge_relative_xyt=np.zeros((0, 3)),
        edge_std_xyt=np.zeros((0, 3)),
        edge_loop=np.zeros(0, dtype=bool),
    )
    write_slam_state(tmp_path / "s.npz", SlamState(**base, keyframe_twist_xyt_per_s=tw))  # type: ignore[arg-type]
    back = read_slam_state(tmp_path / "s.npz")
    assert back.keyframe_twist_xyt_per_s is not None and np.array_equal(back.keyframe_twist_xyt_per_s, tw)
    g = Rbpf(f.cfg, truth[0])
    g.start_from(back.keyframes, back.node_poses_xyt, back.keyframe_roll_pitch_rad, back.keyframe_twist_xyt_per_s)
    assert all(np.array_equal(a.points, b.points) for a, b in zip(g._scans, f._scans, strict=True))
    write_slam_state(tmp_path / "old.npz", SlamState(**base))  # type: ignore[arg-type]
    assert read_slam_state(tmp_path / "old.npz").keyframe_twist_xyt_per_s is None


def test_bad_states_give_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(SlamStateError, match=r"no slam_state\.npz in this folder"):
        read_slam_state(tmp_path)
    with pytest.raises(SlamStateError, match="no such SLAM state"):
        read_slam_state(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(SlamStateError, match="not a hoverfly SLAM state"):
        read_slam_state(tmp_path / "junk.npz")
    grid = _map_of(_loop()[:3], _world())
    scans = tuple(_scan(float(i), _ranges(p, _world())) for i, p in enumerate(_loop()[:2]))
    state = SlamState(
        grid, _loop()[:2], np.arange(2.0), np.arange(2), scans, np.zeros((2, 2)),
        np.array([[0, 1]]), np.zeros((1, 3)), np.ones((1, 3)), np.zeros(1, dtype=bool),
    )  # fmt: skip
    path = write_slam_state(tmp_path / "s.npz", state)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays["header"].tobytes())
    header["version"] = 2
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez_compressed(tmp_path / "v2.npz", **arrays)
    with pytest.raises(SlamStateError, match="version 2; this hoverfly reads version 1"):
        read_slam_state(tmp_path / "v2.npz")
    del arrays["node_poses_xyt"]
    header["version"] = 1
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez_compressed(tmp_path / "cut.npz", **arrays)
    with pytest.raises(SlamStateError, match="missing node_poses_xyt"):
        read_slam_state(tmp_path / "cut.npz")
    with pytest.raises(ValueError, match="keyframes: 1 scans for 2 nodes"):
        dataclasses.replace(state, keyframes=scans[:1])


# --------------------------------------------------------------------------- localization


@pytest.mark.parametrize("direction_deg", [0.0, 135.0, 250.0])
def test_localization_from_1m_and_20deg_off_converges(direction_deg: float) -> None:
    truth = _loop()
    segs = _world()
    loc_cfg = LocalizationConfig()
    a = math.radians(direction_deg)
    sign = 1.0 if direction_deg < 180.0 else -1.0
    start = truth[0] + np.array([math.cos(a), math.sin(a), sign * math.radians(20.0)])
    loc = MapLocalizer.from_grid(_map_of(truth, segs), loc_cfg, start)
    rng = np.random.default_rng(int(direction_deg))
    errors = []
    statuses = []
    for i, pose in enumerate(truth):
        motion = None if i == 0 else se2_relative(truth[i - 1], pose) + rng.normal(0.0, [0.03, 0.03, 0.01])
        s = loc.step(_scan(float(i), _ranges(pose, segs, rng)), motion)
        statuses.append(s.status)
        errors.append(float(np.hypot(*(s.pose_xyt[:2] - pose[:2]))))
    assert loc.converged
    assert statuses[0] == "ok"  # found on the first scan: the start lies inside the recovery radius
    # Within about a cell of the 5 cm map everywhere, and on average well inside one.
    assert max(errors) < 0.08 and float(np.mean(errors)) < 0.04
    assert statuses.count("lost") == 0


def test_localization_recovers_from_a_wrong_motion() -> None:
    truth = _loop()
    segs = _world()
    loc = MapLocalizer.from_grid(_map_of(truth, segs), LocalizationConfig(), truth[0])
    statuses = []
    for i, pose in enumerate(truth):
        motion = None if i == 0 else se2_relative(truth[i - 1], pose)
        if i == 20:
            motion = se2_compose(motion, np.array([1.2, -0.6, math.radians(15.0)]))  # kidnapped
        s = loc.step(_scan(float(i), _ranges(pose, segs)), motion)
        statuses.append(s.status)
        if i >= 20:
            err = float(np.hypot(*(s.pose_xyt[:2] - pose[:2])))
    assert "ok" in statuses[20:23] and statuses[-5:] == ["ok"] * 5
    assert err < 0.08 and abs(float(wrap_angle(s.pose_xyt[2] - truth[-1][2]))) < math.radians(1.0)


def test_scans_of_another_building_are_reported_lost() -> None:
    truth = _loop()
    loc = MapLocalizer.from_grid(_map_of(truth, _world()), LocalizationConfig(), truth[0])
    other = _other_world()
    poses = np.column_stack([np.linspace(-8, 8, 30), np.zeros(30), np.zeros(30)])
    statuses = [
        loc.step(_scan(float(i), _ranges(p, other)), None if i == 0 else se2_relative(poses[i - 1], p)).status
        for i, p in enumerate(poses)
    ]
    assert statuses.count("lost") >= 27 and not loc.converged


def test_localization_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"LocalizationConfig.lost_scans = 0: must be an integer in \[1, 100000\]"):
        LocalizationConfig(lost_scans=0)
    with pytest.raises(ConfigError, match=r"recovery_radius_m = 0\.1: must be >= the tracking window"):
        LocalizationConfig(recovery_radius_m=0.1)
    with pytest.raises(ConfigError, match="exclude each other"):
        RunConfig(localize_on="a", continue_from="b")
    with pytest.raises(ConfigError, match="expected x,y,yaw_deg"):
        RunConfig(start_in_map="1,2")


# --------------------------------------------------------------------------- continue mapping


def test_continuing_a_saved_map_agrees_with_it(tmp_path: Path) -> None:
    truth = _loop(laps=1.5)
    log = tmp_path / "room.log"
    _write_log(log, truth, _world())
    half = 24
    first = run_replay(log, tmp_path / "first", _cfg(), quiet=True, max_scans=half)
    saved = read_slam_state(tmp_path / "first")
    assert saved.n_nodes == first["scans"]
    m = run_replay(log, tmp_path / "second", _cfg(), quiet=True, start_scan=half, continue_from=str(tmp_path / "first"))
    assert m["ended"] == "complete" and m["continued_nodes"] == saved.n_nodes and m["continued_same_log"]
    cont = read_slam_state(tmp_path / "second")
    assert cont.n_nodes > saved.n_nodes
    # Without the pose graph the saved nodes stay where they were; the map grows from the saved one.
    assert np.array_equal(cont.node_poses_xyt[: saved.n_nodes], saved.node_poses_xyt)
    both, agree, occ = grid_agreement(saved.grid, cont.grid)
    assert both > 10_000 and agree > 0.97 and occ > 0.9
    assert m["map_agreement_with_saved"] == agree
    # The continued trajectory stays on the reference (second lap over the first).
    assert m["ate_m"] < 0.1


def test_start_from_only_before_processing() -> None:
    f = Rbpf(RbpfConfig(particles=2, threads=1))
    sc = _scan(0.0, _ranges(_loop()[0], _world()))
    f.process(sc)
    with pytest.raises(ValueError, match="already processed scans"):
        f.start_from([sc], np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r"poses must be finite \(1, 3\)"):
        Rbpf(RbpfConfig(particles=2, threads=1)).start_from([sc], np.zeros((2, 3)))


# --------------------------------------------------------------------------- the command


def test_cli_localize_on_a_saved_map(tmp_path: Path) -> None:
    truth = _loop()
    log = tmp_path / "room.log"
    _write_log(log, truth, _world())
    runner = CliRunner()
    res = runner.invoke(app, ["replay", str(log), "--out", str(tmp_path / "map"), "--particles", "4"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "map" / STATE_FILE).is_file()
    loc = ["--localize-on", str(tmp_path / "map"), "--start", "1,0,20", "--out", str(tmp_path / "loc")]
    res = runner.invoke(app, ["replay", str(log), *loc])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "loc" / "metrics.json").read_text())
    assert m["converged"] and m["converged_after_scans"] == 1 and m["localization_lost_fraction"] == 0.0
    assert m["start_error_m"] == pytest.approx(1.0, abs=0.05) and m["map_trajectory_error_median_m"] < 0.05
    for name in ("trajectory.tum", "localization.csv", "localization.png"):
        assert (tmp_path / "loc" / name).is_file()
    res = runner.invoke(app, ["replay", str(log), "--localize-on", str(tmp_path), "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "no slam_state.npz in this folder" in res.output
    assert len(res.output.strip().splitlines()) == 1
    res = runner.invoke(app, ["replay", str(log), "--start", "1,0,20", "--out", str(tmp_path / "y")])
    assert res.exit_code == 2 and "only with --localize-on" in res.output
