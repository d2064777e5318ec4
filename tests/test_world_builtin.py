"""Built-in worlds: sizes as claimed, closed outer walls, free starts, height-dependent clutter, a corridor loop."""

from __future__ import annotations

import itertools
import math
from functools import cache

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy import ndimage

from hoverfly.viz.world_plot import plot_world, save_world_png
from hoverfly.world.builtin import (
    BUILTIN_WORLDS,
    HALLWAYS_CORRIDOR_CENTRELINE_XY_M,
    HALLWAYS_CORRIDOR_WIDTH_M,
    HALLWAYS_DOOR_WIDTH_M,
    LAB_DESK_CENTRES_XY_M,
    builtin_world,
    corridor_length_m,
    hallway_rooms,
)
from hoverfly.world.model import World, WorldError
from hoverfly.world.occupancy import OccupancyTruth, true_occupancy

RES_M = 0.05


@cache
def world(name: str) -> World:
    return builtin_world(name)


@cache
def slice_at(name: str, z_m: float) -> OccupancyTruth:
    return true_occupancy(world(name), z_m, RES_M)


def free_component(grid: OccupancyTruth, x_m: float, y_m: float, occupied: NDArray[np.bool_] | None = None):
    """Boolean mask of the 4-connected free region holding (x_m, y_m)."""
    occ = grid.occupied if occupied is None else occupied
    labels, _ = ndimage.label(~occ)
    r, c = grid.cell_of(x_m, y_m)
    assert labels[r, c] != 0, "point is not free"
    return labels == labels[r, c]


def test_names_and_descriptions() -> None:
    assert set(BUILTIN_WORLDS) == {"room", "lobby", "lab", "hallways"}
    for name, text in BUILTIN_WORLDS.items():
        w = world(name)
        assert w.name == name
        assert w.description == text and text


def test_unknown_name_lists_known() -> None:
    with pytest.raises(WorldError, match=r"unknown built-in world 'attic'; known: room, lobby, lab, hallways"):
        builtin_world("attic")


@pytest.mark.parametrize("name", list(BUILTIN_WORLDS))
def test_deterministic(name: str) -> None:
    a, b = builtin_world(name), builtin_world(name)
    assert len(a.prisms) == len(b.prisms)
    for p, q in zip(a.prisms, b.prisms, strict=True):
        assert np.array_equal(p.footprint_xy_m, q.footprint_xy_m)
        assert (p.z_min_m, p.z_max_m, p.kind, p.name) == (q.z_min_m, q.z_max_m, q.kind, q.name)
    assert (a.name, a.floor_z_m, a.ceiling_z_m, a.start_xyz_yaw) == (
        b.name,
        b.floor_z_m,
        b.ceiling_z_m,
        b.start_xyz_yaw,
    )


@pytest.mark.parametrize("name", list(BUILTIN_WORLDS))
def test_heights_start_and_walls(name: str) -> None:
    w = world(name)
    assert w.floor_z_m == 0.0
    assert 2.7 <= w.ceiling_z_m <= 4.0
    assert w.start_xyz_yaw is not None
    x, y, z, yaw = w.start_xyz_yaw
    assert z == 1.0
    assert math.isfinite(yaw)
    walls = [p for p in w.prisms if p.kind == "wall"]
    assert len(walls) >= 4
    for p in walls:
        assert (p.z_min_m, p.z_max_m) == (w.floor_z_m, w.ceiling_z_m), p.name
    for p in w.prisms:
        assert w.floor_z_m <= p.z_min_m < p.z_max_m <= w.ceiling_z_m, p.name
    assert len(w.prisms) <= 500
    # The start has at least 0.5 m of free space around it at its height.
    grid = slice_at(name, z)
    xs, ys = grid.cell_centres_xy_m()
    near = (xs[None, :] - x) ** 2 + (ys[:, None] - y) ** 2 <= 0.5**2
    assert near.sum() > 300
    assert not np.any(grid.occupied & near)


