"""3D ray casting and cylinder collision: analytic cases, kernel == numpy reference, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.sim.config import RaycastConfig
from hoverfly.world.builtin import builtin_world
from hoverfly.world.model import MATERIALS, Prism, World, WorldError, with_materials
from hoverfly.world.raycast import (
    HIT_FLOOR,
    NO_HIT,
    RaycastIndex,
    cast_rays,
    cast_rays_cylinders,
    cast_rays_cylinders_reference,
    cast_rays_detailed,
    cast_rays_detailed_reference,
    cast_rays_reference,
    collides,
    collides_reference,
)

RANGE_M = 30.0


def _desk_world() -> World:
    """A wall face at x = 5 (y in [-2, 2]), a legless desk top over (1..2, 1..2), a short wall."""
    return World(
        "desk-world",
        (
            Prism.box(5.0, -2.0, 6.0, 2.0, 0.0, 3.0, name="wall"),
            Prism.box(1.0, 1.0, 2.0, 2.0, 0.72, 0.75, kind="desk", name="desk-3"),
            Prism.box(-3.0, -4.0, 3.0, -3.5, 0.0, 2.0, name="low-wall"),
            Prism.box(-4.0, 2.0, -3.0, 3.0, 0.5, 1.0, kind="crate"),
        ),
        floor_z_m=0.0,
        ceiling_z_m=3.0,
    )


def _clutter_world() -> World:
    """Non-convex footprints, walls at odd angles, columns, a floating shelf, overlapping prisms."""
    ell = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]], dtype=float) + np.array([2.0, 2.0])
    u_shape = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], dtype=float) + np.array(
        [-6.0, 1.0]
    )
    a = np.linspace(0, 2 * np.pi, 10, endpoint=False)
    rad = np.where(np.arange(10) % 2 == 0, 1.2, 0.5)
    star = np.column_stack([-3.0 + rad * np.cos(a), -4.0 + rad * np.sin(a)])
    prisms = [
        Prism(ell, 0.0, 2.2, name="ell"),
        Prism(u_shape, 0.3, 1.7, kind="shelf", name="u"),
        Prism(star, 0.0, 1.2, kind="plant", name="star"),
        Prism.segment_wall(-8.0, -7.0, 7.0, -2.0, 0.15, 0.0, 2.5, name="slant-1"),
        Prism.segment_wall(6.0, -6.0, 9.0, 6.0, 0.1, 0.0, 2.5, name="slant-2"),
        Prism.segment_wall(-8.0, 7.0, 8.0, 7.3, 0.2, 0.0, 2.5, name="slant-3"),
        Prism.cylinder(1.0, -1.0, 0.3, 0.0, 2.5, name="column-a"),
        Prism.cylinder(-1.5, 4.0, 0.2, 0.0, 2.5, sides=7, name="column-b"),
        Prism.box(-1.0, 0.0, 1.0, 0.8, 1.4, 1.5, kind="shelf", name="floating"),
        Prism.box(0.5, 0.4, 1.5, 1.2, 0.0, 1.0, kind="cabinet", name="overlap"),
        Prism(np.array([[3.0, -3.0], [4.0, -2.5], [3.5, -1.0]]), 0.9, 2.0, kind="tri"),
    ]
    return World("clutter", tuple(prisms), floor_z_m=-0.5, ceiling_z_m=2.5)


def _random_rays(world: World, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Origins over the world's bounds (plus 2 m) and a mix of direction families."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = world.bounds_xy_m()
    f, c = world.floor_z_m, world.ceiling_z_m
    o = np.column_stack(
        [rng.uniform(x0 - 2, x1 + 2, n), rng.uniform(y0 - 2, y1 + 2, n), rng.uniform(f + 0.01, c - 0.01, n)]
    )
    d = rng.normal(size=(n, 3))
    k = n // 6
    h = k // 2
    d[:k, 2] = rng.normal(scale=0.01, size=k)  # near-horizontal
    d[k : 2 * k, 2] = 0.0  # horizontal
    d[2 * k : 2 * k + h] = (0.0, 0.0, -1.0)  # straight down (deflected beams)
    d[2 * k + h : 3 * k] = (0.0, 0.0, 1.0)
    d[3 * k : 3 * k + h, :2] = rng.normal(scale=1e-13, size=(h, 2))  # almost vertical
    ax = np.zeros((k - h, 3))
    ax[np.arange(k - h), rng.integers(0, 2, k - h)] = rng.choice([-1.0, 1.0], k - h)
    d[3 * k + h : 4 * k] = ax  # axis-aligned horizontal
    return o, d


def _assert_same(got: np.ndarray, ref: np.ndarray) -> None:
    assert got.shape == ref.shape
    np.testing.assert_array_equal(np.isinf(got), np.isinf(ref))
    fin = np.isfinite(ref)
    assert np.max(np.abs(got[fin] - ref[fin]), initial=0.0) <= 1e-9


def _one(index: RaycastIndex, origin: list[float], direction: list[float], max_range_m: float = RANGE_M) -> float:
    got = cast_rays(index, np.array(origin), np.array([direction]), max_range_m)
    ref = cast_rays_reference(index.world, np.array(origin), np.array([direction]), max_range_m)
    _assert_same(got, ref)
    return float(got[0])


@pytest.fixture(scope="module")
def desk() -> RaycastIndex:
    return RaycastIndex.build(_desk_world())


# ---------------------------------------------------------------- analytic cases


def test_wall_straight_ahead_at_known_distance(desk: RaycastIndex) -> None:
    assert _one(desk, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]) == 5.0
    assert _one(desk, [0.0, -1.0, 2.5], [7.0, 0.0, 0.0]) == 5.0  # direction need not be unit length
    assert _one(desk, [4.0, 0.0, 1.0], [1.0, 1.0, 0.0]) == pytest.approx(math.sqrt(2.0), abs=1e-12)
    assert _one(desk, [9.0, 0.0, 1.0], [-1.0, 0.0, 0.0]) == 3.0  # the far face, from behind the wall


def test_wall_corner_and_top_edge(desk: RaycastIndex) -> None:
    # Aimed exactly at the corner (5, 2): it counts; a hair left of it misses the wall.
    assert _one(desk, [0.0, 0.0, 1.0], [5.0, 2.0, 0.0]) == pytest.approx(math.sqrt(29.0), abs=1e-12)
    assert _one(desk, [0.0, 0.0, 1.0], [5.0, 2.0 + 1e-6, 0.0]) == math.inf
    assert _one(desk, [0.0, 0.0, 1.0], [5.0, 2.0 - 1e-6, 0.0]) == pytest.approx(5.0 * math.sqrt(1 + 0.16), abs=1e-5)
    # The low wall's top edge at z = 2: level with it is a hit, just above passes over.
    assert _one(desk, [0.0, 0.0, 2.0], [0.0, -1.0, 0.0]) == 3.5
    assert _one(desk, [0.0, 0.0, 2.0 + 1e-9], [0.0, -1.0, 0.0]) == math.inf


def test_tilted_scan_plane_meets_the_floor_at_h_over_sin_phi() -> None:
    for floor_z_m in (0.0, -0.5):
        index = RaycastIndex.build(World("open", (), floor_z_m=floor_z_m, ceiling_z_m=3.0))
        h = 1.0 - floor_z_m
        phi = np.radians([1.0, 5.0, 20.0, 45.0, 89.0, 90.0])
        yaw = np.linspace(-3.0, 3.0, phi.size)
        d = np.column_stack([np.cos(phi) * np.cos(yaw), np.cos(phi) * np.sin(yaw), -np.sin(phi)])
        got = cast_rays(index, np.array([0.3, -0.2, 1.0]), d, 1e3)
        np.testing.assert_allclose(got, h / np.sin(phi), rtol=1e-12)
        # Upwards the ceiling, at (ceiling - h) / sin(phi).
        up = d * [1.0, 1.0, -1.0]
        np.testing.assert_allclose(cast_rays(index, np.array([0.3, -0.2, 1.0]), up, 1e3), 2.0 / np.sin(phi), rtol=1e-12)


def test_desk_top_slices(desk: RaycastIndex) -> None:
    # Level rays towards +x through the desk at y = 1.5: the top's face at 0.74 m, under it at
    # 0.5 m and over it at 1.5 m (both then reach the wall at x = 5).
    assert _one(desk, [0.0, 1.5, 0.74], [1.0, 0.0, 0.0]) == 1.0
    assert _one(desk, [0.0, 1.5, 0.5], [1.0, 0.0, 0.0]) == 5.0
    assert _one(desk, [0.0, 1.5, 1.5], [1.0, 0.0, 0.0]) == 5.0
    # Caps: down onto the top, up into the underside.
    assert _one(desk, [1.5, 1.5, 1.5], [0.0, 0.0, -1.0]) == pytest.approx(1.5 - 0.75, abs=1e-12)
    assert _one(desk, [1.5, 1.5, 0.5], [0.0, 0.0, 1.0]) == pytest.approx(0.72 - 0.5, abs=1e-12)
    # Slanted onto the top from 1.5 m: lands at 0.75 m height after (1.5 - 0.75) / sin(45 deg).
    assert _one(desk, [0.9, 1.5, 1.5], [1.0, 0.0, -1.0]) == pytest.approx(0.75 * math.sqrt(2.0), abs=1e-12)


def test_floor_ceiling_and_max_range(desk: RaycastIndex) -> None:
    assert _one(desk, [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]) == 1.0
    assert _one(desk, [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]) == 2.0
    assert _one(desk, [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]) == math.inf  # open side, level: nothing
    assert _one(desk, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], max_range_m=4.99) == math.inf
    assert _one(desk, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], max_range_m=5.0) == 5.0
    assert _one(desk, [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], max_range_m=0.5) == math.inf
    assert _one(desk, [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], max_range_m=math.inf) == math.inf


def test_origin_inside_solid_gives_zero(desk: RaycastIndex) -> None:
    assert _one(desk, [5.5, 0.0, 1.0], [1.0, 0.0, 0.0]) == 0.0  # inside the wall
    assert _one(desk, [1.5, 1.5, 0.73], [0.0, 0.0, 1.0]) == 0.0  # inside the desk top
    assert _one(desk, [0.0, 0.0, -0.1], [0.0, 0.0, 1.0]) == 0.0  # below the floor
    assert _one(desk, [0.0, 0.0, 3.1], [0.0, 0.0, -1.0]) == 0.0  # above the ceiling


def test_origins_outside_the_grid(desk: RaycastIndex) -> None:
    assert _one(desk, [-20.0, 0.0, 1.0], [1.0, 0.0, 0.0]) == 25.0
    assert _one(desk, [20.0, 0.0, 1.0], [-1.0, 0.0, 0.0]) == 14.0
    assert _one(desk, [20.0, 0.0, 1.0], [1.0, 0.0, 0.0]) == math.inf
    assert _one(desk, [20.0, 30.0, 1.0], [0.0, 0.0, -1.0]) == 1.0
    assert _one(desk, [1.5, 1.5, 1.5], [1e-14, -1e-14, -1.0]) == pytest.approx(0.75, abs=1e-12)


def test_shared_origin_equals_per_ray_origins(desk: RaycastIndex) -> None:
    o, d = _random_rays(desk.world, 200, seed=1)
    shared = cast_rays(desk, o[0], d, RANGE_M)
    per_ray = cast_rays(desk, np.repeat(o[:1], len(d), axis=0), d, RANGE_M)
    np.testing.assert_array_equal(shared, per_ray)
    assert cast_rays(desk, o[0], np.zeros((0, 3)), RANGE_M).shape == (0,)


# ---------------------------------------------------------------- kernel == reference


@pytest.mark.parametrize("cell_size_m", [0.3, 1.0, 7.0])
@pytest.mark.parametrize("make_world", [_desk_world, _clutter_world])
def test_kernel_equals_reference_on_random_rays(make_world: object, cell_size_m: float) -> None:
    assert callable(make_world)
    world = make_world()
    index = RaycastIndex.build(world, RaycastConfig(cell_size_m=cell_size_m))
    o, d = _random_rays(world, 2000, seed=int(cell_size_m * 10))
    got = cast_rays(index, o, d, 12.0)
    _assert_same(got, cast_rays_reference(world, o, d, 12.0))
    # Not a vacuous comparison: hits, misses and blocked origins all occur.
    assert np.sum(np.isinf(got)) > 50 and np.sum(got == 0.0) > 20 and np.sum(np.isfinite(got) & (got > 0)) > 1000
    # A scan from one origin, as the laser casts it.
    got = cast_rays(index, np.array([0.2, 0.1, 1.0]), d, RANGE_M)
    _assert_same(got, cast_rays_reference(world, np.array([0.2, 0.1, 1.0]), d, RANGE_M))


def test_empty_world() -> None:
    world = World("empty", ())
    index = RaycastIndex.build(world)
    o, d = _random_rays(World("box", (Prism.box(-5, -5, 5, 5, 0, 1),)), 300, seed=2)
    got = cast_rays(index, o, d, RANGE_M)
    _assert_same(got, cast_rays_reference(world, o, d, RANGE_M))
    assert np.all(np.isinf(got[d[:, 2] == 0.0]))
    assert collides(index, np.array([0.0, 0.0, 1.0]), 0.3, 0.1) is None


def test_kernel_equals_reference_on_builtin_worlds() -> None:
    builtin = pytest.importorskip("hoverfly.world.builtin")
    assert set(builtin.BUILTIN_WORLDS) >= {"room", "lobby", "lab", "hallways"}
    for name in builtin.BUILTIN_WORLDS:
        world = builtin.builtin_world(name)
        index = RaycastIndex.build(world)
        o, d = _random_rays(world, 1500, seed=len(name))
        _assert_same(cast_rays(index, o, d, RANGE_M), cast_rays_reference(world, o, d, RANGE_M))
        assert world.start_xyz_yaw is not None
        start = np.array(world.start_xyz_yaw[:3])
        got = cast_rays(index, start, d, RANGE_M)
        _assert_same(got, cast_rays_reference(world, start, d, RANGE_M))
        assert np.all(got > 0.0), f"{name}: start pose is inside something"


# ---------------------------------------------------------------- collisions


def test_collides_analytic(desk: RaycastIndex) -> None:
    r, h = 0.28, 0.075
    assert collides(desk, np.array([0.0, 0.0, 1.0]), r, h) is None
    assert collides(desk, np.array([4.8, 0.0, 1.0]), r, h) == "prism 'wall' (wall)"
    assert collides(desk, np.array([4.71, 0.0, 1.0]), r, h) is None  # 0.29 m from the face
    assert collides(desk, np.array([1.5, 1.5, 0.7]), r, h) == "prism 'desk-3' (desk)"
    assert collides(desk, np.array([1.5, 1.5, 0.85]), r, h) is None  # hovering above the desk
    assert collides(desk, np.array([2.15, 2.15, 0.74]), r, h) == "prism 'desk-3' (desk)"  # clips the corner
    assert collides(desk, np.array([2.25, 2.25, 0.74]), r, h) is None  # 0.354 m from the corner
    assert collides(desk, np.array([-3.5, 2.5, 0.7]), r, h) == "prism #3 (crate)"
    assert collides(desk, np.array([0.0, 0.0, 0.05]), r, h) == "floor"
    assert collides(desk, np.array([0.0, 0.0, 2.95]), r, h) == "ceiling"
    assert collides(desk, [5.5, 0.0, 1.0], 0.0, 0.0) == "prism 'wall' (wall)"  # a point inside
    assert collides(desk, np.array([30.0, 30.0, 1.0]), r, h) is None  # far outside the grid


@pytest.mark.parametrize("make_world", [_desk_world, _clutter_world])
def test_collides_equals_reference_on_random_points(make_world: object) -> None:
    assert callable(make_world)
    world = make_world()
    rng = np.random.default_rng(5)
    x0, y0, x1, y1 = world.bounds_xy_m()
    for cell_size_m in (0.3, 1.0):
        index = RaycastIndex.build(world, RaycastConfig(cell_size_m=cell_size_m))
        outcomes = set()
        for _ in range(400):
            p = np.array(
                [
                    rng.uniform(x0 - 1, x1 + 1),
                    rng.uniform(y0 - 1, y1 + 1),
                    rng.uniform(world.floor_z_m, world.ceiling_z_m),
                ]
            )
            r = rng.uniform(0.0, 0.6)
            h = rng.uniform(0.0, 0.3)
            got = collides(index, p, r, h)
            assert got == collides_reference(world, p, r, h), (p, r, h)
            outcomes.add(got if got in (None, "floor", "ceiling") else "prism")
        assert outcomes == {None, "floor", "ceiling", "prism"}


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("fn", ["kernel", "reference"])
def test_bad_ray_input(desk: RaycastIndex, fn: str) -> None:
    def cast(o: object, d: object, r: object) -> np.ndarray:
        if fn == "kernel":
            return cast_rays(desk, o, d, r)  # type: ignore[arg-type]
        return cast_rays_reference(desk.world, o, d, r)  # type: ignore[arg-type]

    o = np.array([0.0, 0.0, 1.0])
    d = np.tile([1.0, 0.0, 0.0], (4, 1))
    with pytest.raises(ValueError, match=r"directions_world must have shape \(N, 3\), got shape \(4, 2\)"):
        cast(o, d[:, :2], 10.0)
    with pytest.raises(ValueError, match=r"directions_world must have shape \(N, 3\), got shape \(3,\)"):
        cast(o, d[0], 10.0)
    with pytest.raises(ValueError, match=r"origins_world_m must have shape .* N = 4 .*got shape \(2, 3\)"):
        cast(np.zeros((2, 3)), d, 10.0)
    with pytest.raises(ValueError, match=r"origins_world_m must have shape .*got shape \(4,\)"):
        cast(np.zeros(4), d, 10.0)
    with pytest.raises(ValueError, match=r"origins_world_m is not finite"):
        cast([0.0, np.nan, 1.0], d, 10.0)
    bad_o = np.tile(o, (4, 1))
    bad_o[2, 0] = np.inf
    with pytest.raises(ValueError, match=r"origins_world_m row 2 is not finite"):
        cast(bad_o, d, 10.0)
    for row, bad in ((1, [0.0, 0.0, 0.0]), (3, [np.nan, 0.0, 1.0]), (0, [np.inf, 0.0, 0.0])):
        dd = d.copy()
        dd[row] = bad
        with pytest.raises(ValueError, match=rf"directions_world row {row} must be finite and non-zero"):
            cast(o, dd, 10.0)
    for r in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match=r"max_range_m must be > 0"):
            cast(o, d, r)
    with pytest.raises(ValueError, match=r"max_range_m must be a number"):
        cast(o, d, "far")


@pytest.mark.parametrize("fn", [collides, collides_reference])
def test_bad_collision_input(desk: RaycastIndex, fn: object) -> None:
    target = desk if fn is collides else desk.world
    assert callable(fn)
    with pytest.raises(ValueError, match=r"position_world_m must have shape \(3,\), got shape \(2,\)"):
        fn(target, np.zeros(2), 0.3, 0.1)
    with pytest.raises(ValueError, match=r"position_world_m must be finite"):
        fn(target, np.array([0.0, np.nan, 1.0]), 0.3, 0.1)
    with pytest.raises(ValueError, match=r"radius_m must be finite and >= 0"):
        fn(target, np.array([0.0, 0.0, 1.0]), -0.3, 0.1)
    with pytest.raises(ValueError, match=r"half_height_m must be finite and >= 0"):
        fn(target, np.array([0.0, 0.0, 1.0]), 0.3, np.inf)


def test_too_many_cells_is_refused() -> None:
    world = World("huge", (Prism.box(0.0, 0.0, 5000.0, 5000.0, 0.0, 1.0),))
    with pytest.raises(ValueError, match=r"RaycastConfig.cell_size_m = 0.1 gives a 50001 x 50001 grid"):
        RaycastIndex.build(world, RaycastConfig(cell_size_m=0.1))


# ---------------------------------------------------------------- materials (glass, mirrors, absorbers) and people

SPECULAR = math.cos(math.radians(10.0))


def _pane_world(material: str) -> World:
    """A 2 cm pane of ``material`` at x = 2 (y in [-3, 3]) in front of a wall at x = 6; a side wall at y = 4."""
    return World(
        "pane",
        (
            Prism.box(2.0, -3.0, 2.02, 3.0, 0.0, 3.0, name="pane", material=material),
            Prism.box(6.0, -10.0, 7.0, 10.0, 0.0, 3.0, name="back"),
            Prism.box(-10.0, 4.0, 10.0, 5.0, 0.0, 3.0, name="side"),
        ),
        floor_z_m=0.0,
        ceiling_z_m=3.0,
    )


def _both(world: World, o: list[float], d: list[list[float]], max_range_m: float = 30.0, cos_min: float = SPECULAR):
    index = RaycastIndex.build(world)
    got = cast_rays_detailed(index, np.array(o), np.array(d, dtype=float), max_range_m, cos_min)
    ref = cast_rays_detailed_reference(world, np.array(o), np.array(d, dtype=float), max_range_m, cos_min)
    for a, b in ((got.range_m, ref.range_m), (got.leg_m, ref.leg_m), (got.cos_incidence, ref.cos_incidence)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.hit, ref.hit)
    return got


def test_glass_returns_near_normal_and_passes_otherwise() -> None:
    w = _pane_world("glass")
    a = math.radians(30.0)
    h = _both(w, [0.0, 0.0, 1.0], [[1.0, 0.0, 0.0], [math.cos(a), math.sin(a), 0.0]])
    assert h.range_m[0] == pytest.approx(2.0)  # square-on: the pane itself
    assert h.hit[0] == 0 and h.cos_incidence[0] == pytest.approx(1.0)
    assert h.range_m[1] == pytest.approx(6.0 / math.cos(a))  # slanted: through it, onto the wall behind
    assert h.hit[1] == 1 and h.leg_m[1] == pytest.approx(h.range_m[1])
    # With specular returns off (the default), even square-on glass lets the beam through.
    index = RaycastIndex.build(w)
    assert cast_rays(index, np.array([0.0, 0.0, 1.0]), np.array([[1.0, 0.0, 0.0]]), 30.0)[0] == pytest.approx(6.0)


def test_mirror_gives_the_folded_path() -> None:
    # A mirror at x = 2 seen at 30 deg: the beam folds back to the side wall at y = 4.
    w = _pane_world("mirror")
    a = math.radians(30.0)
    h = _both(w, [0.0, 0.0, 1.0], [[math.cos(a), math.sin(a), 0.0]])
    first = 2.0 / math.cos(a)  # to the mirror, at y = 2 tan(30 deg)
    y_hit = first * math.sin(a)
    second = (4.0 - y_hit) / math.sin(a)  # reflected: (-cos, sin), up to y = 4
    assert h.range_m[0] == pytest.approx(first + second)
    assert h.leg_m[0] == pytest.approx(first)
    assert h.hit[0] == 2
    # The mirrored point: what the laser reports lies behind the mirror, at the image of the true hit.
    x_img, y_img = h.range_m[0] * math.cos(a), h.range_m[0] * math.sin(a)
    x_true = 2.0 - second * math.cos(a)
    assert x_img == pytest.approx(4.0 - x_true) and y_img == pytest.approx(4.0)


def test_absorber_returns_nothing_and_blocks_what_is_behind() -> None:
    h = _both(_pane_world("absorber"), [0.0, 0.0, 1.0], [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    assert h.range_m[0] == math.inf and h.hit[0] == 0 and h.leg_m[0] == pytest.approx(2.0)
    assert h.range_m[1] == 1.0 and h.hit[1] == HIT_FLOOR


def test_facing_mirrors_end_after_max_surfaces() -> None:
    w = World(
        "corridor-of-mirrors",
        (
            Prism.box(-1.0, -5.0, 0.0, 5.0, 0.0, 3.0, material="mirror"),
            Prism.box(3.0, -5.0, 4.0, 5.0, 0.0, 3.0, material="mirror"),
        ),
    )
    d = [[1.0, 0.001, 0.0]]
    h = _both(w, [1.0, 0.0, 1.5], d, max_range_m=1e3, cos_min=1.0)
    assert h.range_m[0] == math.inf and h.hit[0] == NO_HIT  # 8 surfaces, none returned it
    index = RaycastIndex.build(w)
    # Within the max range instead: 30 m of bouncing, no return either.
    assert cast_rays_detailed(index, np.array([1.0, 0.0, 1.5]), np.array(d), 30.0, 1.0, 64).range_m[0] == math.inf


@pytest.mark.parametrize("make_world", [_desk_world, _clutter_world])
@pytest.mark.parametrize("cos_min", [1.0, 0.9])
def test_kernel_equals_reference_with_random_materials(make_world: object, cos_min: float) -> None:
    assert callable(make_world)
    base = make_world()
    rng = np.random.default_rng(7)
    mats = rng.choice(MATERIALS, len(base.prisms))
    rules = tuple((p.name or f"kind:{p.kind}", str(m)) for p, m in zip(base.prisms, mats, strict=True))
    world = with_materials(base, rules)
    assert {p.material for p in world.prisms} != {"opaque"}
    index = RaycastIndex.build(world, RaycastConfig(cell_size_m=0.7))
    o, d = _random_rays(world, 1500, seed=3)
    got = cast_rays_detailed(index, o, d, 12.0, cos_min)
    ref = cast_rays_detailed_reference(world, o, d, 12.0, cos_min)
    np.testing.assert_array_equal(np.isinf(got.range_m), np.isinf(ref.range_m))
    fin = np.isfinite(ref.range_m)
    assert np.max(np.abs(got.range_m[fin] - ref.range_m[fin])) <= 1e-9
    # Which surface returned a beam and at what angle: equal except at exact ties (edges, corners).
    assert np.mean(got.hit == ref.hit) > 0.995
    same = got.hit == ref.hit
    np.testing.assert_allclose(got.cos_incidence[same], ref.cos_incidence[same], atol=1e-9)
    leg_fin = np.isfinite(ref.leg_m)
    np.testing.assert_array_equal(np.isinf(got.leg_m), np.isinf(ref.leg_m))
    assert np.max(np.abs(got.leg_m[leg_fin] - ref.leg_m[leg_fin])) <= 1e-9
    # Not vacuous: beams went through glass and off mirrors.
    assert np.sum(got.leg_m[fin] < got.range_m[fin] - 1e-6) > 10


def test_opaque_detail_equals_reference_on_builtin_worlds() -> None:
    for name in ("room", "lab"):
        world = builtin_world(name)
        index = RaycastIndex.build(world)
        o, d = _random_rays(world, 800, seed=5)
        got = cast_rays_detailed(index, o, d, 30.0)
        ref = cast_rays_detailed_reference(world, o, d, 30.0)
        np.testing.assert_array_equal(got.range_m, cast_rays(index, o, d, 30.0))
        assert np.mean(got.hit == ref.hit) > 0.995
        same = (got.hit == ref.hit) & np.isfinite(ref.range_m)
        np.testing.assert_allclose(got.cos_incidence[same], ref.cos_incidence[same], atol=1e-9)
        np.testing.assert_array_equal(got.leg_m, got.range_m)  # no mirrors: one leg


def test_with_materials_rules_and_errors() -> None:
    w = builtin_world("hallways")
    g = with_materials(w, (("kind:cabinet", "mirror"), ("room1_cabinet", "absorber"), ("corridor_n*", "glass")))
    by_name = {p.name: p.material for p in g.prisms}
    assert by_name["room0_cabinet"] == "mirror" and by_name["room1_cabinet"] == "absorber"
    assert all(m == "glass" for n, m in by_name.items() if n.startswith("corridor_n"))
    assert sum(m != "opaque" for m in by_name.values()) > 30
    assert [p.footprint_xy_m.tolist() for p in g.prisms] == [p.footprint_xy_m.tolist() for p in w.prisms]
    index = RaycastIndex.build(w)
    assert index.with_materials(()) is index
    swapped = index.with_materials((("kind:cabinet", "mirror"),))
    assert swapped.grid is index.grid and swapped.world.prisms[-1].material == "mirror"
    with pytest.raises(WorldError, match="material 'steel'"):
        with_materials(w, (("*", "steel"),))
    with pytest.raises(WorldError, match="material 'velvet'"):
        Prism.box(0, 0, 1, 1, 0, 1, material="velvet")


# ------------------------------------------------------------------------------------- people


def test_cylinders_analytic_and_equal_to_reference() -> None:
    c = np.array([[3.0, 0.0], [0.0, 5.0]])
    d = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    got = cast_rays_cylinders(np.array([0.0, 0.0, 1.0]), d, c, 0.25, 0.0, 1.75)
    assert got[0] == pytest.approx(2.75) and got[1] == pytest.approx(4.75) and got[2] == math.inf
    assert got[3] == math.inf  # down at 45 deg: below the person's feet by x = 2.75 (the floor is not a cylinder)
    slant = cast_rays_cylinders(np.array([0.0, 0.0, 2.0]), np.array([[1.0, 0.0, -0.1]]), c, 0.25, 0.0, 1.75)
    assert slant[0] == pytest.approx(2.75 * math.sqrt(1.01))  # meets the side at z = 1.725, just under the head
    # From above a person, straight down onto the head.
    assert cast_rays_cylinders(np.array([3.0, 0.0, 2.5]), d[4:] * -1, c, 0.25, 0.0, 1.75)[0] == pytest.approx(0.75)
    assert cast_rays_cylinders(np.array([3.1, 0.0, 1.0]), d[:1], c, 0.25, 0.0, 1.75)[0] == 0.0  # inside
    rng = np.random.default_rng(2)
    o = np.column_stack([rng.uniform(-4, 4, 4000), rng.uniform(-4, 6, 4000), rng.uniform(-0.5, 2.5, 4000)])
    dd = rng.normal(size=(4000, 3))
    dd[:1500, 2] *= 0.01
    a = cast_rays_cylinders(o, dd, c, 0.3, 0.0, 1.75)
    b = cast_rays_cylinders_reference(o, dd, c, 0.3, 0.0, 1.75)
    np.testing.assert_array_equal(np.isinf(a), np.isinf(b))
    fin = np.isfinite(b)
    assert fin.sum() > 100 and np.sum(b == 0.0) > 10
    assert np.max(np.abs(a[fin] - b[fin])) <= 1e-12
    assert cast_rays_cylinders(o, dd, np.zeros((0, 2)), 0.3, 0.0, 1.75).tolist() == [math.inf] * 4000
    with pytest.raises(ValueError, match="directions_world row 1"):
        cast_rays_cylinders(o[:2], np.array([[1.0, 0, 0], [0, 0, 0]]), c, 0.3, 0.0, 1.75)
