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


# ----------------------------------------------------------------- backing off, facing the path (office-5 s2)


def _door_scan(pos: tuple[float, float], yaw: float) -> tuple[np.ndarray, World]:
    """The scan (1081 beams over 270 deg) from ``pos`` heading ``yaw`` in a 0.74 m door of a 0.12 m wall along x
    (jambs x < 1.19 and x > 1.93, y in [5.77, 5.89]): the door ``office-5`` seed 2 collided in."""
    world = World(
        "door",
        (_box(-1.0, 5.766, 1.193, 5.889, "west"), _box(1.930, 5.766, 4.0, 5.889, "east")),
        0.0,
        2.5,
        (1.6, 5.87, 1.0, yaw),
    )
    index = RaycastIndex.build(world)
    a = ANGLES + yaw
    r = cast_rays(index, [pos[0], pos[1], 1.0], np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)]), 30.0)
    return np.asarray(r, dtype=np.float64), world


def _clearance_to_jambs(p: np.ndarray) -> float:
    """The least distance (m) of a point to the two jambs of :func:`_door_scan`'s door."""
    out = math.inf
    for x0, x1 in ((-1.0, 1.193), (1.930, 4.0)):
        dx = max(x0 - p[0], 0.0, p[0] - x1)
        dy = max(5.766 - p[1], 0.0, p[1] - 5.889)
        out = min(out, math.hypot(dx, dy))
    return out


def test_a_backoff_in_a_door_goes_where_the_scan_is_clearest_not_at_the_other_jamb() -> None:
    from hoverfly.planning.reactive import backoff_step_ranges

    # 0.337 m from the east jamb, 0.40 m from the west one, heading 125 deg: a 1 cm noisy return reads 0.29 m.
    pos, yaw = np.array([1.593, 5.857]), math.radians(125.0)
    r, _ = _door_scan((pos[0], pos[1]), yaw)
    r = r.copy()
    r[np.argmin(r)] -= 0.04
    d = check_motion_ranges(r, ANGLES, [0.0, 0.0], CFG)
    assert d.too_close
    length = CFG.safety_radius_m + 0.1 - d.min_range_m
    c, s = math.cos(yaw), math.sin(yaw)
    to_world = np.array([[c, -s], [s, c]])
    old_end = pos + to_world @ (d.sidestep_body * length)
    new_end = pos + to_world @ backoff_step_ranges(r, ANGLES, length)
    # The sidestep sees only the returns inside the radius (the east jamb) and pushes at the west one: the
    # back-off ends nearer a jamb than it started (0.297 m from the west one; the body's radius is 0.28 m).
    assert _clearance_to_jambs(old_end) < _clearance_to_jambs(pos) - 0.03
    # The clearest step gains clearance from both jambs (out of the door along its axis).
    assert _clearance_to_jambs(new_end) > _clearance_to_jambs(pos) + 0.01
    assert np.hypot(*(new_end - pos)) == pytest.approx(length)


def test_a_backoff_is_never_into_the_blind_sector_and_none_when_nothing_gains() -> None:
    from hoverfly.planning.reactive import backoff_step_ranges

    # A wall 0.25 m ahead: back off, but behind the laser is unknown: the step stays 20 deg inside its span.
    step = backoff_step_ranges(_wall(0.25, 0), ANGLES, 0.15)
    assert np.hypot(*step) == pytest.approx(0.15)
    assert abs(math.atan2(step[1], step[0])) <= 0.75 * math.pi - 0.35 + 1e-9
    assert step[0] < 0.0  # away from the wall
    # Boxed in a 0.5 m tube around the vehicle (every beam 0.25 m): no step gains clearance.
    assert np.all(backoff_step_ranges(np.full(1081, 0.25), ANGLES, 0.15) == 0.0)


def test_the_follower_faces_the_path_not_a_millimetre_leg_to_it() -> None:
    from hoverfly.control.reference import PathReference, PathReferenceConfig

    # The path goes to -y; the vehicle, heading +x, is 2 mm off it: the path taken up from the vehicle starts
    # with a 2 mm leg pointing at +120 deg.  It turns first (turn_first_rad) at 1 rad/s.
    leg = 0.002 * np.array([math.cos(math.radians(120.0)), math.sin(math.radians(120.0))])
    wp = np.array([[0.0, 0.0, 1.0], [leg[0], leg[1], 1.0], [leg[0], leg[1] - 2.0, 1.0]])
    yaws = {}
    for la in (0.0, 0.2):
        cfg = PathReferenceConfig(
            cruise_speed_mps=0.5, max_lead_m=0.3, yaw_rate_max_radps=1.0, turn_first_rad=1.0, face_lookahead_m=la
        )
        ref = PathReference(wp, cfg, 0.0)
        for k in range(51):  # 0.5 s at 100 Hz, the vehicle where it is
            sp = ref.update(0.01 * k, np.array([0.0, 0.0, 1.0]))
        yaws[la] = sp.yaw_rad
    # Facing the path: it turns towards -90 deg; facing the tangent it turned the other way, towards the leg.
    assert yaws[0.2] == pytest.approx(-0.5, abs=0.02)
    assert yaws[0.0] > 0.0