@pytest.mark.parametrize("name", list(BUILTIN_WORLDS))
@pytest.mark.parametrize("z_m", [0.3, 1.0, 2.5])
def test_closed_outer_boundary(name: str, z_m: float) -> None:
    """The free space around the start never reaches the edge of a grid that has a margin round the world."""
    w = world(name)
    assert w.start_xyz_yaw is not None
    grid = slice_at(name, z_m)
    comp = free_component(grid, w.start_xyz_yaw[0], w.start_xyz_yaw[1])
    assert comp.sum() > 1000
    assert not (comp[0, :].any() or comp[-1, :].any() or comp[:, 0].any() or comp[:, -1].any())


def test_room_size() -> None:
    x0, y0, x1, y1 = world("room").bounds_xy_m()
    assert 8.0 <= x1 - x0 <= 8.6 and 6.0 <= y1 - y0 <= 6.6
    # Walls always within laser range: the room's diagonal is far below 30 m.
    assert math.hypot(x1 - x0, y1 - y0) < 30.0


def test_lobby_size_columns_angles_and_sight_lines() -> None:
    w = world("lobby")
    x0, y0, x1, y1 = w.bounds_xy_m()
    assert x1 - x0 >= 40.0 and y1 - y0 >= 25.0
    assert sum(p.kind == "column" for p in w.prisms) >= 6
    # Non-axis-aligned outer walls: some wall edge is neither along x nor along y.
    angles = []
    for p in w.prisms:
        if p.kind == "wall":
            d = np.diff(np.vstack([p.footprint_xy_m, p.footprint_xy_m[:1]]), axis=0)
            angles += list(np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 90.0)
    assert any(5.0 < a < 85.0 for a in angles)
    # Free-standing obstacles of several heights below the ceiling.
    low = {round(p.z_max_m, 2) for p in w.prisms if p.z_max_m < w.ceiling_z_m}
    assert len(low) >= 4
    assert {"bench", "kiosk", "planter"} <= {p.kind for p in w.prisms}
    # A long sight line: some row of free cells inside the lobby is >= 40 m long.
    assert w.start_xyz_yaw is not None
    grid = slice_at("lobby", 1.0)
    comp = free_component(grid, w.start_xyz_yaw[0], w.start_xyz_yaw[1])
    longest = 0
    for row in comp:
        padded = np.concatenate([[0], row.astype(np.int8), [0]])
        edges = np.flatnonzero(np.diff(padded))
        if edges.size:
            longest = max(longest, int(np.max(edges[1::2] - edges[0::2])))
    assert longest * RES_M >= 40.0


def test_lab_size_and_clutter_by_height() -> None:
    w = world("lab")
    x0, y0, x1, y1 = w.bounds_xy_m()
    assert 20.0 <= x1 - x0 <= 20.6 and 15.0 <= y1 - y0 <= 15.6
    kinds = {p.kind for p in w.prisms}
    assert {"desk", "chair", "shelf", "cabinet", "plant"} <= kinds
    shelf_heights = {p.z_max_m for p in w.prisms if p.kind in ("shelf", "cabinet")}
    assert {1.0, 1.5, 2.0} <= shelf_heights
    for p in w.prisms:
        if p.kind == "desk" and p.name.endswith("_top"):
            assert 0.72 <= p.z_min_m < p.z_max_m <= 0.75
        if p.kind == "plant":
            assert 1.0 <= p.z_max_m <= 1.4
    # Every desk top is seen at 0.74 m and not at 0.5 m or 1.5 m.
    for cx, cy in LAB_DESK_CENTRES_XY_M:
        assert slice_at("lab", 0.74).is_occupied(cx, cy)
        assert not slice_at("lab", 0.5).is_occupied(cx, cy)
        assert not slice_at("lab", 1.5).is_occupied(cx, cy)
    # The slices at 0.5 m and 1.5 m differ clearly, away from the outer walls.
    low, high = slice_at("lab", 0.5).occupied, slice_at("lab", 1.5).occupied
    xs, ys = slice_at("lab", 0.5).cell_centres_xy_m()
    inside = ((xs[None, :] > 0.05) & (xs[None, :] < 19.95)) & ((ys[:, None] > 0.05) & (ys[:, None] < 14.95))
    differ = np.sum((low ^ high) & inside)
    assert differ >= 0.3 * np.sum((low | high) & inside)


