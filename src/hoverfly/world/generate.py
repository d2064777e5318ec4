"""Procedural buildings: a seeded generator of closed indoor worlds to explore (issue 23).

``generate_world(kind, seed)`` builds one :class:`~hoverfly.world.model.World` of a kind:

* ``office``: a corridor spine between two bands of rooms, sometimes a dead-end stub
  corridor through one band;
* ``lab``: a dead-end corridor along one side of two or three large rooms crowded with
  desks, benches, racks, columns, plants and free-standing diagonal partitions;
* ``atrium``: an open hall with a round end (two quarter-circle fillets) and diagonal
  corners, columns, kiosks, planters and benches, and a band of side rooms;
* ``corridor``: a long spine (up to 48 m) with branches that end at the outer wall or in
  round or diagonal dead ends, and rooms between them.

Every room hangs off a corridor or another room by a door 0.7-0.9 m wide (a few are
wider), some rooms have a diagonal or a round corner (solid fills, so no hidden pocket),
and clutter stands at several heights: below the laser's plane at the default 1.0 m flight
(chairs, desk tops at 0.72-0.75 m on legs, benches, low cabinets and robots, tops
<= ``LOW_TOP_MAX_M``), through it (cabinets, shelves, racks, plants, columns, partitions,
tops >= ``TALL_TOP_MIN_M``).  Nothing ends between the two: a prism whose top lies between
the vehicle's underside (0.925 m) and the laser's plane (1.08 m) at the default flight
height would hit the body without ever being in a level scan, which no 2D laser can see.

Construction.  The building is the rectangle [0, W] x [0, H] inside a 0.25 m outer wall.
Areas (rectangles of free space) are split recursively (a binary space partition) by walls
of thickness ``t`` centred on the split lines; every wall is one object spanning its whole
line, doors are gaps cut in it.  A split never lands within 0.4 m of a door in the walls it
meets, and every area is connected when it is made: a child without a corridor side or a
door gets a door through the split wall to its sibling, so the rooms form a tree (each leaf
room with one door is a dead end) with a few extra doors that make loops.  Clutter stands
flush against a wall (1 cm into it, so no sliver of free space is left behind) or at least
``AISLE_M`` from every other obstacle, never in front of a door.

Checks.  The result is rasterised at the flight height (:func:`check_building`): the free
space around the start must not reach the outside (closed), every free cell must be
8-connected to the start (connected), and every door's opening must hold the vehicle.  A
layout that fails is redrawn from the same generator (up to ``MAX_ATTEMPTS`` times), so a
seed always gives the same building.

Corpus.  :data:`CORPUS` lists the development buildings (kinds x seeds 1-6) and
:data:`HELD_APART` a fixed set (kinds x seeds 901-903) that no choice of parameters or
mechanism may look at; they are flown only to report, in their own column.  A held-apart
building that a diagnosis looked at moves to :data:`CORPUS` and a fresh seed takes its place:
lab-903, where the corridor estimate loss of issue 23 was traced (2026-12-20), by lab-904; lab-901,
where that mend's metre-long slip of the odometry frame was traced (the same day), by lab-905.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from hoverfly.world.model import Prism, World, WorldError
from hoverfly.world.occupancy import OccupancyTruth, true_occupancy

FloatArray = NDArray[np.float64]

KINDS: dict[str, str] = {
    "office": "corridor spine between two bands of rooms, a dead-end stub, narrow doors, round and diagonal corners",
    "lab": "dead-end corridor along two or three cluttered labs: desks, benches, racks, columns, diagonal partitions",
    "atrium": "open hall with a round end and diagonal corners, columns, kiosks, planters, a band of side rooms",
    "corridor": "long spine with branches ending in round or diagonal dead ends, rooms between them",
}
# Held-apart buildings a diagnosis has since looked at (module docstring), and the seeds that replace them.
SEEN: tuple[tuple[str, int], ...] = (("lab", 903), ("lab", 901))
REPLACEMENTS: tuple[tuple[str, int], ...] = (("lab", 904), ("lab", 905))
CORPUS: tuple[tuple[str, int], ...] = tuple((k, s) for k in KINDS for s in range(1, 7)) + SEEN
HELD_APART: tuple[tuple[str, int], ...] = (
    tuple((k, s) for k in KINDS for s in (901, 902, 903) if (k, s) not in SEEN) + REPLACEMENTS
)

START_HEIGHT_M = 1.0
OUTER_WALL_M = 0.25
DOOR_MIN_M = 0.7
DOOR_MAX_M = 0.9
LOW_TOP_MAX_M = 0.85
TALL_TOP_MIN_M = 1.3
AISLE_M = 0.9
MAX_ATTEMPTS = 20
_JAMB_M = 0.35  # a door's edge stays this far from the walls the door's wall meets
_SPLIT_CLEAR_M = 0.4  # a split wall stays this far from any door in the walls it meets
_EMBED_M = 0.01  # flush clutter reaches this far into the wall behind it


# ---------------------------------------------------------------- walls and areas


@dataclass
class _Wall:
    """A straight interior wall centred on a line: ``horizontal`` (along x at y = c) or vertical (along y at
    x = c), from a0 to a1 along its axis (its ends reach t/2 further into the walls they meet); ``doors``
    are the gaps (lo, hi) along the axis."""

    horizontal: bool
    c: float
    a0: float
    a1: float
    t: float
    doors: list[tuple[float, float]] = field(default_factory=list)
    # Which side of the wall each door is reached from ("lo": the side of smaller y or x, "hi", or None):
    # a door leads an area on the other side to connected space.
    sources: list[str | None] = field(default_factory=list)
    blocked: list[tuple[float, float]] = field(default_factory=list)  # no door here (a split may cross)

    def clear_of_doors(self, lo: float, hi: float, margin: float, blocked: bool = False) -> bool:
        """Whether (lo, hi) keeps ``margin`` from every door (and every blocked stretch, with ``blocked``)."""
        spans = self.doors + self.blocked if blocked else self.doors
        return all(hi + margin <= d0 or lo - margin >= d1 for d0, d1 in spans)

    def prisms(self, z1: float, name: str) -> list[Prism]:
        h = 0.5 * self.t
        cuts = [self.a0 - h]
        for d0, d1 in sorted(self.doors):
            cuts += [d0, d1]
        cuts.append(self.a1 + h)
        out = []
        for j in range(0, len(cuts), 2):
            s0, s1 = cuts[j], cuts[j + 1]
            if s1 - s0 < 0.02:
                continue
            if self.horizontal:
                out.append(Prism.box(s0, self.c - h, s1, self.c + h, 0.0, z1, "wall", f"{name}_{j // 2}"))
            else:
                out.append(Prism.box(self.c - h, s0, self.c + h, s1, 0.0, z1, "wall", f"{name}_{j // 2}"))
        return out


SIDES = ("S", "N", "W", "E")


@dataclass
class _Area:
    """A rectangle of free space between wall centrelines (or the building's inner faces); ``walls`` maps a
    side to its wall (None: the outer wall or an open side); ``corridor`` the sides that face a corridor
    (a door may be cut there)."""

    x0: float
    y0: float
    x1: float
    y1: float
    walls: dict[str, _Wall | None]
    corridor: set[str]

    def span(self, side: str) -> tuple[float, float]:
        return (self.x0, self.x1) if side in "SN" else (self.y0, self.y1)

    def doors_on(self, side: str) -> list[tuple[float, float]]:
        w = self.walls.get(side)
        if w is None:
            return []
        lo, hi = self.span(side)
        return [d for d in w.doors if d[1] > lo and d[0] < hi]

    @property
    def linked(self) -> bool:
        """Whether a door in one of its walls leads from connected space into it."""
        for side in SIDES:
            w = self.walls.get(side)
            if w is None:
                continue
            lo, hi = self.span(side)
            far = "lo" if side in "SW" else "hi"
            if any(d[1] > lo and d[0] < hi and src == far for d, src in zip(w.doors, w.sources, strict=True)):
                return True
        return False


@dataclass
class _Room:
    """A finished room: its inner faces (x0, y0, x1, y1), its doors (side, lo, hi) and its kind."""

    x0: float
    y0: float
    x1: float
    y1: float
    doors: list[tuple[str, float, float]]
    kind: str = "room"


class _Builder:
    """The layout of one building, drawn from one random generator."""

    def __init__(self, rng: np.random.Generator, width_m: float, height_m: float, ceiling_m: float) -> None:
        self.rng = rng
        self.W = width_m
        self.H = height_m
        self.ceiling = ceiling_m
        self.t = float(rng.uniform(0.1, 0.16))
        self.walls: list[_Wall] = []
        self.rooms: list[_Room] = []
        self.prisms: list[Prism] = []
        self.keepout: list[tuple[float, float, float, float]] = []  # boxes clutter must not overlap
        self.solid: list[tuple[float, float, float, float]] = []  # boxes of clutter placed (for aisles)

    def start_at(self, x: float, y: float) -> tuple[float, float]:
        """Declare the start (x, y) m and keep 1 m around it clear of clutter."""
        self.keepout.append((x - 1.0, y - 1.0, x + 1.0, y + 1.0))
        return (x, y)

    # -- geometry helpers
    def inner(self, a: _Area) -> tuple[float, float, float, float]:
        """The inner faces of an area: centrelines inset by t/2 where a wall stands, the building's faces."""
        h = 0.5 * self.t
        x0 = a.x0 + (h if a.x0 > 1e-9 else 0.0)
        x1 = a.x1 - (h if a.x1 < self.W - 1e-9 else 0.0)
        y0 = a.y0 + (h if a.y0 > 1e-9 else 0.0)
        y1 = a.y1 - (h if a.y1 < self.H - 1e-9 else 0.0)
        return x0, y0, x1, y1

    def wall(self, horizontal: bool, c: float, a0: float, a1: float) -> _Wall:
        w = _Wall(horizontal, c, a0, a1, self.t)
        self.walls.append(w)
        return w

    def door_width(self) -> float:
        return float(self.rng.uniform(DOOR_MIN_M, DOOR_MAX_M))

    def can_door(self, a: _Area, side: str) -> bool:
        """Whether a door of the widest kind fits somewhere on ``side`` of ``a`` (clear of doors and blocks)."""
        w = a.walls.get(side)
        if w is None or side not in a.corridor:
            return False
        lo, hi = self.span_inner(a, side)
        lo, hi = lo + _JAMB_M, hi - _JAMB_M
        spans = sorted((d0 - 0.5, d1 + 0.5) for d0, d1 in w.doors + w.blocked)
        for d0, d1 in spans:
            if min(d0, hi) - lo >= DOOR_MAX_M:
                return True
            lo = max(lo, d1)
        return hi - lo >= DOOR_MAX_M

    def add_door(
        self, a: _Area, side: str, source: str | None = "far", width: float | None = None
    ) -> tuple[float, float] | None:
        """Cut a door in the wall on ``side`` of ``a`` within the area's span; None when it does not fit.

        ``source``: the door is reached from the far side of the wall ("far": a corridor, or a connected
        sibling), from ``a``'s side ("near") or from both (None)."""
        w = a.walls.get(side)
        if w is None:
            return None
        width = self.door_width() if width is None else width
        lo, hi = self.span_inner(a, side)
        lo += _JAMB_M
        hi -= _JAMB_M
        if hi - lo < width:
            return None
        for _ in range(30):
            d0 = float(self.rng.uniform(lo, hi - width))
            if w.clear_of_doors(d0, d0 + width, 0.5, blocked=True):
                w.doors.append((d0, d0 + width))
                near = "hi" if side in "SW" else "lo"
                far = "lo" if near == "hi" else "hi"
                w.sources.append({"far": far, "near": near, None: None}[source])
                self._keep_door_clear(w, d0, d0 + width)
                return (d0, d0 + width)
        return None

    def open_side(self, a: _Area, side: str, lo: float, hi: float) -> None:
        """A full opening (lo, hi) in the wall on ``side`` of ``a`` (a corridor joining another)."""
        w = a.walls[side]
        assert w is not None
        w.doors.append((lo, hi))
        w.sources.append(None)
        self._keep_door_clear(w, lo, hi)

    def _keep_door_clear(self, w: _Wall, d0: float, d1: float) -> None:
        depth = 1.1
        if w.horizontal:
            self.keepout.append((d0 - 0.3, w.c - depth, d1 + 0.3, w.c + depth))
        else:
            self.keepout.append((w.c - depth, d0 - 0.3, w.c + depth, d1 + 0.3))

    def span_inner(self, a: _Area, side: str) -> tuple[float, float]:
        x0, y0, x1, y1 = self.inner(a)
        return (x0, x1) if side in "SN" else (y0, y1)

    # -- the partition
    def split(self, a: _Area, vertical: bool, at: float) -> tuple[_Area, _Area] | None:
        """Split ``a`` by a wall at x = at (``vertical``) or y = at; None when it would meet a door."""
        sides = ("S", "N") if vertical else ("W", "E")
        for s in sides:
            w = a.walls.get(s)
            if w is not None and not w.clear_of_doors(at - 0.5 * self.t, at + 0.5 * self.t, _SPLIT_CLEAR_M):
                return None
        if vertical:
            w = self.wall(False, at, a.y0, a.y1)
            lo = _Area(a.x0, a.y0, at, a.y1, {**a.walls, "E": w}, {s for s in a.corridor if s != "E"})
            hi = _Area(at, a.y0, a.x1, a.y1, {**a.walls, "W": w}, {s for s in a.corridor if s != "W"})
        else:
            w = self.wall(True, at, a.x0, a.x1)
            lo = _Area(a.x0, a.y0, a.x1, at, {**a.walls, "N": w}, {s for s in a.corridor if s != "N"})
            hi = _Area(a.x0, at, a.x1, a.y1, {**a.walls, "S": w}, {s for s in a.corridor if s != "S"})
        return lo, hi

    def fill(self, a: _Area, min_room_m: float, max_room_m: float, loop_p: float = 0.25, depth: int = 0) -> None:
        """Partition ``a`` into rooms no larger than ``max_room_m`` a side; every room reached by a door."""
        x0, y0, x1, y1 = self.inner(a)
        wx, wy = x1 - x0, y1 - y0
        big = max(wx, wy) > max_room_m * float(self.rng.uniform(0.8, 1.2))
        vertical = wx >= wy
        lo, hi = (a.x0, a.x1) if vertical else (a.y0, a.y1)
        if big and depth < 12 and hi - lo > 2.0 * (min_room_m + self.t):
            for _ in range(10):
                at = float(self.rng.uniform(lo + min_room_m + self.t, hi - min_room_m - self.t))
                if at - lo < min_room_m or hi - at < min_room_m:
                    continue
                parts = self.split(a, vertical, at)
                if parts is None:
                    continue
                p0, p1 = parts
                between = "E" if vertical else "N"
                # A child is grounded by a corridor side or by a door already in one of its walls (every
                # such door leads to a grounded area); the parent's grounding lies on one of the two.
                ok0 = p0.linked or any(self.can_door(p0, s) for s in p0.corridor)
                ok1 = p1.linked or any(self.can_door(p1, s) for s in p1.corridor)
                if not ok0 or not ok1 or self.rng.random() < loop_p:
                    # The door is reached from the grounded child (from both when both are).
                    source = None if ok0 and ok1 else ("near" if ok0 else "far")
                    if self.add_door(p0, between, source) is not None:
                        pass
                    elif not (ok0 and ok1):
                        self.walls.remove(p0.walls[between])  # type: ignore[arg-type]
                        break
                self.fill(p0, min_room_m, max_room_m, loop_p, depth + 1)
                self.fill(p1, min_room_m, max_room_m, loop_p, depth + 1)
                return
        self.room(a)

    def room(self, a: _Area, kind: str = "room") -> _Room:
        """Finish ``a`` as a room: a door onto a corridor side unless it is linked already (sometimes both)."""
        sides = [s for s in SIDES if s in a.corridor]
        self.rng.shuffle(sides)
        need = not a.linked
        for s in sides:
            if need or self.rng.random() < 0.15:
                if self.add_door(a, s) is not None:
                    need = False
        if need:
            raise _Retry(f"room {self.inner(a)} has no door")
        x0, y0, x1, y1 = self.inner(a)
        doors = [(s, d0, d1) for s in SIDES for d0, d1 in a.doors_on(s)]
        r = _Room(x0, y0, x1, y1, doors, kind)
        self.rooms.append(r)
        return r

    # -- solids and clutter
    def box(self, x0: float, y0: float, x1: float, y1: float, z0: float, z1: float, kind: str) -> None:
        self.prisms.append(Prism.box(x0, y0, x1, y1, z0, z1, kind, f"{kind}_{len(self.prisms)}"))
        self.solid.append((x0, y0, x1, y1))

    def free_box(self, b: tuple[float, float, float, float], gap: float) -> bool:
        """Whether the box overlaps no keep-out and keeps ``gap`` from every clutter box placed."""
        x0, y0, x1, y1 = b
        for k in self.keepout:
            if x0 < k[2] and x1 > k[0] and y0 < k[3] and y1 > k[1]:
                return False
        for s in self.solid:
            if x0 < s[2] + gap and x1 > s[0] - gap and y0 < s[3] + gap and y1 > s[1] - gap:
                return False
        return True

    def along_wall(self, r: _Room, depth: float, length: float, z1: float, kind: str, z0: float = 0.0) -> bool:
        """Place a box flush against a random wall of room ``r``: in a corner or at least AISLE_M from one."""
        side = str(self.rng.choice(SIDES))
        lo, hi = (r.x0, r.x1) if side in "SN" else (r.y0, r.y1)
        if hi - lo < length + 0.1:
            return False
        if self.rng.random() < 0.4:
            a = lo - _EMBED_M if self.rng.random() < 0.5 else hi - length + _EMBED_M
        else:
            if hi - lo < length + 2 * AISLE_M:
                return False
            a = float(self.rng.uniform(lo + AISLE_M, hi - AISLE_M - length))
        e = _EMBED_M
        b = {
            "S": (a, r.y0 - e, a + length, r.y0 + depth),
            "N": (a, r.y1 - depth, a + length, r.y1 + e),
            "W": (r.x0 - e, a, r.x0 + depth, a + length),
            "E": (r.x1 - depth, a, r.x1 + e, a + length),
        }[side]
        if (b[2] - b[0] > r.x1 - r.x0 - AISLE_M) or (b[3] - b[1] > r.y1 - r.y0 - AISLE_M):
            return False
        if not self.free_box(b, AISLE_M):
            return False
        self.box(*b, z0, z1, kind)
        return True

    def desk(self, x0: float, y0: float, x1: float, y1: float, top_m: float = 0.75, kind: str = "desk") -> None:
        """A table top (3 cm) on four 5 cm legs: below the flight plane, it shows in the scan when the vehicle tilts."""
        self.prisms.append(Prism.box(x0, y0, x1, y1, top_m - 0.03, top_m, kind, f"{kind}_top_{len(self.prisms)}"))
        for i, (lx, ly) in enumerate(((x0, y0), (x1 - 0.05, y0), (x1 - 0.05, y1 - 0.05), (x0, y1 - 0.05))):
            self.prisms.append(Prism.box(lx, ly, lx + 0.05, ly + 0.05, 0.0, top_m - 0.03, "leg", f"{kind}_leg{i}"))
        self.solid.append((x0, y0, x1, y1))

    def chair(self, cx: float, cy: float) -> None:
        s = 0.22
        self.prisms.append(Prism.cylinder(cx, cy, 0.03, 0.0, 0.42, "chair", f"chair_{len(self.prisms)}", sides=8))
        self.prisms.append(Prism.box(cx - s, cy - s, cx + s, cy + s, 0.42, 0.47, "chair", f"seat_{len(self.prisms)}"))
        self.prisms.append(Prism.box(cx - s, cy - s, cx + s, cy - s + 0.04, 0.47, 0.85, "chair", "back"))

    def corner_fill(self, r: _Room, corner: str, size: float, round_: bool, force: bool = False) -> bool:
        """Fill a corner of room ``r`` solid behind a diagonal (a triangle) or a quarter circle of ``size`` m
        (the corner square minus the disc of that radius centred ``size`` into the room).  ``force``: a part of
        the building's shape, placed whatever the keep-outs say."""
        cx = r.x0 if "W" in corner else r.x1
        cy = r.y0 if "S" in corner else r.y1
        sx = 1.0 if "W" in corner else -1.0
        sy = 1.0 if "S" in corner else -1.0
        if size > 0.5 * min(r.x1 - r.x0, r.y1 - r.y0) - 0.01:
            return False
        # No door within the fill (plus a jamb's clearance) along either wall of the corner.
        for side, lo, hi in r.doors:
            if side == ("S" if sy > 0 else "N") and (
                (sx > 0 and lo < cx + size + 0.4) or (sx < 0 and hi > cx - size - 0.4)
            ):
                return False
            if side == ("W" if sx > 0 else "E") and (
                (sy > 0 and lo < cy + size + 0.4) or (sy < 0 and hi > cy - size - 0.4)
            ):
                return False
        bb = (min(cx, cx + sx * size), min(cy, cy + sy * size), max(cx, cx + sx * size), max(cy, cy + sy * size))
        if not force and not self.free_box(bb, 0.0):
            return False
        e = _EMBED_M
        ends = [[cx + sx * size, cy - sy * e], [cx - sx * e, cy + sy * size]]
        if round_:
            a = np.linspace(0.5 * math.pi, 0.0, 12)[1:-1]
            arc = np.column_stack([cx + sx * size * (1.0 - np.cos(a)), cy + sy * size * (1.0 - np.sin(a))])
            pts = np.vstack([[cx - sx * e, cy - sy * e], ends[0], arc, ends[1]])
            kind = "round_wall"
        else:
            pts = np.array([[cx - sx * e, cy - sy * e], ends[0], ends[1]])
            kind = "diagonal_wall"
        self.prisms.append(Prism(pts, 0.0, self.ceiling, kind, f"{kind}_{len(self.prisms)}"))
        self.solid.append(bb)
        return True

    def free_standing(self, r: _Room, w: float, d: float, z1: float, kind: str, z0: float = 0.0) -> bool:
        """A box of w x d at a random place in room ``r``, at least AISLE_M from walls and clutter."""
        if r.x1 - r.x0 < w + 2 * AISLE_M or r.y1 - r.y0 < d + 2 * AISLE_M:
            return False
        x = float(self.rng.uniform(r.x0 + AISLE_M, r.x1 - AISLE_M - w))
        y = float(self.rng.uniform(r.y0 + AISLE_M, r.y1 - AISLE_M - d))
        b = (x, y, x + w, y + d)
        if not self.free_box(b, AISLE_M):
            return False
        self.box(*b, z0, z1, kind)
        return True

    def furnish(self, r: _Room, n: int, tall_p: float = 0.5) -> None:
        """Clutter along the walls of a room: desks with chairs, cabinets, shelves, plants; and corner fills."""
        rng = self.rng
        if rng.random() < 0.3:
            corner = str(rng.choice(["SW", "SE", "NW", "NE"]))
            self.corner_fill(r, corner, float(rng.uniform(0.7, 1.6)), round_=bool(rng.random() < 0.5))
        for _ in range(n):
            u = rng.random()
            if u < tall_p:
                h = float(rng.choice([1.3, 1.5, 1.8, 2.0, 2.2]))
                self.along_wall(r, float(rng.uniform(0.35, 0.6)), float(rng.uniform(0.6, 2.0)), h, "shelf")
            elif u < tall_p + 0.25:
                self.desk_with_chair(r)
            else:
                self.along_wall(r, float(rng.uniform(0.4, 0.6)), float(rng.uniform(0.4, 1.0)), 0.8, "low_cabinet")
        if rng.random() < 0.4:
            self.plant(r)

    def desk_with_chair(self, r: _Room) -> None:
        side = str(self.rng.choice(SIDES))
        length, depth = float(self.rng.uniform(1.2, 1.8)), 0.7
        lo, hi = (r.x0, r.x1) if side in "SN" else (r.y0, r.y1)
        if hi - lo < length + 2 * AISLE_M:
            return
        a = float(self.rng.uniform(lo + 0.2, hi - 0.2 - length))
        b = {
            "S": (a, r.y0, a + length, r.y0 + depth),
            "N": (a, r.y1 - depth, a + length, r.y1),
            "W": (r.x0, a, r.x0 + depth, a + length),
            "E": (r.x1 - depth, a, r.x1, a + length),
        }[side]
        if not self.free_box(b, 0.3):
            return
        self.desk(*b)
        mx, my = 0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])
        off = depth + 0.15
        self.chair(*{"S": (mx, r.y0 + off), "N": (mx, r.y1 - off), "W": (r.x0 + off, my), "E": (r.x1 - off, my)}[side])

    def plant(self, r: _Room) -> None:
        """A potted plant (a cylinder 0.6, 1.4 or 1.7 m tall) against one wall, never in a corner (the corner
        behind a round pot would be a closed pocket)."""
        rad = float(self.rng.uniform(0.18, 0.3))
        side = str(self.rng.choice(SIDES))
        lo, hi = (r.x0, r.x1) if side in "SN" else (r.y0, r.y1)
        if hi - lo < 2 * (AISLE_M + rad):
            return
        a = float(self.rng.uniform(lo + AISLE_M + rad, hi - AISLE_M - rad))
        e = rad - 0.02  # 2 cm into the wall
        cx, cy = {"S": (a, r.y0 + e), "N": (a, r.y1 - e), "W": (r.x0 + e, a), "E": (r.x1 - e, a)}[side]
        bb = (cx - rad, cy - rad, cx + rad, cy + rad)
        if self.free_box(bb, AISLE_M):
            h = float(self.rng.choice([0.6, 1.4, 1.7]))
            self.prisms.append(Prism.cylinder(cx, cy, rad, 0.0, h, "plant", f"plant_{len(self.prisms)}", sides=12))
            self.solid.append(bb)

    # -- the world
    def world(self, name: str, start_xy: tuple[float, float], description: str) -> World:
        t = OUTER_WALL_M
        W, H, z1 = self.W, self.H, self.ceiling
        outer = [
            Prism.box(-t, -t, W + t, 0.0, 0.0, z1, "wall", "outer_s"),
            Prism.box(-t, H, W + t, H + t, 0.0, z1, "wall", "outer_n"),
            Prism.box(-t, 0.0, 0.0, H, 0.0, z1, "wall", "outer_w"),
            Prism.box(W, 0.0, W + t, H, 0.0, z1, "wall", "outer_e"),
        ]
        walls = [p for i, w in enumerate(self.walls) for p in w.prisms(z1, f"wall{i}")]
        return World(
            name=name,
            prisms=(*outer, *walls, *self.prisms),
            floor_z_m=0.0,
            ceiling_z_m=z1,
            start_xyz_yaw=(start_xy[0], start_xy[1], START_HEIGHT_M, 0.0),
            description=description,
            source=f"generated:{name}",
        )


