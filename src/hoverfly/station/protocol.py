"""The one protocol between a vehicle (the simulated mission, later a real one) and the ground station.

Every message is a frozen dataclass here; on the wire it is one JSON object (one WebSocket text
frame) ``{"v": PROTOCOL_VERSION, "type": "<name>", ...fields}``.  :func:`encode` and :func:`decode`
are exact inverses for every message (the tests round-trip each one); :func:`decode` refuses another
version, an unknown type, a missing or unknown field and a value of the wrong type, with a
:class:`ProtocolError` that names the message and the field.  A change of any message's fields
bumps :data:`PROTOCOL_VERSION`.

Vehicle -> station (telemetry): :class:`MissionInfo` once per mission, then :class:`MapUpdate` (only
the tiles that changed since the last one; ``reset`` when the map was rebuilt), :class:`Trail` (new
points of the estimated path), :class:`VehicleState`, :class:`ScanView`, :class:`PlanView` and
:class:`Status`.  Station -> page: the same, plus :class:`Welcome` on connecting and
:class:`CommandResult` for each command.  Page -> station -> vehicle: :class:`GoalCommand`,
:class:`ClearGoals`, :class:`SetExploring`, :class:`Hold`, :class:`Land` and :class:`NewMission`.

Units are in the field names; frames: the map (world x-y) frame of the vehicle's estimate, angles in
radians.  Scan points: (N, 3) int16 little-endian centimetres, (x, y) relative to the laser's position
and z absolute, base64-encoded (:func:`encode_points`).  Map tiles: ``tile_cells`` x ``tile_cells``
cells, tile (row, col) covering global cells [row * tile_cells, (row + 1) * tile_cells) in y from
``anchor_xy_m`` (and likewise in x), each cell
one byte round(255 * p(occupied)) (so 128 is unknown), row-major with the row index growing with y,
deflated (zlib) and base64-encoded in ``cells_b64``.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import types
import typing
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

PROTOCOL_VERSION = 1

XY = tuple[float, float]


class ProtocolError(ValueError):
    """A message that does not follow the protocol (wrong version, type, field or value)."""


# --- vehicle -> station ------------------------------------------------------------------------------


@dataclass(frozen=True)
class MissionInfo:
    """A new mission: its world, seed and start, the map's tiling and classification, and its pacing
    (``speed``: simulated seconds per wall second, 0 = as fast as the computer flies it)."""

    mission_id: int
    world: str
    seed: int
    start_xyt: tuple[float, float, float]
    resolution_m: float
    tile_cells: int
    anchor_xy_m: XY
    occ_threshold: float
    free_threshold: float
    lethal_radius_m: float
    goal_snap_m: float
    speed: float


@dataclass(frozen=True)
class Tile:
    """One map tile (module docstring: layout and encoding)."""

    row: int
    col: int
    cells_b64: str


@dataclass(frozen=True)
class MapUpdate:
    """The tiles changed since the previous update; ``extent_xy_m`` (x_min, y_min, x_max, y_max) of the
    cells mapped so far; ``reset``: drop every tile held before these."""

    mission_id: int
    seq: int
    t_s: float
    extent_xy_m: tuple[float, float, float, float]
    tiles: tuple[Tile, ...]
    reset: bool = False


@dataclass(frozen=True)
class Trail:
    """Points of the estimated path from index ``start`` on (a receiver holding fewer drops nothing:
    it asks for the state again)."""

    mission_id: int
    start: int
    xy_m: tuple[XY, ...]


@dataclass(frozen=True)
class VehicleState:
    """The onboard estimate at ``t_s``: position, yaw, velocity, and the covariance of (x, y) in m^2
    as (xx, xy, yy) and the yaw's std."""

    mission_id: int
    t_s: float
    position_m: tuple[float, float, float]
    yaw_rad: float
    velocity_mps: tuple[float, float, float]
    cov_xy_m2: tuple[float, float, float]
    std_yaw_rad: float


@dataclass(frozen=True)
class ScanView:
    """The latest scan: its stamp, the wall clock (s since the epoch) when the vehicle's stack received
    it (for the scan-to-screen latency), whether the scan matcher placed it, the laser pose it is drawn
    from, and its returns in the world frame (3D: the scan plane tilts with the vehicle), packed by
    :func:`encode_points` relative to the laser's (x, y) (a thousand numbers as JSON text cost the
    sender ten times more)."""

    mission_id: int
    t_s: float
    wall_s: float
    ok: bool
    laser_pose_xyt: tuple[float, float, float]
    points_b64: str


@dataclass(frozen=True)
class Frontier:
    """A frontier region the explorer scored: its centroid and size, its best candidate goal pose, score."""

    centroid_xy_m: XY
    size_cells: int
    goal_xyt: tuple[float, float, float]
    score: float


@dataclass(frozen=True)
class PlanView:
    """What the high level is doing: the path being flown, the goal it leads to (None: hovering), the
    operator goals still queued (the first is the current one), and the frontiers last scored."""

    mission_id: int
    t_s: float
    path_xy_m: tuple[XY, ...]
    goal_xy_m: XY | None
    queued_goals_xy_m: tuple[XY, ...]
    frontiers: tuple[Frontier, ...]


