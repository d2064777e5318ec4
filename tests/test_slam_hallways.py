"""SLAM closes the 96 m loop of ``hallways`` (issue 5): simulated UTM-30LX scans, drifting odometry."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from hoverfly.config import preset_config
from hoverfly.mapping.rbpf import Rbpf, RbpfConfig
from hoverfly.sim.config import LaserConfig, VehicleConfig
from hoverfly.sim.sensors import Laser
from hoverfly.sim.vehicle import VehicleState
from hoverfly.transform import wrap_angle
from hoverfly.world.builtin import HALLWAYS_CORRIDOR_CENTRELINE_XY_M, builtin_world
from hoverfly.world.raycast import RaycastIndex


def ring_poses(step_m: float = 0.5, turn_rad: float = 0.3) -> np.ndarray:
    """Poses (K, 3) around the corridor's centreline from the world's start, back to it."""
    c = np.asarray(HALLWAYS_CORRIDOR_CENTRELINE_XY_M, dtype=float)  # SW, SE, NE, NW, SW
    start = np.array([c[0, 0], 0.5 * (c[0, 1] + c[3, 1])])  # the west corridor's middle: the world's start
    pts = [start, c[3], c[2], c[1], c[0], start]
    yaw = math.atan2(pts[1][1] - pts[0][1], pts[1][0] - pts[0][0])
    poses = [[start[0], start[1], yaw]]
    for a, b in itertools.pairwise(np.asarray(pts)):
        want = math.atan2(b[1] - a[1], b[0] - a[0])
        while abs(float(wrap_angle(want - yaw))) > 1e-9:  # turn on the spot
            yaw += float(np.clip(wrap_angle(want - yaw), -turn_rad, turn_rad))
            poses.append([a[0], a[1], yaw])
        n = max(1, round(float(np.linalg.norm(b - a)) / step_m))
        for k in range(1, n + 1):
            p = a + (b - a) * k / n
            poses.append([p[0], p[1], yaw])
    return np.array(poses)


def test_a_loop_around_hallways_closes_within_ten_centimetres() -> None:
    """The flying case: no odometry at all, the RBPF's motion comes from matching scan to scan."""
    world = builtin_world("hallways")
    lcfg = dataclasses.replace(LaserConfig(), offset_body_m=(0.0, 0.0, 0.0))
    laser = Laser(lcfg, RaycastIndex.build(world), np.random.default_rng(3))
    truth = ring_poses()
    assert np.linalg.norm(truth[-1, :2] - truth[0, :2]) < 1e-9 and len(truth) > 180
    # The corridors are 32 m long, beyond the flight's proposal of 12 m (the flight preset): without a query
    # margin the matches favour standing still where the end walls are out of range
    # (RbpfConfig.query_range_margin_m).
    proposal = preset_config("flight").slam.rbpf.proposal
    cfg = RbpfConfig(
        particles=8, linear_update_m=0.45, angular_update_rad=0.25, query_range_margin_m=2.0, seed=5, proposal=proposal
    )
    slam = Rbpf(cfg, truth[0])
    used = []
    for k, pose in enumerate(truth):
        state = VehicleState.hovering(VehicleConfig(), np.array([pose[0], pose[1], 1.0]), float(pose[2]))
        if slam.process(dataclasses.replace(laser.scan(state), stamp_s=0.5 * k)):
            used.append(k)
    _, traj = slam.best_trajectory()
    err = np.linalg.norm(np.asarray(traj)[:, :2] - truth[used, :2], axis=1)
    assert len(used) > 150
    assert float(err.max()) > 0.3, float(err.max())  # it drifted along the far side: there was a loop to close
    assert float(err[-1]) < 0.1, float(err[-1])  # back at the start: the loop is closed