class _Retry(Exception):
    """This draw of the layout failed a check; draw again."""


# ---------------------------------------------------------------- the kinds


def _solid_core(b: _Builder, a: _Area) -> None:
    """Fill an area solid (a service core: lifts, shafts), full height; no door may open onto it."""
    x0, y0, x1, y1 = b.inner(a)
    e = _EMBED_M
    b.box(x0 - e, y0 - e, x1 + e, y1 + e, 0.0, b.ceiling, "core")
    for side in SIDES:
        w = a.walls.get(side)
        if w is not None:
            w.blocked.append(a.span(side))


def _office(b: _Builder) -> tuple[float, float]:
    rng = b.rng
    ds, cw, dn = float(rng.uniform(3.5, 5.5)), float(rng.uniform(1.5, 2.4)), float(rng.uniform(3.5, 5.5))
    W = b.W
    b.H = H = ds + cw + dn
    h = 0.5 * b.t
    ws = b.wall(True, ds, 0.0, W)
    wn = b.wall(True, ds + cw, 0.0, W)
    b.keepout.append((0.0, ds, W, ds + cw))
    start = b.start_at(float(rng.uniform(1.5, W - 1.5)), ds + 0.5 * cw)
    b.fill(_Area(0.0, 0.0, W, ds, {"S": None, "N": ws, "W": None, "E": None}, {"N"}), 2.8, 5.0)
    if rng.random() < 0.7:
        # A dead-end stub corridor through the north band, ending at the outer wall or at a room.
        sw = float(rng.uniform(1.3, 1.8))
        xs = float(rng.uniform(0.3 * W, 0.7 * W - sw))
        wl = b.wall(False, xs, ds + cw, H)
        wr = b.wall(False, xs + sw, ds + cw, H)
        b.open_side(_Area(0.0, 0.0, W, ds + cw, {"N": wn}, set()), "N", xs + h, xs + sw - h)
        end = H if rng.random() < 0.5 or dn < 4.4 else float(rng.uniform(ds + cw + 2.0, H - 2.2))
        b.keepout.append((xs, ds + cw, xs + sw, end))
        if end < H:
            we = b.wall(True, end, xs, xs + sw)
            top = _Area(xs, end, xs + sw, H, {"S": we, "N": None, "W": wl, "E": wr}, {"S"})
            if rng.random() < 0.5 and b.can_door(top, "S"):
                b.room(top)
            else:
                _solid_core(b, top)
        left = _Area(0.0, ds + cw, xs, H, {"S": wn, "N": None, "W": None, "E": wl}, {"S", "E"})
        right = _Area(xs + sw, ds + cw, W, H, {"S": wn, "N": None, "W": wr, "E": None}, {"S", "W"})
        if end < H:
            wl.blocked.append((end - 0.5, H + 1.0))
            wr.blocked.append((end - 0.5, H + 1.0))
        for a in (left, right):
            if a.x1 - a.x0 < 2.8:
                raise _Retry("the stub is too close to the end")
            b.fill(a, 2.8, 5.0)
    else:
        b.fill(_Area(0.0, ds + cw, W, H, {"S": wn, "N": None, "W": None, "E": None}, {"S"}), 2.8, 5.0)
    for r in b.rooms:
        b.furnish(r, int(rng.integers(2, 6)))
    # A cabinet or two in the corridor if it is wide enough (1.2 m left beside it).
    if cw > 1.9:
        b.keepout = [k for k in b.keepout if k != (0.0, ds, W, ds + cw)]
        for _ in range(2):
            x = float(rng.uniform(1.0, W - 2.0))
            bx = (x, ds + h - _EMBED_M, x + 0.8, ds + h + 0.45)
            if b.free_box(bx, AISLE_M):
                b.box(*bx, 0.0, 1.5, "cabinet")
    return start


