"""True occupancy slices: exact cells for a box, height selection, the even-odd test against matplotlib."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from hoverfly.world.model import Prism, World, WorldError
from hoverfly.world.occupancy import points_in_polygon, true_occupancy


def box_world() -> World:
    return World("box", (Prism.box(1.0, 0.5, 2.0, 1.5, 0.0, 3.0),), 0.0, 3.0)


def test_box_gives_exact_cells() -> None:
    grid = true_occupancy(box_world(), 1.0, resolution_m=0.1, bounds_xy_m=(0.0, 0.0, 3.0, 2.0))
    assert grid.shape == (20, 30)
    assert grid.origin_xy_m == (0.0, 0.0)
    expected = np.zeros((20, 30), dtype=bool)
    expected[5:15, 10:20] = True
    assert np.array_equal(grid.occupied, expected)
    assert grid.is_occupied(1.5, 1.0) and not grid.is_occupied(0.5, 1.0)
    assert grid.extent_xy_m() == pytest.approx((0.0, 0.0, 3.0, 2.0))


def test_row_index_grows_with_y() -> None:
    w = World("high", (Prism.box(0.0, 1.8, 0.5, 2.0, 0.0, 3.0),), 0.0, 3.0)
    grid = true_occupancy(w, 1.0, resolution_m=0.1, bounds_xy_m=(0.0, 0.0, 1.0, 2.0))
    rows, cols = np.nonzero(grid.occupied)
    assert set(rows.tolist()) == {18, 19}
    assert set(cols.tolist()) == {0, 1, 2, 3, 4}
    assert grid.cell_of(0.25, 1.95) == (19, 2)


def test_default_bounds_add_margin() -> None:
    grid = true_occupancy(box_world(), 1.0, resolution_m=0.1, margin_m=0.5)
    assert grid.origin_xy_m == pytest.approx((0.5, 0.0))
    assert grid.shape == (20, 20)
    assert grid.occupied.sum() == 100
    assert not grid.occupied.flags.writeable


def test_desk_top_only_at_its_height() -> None:
    desk = Prism.box(0.0, 0.0, 1.6, 0.8, 0.72, 0.75, "desk", "top")
    w = World("desk", (desk,), 0.0, 3.0)
    assert true_occupancy(w, 0.74, 0.05).is_occupied(0.8, 0.4)
    assert not true_occupancy(w, 0.5, 0.05).occupied.any()
    assert not true_occupancy(w, 1.5, 0.05).occupied.any()
    # The z range is closed: the slice exactly at the top still sees the desk.
    assert true_occupancy(w, 0.75, 0.05).occupied.sum() == 32 * 16


def test_rotated_triangle_area() -> None:
    tri = Prism(np.array([[0.0, 0.0], [4.0, 1.0], [1.0, 3.0]]), 0.0, 2.0)
    w = World("tri", (tri,), 0.0, 2.0)
    grid = true_occupancy(w, 1.0, 0.02)
    area = 0.5 * abs(4.0 * 3.0 - 1.0 * 1.0)
    assert grid.occupied.sum() * 0.02**2 == pytest.approx(area, rel=0.02)


def test_points_in_polygon_matches_matplotlib() -> None:
    rng = np.random.default_rng(7)
    poly = np.array([[0, 0], [5, 0], [5, 4], [3, 4], [3, 1.5], [2, 1.5], [2, 4], [0, 4]], dtype=float)  # a U shape
    pts = rng.uniform(-1.0, 6.0, size=(4000, 2))
    ours = points_in_polygon(pts, poly)
    ref = MplPath(poly).contains_points(pts)
    assert ours.shape == (4000,)
    assert np.mean(ours == ref) == 1.0
    assert 0 < ours.sum() < 4000


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"z_m": 1.0, "resolution_m": 0.0}, r"resolution_m \(0.0\) must be a finite number > 0"),
        ({"z_m": 1.0, "margin_m": -1.0}, r"margin_m \(-1.0\) must be a finite number >= 0"),
        ({"z_m": 3.5}, r"z_m \(3.5\) must lie between world 'box' floor_z_m \(0.0\) and ceiling_z_m \(3.0\)"),
        ({"z_m": 1.0, "bounds_xy_m": (0.0, 0.0, 0.0, 1.0)}, r"must have x_max > x_min and y_max > y_min"),
        ({"z_m": 1.0, "bounds_xy_m": (0.0, 0.0, 1.0)}, r"bounds_xy_m must be \(x_min, y_min, x_max, y_max\)"),
    ],
)
def test_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(WorldError, match=match):
        true_occupancy(box_world(), **kwargs)


def test_point_outside_grid() -> None:
    grid = true_occupancy(box_world(), 1.0, 0.1, bounds_xy_m=(0.0, 0.0, 3.0, 2.0))
    with pytest.raises(WorldError, match=r"point \(5.0, 1.0\) m lies outside the occupancy grid"):
        grid.cell_of(5.0, 1.0)