def _hover_in_a_door(clearest: bool) -> tuple[float, float, str | None, int, int]:
    """Hover (held by the operator) in a 0.72 m door of a closed room, 0.32 m from one jamb and 0.40 m from the
    other, heading 125 deg, for 8 s: the returns of the near jamb read inside the 0.30 m radius now and then,
    and each time the vehicle backs off.  Returns the truth's clearance to the jambs at the start and its
    least over the flight (m), the collision, the back-offs and the back-offs a stop ended."""
    from hoverfly.pipelines.fly import default_model
    from hoverfly.runtime.mission import Mission
    from hoverfly.sim.simulate import simulate_flight

    west_x = 1.930 - 0.72
    walls = (
        _box(-1.0, 5.766, west_x, 5.889, "west"),
        _box(1.930, 5.766, 4.0, 5.889, "east"),
        _box(-1.2, 3.6, 4.2, 3.8, "s"),
        _box(-1.2, 7.8, 4.2, 8.0, "n"),
        _box(-1.2, 3.6, -1.0, 8.0, "w"),
        _box(4.0, 3.6, 4.2, 8.0, "e"),
        _box(0.3, 4.5, 0.6, 4.8, "pillar"),
    )
    world = World("door_room", walls, 0.0, 2.5, (1.930 - 0.32, 5.83, 1.0, math.radians(125.0)))
    cfg = _mission_cfg(backoff_clearest=clearest)
    m = Mission(cfg, default_model(), world.start_xyz_yaw, max_duration_s=8.0)  # type: ignore[arg-type]
    m.send("hold")
    m.send("no-explore")
    res = simulate_flight(world, cfg.sim, None, 8.0, 1, world.start_xyz_yaw, onboard=m, stop_when=m.stop)

    def clearance(p: np.ndarray) -> float:
        out = math.inf
        for x0, x1 in ((-1.0, west_x), (1.930, 4.0)):
            dx = max(x0 - p[0], 0.0, p[0] - x1)
            dy = max(5.766 - p[1], 0.0, p[1] - 5.889)
            out = min(out, math.hypot(dx, dy))
        return out

    c = [clearance(p) for p in res.positions_m]
    hit = None if res.collision is None else res.collision.what
    return c[0], min(c), hit, m.log.reactive_backoffs, m.log.reactive_backoffs_ended


def test_a_backoff_in_a_door_keeps_its_clearance_and_one_that_meets_the_other_jamb_ends() -> None:
    # To where the scan is clearest: out of the door, never nearer a jamb than at the start.
    start, least, hit, backoffs, _ = _hover_in_a_door(clearest=True)
    assert hit is None and backoffs >= 1
    assert least >= start - 0.005
    # Along sidestep_body (the near jamb's returns only) it backs off at the other jamb, 0.40 m away; the motion
    # check sees that jamb in its way and the back-off ends there, 2 cm beyond the body (0.28 m) at least.
    # (Not ended, the vehicle came to 0.288 m of the jamb.)
    start, least, hit, backoffs, ended = _hover_in_a_door(clearest=False)
    assert hit is None and backoffs >= 1 and ended >= 1
    assert least > 0.30


def test_a_backoff_sideways_is_flown_without_turning_first() -> None:
    # Held 0.31 m from a wall on its left, heading along it: the back-off is to the right, 90 deg off the
    # heading.  Turning first to face it (turn_first_rad 1 rad) the vehicle drifted on into the wall meanwhile
    # (lab-1 seed 2); a back-off keeps the heading and goes at once.
    from hoverfly.pipelines.fly import default_model
    from hoverfly.runtime.mission import Mission
    from hoverfly.sim.simulate import simulate_flight

    walls = (
        _box(-1.2, 3.6, 4.2, 3.8, "s"),
        _box(-1.2, 7.8, 4.2, 8.0, "n"),
        _box(-1.2, 3.6, -1.0, 8.0, "w"),
        _box(4.0, 3.6, 4.2, 8.0, "e"),
        _box(0.3, 4.5, 0.6, 4.8, "pillar"),
        _box(1.0, 5.766, 4.0, 5.889, "wall"),
    )
    world = World("wall_room", walls, 0.0, 2.5, (2.5, 5.766 - 0.31, 1.0, 0.0))
    cfg = _mission_cfg()
    m = Mission(cfg, default_model(), world.start_xyz_yaw, max_duration_s=6.0)  # type: ignore[arg-type]
    m.send("hold")
    m.send("no-explore")
    res = simulate_flight(world, cfg.sim, None, 6.0, 1, world.start_xyz_yaw, onboard=m, stop_when=m.stop)
    gap = 5.766 - res.positions_m[:, 1]
    assert res.collision is None and m.log.reactive_backoffs >= 1
    assert float(np.max(np.abs(res.rpy_rad[:, 2]))) < 0.2  # no turn
    assert float(gap.min()) >= 0.31 - 0.005 and float(gap[-1]) > 0.35  # backed off, never nearer