def _diagonal_partition(
    b: _Builder, r: _Room, height_m: float, thickness_m: float, length_m: tuple[float, float]
) -> None:
    """A free-standing straight partition at 20-75 degrees, at least AISLE_M from everything."""
    rng = b.rng
    for _ in range(8):
        L = float(rng.uniform(*length_m))
        ang = float(rng.uniform(0.35, 1.3)) * (1.0 if rng.random() < 0.5 else -1.0)
        dx, dy = 0.5 * L * math.cos(ang), 0.5 * L * math.sin(ang)
        mx, my = abs(dx) + AISLE_M + 0.1, abs(dy) + AISLE_M + 0.1
        if r.x1 - r.x0 < 2 * mx or r.y1 - r.y0 < 2 * my:
            continue
        cx = float(rng.uniform(r.x0 + mx, r.x1 - mx))
        cy = float(rng.uniform(r.y0 + my, r.y1 - my))
        bb = (cx - abs(dx) - 0.1, cy - abs(dy) - 0.1, cx + abs(dx) + 0.1, cy + abs(dy) + 0.1)
        if b.free_box(bb, AISLE_M):
            b.prisms.append(
                Prism.segment_wall(cx - dx, cy - dy, cx + dx, cy + dy, thickness_m, 0.0, height_m, "partition", "diag")
            )
            b.solid.append(bb)
            return


