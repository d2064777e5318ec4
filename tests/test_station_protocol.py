"""The station protocol: every message round-trips exactly; bad messages are refused with the reason;
the station's map state answers goals as the planner would."""

from __future__ import annotations

import dataclasses
import json
import math
import typing
import zlib

import numpy as np
import pytest

from hoverfly.station import protocol as P
from hoverfly.station.state import StationState


def _example(hint: typing.Any, rng: np.random.Generator) -> typing.Any:
    """A random value of the type ``hint`` (a message field's)."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, __import__("types").UnionType):
        rest = [a for a in args if a is not type(None)]
        return None if rng.random() < 0.3 else _example(rest[0], rng)
    if hint is bool:
        return bool(rng.random() < 0.5)
    if hint is int:
        return int(rng.integers(-5, 1000))
    if hint is float:
        return float(np.round(rng.normal(0, 10), 3))
    if hint is str:
        return "".join(rng.choice(list("abc xyz:é→"), size=int(rng.integers(0, 12))))
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_example(args[0], rng) for _ in range(int(rng.integers(0, 5))))
        return tuple(_example(a, rng) for a in args)
    if dataclasses.is_dataclass(hint):
        return _random(hint, rng)
    raise AssertionError(hint)


def _random(cls: typing.Any, rng: np.random.Generator) -> typing.Any:
    hints = typing.get_type_hints(cls)
    return cls(**{f.name: _example(hints[f.name], rng) for f in dataclasses.fields(cls)})


@pytest.mark.parametrize("name", sorted(P.MESSAGE_TYPES))
def test_every_message_round_trips_through_json(name: str) -> None:
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for _ in range(20):
        msg = _random(P.MESSAGE_TYPES[name], rng)
        text = P.encode(msg)
        data = json.loads(text)
        assert data["v"] == P.PROTOCOL_VERSION and data["type"] == name
        assert P.decode(text) == msg
        assert P.decode(text.encode()) == msg


def test_bad_messages_are_refused_with_the_reason() -> None:
    good = json.loads(P.encode(P.GoalCommand(3, 1.0, 2.0)))
    cases = [
        ({**good, "v": 2}, "version 2"),
        ({k: v for k, v in good.items() if k != "v"}, "version None"),
        ({**good, "type": "teleport"}, "message type 'teleport'"),
        ({k: v for k, v in good.items() if k != "x_m"}, "missing field 'x_m'"),
        ({**good, "z_m": 1.0}, r"unknown field\(s\) \['z_m'\]"),
        ({**good, "x_m": "1"}, "goal.x_m: expected a finite number"),
        ({**good, "id": 1.5}, "goal.id: expected an integer"),
        ({**good, "id": True}, "goal.id: expected an integer"),
    ]
    for data, match in cases:
        with pytest.raises(P.ProtocolError, match=match):
            P.decode(json.dumps(data))
    with pytest.raises(P.ProtocolError, match="not JSON"):
        P.decode("{nope")
    with pytest.raises(P.ProtocolError, match="expected a JSON object"):
        P.decode("[1, 2]")
    trail = json.loads(P.encode(P.Trail(0, 0, ((1.0, 2.0),))))
    with pytest.raises(P.ProtocolError, match=r"trail.xy_m\[0\]: expected 2 values"):
        P.decode(json.dumps({**trail, "xy_m": [[1.0, 2.0, 3.0]]}))
    with pytest.raises(ValueError):
        P.encode(P.GoalCommand(1, math.nan, 0.0))  # NaN is not JSON: a bug on the sender's side


def test_tiles_round_trip_at_one_byte_per_cell() -> None:
    rng = np.random.default_rng(0)
    lo = rng.uniform(-3.5, 3.5, size=(64, 64)).astype(np.float32)
    lo[:10] = 0.0  # never touched: unknown
    t = P.encode_tile(-2, 5, lo)
    cells = P.decode_tile(t, 64)
    p = 1.0 / (1.0 + np.exp(-lo.astype(np.float64)))
    assert cells.shape == (64, 64) and cells.dtype == np.uint8
    assert np.abs(cells / 255.0 - p).max() <= 0.5 / 255.0 + 1e-6
    assert np.all(cells[:10] == 128)
    # A mostly unknown tile is small on the wire.
    empty = P.encode_tile(0, 0, np.zeros((64, 64), np.float32))
    assert len(empty.cells_b64) < 100
    with pytest.raises(P.ProtocolError, match="expected 32"):
        P.decode_tile(t, 32)
    with pytest.raises(P.ProtocolError, match="not base64"):
        P.decode_tile(P.Tile(0, 0, "!!!"), 64)


def test_scan_points_round_trip_to_the_centimetre() -> None:
    rng = np.random.default_rng(1)
    origin = (250.0, -40.0)  # far from the map origin: points travel relative to the laser
    pts = np.column_stack([rng.uniform(-30, 30, (540, 2)) + origin, rng.uniform(0.5, 1.5, 540)])
    text = P.encode_points(pts, origin)
    assert len(text) == 4 * (540 * 6 // 3)  # 6 bytes a point, base64
    back = P.decode_points(text, origin)
    assert back.shape == (540, 3) and np.abs(back - pts).max() <= 0.005 + 1e-9
    assert P.decode_points(P.encode_points(np.zeros((0, 3)), origin), origin).shape == (0, 3)
    with pytest.raises(P.ProtocolError, match="whole number"):
        P.decode_points("AAAA", origin)
    with pytest.raises(P.ProtocolError, match="not base64"):
        P.decode_points("@@", origin)


def _room_state() -> StationState:
    """A 6 x 4 m room mapped free, walls occupied, the world east of x = 6 m unknown, anchored at (0, 0)."""
    n, res = 64, 0.1
    info = P.MissionInfo(1, "room", 0, (1.0, 1.0, 0.0), res, n, (0.0, 0.0), 0.65, 0.25, 0.35, 1.0, 1.0)
    lo = np.zeros((2 * n, 2 * n), np.float32)  # rows: y from 0 to 12.8 m, cols: x
    lo[0:40, 0:60] = -3.0  # free: x < 6 m, y < 4 m
    lo[0:40, 30] = 3.0  # a wall along x = 3.05 m
    lo[40, 0:60] = 3.0  # the north wall at y = 4.05 m
    tiles = tuple(P.encode_tile(r, c, lo[r * n : (r + 1) * n, c * n : (c + 1) * n]) for r in range(2) for c in range(2))
    s = StationState()
    assert s.goal_refusal(1.0, 1.0) == "no map yet"
    s.apply(info)
    s.apply(P.MapUpdate(1, 0, 1.0, (0.0, 0.0, 8.0, 4.2), tiles, True))
    return s


def test_goals_are_checked_against_the_station_map() -> None:
    s = _room_state()
    assert s.goal_refusal(1.5, 2.0) is None
    assert s.goal_refusal(6.4, 2.0) is None  # unknown, but 0.4 m from a free cell: the mission snaps it
    why = s.goal_refusal(9.0, 2.0)
    assert why is not None and "outside the map" in why and "x 0.0 to 8.0 m" in why
    why = s.goal_refusal(3.0, 2.0)
    assert why is not None and "in an obstacle" in why and "0.35 m" in why
    why = s.goal_refusal(3.3, 2.0)  # 0.25 m from the wall's centre: inside the vehicle's radius
    assert why is not None and "in an obstacle" in why
    assert s.goal_refusal(3.5, 2.0) is None
    why = s.goal_refusal(7.5, 2.0)
    assert why is not None and "unexplored" in why
    assert s.goal_refusal(math.nan, 0.0) == "the goal is not a finite position"


def test_a_reconnecting_browser_gets_the_whole_current_state() -> None:
    s = _room_state()
    s.apply(P.Trail(1, 0, ((1.0, 1.0), (1.1, 1.0))))
    s.apply(P.Trail(1, 2, ((1.2, 1.0),)))
    s.apply(P.Trail(1, 5, ((9.0, 9.0),)))  # a gap: not appended
    s.apply(P.Trail(7, 3, ((9.0, 9.0),)))  # another mission's: ignored
    state = P.VehicleState(1, 2.0, (1.2, 1.0, 1.0), 0.0, (0.0, 0.0, 0.0), (1e-4, 0.0, 1e-4), 0.01)
    s.apply(state)
    msgs = s.messages()
    assert isinstance(msgs[0], P.MissionInfo)
    m = msgs[1]
    assert isinstance(m, P.MapUpdate) and m.reset and len(m.tiles) == 4
    t = msgs[2]
    assert isinstance(t, P.Trail) and t.start == 0 and t.xy_m == ((1.0, 1.0), (1.1, 1.0), (1.2, 1.0))
    assert msgs[3] == state
    # A new mission starts from nothing.
    s.apply(dataclasses.replace(s.info, mission_id=2))  # type: ignore[type-var]
    assert [type(x) for x in s.messages()] == [P.MissionInfo, P.Trail] and not s.tiles
