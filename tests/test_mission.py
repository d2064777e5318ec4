"""End-to-end missions: every level flying together in the simulator (short flights)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hoverfly.config import preset_config
from hoverfly.harness import run_mission
from hoverfly.pipelines.explore import parse_goals, run_explore, start_pose
from hoverfly.pipelines.fly import default_model
from hoverfly.runtime.mission import ENDINGS, MissionConfig
from hoverfly.runtime.scheduler import LatencyConfig
from hoverfly.runtime.slam import SlamConfig, SlamWorker
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world

FLIGHT = preset_config("flight")


def test_operator_goals_in_room_are_all_reached_without_collision() -> None:
    world = builtin_world("room")
    sx, sy, _, syaw = world.start_xyz_yaw  # type: ignore[misc]
    goals = np.array([[sx + 1.5, sy], [sx + 1.5, sy + 1.0]])
    m, res = run_mission(world, FLIGHT, default_model(), (sx, sy, 1.0, syaw), 0, 40.0, goals)
    assert m.ended == "complete", m.reason
    assert res.collision is None
    final = res.positions_m[-1, :2]
    assert np.linalg.norm(final - goals[-1]) < 0.6
    # SLAM ran off the real-time path and its results came back late.
    assert m.slam is not None and len(m.slam.latency_s) >= 2 and min(m.slam.latency_s) >= 1.0
    assert m.map.grid.free_mask().sum() > 1000


def test_exploring_room_writes_a_complete_run_folder(tmp_path: Path) -> None:
    world = builtin_world("room")
    out = tmp_path / "run"
    out.mkdir()
    m = run_explore(world, out, FLIGHT, seed=2, duration_s=20.0, quiet=True)
    assert m["ended"] in ENDINGS and m["collisions"] == 0
    for name in ("metrics.json", "config.yaml", "flight.log.bz2", "estimate.tum", "truth.tum", "map.pgm", "map.yaml"):
        assert (out / name).is_file(), name
    assert (out / "exploration.png").stat().st_size > 10_000
    written = json.loads((out / "metrics.json").read_text())
    for key in ("duration_s", "distance_m", "explored_fraction", "pos_error_mean_m", "map_precision", "wall_s"):
        assert math.isfinite(written[key]), key
    assert written["explored_fraction"] > 0.5 and written["map_precision"] > 0.9
    assert written["pos_error_mean_m"] < 0.05


def test_bad_goals_start_and_config_are_refused_with_the_reason() -> None:
    with pytest.raises(ValueError, match="entry 2"):
        parse_goals("1,2;3")
    with pytest.raises(ValueError, match="no goal"):
        parse_goals(" ; ")
    world = builtin_world("room")
    with pytest.raises(ValueError, match="--start"):
        start_pose(world, "1,x", 1.0)
    assert start_pose(world, "1,2", 1.0) == (1.0, 2.0, 1.0, 0.0)
    with pytest.raises(ConfigError, match="apply_sigmas"):
        SlamConfig(apply_sigmas=0.0)
    with pytest.raises(ConfigError, match="planning_rate_hz"):
        MissionConfig(planning_rate_hz=-1.0)
    with pytest.raises(ConfigError, match="run_in"):
        SlamConfig(run_in="thread")
    with pytest.raises(ConfigError, match="measured"):
        SlamConfig(latency=LatencyConfig("measured", 0.0))
    assert SlamConfig(latency=LatencyConfig("measured", 0.0), run_in="inline").run_in == "inline"


def test_slam_in_a_worker_process_flies_exactly_as_inline() -> None:
    world = builtin_world("room")
    sx, sy, _, syaw = world.start_xyz_yaw  # type: ignore[misc]
    goals = np.array([[sx + 1.5, sy], [sx + 1.5, sy + 1.0]])
    runs = {}
    for run_in in ("worker", "inline"):
        cfg = dataclasses.replace(FLIGHT, slam=dataclasses.replace(FLIGHT.slam, run_in=run_in))
        runs[run_in] = run_mission(world, cfg, default_model(), (sx, sy, 1.0, syaw), 0, 25.0, goals)
    (mw, rw), (mi, ri) = runs["worker"], runs["inline"]
    assert isinstance(mw.slam, SlamWorker) and not isinstance(mi.slam, SlamWorker)
    assert mw.slam is not None and mi.slam is not None and len(mw.slam.scans) == len(mi.slam.scans) >= 2
    np.testing.assert_array_equal(mw.slam.best_trajectory(), mi.slam.best_trajectory())
    assert mw.slam.latency_s == mi.slam.latency_s
    np.testing.assert_array_equal(rw.positions_m, ri.positions_m)
    np.testing.assert_array_equal(np.array(mw.stack.log.position_m), np.array(mi.stack.log.position_m))


def test_a_failing_slam_worker_is_reported_with_its_traceback() -> None:
    from hoverfly.messages import LaserScan
    from hoverfly.runtime.slam import SlamWorkerError

    w = SlamWorker(SlamConfig(), np.array([np.nan, 0.0, 0.0]))  # the worker's RBPF refuses this pose
    scan = LaserScan(0.0, -1.0, 0.01, 0.1, 30.0, np.full(201, 5.0), np.zeros(201, dtype=bool))
    w.offer(scan, np.zeros(3), 0.0, 0.0)
    with pytest.raises(SlamWorkerError, match="initial_pose_xyt must be 3 finite numbers"):
        w.ready(10.0)
    w.close()
    assert w.best_trajectory().shape == (0, 3)


def test_windowed_plan_checks_fly_exactly_as_whole_map_checks() -> None:
    import dataclasses

    world = builtin_world("hallways")
    sx, sy, _, syaw = world.start_xyz_yaw  # type: ignore[misc]
    runs = []
    for window in (True, False):
        cfg = dataclasses.replace(
            FLIGHT,
            exploration=dataclasses.replace(FLIGHT.exploration, window_checks=window),
            slam=dataclasses.replace(FLIGHT.slam, enabled=False),
        )
        runs.append(run_mission(world, cfg, default_model(), (sx, sy, 1.0, syaw), 3, 40.0))
    (mw, rw), (mf, rf) = runs
    assert mw.log.decisions >= 20 and len(mw.log.plans) >= 2, (mw.ended, mw.reason, mw.log.decisions)
    assert [p.waypoints_xy.tolist() for p in mw.log.plans] == [p.waypoints_xy.tolist() for p in mf.log.plans]
    np.testing.assert_array_equal(rw.positions_m, rf.positions_m)


def test_an_operator_goal_inside_an_obstacle_is_flown_to_as_near_as_the_map_allows() -> None:
    world = builtin_world("room")
    sx, sy, _, syaw = world.start_xyz_yaw  # type: ignore[misc]
    shelf = next(p for p in world.prisms if p.name == "bookshelf").footprint_xy_m
    x0, y0 = (float(v) for v in shelf.min(axis=0))
    x1 = float(shelf[:, 0].max())
    goals = np.array([[sx + 1.0, sy], [(x0 + x1) / 2.0, y0 + 0.05]])  # the second lies inside the bookshelf
    cfg = dataclasses.replace(
        FLIGHT,
        slam=dataclasses.replace(FLIGHT.slam, enabled=False),
        mission=dataclasses.replace(FLIGHT.mission, goal_snap_m=1.0),
    )
    m, res = run_mission(world, cfg, default_model(), (sx, sy, 1.0, syaw), 0, 60.0, goals)
    assert res.collision is None
    assert m.ended == "complete", m.reason
    assert not m.log.skipped_goals
    # It reached the free cell nearest to the goal: within the snap radius of the goal in the wall.
    assert np.hypot(*(res.positions_m[-1, :2] - goals[1])) < cfg.mission.goal_snap_m + cfg.mission.goal_radius_m


def test_an_unreachable_operator_goal_is_skipped_after_its_failures() -> None:
    world = builtin_world("room")
    sx, sy, _, syaw = world.start_xyz_yaw  # type: ignore[misc]
    goals = np.array([[sx + 40.0, sy], [sx + 1.0, sy]])  # the first lies far outside the room (and its map)
    cfg = dataclasses.replace(
        FLIGHT,
        slam=dataclasses.replace(FLIGHT.slam, enabled=False),
        mission=dataclasses.replace(FLIGHT.mission, goal_skip_failures=5),
    )
    m, res = run_mission(world, cfg, default_model(), (sx, sy, 1.0, syaw), 0, 40.0, goals)
    assert m.ended == "complete", m.reason
    assert [i for i, _ in m.log.skipped_goals] == [0] and "outside the map" in m.log.skipped_goals[0][1]
    assert np.hypot(*(res.positions_m[-1, :2] - goals[1])) < 0.6


def _graph_result(m, stamp: float, pose: np.ndarray, std_m: float):  # type: ignore[no-untyped-def]
    from hoverfly.mapping.online_graph import GraphCorrection
    from hoverfly.runtime.slam import SlamResult

    cov = np.diag([std_m**2, std_m**2, math.radians(0.2) ** 2])
    return SlamResult(10_000, stamp, pose, cov, 0.0, GraphCorrection(0, pose, cov, 0), True, pose, pose)


def test_a_graph_correction_that_would_make_the_estimate_worse_is_refused_and_a_right_one_applied() -> None:
    """After a short flight in room (estimate within centimetres of the truth): a loop correction 2 m from
    the estimate after 3 m of travel is more than the odometry can have drifted, a wrong loop, and is refused;
    one 0.2 m off, within the bound, is applied and moves the estimate."""
    world = builtin_world("room")
    sx, sy, _, syaw = world.start_xyz_yaw  # type: ignore[misc]
    cfg = dataclasses.replace(FLIGHT, slam=dataclasses.replace(FLIGHT.slam, run_in="inline", apply_corrections=True))
    m, _ = run_mission(world, cfg, default_model(), (sx, sy, 1.0, syaw), 0, 6.0, np.array([[sx + 1.0, sy]]))
    stamp = m.t_s - 0.5
    ekf = m.stack.estimator.laser_pose_at(stamp)
    assert ekf is not None
    before = m.stack.estimator.estimate().position_m.copy()
    m._travel_since_correction_m = 3.0
    applied = len(m.log.corrections)
    m._apply_slam(_graph_result(m, stamp, ekf + np.array([2.0, 0.0, 0.0]), 0.0005), m.t_s)
    assert m.log.corrections_refused == 1 and len(m.log.corrections) == applied
    np.testing.assert_array_equal(m.stack.estimator.estimate().position_m, before)
    m._apply_slam(_graph_result(m, stamp, ekf + np.array([0.2, 0.0, 0.0]), 0.0005), m.t_s)
    assert m.log.corrections_refused == 1 and len(m.log.corrections) == applied + 1
    assert m.log.corrections[-1].accepted
    moved = m.stack.estimator.estimate().position_m - before
    assert abs(moved[0] - 0.2) < 0.03 and abs(moved[1]) < 0.03, moved
    assert m._travel_since_correction_m == 0.0
    # With corrections off, the same result is only counted as skipped.
    off = dataclasses.replace(cfg, slam=dataclasses.replace(cfg.slam, apply_corrections=False))
    m2, _ = run_mission(world, off, default_model(), (sx, sy, 1.0, syaw), 0, 3.0, np.array([[sx + 1.0, sy]]))
    skipped = m2.log.corrections_skipped
    p2 = m2.stack.estimator.estimate().position_m.copy()
    m2._apply_slam(_graph_result(m2, m2.t_s - 0.5, np.array([p2[0] + 0.2, p2[1], 0.0]), 0.0005), m2.t_s)
    assert m2.log.corrections_skipped == skipped + 1 and not m2.log.corrections