def _column(b: _Builder, x: float, y: float, rad: float) -> None:
    bb = (x - rad, y - rad, x + rad, y + rad)
    if b.free_box(bb, AISLE_M):
        b.prisms.append(Prism.cylinder(x, y, rad, 0.0, b.ceiling, "column", f"column_{len(b.prisms)}"))
        b.solid.append(bb)


def _lab(b: _Builder) -> tuple[float, float]:
    rng = b.rng
    cw = float(rng.uniform(1.4, 2.0))
    W, H = b.W, b.H
    wc = b.wall(True, cw, 0.0, W)
    b.keepout.append((0.0, 0.0, W, cw))
    start = b.start_at(float(rng.uniform(1.0, 3.0)), 0.5 * cw)
    n_labs = int(rng.integers(2, 4))
    b.fill(
        _Area(0.0, cw, W, H, {"S": wc, "N": None, "W": None, "E": None}, {"S"}),
        W / (n_labs + 1.0),
        W / n_labs + 0.5,
        0.6,
    )
    for r in list(b.rooms):
        if r.x1 - r.x0 > 7.0 and rng.random() < 0.7:
            for _ in range(3):
                _column(b, float(rng.uniform(r.x0 + 2.0, r.x1 - 2.0)), float(rng.uniform(r.y0 + 2.0, r.y1 - 2.0)), 0.25)
        if rng.random() < 0.7:
            _diagonal_partition(b, r, 2.0, 0.08, (1.5, 3.0))
        # Racks and shelves through the laser's plane, free-standing, in rows.
        for _ in range(int(rng.integers(1, 4))):
            h = float(rng.choice([1.4, 1.8, 2.2]))
            long_, short = float(rng.uniform(1.0, 2.5)), float(rng.uniform(0.4, 0.6))
            w, d = (short, long_) if rng.random() < 0.5 else (long_, short)
            b.free_standing(r, w, d, h, "rack")
        # Desks and benches below the plane (they show when the vehicle tilts).
        for _ in range(int(rng.integers(3, 8))):
            w, d = float(rng.uniform(1.2, 1.8)), 0.8
            if rng.random() < 0.5:
                w, d = d, w
            if r.x1 - r.x0 < w + 2 * AISLE_M or r.y1 - r.y0 < d + 2 * AISLE_M:
                continue
            x = float(rng.uniform(r.x0 + AISLE_M, r.x1 - AISLE_M - w))
            y = float(rng.uniform(r.y0 + AISLE_M, r.y1 - AISLE_M - d))
            if b.free_box((x, y, x + w, y + d), AISLE_M):
                bench = rng.random() < 0.3
                b.desk(x, y, x + w, y + d, top_m=0.85 if bench else 0.75, kind="bench" if bench else "desk")
                if not bench:
                    b.chair(x + 0.5 * w, y - 0.3)
        b.furnish(r, int(rng.integers(3, 7)), tall_p=0.6)
        for _ in range(int(rng.integers(0, 3))):
            b.free_standing(r, 0.5, 0.5, 0.4, "robot")
    return start


