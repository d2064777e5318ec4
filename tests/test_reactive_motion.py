"""The reactive check against the vehicle's motion (planning/reactive.py check_motion), and doorways (issue 23).

In flight: the check stops the vehicle before a wall its planner's map does not know, and a door 0.1 m
wider than the vehicle's clearance (twice the cost map's lethal radius) is flown through, one 0.1 m
narrower is not."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hoverfly.config import HoverflyConfig, build_config
from hoverfly.planning.reactive import ReactiveConfig, check_motion_ranges
from hoverfly.world.model import Prism, World
from hoverfly.world.raycast import RaycastIndex, cast_rays

CFG = ReactiveConfig(safety_radius_m=0.30, stop_time_s=0.5, stop_margin_m=0.05)
ANGLES = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)


def _wall(d: float, axis: int) -> np.ndarray:
    """Ranges to a straight wall at distance d ahead (axis 0) or on the left (axis 1)."""
    c = np.cos(ANGLES) if axis == 0 else np.sin(ANGLES)
    with np.errstate(divide="ignore"):
        return np.where(c > 1e-6, d / np.maximum(c, 1e-12), np.inf)


@pytest.mark.parametrize(("speed", "stop_within_m"), [(0.5, 0.30 + 0.5 * 0.5 + 0.05), (0.15, 0.30 + 0.075 + 0.05)])
def test_a_wall_ahead_stops_within_the_stopping_distance_and_not_before(speed: float, stop_within_m: float) -> None:
    assert check_motion_ranges(_wall(stop_within_m - 0.01, 0), ANGLES, [speed, 0.0], CFG).stop
    assert not check_motion_ranges(_wall(stop_within_m + 0.01, 0), ANGLES, [speed, 0.0], CFG).stop


def test_walls_beside_or_behind_the_motion_do_not_stop_it() -> None:
    along = check_motion_ranges(_wall(0.33, 1), ANGLES, [0.5, 0.0], CFG)  # a door jamb 0.33 m to the side
    assert not along.stop and not along.too_close
    away = check_motion_ranges(_wall(0.25, 1), ANGLES, [0.0, -0.2], CFG)  # too close, but leaving
    assert not away.stop and not away.too_close
    still = check_motion_ranges(_wall(0.25, 1), ANGLES, [0.0, 0.0], CFG)  # too close and still: back off
    assert still.too_close and still.sidestep_body == pytest.approx([0.0, -1.0], abs=1e-9)


def test_bad_velocity_is_refused() -> None:
    with pytest.raises(ValueError, match="velocity_body_mps must be 2 finite numbers"):
        check_motion_ranges(_wall(1.0, 0), ANGLES, [math.nan, 0.0], CFG)


# ----------------------------------------------------------------- in flight


def _box(x0: float, y0: float, x1: float, y1: float, name: str) -> Prism:
    return Prism.box(x0, y0, x1, y1, 0.0, 2.5, "wall", name)


def _two_rooms(door_m: float | None) -> World:
    """Two 4 x 4 m rooms side by side, x in [0, 8], joined by a door of ``door_m`` (None: no wall between)."""
    t = 0.2
    walls = [
        _box(-t, -t, 8 + t, 0.0, "s"),
        _box(-t, 4.0, 8 + t, 4 + t, "n"),
        _box(-t, 0.0, 0.0, 4.0, "w"),
        _box(8.0, 0.0, 8 + t, 4.0, "e"),
    ]
    if door_m is not None:
        walls += [_box(3.95, 0.0, 4.05, 2.0 - door_m / 2, "mid_s"), _box(3.95, 2.0 + door_m / 2, 4.05, 4.0, "mid_n")]
    return World("two_rooms", tuple(walls), 0.0, 2.5, (2.0, 2.0, 1.0, 0.0))


def _mission_cfg(**mission: object) -> HoverflyConfig:
    # No SLAM (faster; the planner's map is the estimate's), the flight preset otherwise.
    return build_config("flight", overrides={"slam.enabled": False, **{f"mission.{k}": v for k, v in mission.items()}})


def _fly_unknown_wall(cfg: HoverflyConfig) -> tuple[float, str | None, int]:
    """Fly to a goal beyond a wall across the room that the planner's map says is free space; the map is not
    updated from the scans (so only the reactive check can see the wall).  Returns the truth's least
    clearance to the wall's face (m), the collision and the reactive stops."""
    from hoverfly.mapping.grid import OccupancyGrid
    from hoverfly.pipelines.fly import default_model
    from hoverfly.runtime.mission import Mission
    from hoverfly.sim.simulate import simulate_flight

    world = World(
        "room_with_wall",
        (*_two_rooms(None).prisms, _box(4.95, 0.0, 5.05, 4.0, "unknown")),
        0.0,
        2.5,
        (2.5, 2.0, 1.0, 0.0),
    )
    m = Mission(cfg, default_model(), world.start_xyz_yaw, goals_xy=np.array([[7.0, 2.0]]), max_duration_s=12.0)  # type: ignore[arg-type]
    # The planner's map: the two rooms as one, seen from the start (an old map: the wall is new).
    index = RaycastIndex.build(_two_rooms(None))
    a = np.linspace(-math.pi, math.pi, 2000, endpoint=False)
    r = cast_rays(index, [2.5, 2.0, 1.0], np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)]), 30.0)
    grid = m.map.grid
    assert isinstance(grid, OccupancyGrid)
    for _ in range(3):
        grid.insert_ranges([2.5, 2.0, 0.0], r, a, 30.0)
    m.mcfg = dataclasses.replace(m.mcfg, map_every_scans=10**9)
    res = simulate_flight(world, cfg.sim, None, 12.0, 1, world.start_xyz_yaw, onboard=m, stop_when=m.stop)
    clearance = float(4.95 - (res.positions_m[:, 0].max() + cfg.sim.vehicle.radius_m))
    return clearance, None if res.collision is None else res.collision.what, m.log.reactive_stops


def test_the_reactive_check_stops_the_vehicle_before_a_wall_the_map_does_not_know() -> None:
    clearance, hit, stops = _fly_unknown_wall(_mission_cfg())
    assert hit is None and stops >= 1
    assert clearance > 0.0
    # The plain radius check (0.30 m from the laser, 2 cm beyond the body) fires too late at cruise speed.
    _, hit_radius, _ = _fly_unknown_wall(_mission_cfg(reactive_check="radius"))
    assert hit_radius is not None and "unknown" in hit_radius


@pytest.mark.parametrize("wider", [True, False])
def test_a_door_0p1_m_wider_than_the_clearance_is_flown_through_and_one_0p1_m_narrower_is_not(wider: bool) -> None:
    from hoverfly.harness import run_mission
    from hoverfly.pipelines.fly import default_model

    cfg = _mission_cfg()
    clearance = 2.0 * cfg.exploration.costmap.lethal_m  # the narrowest passage the planner keeps open
    door = clearance + (0.1 if wider else -0.1)
    world = _two_rooms(door)
    goal = np.array([[6.0, 2.0]])
    m, res = run_mission(world, cfg, default_model(), world.start_xyz_yaw, 1, 40.0 if wider else 20.0, goal)  # type: ignore[arg-type]
    assert res.collision is None
    crossed = bool(np.any(res.positions_m[:, 0] > 4.3))
    if wider:
        assert m.ended == "complete" and crossed, m.reason
    else:
        assert not crossed and m.ended != "complete"