@dataclass(frozen=True)
class Status:
    """The status panel.  ``mode``: what the vehicle does ("exploring", "goal 2 of 3", "holding",
    "hovering", "ended"); ``ended``/``reason``: how it ended or "" while flying; SLAM: where it runs
    ("worker", "inline" or "off"), scans processed, the last result's latency, corrections applied and
    skipped, the last SLAM-versus-filter disagreement; scan matches placed and failed (and the current
    run of failures); ``faults``: what went wrong so far, one line each; ``realtime_factor``: simulated
    over wall seconds over the last few seconds; ``dropped``: telemetry messages dropped because the
    station's queue was full."""

    mission_id: int
    t_s: float
    mode: str
    ended: str
    reason: str
    exploring: bool
    held: bool
    slam: str
    slam_processed: int
    slam_latency_s: float | None
    corrections_applied: int
    corrections_skipped: int
    slam_disagreement_m: float | None
    matches_ok: int
    matches_failed: int
    failed_run: int
    reactive_stops: int
    decision: str
    faults: tuple[str, ...]
    realtime_factor: float | None
    dropped: int


# --- station -> page ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Welcome:
    """Sent first on every connection: the protocol version, whether this connection may send
    commands (it presented the session token), and the worlds a new mission may be started in."""

    protocol: int
    can_control: bool
    worlds: tuple[str, ...]


@dataclass(frozen=True)
class CommandResult:
    """The answer to the command ``id``: accepted, or refused with the reason."""

    id: int
    accepted: bool
    reason: str


# --- page -> station -> vehicle ------------------------------------------------------------------------


@dataclass(frozen=True)
class GoalCommand:
    """Fly to (x_m, y_m) after the goals already queued (before exploring)."""

    id: int
    x_m: float
    y_m: float


@dataclass(frozen=True)
class ClearGoals:
    id: int


@dataclass(frozen=True)
class SetExploring:
    id: int
    on: bool


@dataclass(frozen=True)
class Hold:
    """Stop and hover where it is (``on``), or go on (not ``on``)."""

    id: int
    on: bool


@dataclass(frozen=True)
class Land:
    id: int


@dataclass(frozen=True)
class NewMission:
    """End the current mission and start one in ``world`` (a name from :class:`Welcome`) with ``seed``."""

    id: int
    world: str
    seed: int


Telemetry = MissionInfo | MapUpdate | Trail | VehicleState | ScanView | PlanView | Status
Command = GoalCommand | ClearGoals | SetExploring | Hold | Land | NewMission
Message = Telemetry | Welcome | CommandResult | Command

MESSAGE_TYPES: dict[str, type[Any]] = {
    "mission_info": MissionInfo,
    "map_update": MapUpdate,
    "trail": Trail,
    "vehicle_state": VehicleState,
    "scan": ScanView,
    "plan": PlanView,
    "status": Status,
    "welcome": Welcome,
    "command_result": CommandResult,
    "goal": GoalCommand,
    "clear_goals": ClearGoals,
    "set_exploring": SetExploring,
    "hold": Hold,
    "land": Land,
    "new_mission": NewMission,
}
TYPE_NAMES: dict[type[Any], str] = {cls: name for name, cls in MESSAGE_TYPES.items()}
COMMAND_TYPES = (GoalCommand, ClearGoals, SetExploring, Hold, Land, NewMission)


# --- JSON ----------------------------------------------------------------------------------------------


_SCALARS = (int, float, str, bool, type(None))


def _plain(v: Any) -> Any:
    if type(v) in _SCALARS:
        return v
    if isinstance(v, tuple):
        # json writes tuples as arrays: only tuples of records need converting (message tuples are homogeneous).
        if not v or type(v[0]) in _SCALARS or (type(v[0]) is tuple and (not v[0] or type(v[0][0]) in _SCALARS)):
            return v
        return [_plain(x) for x in v]
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def to_json_dict(msg: Message) -> dict[str, Any]:
    """The message as the JSON object it is sent as (version and type first)."""
    name = TYPE_NAMES.get(type(msg))
    if name is None:
        raise ProtocolError(f"{type(msg).__name__}: not a protocol message")
    out = _plain(msg)
    assert isinstance(out, dict)
    return {"v": PROTOCOL_VERSION, "type": name, **out}


def encode(msg: Message) -> str:
    """One message as compact JSON (a NaN or inf anywhere is a bug: ValueError)."""
    return json.dumps(to_json_dict(msg), separators=(",", ":"), allow_nan=False)


_HINTS: dict[type[Any], dict[str, Any]] = {}