def _atrium(b: _Builder) -> tuple[float, float]:
    rng = b.rng
    W = b.W
    hall_h = float(rng.uniform(13.0, 19.0))
    band = float(rng.uniform(3.8, 5.0))
    b.H = hall_h + band
    r_round = float(rng.uniform(3.0, min(6.0, 0.5 * hall_h - 0.5)))
    ch = float(rng.uniform(1.5, 3.5))
    wb = b.wall(True, hall_h, 0.0, W)
    hall = _Room(0.0, 0.0, W, hall_h - 0.5 * b.t, [], "hall")
    start = b.start_at(r_round + 1.0, 0.5 * hall_h)
    # No side-room door opens onto the round end or a diagonal corner.
    wb.blocked += [(-10.0, r_round + 0.3), (W - ch - 0.3, W + 10.0)]
    b.fill(_Area(0.0, hall_h, W, b.H, {"S": wb, "N": None, "W": None, "E": None}, {"S"}), 3.0, 5.5)
    # The round end (west): two quarter-circle fillets; the diagonal corners (east): two triangles.
    for corner in ("SW", "NW"):
        b.corner_fill(hall, corner, r_round, round_=True, force=True)
    for corner in ("SE", "NE"):
        b.corner_fill(hall, corner, ch, round_=False, force=True)
    # Columns in two rows, kiosks, benches (low), planters, a free-standing diagonal wall.
    sx = float(rng.uniform(4.5, 7.0))
    rows = (float(rng.uniform(3.0, 4.5)), hall_h - float(rng.uniform(3.0, 4.5)))
    for x in np.arange(r_round + 2.0, W - ch - 1.5, sx):
        for y in rows:
            _column(b, float(x), y, 0.3)
    for _ in range(int(rng.integers(2, 5))):
        b.free_standing(hall, float(rng.uniform(1.0, 1.6)), float(rng.uniform(1.0, 1.6)), 1.3, "kiosk")
    for _ in range(int(rng.integers(2, 5))):
        b.free_standing(hall, float(rng.uniform(1.5, 2.2)), 0.5, 0.45, "bench")
    for _ in range(int(rng.integers(2, 5))):
        rad = float(rng.uniform(0.35, 0.6))
        x = float(rng.uniform(AISLE_M + rad, W - AISLE_M - rad))
        y = float(rng.uniform(AISLE_M + rad, hall_h - AISLE_M - rad))
        bb = (x - rad, y - rad, x + rad, y + rad)
        if b.free_box(bb, AISLE_M):
            h = float(rng.choice([0.7, 1.6, 2.2]))
            b.prisms.append(Prism.cylinder(x, y, rad, 0.0, h, "planter", f"planter_{len(b.prisms)}", sides=12))
            b.solid.append(bb)
    _diagonal_partition(b, hall, b.ceiling, 0.15, (2.0, 4.0))
    for r in b.rooms:
        b.furnish(r, int(rng.integers(2, 5)))
    return start