def test_hallways_corridor_length_and_width() -> None:
    assert corridor_length_m() >= 80.0
    assert 1.5 <= HALLWAYS_CORRIDOR_WIDTH_M <= 2.5
    assert 0.9 <= HALLWAYS_DOOR_WIDTH_M <= 1.0
    grid = slice_at("hallways", 1.0)
    line = HALLWAYS_CORRIDOR_CENTRELINE_XY_M
    widths = []
    for a, b in itertools.pairwise(line):
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        for s in np.arange(1.5, np.linalg.norm(b - a) - 1.5, 1.0):
            p = a + s * d
            assert not grid.is_occupied(*p)
            reach = []
            for sign in (1.0, -1.0):
                t = 0.0
                while not grid.is_occupied(*(p + sign * t * n)):
                    t += RES_M / 2
                reach.append(t)
            widths.append(sum(reach))
    assert min(widths) >= HALLWAYS_CORRIDOR_WIDTH_M - 0.1
    assert abs(float(np.median(widths)) - HALLWAYS_CORRIDOR_WIDTH_M) <= 0.1


def test_hallways_door_gaps() -> None:
    """The corridor's south wall has one door per room of the south band, each ~0.9 m wide."""
    grid = slice_at("hallways", 1.0)
    (x0, y0), (x1, _) = HALLWAYS_CORRIDOR_CENTRELINE_XY_M[0], HALLWAYS_CORRIDOR_CENTRELINE_XY_M[1]
    y_wall = y0 - 0.5 * HALLWAYS_CORRIDOR_WIDTH_M - 0.03
    reach = 0.5 * HALLWAYS_CORRIDOR_WIDTH_M
    xs = np.arange(x0 - reach, x1 + reach, RES_M / 2)
    free = np.array([not grid.is_occupied(x, y_wall) for x in xs])
    padded = np.concatenate([[0], free.astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(padded))
    gaps_m = (edges[1::2] - edges[0::2]) * RES_M / 2
    south_rooms = [r for r in hallway_rooms() if r[1] == 0.0]
    assert len(gaps_m) == len(south_rooms)
    assert np.all(np.abs(gaps_m - HALLWAYS_DOOR_WIDTH_M) <= 0.1)


def test_hallways_loop_and_rooms_reachable() -> None:
    """Cutting the ring corridor once keeps it connected; cutting it twice splits it: it is a loop."""
    w = world("hallways")
    grid = slice_at("hallways", 1.0)
    line = HALLWAYS_CORRIDOR_CENTRELINE_XY_M
    a_xy = 0.5 * (line[0] + line[1])  # middle of the south corridor
    b_xy = 0.5 * (line[2] + line[3])  # middle of the north corridor
    xs, ys = grid.cell_centres_xy_m()
    half = 0.5 * HALLWAYS_CORRIDOR_WIDTH_M + 0.3

    def cut(occ: NDArray[np.bool_], x_m: float, y_m: float) -> NDArray[np.bool_]:
        """Block the (vertical) corridor at (x_m, y_m) with a 0.2 m thick line across it."""
        out = occ.copy()
        out[np.ix_(np.abs(ys - y_m) <= 0.1, np.abs(xs - x_m) <= half)] = True
        return out

    # Cut where no door opens onto the corridor (a door's two halves would let a room bridge the cut).
    mid_y = 11.0
    west, east = float(line[0, 0]), float(line[1, 0])
    assert free_component(grid, *a_xy)[grid.cell_of(*b_xy)]
    once = cut(grid.occupied, west, mid_y)
    assert free_component(grid, *a_xy, occupied=once)[grid.cell_of(*b_xy)]
    twice = cut(once, east, mid_y)
    assert not free_component(grid, *a_xy, occupied=twice)[grid.cell_of(*b_xy)]
    # Every room opens onto the corridor.
    assert w.start_xyz_yaw is not None
    comp = free_component(grid, w.start_xyz_yaw[0], w.start_xyz_yaw[1])
    rooms = hallway_rooms()
    assert len(rooms) >= 20
    for x0, y0, x1, y1, _side in rooms:
        assert comp[grid.cell_of(0.5 * (x0 + x1), 0.5 * (y0 + y1))]


def test_plot_world(tmp_path) -> None:
    w = world("room")
    fig = plot_world(w)
    ax = fig.axes[0]
    assert "room" in ax.get_title()
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert fig.axes[1].get_ylabel() == "top height (m)"
    out = save_world_png(w, tmp_path / "img" / "room.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
