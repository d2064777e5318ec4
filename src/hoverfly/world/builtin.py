"""Built-in indoor worlds, modelled on the environments of Bachrach, He and Roy,
"Autonomous Flight in Unknown Indoor Environments" (paper §5):

* ``room``: a closed 8 x 6 m room whose walls are always in laser range (§5.2, EKF test);
* ``lobby``: a large open atrium with angled walls and columns, like the first floor of
  MIT's Stata Center (§5.4, Figure 7a), where sight lines exceed the laser's 30 m range;
* ``lab``: a cluttered 20 x 15 m lab (Figure 7b) whose desks, chairs, shelves and plants
  make the laser's slice change with flight height;
* ``hallways``: an office floor with a ring corridor around a core of rooms (Figure 7c).

Every world is deterministic (built from fixed numbers, no randomness), closed by an outer
wall from floor to ceiling, and declares a start pose in free space at 1.0 m height.
Units are metres and radians; the world frame has z up.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from hoverfly.world.model import Prism, World, WorldError

FloatArray = NDArray[np.float64]

BUILTIN_WORLDS: dict[str, str] = {
    "room": "closed 8 x 6 m room, 2.7 m ceiling, a table, a bookshelf and a cabinet; walls always within laser range",
    "lobby": "56 x 33 m open atrium with angled walls, columns, benches, kiosks and planters; 4 m ceiling",
    "lab": "cluttered 20 x 15 m lab: desks, chairs, shelves and cabinets of several heights, plants, robots",
    "hallways": "44 x 28 m office floor: 96 m ring corridor, 2 m wide, around a core of rooms, with door openings",
}

START_HEIGHT_M = 1.0

# ---------------------------------------------------------------- building blocks


def _ring_walls(
    centreline_xy: Sequence[tuple[float, float]], thickness_m: float, z0: float, z1: float, name: str
) -> list[Prism]:
    """A closed wall along a simple polygon's edges, one mitred quadrilateral per edge.

    The wall is centred on the polygon; mitred corners leave no gap, so no ray can pass
    from the inside to the outside.  Vertices may go either way round.
    """
    v = np.asarray(centreline_xy, dtype=np.float64)
    area = 0.5 * float(np.dot(v[:, 0], np.roll(v[:, 1], -1)) - np.dot(np.roll(v[:, 0], -1), v[:, 1]))
    if area < 0:
        v = v[::-1].copy()
    d = np.roll(v, -1, axis=0) - v
    d /= np.linalg.norm(d, axis=1)[:, None]
    n = np.column_stack([-d[:, 1], d[:, 0]])  # left normal: points inside for counter-clockwise
    n_prev = np.roll(n, 1, axis=0)
    m = n_prev + n
    m /= np.linalg.norm(m, axis=1)[:, None]
    scale = 0.5 * thickness_m / np.sum(m * n, axis=1)
    inner = v + m * scale[:, None]
    outer = v - m * scale[:, None]
    k = len(v)
    return [
        Prism(
            np.array([outer[i], outer[(i + 1) % k], inner[(i + 1) % k], inner[i]]),
            z0,
            z1,
            "wall",
            f"{name}_{i}",
        )
        for i in range(k)
    ]


def _line_wall(
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    thickness_m: float,
    z0: float,
    z1: float,
    name: str,
    doors: Sequence[float] = (),
    door_width_m: float = 0.9,
) -> list[Prism]:
    """An axis-aligned straight wall from (x0, y0) to (x1, y1), with door gaps.

    ``doors`` are the door centres along the wall (x for a wall along x, y for one along y).
    The wall runs thickness/2 past each end so that walls meeting at a corner close it.
    """
    h = 0.5 * thickness_m
    along_x = y0 == y1
    if not along_x and x0 != x1:
        raise WorldError(f"wall {name!r}: _line_wall needs an axis-aligned segment")
    a0, a1 = (min(x0, x1), max(x0, x1)) if along_x else (min(y0, y1), max(y0, y1))
    cuts = [a0 - h]
    for c in sorted(doors):
        cuts += [c - 0.5 * door_width_m, c + 0.5 * door_width_m]
    cuts.append(a1 + h)
    prisms = []
    for j in range(0, len(cuts), 2):
        s0, s1 = cuts[j], cuts[j + 1]
        if s1 - s0 < 1e-6:
            continue
        label = f"{name}_{j // 2}" if doors else name
        if along_x:
            prisms.append(Prism.box(s0, y0 - h, s1, y0 + h, z0, z1, "wall", label))
        else:
            prisms.append(Prism.box(x0 - h, s0, x0 + h, s1, z0, z1, "wall", label))
    return prisms


def _rotated_box(
    cx: float, cy: float, length_m: float, width_m: float, yaw_deg: float, z0: float, z1: float, kind: str, name: str
) -> Prism:
    """A box of ``length_m`` along its own x and ``width_m`` along its y, centred at (cx, cy), turned yaw_deg."""
    c = math.cos(math.radians(yaw_deg))
    s = math.sin(math.radians(yaw_deg))
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * [0.5 * length_m, 0.5 * width_m]
    rot = np.array([[c, -s], [s, c]])
    return Prism(local @ rot.T + [cx, cy], z0, z1, kind, name)


def _table(
    x0: float, y0: float, x1: float, y1: float, top_z_m: float, name: str, kind: str = "desk", top_m: float = 0.03
) -> list[Prism]:
    """A table: a thin top at [top_z_m - top_m, top_z_m] on four 5 cm legs."""
    leg = 0.05
    inset = 0.04
    parts = [Prism.box(x0, y0, x1, y1, top_z_m - top_m, top_z_m, kind, f"{name}_top")]
    for i, (lx, ly) in enumerate(
        [
            (x0 + inset, y0 + inset),
            (x1 - inset - leg, y0 + inset),
            (x1 - inset - leg, y1 - inset - leg),
            (x0 + inset, y1 - inset - leg),
        ]
    ):
        parts.append(Prism.box(lx, ly, lx + leg, ly + leg, 0.0, top_z_m - top_m, "leg", f"{name}_leg{i}"))
    return parts


def _chair(cx: float, cy: float, back_side: str, name: str) -> list[Prism]:
    """An office chair: pedestal, 0.46 m seat at 0.42-0.47 m, back from the seat up to 0.9 m.

    ``back_side`` is where the back stands: "S" (lower y), "N", "W" or "E".
    """
    s = 0.23
    parts = [
        Prism.cylinder(cx, cy, 0.03, 0.0, 0.42, "chair", f"{name}_pedestal", sides=8),
        Prism.box(cx - s, cy - s, cx + s, cy + s, 0.42, 0.47, "chair", f"{name}_seat"),
    ]
    t = 0.04
    back = {
        "S": (cx - s, cy - s, cx + s, cy - s + t),
        "N": (cx - s, cy + s - t, cx + s, cy + s),
        "W": (cx - s, cy - s, cx - s + t, cy + s),
        "E": (cx + s - t, cy - s, cx + s, cy + s),
    }[back_side]
    parts.append(Prism.box(*back, 0.47, 0.9, "chair", f"{name}_back"))
    return parts


# ---------------------------------------------------------------- room


ROOM_SIZE_XY_M = (8.0, 6.0)


def _room() -> World:
    ceiling = 2.7
    w, d = ROOM_SIZE_XY_M
    t = 0.2
    prisms = _ring_walls(
        [(-t / 2, -t / 2), (w + t / 2, -t / 2), (w + t / 2, d + t / 2), (-t / 2, d + t / 2)], t, 0.0, ceiling, "outer"
    )
    prisms += _table(0.4, 4.8, 1.6, 5.6, 0.74, "table")
    prisms.append(Prism.box(6.2, 5.55, 7.8, 5.95, 0.0, 1.8, "shelf", "bookshelf"))
    prisms.append(Prism.box(7.3, 0.1, 7.9, 0.7, 0.0, 0.8, "cabinet", "cabinet"))
    return World(
        name="room",
        prisms=tuple(prisms),
        floor_z_m=0.0,
        ceiling_z_m=ceiling,
        start_xyz_yaw=(4.0, 3.0, START_HEIGHT_M, 0.0),
        description=BUILTIN_WORLDS["room"],
        source="builtin:room",
    )


# ---------------------------------------------------------------- lobby

# Centreline of the outer wall, counter-clockwise: angled walls and one re-entrant bay.
LOBBY_OUTLINE_XY_M: tuple[tuple[float, float], ...] = (
    (0.0, 4.0),
    (22.0, 0.0),
    (44.0, 2.0),
    (54.0, 10.0),
    (52.0, 24.0),
    (40.0, 32.0),
    (24.0, 30.0),
    (16.0, 33.0),
    (4.0, 28.0),
    (-2.0, 16.0),
)


def _lobby() -> World:
    ceiling = 4.0
    prisms = _ring_walls(LOBBY_OUTLINE_XY_M, 0.3, 0.0, ceiling, "outer")
    # Two skewed rows of columns; the band between them stays open over ~50 m.
    for row, ((ax, ay), (bx, by)) in enumerate((((9.0, 8.0), (42.0, 10.0)), ((11.0, 23.0), (44.0, 22.0)))):
        for k in range(6):
            f = k / 5.0
            prisms.append(
                Prism.cylinder(
                    ax + f * (bx - ax), ay + f * (by - ay), 0.35, 0.0, ceiling, "column", f"column_{row}_{k}"
                )
            )
    for i, (cx, cy, yaw) in enumerate(((17.0, 4.5, -10.0), (29.0, 4.0, 5.0), (26.0, 26.5, -5.0), (6.0, 12.0, 70.0))):
        prisms.append(_rotated_box(cx, cy, 2.0, 0.5, yaw, 0.0, 0.45, "bench", f"bench_{i}"))
    for i, (cx, cy, yaw) in enumerate(((36.0, 17.0, 30.0), (14.0, 18.0, -20.0))):
        prisms.append(_rotated_box(cx, cy, 1.4, 1.4, yaw, 0.0, 1.3, "kiosk", f"kiosk_{i}"))
    for i, (cx, cy, r, h) in enumerate(((22.0, 15.5, 0.6, 0.9), (46.0, 14.0, 0.6, 0.9), (30.0, 15.0, 0.5, 2.2))):
        prisms.append(Prism.cylinder(cx, cy, r, 0.0, h, "planter", f"planter_{i}", sides=12))
    prisms.append(_rotated_box(47.5, 18.0, 4.0, 0.8, 75.0, 0.0, 1.1, "counter", "info_desk"))
    # A free-standing angled partition and a low wall around a seating area.
    prisms.append(Prism.segment_wall(6.0, 22.0, 10.0, 27.0, 0.2, 0.0, ceiling, "wall", "partition"))
    prisms.append(Prism.segment_wall(34.0, 26.0, 39.0, 27.5, 0.2, 0.0, 1.0, "low_wall", "low_wall"))
    # An irregular stair core, full height, near the south-east.
    prisms.append(
        Prism(np.array([[38.0, 4.5], [42.0, 5.0], [43.0, 7.0], [39.5, 7.5]]), 0.0, ceiling, "stair", "stair_core")
    )
    return World(
        name="lobby",
        prisms=tuple(prisms),
        floor_z_m=0.0,
        ceiling_z_m=ceiling,
        start_xyz_yaw=(4.0, 16.0, START_HEIGHT_M, 0.0),
        description=BUILTIN_WORLDS["lobby"],
        source="builtin:lobby",
    )


# ---------------------------------------------------------------- lab

LAB_SIZE_XY_M = (20.0, 15.0)
# Desk top centres (x, y); every desk is 1.6 x 0.8 m with its top at 0.72-0.75 m.
LAB_DESK_CENTRES_XY_M: tuple[tuple[float, float], ...] = tuple(
    (x, y) for y in (3.0, 7.0, 11.0) for x in (3.6, 5.3, 9.0, 10.7)
)


def _lab() -> World:
    ceiling = 3.0
    w, d = LAB_SIZE_XY_M
    t = 0.2
    prisms = _ring_walls(
        [(-t / 2, -t / 2), (w + t / 2, -t / 2), (w + t / 2, d + t / 2), (-t / 2, d + t / 2)], t, 0.0, ceiling, "outer"
    )
    for i, (cx, cy) in enumerate(LAB_DESK_CENTRES_XY_M):
        prisms += _table(cx - 0.8, cy - 0.4, cx + 0.8, cy + 0.4, 0.75, f"desk_{i}")
        prisms += _chair(cx, cy - 0.75, "S", f"chair_{i}")
    # Shelves along the east and north walls, 0.4 m deep, of several heights.
    for i, (y0, y1, h) in enumerate(
        ((1.0, 3.0, 2.0), (3.2, 5.2, 1.5), (5.4, 7.4, 2.0), (9.0, 11.0, 1.0), (11.2, 13.0, 1.5))
    ):
        prisms.append(Prism.box(w - 0.45, y0, w - 0.05, y1, 0.0, h, "shelf", f"shelf_e{i}"))
    for i, (x0, x1, h) in enumerate(((1.0, 3.0, 1.5), (3.2, 5.2, 2.0), (7.0, 9.0, 1.0), (12.0, 14.0, 2.0))):
        prisms.append(Prism.box(x0, d - 0.45, x1, d - 0.05, 0.0, h, "shelf", f"shelf_n{i}"))
    # Filing cabinets on the west wall, a tall cabinet and two low ones on the south wall.
    prisms.append(Prism.box(0.05, 12.4, 0.65, 12.9, 0.0, 1.3, "cabinet", "filing_0"))
    prisms.append(Prism.box(0.05, 13.0, 0.65, 13.5, 0.0, 1.3, "cabinet", "filing_1"))
    prisms.append(Prism.box(14.0, 0.05, 15.0, 0.65, 0.0, 2.0, "cabinet", "tall_cabinet"))
    prisms.append(Prism.box(15.2, 0.05, 16.0, 0.55, 0.0, 1.0, "cabinet", "low_cabinet_0"))
    prisms.append(Prism.box(16.1, 0.05, 16.9, 0.55, 0.0, 1.0, "cabinet", "low_cabinet_1"))
    # Workbenches with a lower shelf.
    for i, (y0, y1) in enumerate(((6.0, 6.9), (8.5, 9.4))):
        prisms += _table(14.5, y0, 17.0, y1, 0.9, f"workbench_{i}", kind="workbench", top_m=0.04)
        prisms.append(Prism.box(14.6, y0 + 0.1, 16.9, y1 - 0.1, 0.15, 0.2, "workbench", f"workbench_{i}_shelf"))
    # Robots: a low ground robot and one carrying a sensor mast.
    prisms.append(Prism.box(15.7, 11.25, 16.3, 11.75, 0.0, 0.4, "robot", "ground_robot"))
    prisms.append(Prism.box(12.75, 12.25, 13.25, 12.75, 0.0, 0.35, "robot", "mast_robot_base"))
    prisms.append(Prism.cylinder(13.0, 12.5, 0.05, 0.35, 1.4, "robot", "mast_robot_mast", sides=8))
    prisms.append(Prism.box(12.9, 12.4, 13.1, 12.6, 1.4, 1.5, "robot", "mast_robot_sensor"))
    # Plants in pots, ~1.2 m tall.
    for i, (cx, cy) in enumerate(((0.6, 0.6), (19.4, 14.4), (12.0, 0.5), (6.1, 14.4))):
        prisms.append(Prism.cylinder(cx, cy, 0.25, 0.0, 1.2, "plant", f"plant_{i}", sides=12))
    # A structural pillar and a whiteboard on feet (seen at 1.5 m, only its feet at 0.5 m).
    prisms.append(Prism.box(12.75, 7.25, 13.25, 7.75, 0.0, ceiling, "column", "pillar"))
    prisms.append(_rotated_box(12.5, 4.0, 1.8, 0.05, 20.0, 0.8, 2.0, "whiteboard", "whiteboard"))
    for i, sx in enumerate((-0.8, 0.8)):
        c, s = math.cos(math.radians(20.0)), math.sin(math.radians(20.0))
        prisms.append(
            _rotated_box(12.5 + c * sx, 4.0 + s * sx, 0.06, 0.5, 20.0, 0.0, 0.8, "whiteboard", f"whiteboard_foot{i}")
        )
    return World(
        name="lab",
        prisms=tuple(prisms),
        floor_z_m=0.0,
        ceiling_z_m=ceiling,
        start_xyz_yaw=(1.5, 7.5, START_HEIGHT_M, 0.0),
        description=BUILTIN_WORLDS["lab"],
        source="builtin:lab",
    )


# ---------------------------------------------------------------- hallways

HALLWAYS_SIZE_XY_M = (44.0, 28.0)
HALLWAYS_CORRIDOR_WIDTH_M = 2.0  # clear width between wall faces
HALLWAYS_DOOR_WIDTH_M = 0.9
HALLWAYS_WALL_THICKNESS_M = 0.12
# The ring corridor's centreline, closed (last point repeats the first), metres.
HALLWAYS_CORRIDOR_CENTRELINE_XY_M: FloatArray = np.array(
    [[6.0, 6.0], [38.0, 6.0], [38.0, 22.0], [6.0, 22.0], [6.0, 6.0]], dtype=np.float64
)
HALLWAYS_CORRIDOR_CENTRELINE_XY_M.setflags(write=False)


def corridor_length_m(centreline_xy_m: FloatArray = HALLWAYS_CORRIDOR_CENTRELINE_XY_M) -> float:
    """Length (m) of a corridor centreline polyline given as (N, 2) points."""
    return float(np.sum(np.linalg.norm(np.diff(centreline_xy_m, axis=0), axis=1)))


def _hallway_layout() -> tuple[list[tuple[float, float, float, float, str]], dict[str, float]]:
    """Rooms (x0, y0, x1, y1, door side "S"/"N"/"W"/"E") and the corridor wall lines of the hallways world."""
    W, H = HALLWAYS_SIZE_XY_M
    (cx0, cy0), (cx1, cy1) = HALLWAYS_CORRIDOR_CENTRELINE_XY_M[0], HALLWAYS_CORRIDOR_CENTRELINE_XY_M[2]
    off = 0.5 * HALLWAYS_CORRIDOR_WIDTH_M + 0.5 * HALLWAYS_WALL_THICKNESS_M
    lines = {
        "out_x0": float(cx0 - off),
        "out_x1": float(cx1 + off),
        "out_y0": float(cy0 - off),
        "out_y1": float(cy1 + off),
        "in_x0": float(cx0 + off),
        "in_x1": float(cx1 - off),
        "in_y0": float(cy0 + off),
        "in_y1": float(cy1 - off),
    }
    rooms: list[tuple[float, float, float, float, str]] = []
    xs = [0.0, 8.0, 14.0, 20.0, 26.0, 32.0, 37.0, W]
    for a, b in itertools.pairwise(xs):
        rooms.append((a, 0.0, b, lines["out_y0"], "N"))  # south band: door on its north side
        rooms.append((a, lines["out_y1"], b, H, "S"))  # north band
    ys = [lines["out_y0"], 11.0, 17.0, lines["out_y1"]]
    for a, b in itertools.pairwise(ys):
        rooms.append((0.0, a, lines["out_x0"], b, "E"))  # west band
        rooms.append((lines["out_x1"], a, W, b, "W"))  # east band
    core_x = [lines["in_x0"], 13.0, 19.0, 25.0, 31.0, lines["in_x1"]]
    mid_y = 0.5 * (cy0 + cy1)
    for a, b in itertools.pairwise(core_x):
        rooms.append((a, lines["in_y0"], b, mid_y, "S"))
        rooms.append((a, mid_y, b, lines["in_y1"], "N"))
    return rooms, lines


def hallway_rooms() -> list[tuple[float, float, float, float, str]]:
    """The rooms of the ``hallways`` world: (x0, y0, x1, y1, door side) in metres, side in "S", "N", "W", "E"."""
    return _hallway_layout()[0]


def _hallways() -> World:
    ceiling = 2.7
    W, H = HALLWAYS_SIZE_XY_M
    t = HALLWAYS_WALL_THICKNESS_M
    dw = HALLWAYS_DOOR_WIDTH_M
    rooms, L = _hallway_layout()
    prisms = _ring_walls([(0.0, 0.0), (W, 0.0), (W, H), (0.0, H)], 0.25, 0.0, ceiling, "outer")

    def on_line(
        rooms_on: Callable[[tuple[float, float, float, float, str]], bool], side: str, lo: float, hi: float
    ) -> list[float]:
        sel = [r for r in rooms if rooms_on(r) and r[4] == side]
        out = []
        for x0, y0, x1, y1, _ in sel:
            a, b = (x0, x1) if side in "SN" else (y0, y1)
            a, b = max(a, lo) + 0.3 + dw / 2, min(b, hi) - 0.3 - dw / 2
            out.append(0.5 * (a + b))
        return out

    eps = 1e-9
    ox0, ox1, oy0, oy1 = L["out_x0"], L["out_x1"], L["out_y0"], L["out_y1"]
    ix0, ix1, iy0, iy1 = L["in_x0"], L["in_x1"], L["in_y0"], L["in_y1"]
    # Corridor walls: outer rectangle (rooms of the bands open onto it), inner rectangle (core rooms).
    prisms += _line_wall(
        ox0, oy0, ox1, oy0, t, 0.0, ceiling, "corridor_s", on_line(lambda r: abs(r[3] - oy0) < eps, "N", ox0, ox1), dw
    )
    prisms += _line_wall(
        ox0, oy1, ox1, oy1, t, 0.0, ceiling, "corridor_n", on_line(lambda r: abs(r[1] - oy1) < eps, "S", ox0, ox1), dw
    )
    prisms += _line_wall(
        ox0, oy0, ox0, oy1, t, 0.0, ceiling, "corridor_w", on_line(lambda r: abs(r[2] - ox0) < eps, "E", oy0, oy1), dw
    )
    prisms += _line_wall(
        ox1, oy0, ox1, oy1, t, 0.0, ceiling, "corridor_e", on_line(lambda r: abs(r[0] - ox1) < eps, "W", oy0, oy1), dw
    )
    prisms += _line_wall(
        ix0, iy0, ix1, iy0, t, 0.0, ceiling, "core_s", on_line(lambda r: abs(r[1] - iy0) < eps, "S", ix0, ix1), dw
    )
    prisms += _line_wall(
        ix0, iy1, ix1, iy1, t, 0.0, ceiling, "core_n", on_line(lambda r: abs(r[3] - iy1) < eps, "N", ix0, ix1), dw
    )
    prisms += _line_wall(ix0, iy0, ix0, iy1, t, 0.0, ceiling, "core_w")
    prisms += _line_wall(ix1, iy0, ix1, iy1, t, 0.0, ceiling, "core_e")
    # Partitions between rooms.
    for i, x in enumerate((8.0, 14.0, 20.0, 26.0, 32.0, 37.0)):
        prisms += _line_wall(x, 0.0, x, oy0, t, 0.0, ceiling, f"part_s{i}")
        prisms += _line_wall(x, oy1, x, H, t, 0.0, ceiling, f"part_n{i}")
    for i, y in enumerate((oy0, 11.0, 17.0, oy1)):
        prisms += _line_wall(0.0, y, ox0, y, t, 0.0, ceiling, f"part_w{i}")
        prisms += _line_wall(ox1, y, W, y, t, 0.0, ceiling, f"part_e{i}")
    mid_y = float(0.5 * (iy0 + iy1))
    prisms += _line_wall(ix0, mid_y, ix1, mid_y, t, 0.0, ceiling, "part_core_mid")
    for i, x in enumerate((13.0, 19.0, 25.0, 31.0)):
        prisms += _line_wall(x, iy0, x, iy1, t, 0.0, ceiling, f"part_core{i}")
    # Furniture: a desk against the wall facing the door, a cabinet in a far corner.
    for k, (x0, y0, x1, y1, side) in enumerate(rooms):
        g = 0.5 * t + 0.05  # clearance from the wall's centreline
        mx, my = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        if side == "N":  # desk along the south wall
            desk = (mx - 0.7, y0 + g, mx + 0.7, y0 + g + 0.7)
            cab = (x0 + g, y0 + g, x0 + g + 0.5, y0 + g + 0.5)
        elif side == "S":
            desk = (mx - 0.7, y1 - g - 0.7, mx + 0.7, y1 - g)
            cab = (x1 - g - 0.5, y1 - g - 0.5, x1 - g, y1 - g)
        elif side == "E":  # desk along the west wall
            desk = (x0 + g, my - 0.7, x0 + g + 0.7, my + 0.7)
            cab = (x0 + g, y1 - g - 0.5, x0 + g + 0.5, y1 - g)
        else:
            desk = (x1 - g - 0.7, my - 0.7, x1 - g, my + 0.7)
            cab = (x1 - g - 0.5, y0 + g, x1 - g, y0 + g + 0.5)
        prisms.append(Prism.box(*desk, 0.72, 0.75, "desk", f"room{k}_desk_top"))
        dx0, dy0, dx1, dy1 = desk
        if dx1 - dx0 > dy1 - dy0:  # side panels at the desk's short ends
            prisms.append(Prism.box(dx0, dy0, dx0 + 0.03, dy1, 0.0, 0.72, "desk", f"room{k}_desk_panel0"))
            prisms.append(Prism.box(dx1 - 0.03, dy0, dx1, dy1, 0.0, 0.72, "desk", f"room{k}_desk_panel1"))
        else:
            prisms.append(Prism.box(dx0, dy0, dx1, dy0 + 0.03, 0.0, 0.72, "desk", f"room{k}_desk_panel0"))
            prisms.append(Prism.box(dx0, dy1 - 0.03, dx1, dy1, 0.0, 0.72, "desk", f"room{k}_desk_panel1"))
        prisms.append(Prism.box(*cab, 0.0, 1.2, "cabinet", f"room{k}_cabinet"))
    return World(
        name="hallways",
        prisms=tuple(prisms),
        floor_z_m=0.0,
        ceiling_z_m=ceiling,
        start_xyz_yaw=(6.0, 14.0, START_HEIGHT_M, 0.5 * math.pi),
        description=BUILTIN_WORLDS["hallways"],
        source="builtin:hallways",
    )


_BUILDERS: dict[str, Callable[[], World]] = {"room": _room, "lobby": _lobby, "lab": _lab, "hallways": _hallways}


def builtin_world(name: str) -> World:
    """The built-in world called ``name`` (one of :data:`BUILTIN_WORLDS`); a fresh, identical one each call."""
    builder = _BUILDERS.get(name)
    if builder is None:
        raise WorldError(f"unknown built-in world {name!r}; known: {', '.join(BUILTIN_WORLDS)}")
    return builder()