def _corridor(b: _Builder) -> tuple[float, float]:
    rng = b.rng
    W = b.W
    ds, cw, dn = float(rng.uniform(4.0, 7.0)), float(rng.uniform(1.2, 1.9)), float(rng.uniform(6.0, 10.0))
    b.H = H = ds + cw + dn
    h = 0.5 * b.t
    ws = b.wall(True, ds, 0.0, W)
    wn = b.wall(True, ds + cw, 0.0, W)
    b.keepout.append((0.0, ds, W, ds + cw))
    start = b.start_at(float(rng.uniform(1.5, 4.0)), ds + 0.5 * cw)
    b.fill(_Area(0.0, 0.0, W, ds, {"S": None, "N": ws, "W": None, "E": None}, {"N"}), 3.0, 6.0)
    # Branches north off the spine: each a corridor that ends at the outer wall or in a dead end
    # (round, diagonal or square), beyond which lies a room or a solid core.
    xs: list[float] = []
    for x in sorted(float(v) for v in rng.uniform(3.0, W - 5.0, size=int(rng.integers(2, 4)))):
        if (not xs or x - xs[-1] > 7.0) and x > 3.0:
            xs.append(x)
    x_prev, w_prev = 0.0, None
    north: _Area = _Area(0.0, 0.0, W, ds + cw, {"N": wn}, set())
    for x in xs:
        bw = float(rng.uniform(1.2, 1.7))
        wl = b.wall(False, x, ds + cw, H)
        wr = b.wall(False, x + bw, ds + cw, H)
        b.open_side(north, "N", x + h, x + bw - h)
        end = H if rng.random() < 0.4 else float(rng.uniform(ds + cw + 3.0, H - 2.5))
        b.keepout.append((x, ds + cw, x + bw, end))
        if end < H:
            we = b.wall(True, end, x, x + bw)
            top = _Area(x, end, x + bw, H, {"S": we, "N": None, "W": wl, "E": wr}, {"S"})
            wl.blocked.append((end - 0.5, H + 1.0))
            wr.blocked.append((end - 0.5, H + 1.0))
            if rng.random() < 0.5 and b.can_door(top, "S"):
                b.room(top)
            else:
                _solid_core(b, top)
                dead = _Room(x + h, ds + cw, x + bw - h, end - h, [], "corridor")
                shape = rng.random()
                if shape < 0.7:
                    for corner in ("NW", "NE"):
                        b.corner_fill(dead, corner, 0.5 * (bw - b.t) - 0.02, round_=shape < 0.35, force=True)
        seg = _Area(x_prev, ds + cw, x, H, {"S": wn, "N": None, "W": w_prev, "E": wl}, {"S", "E"})
        if w_prev is not None:
            seg.corridor.add("W")
        b.fill(seg, 3.0, 6.0)
        x_prev, w_prev = x + bw, wr
    seg = _Area(x_prev, ds + cw, W, H, {"S": wn, "N": None, "W": w_prev, "E": None}, {"S"})
    if w_prev is not None:
        seg.corridor.add("W")
    if W - x_prev < 3.0:
        raise _Retry("the last branch is too close to the end")
    b.fill(seg, 3.0, 6.0)
    for r in b.rooms:
        b.furnish(r, int(rng.integers(2, 5)))
    return start