def _hints(cls: type[Any]) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _value(hint: Any, v: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if isinstance(hint, types.UnionType) or origin is typing.Union:
        args = typing.get_args(hint)
        if v is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        return _value(rest[0], v, where)
    if hint is bool:
        if not isinstance(v, bool):
            raise ProtocolError(f"{where}: expected true or false, got {v!r}")
        return v
    if hint is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ProtocolError(f"{where}: expected an integer, got {v!r}")
        return v
    if hint is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ProtocolError(f"{where}: expected a finite number, got {v!r}")
        return float(v)
    if hint is str:
        if not isinstance(v, str):
            raise ProtocolError(f"{where}: expected a string, got {v!r}")
        return v
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(v, list):
            raise ProtocolError(f"{where}: expected a list, got {v!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(args[0], x, f"{where}[{i}]") for i, x in enumerate(v))
        if len(v) != len(args):
            raise ProtocolError(f"{where}: expected {len(args)} values, got {len(v)}")
        return tuple(_value(a, x, f"{where}[{i}]") for i, (a, x) in enumerate(zip(args, v, strict=True)))
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _build(hint, v, where)
    raise ProtocolError(f"{where}: no decoder for {hint!r}")  # a bug in this module, not in the message


def _build(cls: type[Any], data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise ProtocolError(f"{where}: expected an object, got {data!r}")
    hints = _hints(cls)
    fields = dataclasses.fields(cls)
    names = {f.name for f in fields}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ProtocolError(f"{where}: unknown field(s) {unknown}")
    kwargs = {}
    for f in fields:
        if f.name not in data:
            if f.default is dataclasses.MISSING:
                raise ProtocolError(f"{where}: missing field {f.name!r}")
            continue
        kwargs[f.name] = _value(hints[f.name], data[f.name], f"{where}.{f.name}")
    return cls(**kwargs)


def from_json_dict(data: Any) -> Message:
    """The message of a parsed JSON object (see :func:`decode`)."""
    if not isinstance(data, dict):
        raise ProtocolError(f"expected a JSON object, got {type(data).__name__}")
    body = dict(data)
    v = body.pop("v", None)
    if v != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {v!r}: this station speaks version {PROTOCOL_VERSION}")
    name = body.pop("type", None)
    cls = MESSAGE_TYPES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ProtocolError(f"message type {name!r}: not one of {sorted(MESSAGE_TYPES)}")
    msg: Message = _build(cls, body, name)
    return msg


def decode(text: str | bytes) -> Message:
    """The message of one JSON text; :class:`ProtocolError` for anything else."""
    try:
        data = json.loads(text)
    except (ValueError, UnicodeDecodeError) as e:
        raise ProtocolError(f"not JSON: {e}") from None
    return from_json_dict(data)


# --- map tiles -----------------------------------------------------------------------------------------


def tile_bytes(log_odds: NDArray[np.float32]) -> NDArray[np.uint8]:
    """One byte per cell: round(255 p(occupied)) of a log-odds tile (rows growing with y)."""
    p = 1.0 / (1.0 + np.exp(-np.asarray(log_odds, dtype=np.float32)))
    return np.asarray(np.rint(255.0 * p), dtype=np.uint8)


def encode_tile(row: int, col: int, log_odds: NDArray[np.float32]) -> Tile:
    """A :class:`Tile` of a square log-odds tile."""
    raw = np.ascontiguousarray(tile_bytes(log_odds)).tobytes()
    return Tile(int(row), int(col), base64.b64encode(zlib.compress(raw, 6)).decode("ascii"))


def decode_tile(tile: Tile, tile_cells: int) -> NDArray[np.uint8]:
    """The (tile_cells, tile_cells) bytes of a :class:`Tile`; ProtocolError if they do not fit."""
    try:
        raw = zlib.decompress(base64.b64decode(tile.cells_b64, validate=True))
    except (ValueError, zlib.error) as e:
        raise ProtocolError(f"tile ({tile.row}, {tile.col}): cells_b64 is not base64 of zlib data: {e}") from None
    if len(raw) != tile_cells * tile_cells:
        raise ProtocolError(f"tile ({tile.row}, {tile.col}): {len(raw)} bytes, expected {tile_cells}^2")
    return np.frombuffer(raw, dtype=np.uint8).reshape(tile_cells, tile_cells)


# --- scan points ---------------------------------------------------------------------------------------


def encode_points(points_m: NDArray[np.float64], origin_xy_m: tuple[float, float]) -> str:
    """World points (N, 3) m as base64 of int16 centimetres, (x, y) relative to ``origin_xy_m`` (within
    327 m of it; farther points are clipped)."""
    p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3) - np.array([origin_xy_m[0], origin_xy_m[1], 0.0])
    cm = np.clip(np.rint(100.0 * p), -32768, 32767).astype("<i2")
    return base64.b64encode(cm.tobytes()).decode("ascii")


def decode_points(points_b64: str, origin_xy_m: tuple[float, float]) -> NDArray[np.float64]:
    """The world points (N, 3) m of :func:`encode_points`; ProtocolError if the text does not fit."""
    try:
        raw = base64.b64decode(points_b64, validate=True)
    except ValueError as e:
        raise ProtocolError(f"scan points: not base64: {e}") from None
    if len(raw) % 6:
        raise ProtocolError(f"scan points: {len(raw)} bytes, not a whole number of (x, y, z) int16 triples")
    p = np.frombuffer(raw, dtype="<i2").reshape(-1, 3).astype(np.float64) / 100.0
    return p + np.array([origin_xy_m[0], origin_xy_m[1], 0.0])
