"""Occupancy grid: kernel vs reference, geometry, growth, copy-on-write, capping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.mapping import _kernels
from hoverfly.mapping.grid import (
    GridConfig,
    OccupancyGrid,
    insert_rays_reference,
    logit,
    shared_memory_bytes,
)
from hoverfly.messages import LaserScan
from hoverfly.validation import ConfigError


def _ring_scan(radius_m: float, n: int = 360) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(-math.pi, math.pi, n, endpoint=False)
    return np.full(n, radius_m), a


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_matches_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    window = rng.uniform(-2.0, 2.0, (128, 192)).astype(np.float32)
    ref = window.copy()
    sx, sy = rng.uniform(40, 150), rng.uniform(30, 100)
    ends = np.column_stack([rng.uniform(-10, 200, 400), rng.uniform(-10, 140, 400)])  # some leave the window
    hit = rng.random(400) < 0.7
    args = (0.85, -0.4, -2.5, 2.5)
    info, touched = _kernels.insert_rays(window, sx, sy, ends, hit, *args, 64)
    cells = insert_rays_reference(ref, sx, sy, ends, hit, *args)
    assert info[4] == len(cells)
    assert np.array_equal(window, ref)
    rows = [r for r, _ in cells]
    cols = [c for _, c in cells]
    assert (info[0], info[1], info[2], info[3]) == (min(rows), max(rows), min(cols), max(cols))
    expect_tiles = {(r // 64, c // 64) for r, c in cells}
    assert set(zip(*np.nonzero(touched), strict=True)) == expect_tiles


def test_kernel_axis_aligned_and_zero_length_rays() -> None:
    window = np.zeros((16, 16), dtype=np.float32)
    ref = window.copy()
    ends = np.array([[12.5, 3.5], [3.5, 12.5], [3.5, 3.5], [0.2, 3.5]])
    hit = np.array([True, True, True, False])
    info, _ = _kernels.insert_rays(window, 3.5, 3.5, ends, hit, 1.0, -0.5, -5.0, 5.0, 8)
    insert_rays_reference(ref, 3.5, 3.5, ends, hit, 1.0, -0.5, -5.0, 5.0)
    assert np.array_equal(window, ref)
    assert window[3, 12] == 1.0 and window[12, 3] == 1.0
    assert window[3, 3] == 1.0  # the sensor cell holds a return: the hit wins over every pass
    assert window[3, 0] == -0.5 and window[3, 7] == -0.5
    assert info[4] == np.count_nonzero(window)


def test_ring_scan_geometry_and_growth() -> None:
    cfg = GridConfig(resolution_m=0.1, chunk_cells=16)
    g = OccupancyGrid(cfg, origin_xy_m=(-1.0, 2.0))
    assert g.shape == (0, 0) and g.memory_bytes() == 0 and g.occupied_points_xy().shape == (0, 2)
    r, a = _ring_scan(2.0, 720)
    for _ in range(3):
        g.insert_ranges([5.0, 5.0, 0.3], r, a, 30.0)
    occ = g.occupied_points_xy()
    d = np.hypot(occ[:, 0] - 5.0, occ[:, 1] - 5.0)
    assert occ.shape[0] > 100
    assert np.all(np.abs(d - 2.0) < 0.1 * math.sqrt(2))
    # The centre is free, outside the ring unknown.
    assert g.log_odds_at([[5.0, 5.0], [5.5, 4.6]]).max() < logit(cfg.free_threshold)
    assert g.log_odds_at([[8.0, 8.0], [100.0, -50.0]]).tolist() == [0.0, 0.0]
    ny, nx = g.shape
    assert g.probability().shape == (ny, nx) and 40 <= nx <= 42 and 40 <= ny <= 42
    x0, y0, x1, y1 = g.extent_xy_m()
    assert x0 <= 3.0 + 1e-9 and x1 >= 7.0 - 1e-9 and y0 <= 3.0 + 1e-9 and y1 >= 7.0 - 1e-9
    # Extent aligned to the anchor.
    assert abs((x0 + 1.0) / 0.1 - round((x0 + 1.0) / 0.1)) < 1e-9
    masks = g.occupied_mask().astype(int) + g.free_mask().astype(int) + g.unknown_mask().astype(int)
    assert np.all(masks == 1)
    mem_room = g.memory_bytes()
    assert mem_room == g.n_tiles * 16 * 16 * 4
    # Growth: a second room 20 m away adds tiles for its own area only, not the gap between.
    g.insert_ranges([25.0, 5.0, 0.0], r, a, 30.0)
    assert g.memory_bytes() <= 2.2 * mem_room
    assert g.shape[1] > 200


def test_dense_arrays_match_lookups() -> None:
    g = OccupancyGrid(GridConfig(resolution_m=0.05, chunk_cells=8))
    rng = np.random.default_rng(3)
    g.insert_ranges([0.0, 0.0, 0.0], rng.uniform(0.5, 3.0, 200), np.linspace(-3, 3, 200), 30.0)
    lo = g.log_odds()
    xs, ys = g.cell_centres_xy_m()
    gx, gy = np.meshgrid(xs, ys)
    looked = g.log_odds_at(np.column_stack([gx.ravel(), gy.ravel()])).reshape(lo.shape)
    assert np.array_equal(lo, looked)
    assert np.allclose(g.probability(), 1.0 / (1.0 + np.exp(-lo.astype(np.float64))))


def _dense_occupied_points(g: OccupancyGrid) -> np.ndarray:
    rows, cols = np.nonzero(g.occupied_mask())
    xs, ys = g.cell_centres_xy_m()
    return np.column_stack([xs[cols], ys[rows]])


def _sorted(p: np.ndarray) -> np.ndarray:
    return p[np.lexsort((p[:, 1], p[:, 0]))]


def test_occupied_points_cache_follows_updates() -> None:
    g = OccupancyGrid(GridConfig(chunk_cells=16), origin_xy_m=(0.3, -0.2))
    r, a = _ring_scan(1.5)
    g.insert_ranges([0.0, 0.0, 0.0], r, a, 30.0)
    first = g.occupied_points_xy()
    assert np.allclose(_sorted(first), _sorted(_dense_occupied_points(g)))
    h = g.copy()
    h.insert_ranges([2.0, 0.5, 0.0], np.full_like(r, 0.7), a, 30.0)
    assert np.allclose(_sorted(h.occupied_points_xy()), _sorted(_dense_occupied_points(h)))
    assert np.array_equal(g.occupied_points_xy(), first)  # the original's points did not change


def test_copy_on_write_shares_tiles() -> None:
    cfg = GridConfig(chunk_cells=16)
    g = OccupancyGrid(cfg)
    r, a = _ring_scan(1.5)
    g.insert_ranges([0.0, 0.0, 0.0], r, a, 30.0)
    before = g.log_odds()
    copies = [g.copy() for _ in range(30)]
    assert shared_memory_bytes([g, *copies]) == g.memory_bytes()
    copies[0].insert_ranges([3.0, 0.0, 0.0], r, a, 30.0)
    assert np.array_equal(g.log_odds(), before)  # the original is untouched
    assert np.array_equal(copies[1].log_odds(), before)
    assert not np.array_equal(copies[0].log_odds(), before)
    shared = shared_memory_bytes([g, *copies])
    assert g.memory_bytes() < shared < 2 * copies[0].memory_bytes()


def test_far_returns_and_no_return_beams() -> None:
    cfg = GridConfig(resolution_m=0.1, max_range_m=2.0, free_on_no_return_m=1.0)
    g = OccupancyGrid(cfg)
    g.insert_scan([0.0, 0.0, 0.0], np.array([[5.0, 0.0]]), np.array([[0.0, 3.0]]))
    assert g.occupied_points_xy().shape == (0, 2)  # the far return only clears space
    lo = g.log_odds_at([[1.95, 0.01], [2.3, 0.01], [0.01, 0.95], [0.01, 1.2]])
    assert lo[0] < 0 and lo[1] == 0 and lo[2] < 0 and lo[3] == 0
    # Default: a beam without a return changes nothing.
    g2 = OccupancyGrid(GridConfig())
    g2.insert_ranges([0.0, 0.0, 0.0], [math.inf, 30.0, 40.0], [0.0, 1.0, 2.0], 30.0)
    assert g2.shape == (0, 0) and g2.n_scans == 1


def test_insert_laser_scan_matches_insert_scan() -> None:
    n = 200
    r = np.full(n, 2.0)
    r[50:60] = math.inf  # no return
    r[60:65] = 30.0  # at the sensor's maximum: no return either
    mask = np.zeros(n, dtype=bool)
    mask[:10] = True  # deflected to the floor: ignored
    scan = LaserScan(
        stamp_s=0.0,
        angle_min_rad=-2.0,
        angle_increment_rad=4.0 / n,
        range_min_m=0.1,
        range_max_m=30.0,
        ranges_m=r,
        deflected_mask=mask,
    )
    cfg = GridConfig(free_on_no_return_m=3.0)
    g1 = OccupancyGrid(cfg)
    g1.insert_laser_scan([1.0, 2.0, 0.4], scan)
    a = scan.angles_rad()
    ok = np.ones(n, dtype=bool)
    ok[:10] = ok[50:65] = False
    g2 = OccupancyGrid(cfg)
    dirs = np.column_stack([np.cos(a[50:65]), np.sin(a[50:65])])
    g2.insert_scan([1.0, 2.0, 0.4], np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])]), dirs)
    assert np.array_equal(g1.log_odds(), g2.log_odds())
    assert g1.occupied_points_xy().shape[0] > 50


def _passes_to_clear(cfg: GridConfig, n_hits: int) -> int:
    """Hit a wall cell n_hits times, then make it vanish; count the scans until it reads free."""
    g = OccupancyGrid(cfg)
    target = np.array([[1.025, 0.025]])
    for _ in range(n_hits):
        g.insert_scan([0.025, 0.025, 0.0], np.array([[1.0, 0.0]]))
    assert g.log_odds_at(target)[0] > logit(cfg.occ_threshold)
    for k in range(1, 10_000):
        g.insert_scan([0.025, 0.025, 0.0], np.array([[3.0, 0.0]]))
        if g.log_odds_at(target)[0] < logit(cfg.free_threshold):
            return k
    raise AssertionError("never cleared")


def test_capping_bounds_the_passes_to_clear() -> None:
    capped = GridConfig()
    uncapped = GridConfig(l_max=math.inf, l_min=-math.inf)
    bound = math.ceil((capped.l_max - logit(capped.free_threshold)) / -capped.l_free)
    for n_hits in (20, 100, 400):
        k_cap = _passes_to_clear(capped, n_hits)
        k_unc = _passes_to_clear(uncapped, n_hits)
        assert k_cap == bound  # independent of how long the cell was seen
        expect = (n_hits * uncapped.l_occ - logit(uncapped.free_threshold)) / -uncapped.l_free
        assert abs(k_unc - expect) <= 1.0  # grows with the number of hits
    assert not uncapped.capped and capped.capped


def test_log_odds_stay_within_cap() -> None:
    g = OccupancyGrid(GridConfig(l_max=2.0, l_min=-1.5))
    r, a = _ring_scan(1.0)
    for _ in range(20):
        g.insert_ranges([0.0, 0.0, 0.0], r, a, 30.0)
    lo = g.log_odds()
    assert lo.max() == pytest.approx(2.0) and lo.min() == pytest.approx(-1.5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"resolution_m": 0.0}, "resolution_m"),
        ({"resolution_m": math.nan}, "resolution_m"),
        ({"l_occ": -1.0}, "l_occ"),
        ({"l_free": 0.2}, "l_free"),
        ({"occ_threshold": 1.0}, "occ_threshold"),
        ({"free_threshold": 0.6}, "free_threshold"),
        ({"l_max": 0.1}, "l_max"),
        ({"l_min": 0.0}, "l_min"),
        ({"max_range_m": -1.0}, "max_range_m"),
        ({"max_range_m": math.inf}, "max_range_m"),
        ({"free_on_no_return_m": -1.0}, "free_on_no_return_m"),
        ({"chunk_cells": 4}, "chunk_cells"),
        ({"chunk_cells": 2048}, "chunk_cells"),
        ({"chunk_cells": 16.0}, "chunk_cells"),
        ({"l_occ": "a"}, "l_occ"),
    ],
)
def test_config_errors(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        GridConfig(**kwargs)  # type: ignore[arg-type]


def test_input_errors() -> None:
    g = OccupancyGrid(GridConfig())
    with pytest.raises(ValueError, match="origin_xy_m"):
        OccupancyGrid(GridConfig(), origin_xy_m=(0.0, math.nan))
    with pytest.raises(ValueError, match="pose_xyt"):
        g.insert_scan([0.0, 0.0], np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"points_sensor must have shape \(N, 2\)"):
        g.insert_scan([0.0, 0.0, 0.0], np.zeros((3,)))
    with pytest.raises(ValueError, match="points_sensor contains NaN"):
        g.insert_scan([0.0, 0.0, 0.0], np.array([[math.nan, 0.0]]))
    with pytest.raises(ValueError, match="no_return_dirs_sensor must have shape"):
        g.insert_scan([0.0, 0.0, 0.0], np.zeros((1, 2)), np.zeros((2, 3)))
    g_nr = OccupancyGrid(GridConfig(free_on_no_return_m=1.0))
    with pytest.raises(ValueError, match="zero-length direction"):
        g_nr.insert_scan([0.0, 0.0, 0.0], np.zeros((0, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="same length"):
        g.insert_ranges([0.0, 0.0, 0.0], [1.0, 2.0], [0.0], 30.0)
    with pytest.raises(ValueError, match="angles_rad contains NaN"):
        g.insert_ranges([0.0, 0.0, 0.0], [1.0], [math.nan], 30.0)
    with pytest.raises(ValueError, match="range_max_m"):
        g.insert_ranges([0.0, 0.0, 0.0], [1.0], [0.0], 0.0)
    with pytest.raises(ValueError, match="points_xy_m"):
        g.log_odds_at(np.zeros((2, 3)))
    assert g.shape == (0, 0)