_KIND_SIZE: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "office": ((18.0, 30.0), (10.0, 10.0)),
    "lab": ((16.0, 26.0), (12.0, 18.0)),
    "atrium": ((22.0, 32.0), (18.0, 18.0)),
    "corridor": ((34.0, 48.0), (14.0, 14.0)),
}
_LAYOUTS = {"office": _office, "lab": _lab, "atrium": _atrium, "corridor": _corridor}


# ---------------------------------------------------------------- checks


@dataclass(frozen=True)
class BuildingCheck:
    """What :func:`check_building` found: ``closed`` (the start's free space never reaches the outside),
    ``components`` (8-connected components of free space inside), ``free_m2`` and ``reachable_m2`` (the part a
    disc of the vehicle's radius reaches from the start, dilated by the radius), ``start_clearance_m``."""

    closed: bool
    components: int
    free_m2: float
    reachable_m2: float
    start_clearance_m: float

    @property
    def ok(self) -> bool:
        return self.closed and self.components == 1 and self.start_clearance_m >= 0.6


def check_building(world: World, z_m: float = START_HEIGHT_M, radius_m: float = 0.28) -> BuildingCheck:
    """Rasterise ``world`` at ``z_m`` (5 cm) and check it is closed, its free space one piece, its start clear."""
    truth = true_occupancy(world, z_m, margin_m=0.5)
    return _check(truth, world, radius_m)


def _check(truth: OccupancyTruth, world: World, radius_m: float) -> BuildingCheck:
    free = ~truth.occupied
    eight = np.ones((3, 3), dtype=bool)
    labels, n = ndimage.label(free, structure=eight)
    assert world.start_xyz_yaw is not None
    r, c = truth.cell_of(world.start_xyz_yaw[0], world.start_xyz_yaw[1])
    lab = labels[r, c]
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    closed = lab != 0 and lab not in set(border.tolist())
    inside = [k for k in range(1, n + 1) if k not in set(border.tolist())]
    res = truth.resolution_m
    dist = ndimage.distance_transform_edt(free) * res
    from hoverfly.eval.coverage import reachable_free

    reach = reachable_free(truth, (world.start_xyz_yaw[0], world.start_xyz_yaw[1]), radius_m)
    in_free = np.isin(labels, inside)
    return BuildingCheck(
        closed=bool(closed),
        components=len(inside),
        free_m2=float(in_free.sum()) * res * res,
        reachable_m2=float(reach.sum()) * res * res,
        start_clearance_m=float(dist[r, c]),
    )


# ---------------------------------------------------------------- entry point


def generate_world(kind: str, seed: int) -> World:
    """The building of ``kind`` (one of :data:`KINDS`) drawn with ``seed`` (an integer >= 0): the same each call.

    Raises WorldError for an unknown kind or a negative seed."""
    if kind not in KINDS:
        raise WorldError(f"unknown building kind {kind!r}; known: {', '.join(KINDS)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise WorldError(f"building seed {seed!r}: must be an integer >= 0")
    rng = np.random.default_rng([list(KINDS).index(kind), int(seed)])
    (w0, w1), (h0, h1) = _KIND_SIZE[kind]
    why = ""
    for attempt in range(MAX_ATTEMPTS):
        b = _Builder(rng, float(rng.uniform(w0, w1)), float(rng.uniform(h0, h1)), float(rng.uniform(2.6, 3.4)))
        try:
            start = _LAYOUTS[kind](b)
        except _Retry as e:
            why = str(e)
            continue
        name = f"{kind}-{seed}"
        desc = f"generated {kind} {b.W:.1f} x {b.H:.1f} m, seed {seed}: {KINDS[kind]}"
        world = b.world(name, start, desc)
        check = check_building(world)
        if check.ok:
            return world
        why = f"attempt {attempt}: {check}"
    raise WorldError(f"generate_world({kind!r}, {seed}): no valid layout in {MAX_ATTEMPTS} attempts ({why})")
