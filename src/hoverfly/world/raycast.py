"""Exact 3D ray casting and cylinder collision checks against a :class:`World`.

A ray meets the first of: a prism's vertical faces (inside the prism's z range), a
prism's top or bottom cap, the floor plane ``z = floor_z_m`` and the ceiling plane
``z = ceiling_z_m``.  A ray whose origin is inside a prism, below the floor or above
the ceiling returns 0.

The fast path (:func:`cast_rays`, :func:`collides`) runs numba kernels over a 2D
uniform grid (cells of ``RaycastConfig.cell_size_m``) that lists, per cell, the prism
faces crossing it and the prisms whose footprint bounding box overlaps it.  Rays walk
the cells along their xy projection in order (Amanatides & Woo, "A Fast Voxel
Traversal Algorithm for Ray Tracing", Eurographics 1987); a hit only counts in the
cell whose [t_enter, t_exit] window holds it, so the first cell with a hit gives the
exact nearest hit and traversal stops there.  Caps use the even-odd crossing-number
point-in-polygon test (Haines, "Point in Polygon Strategies", Graphics Gems IV, 1994).

Materials (:data:`hoverfly.world.model.MATERIALS`): :func:`cast_rays_detailed` follows a
beam through glass (passed on unless near normal incidence) and off mirrors (reflected,
the range is the folded path), ends it at an absorber, and reports what returned it, the
incidence angle there and the first straight leg; :func:`cast_rays` is its range alone.
With only opaque prisms (every built-in world) the first leg is the whole answer, computed
exactly as before materials existed.  :func:`cast_rays_cylinders` casts against a few
moving vertical cylinders (people) in closed form, without an index.

:func:`cast_rays_reference`, :func:`cast_rays_detailed_reference`,
:func:`cast_rays_cylinders_reference` and :func:`collides_reference` are plain-numpy
brute-force versions with the same semantics, used by the tests to check the kernels.

Frames: everything is in the world frame (z up), metres.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.sim.config import RaycastConfig
from hoverfly.world import _kernels
from hoverfly.world.model import MATERIALS, World, with_materials

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Grid margin around the prisms' bounding box (m), so no footprint lies on the grid border.
_GRID_MARGIN_M = 1e-3
_MAX_CELLS = 1 << 24
# Reference implementation: (rays x edges) elements per vectorised chunk.
_REFERENCE_CHUNK = 1 << 18


_A = TypeVar("_A", FloatArray, IntArray)


def _readonly(a: _A) -> _A:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class _Flat:
    """Every prism of a world flattened into arrays (no acceleration structure).

    Faces: (E,) arrays, edge k from (x0, y0) to (x0 + ex, y0 + ey) of prism ``edge_prism[k]``
    (footprints are counter-clockwise).  Polygons: ``poly_xy`` (V, 2) with CSR ``poly_offsets``
    (P+1,); vertex i of a prism is also the start of its edge i, so E == V.
    """

    edge_geom: FloatArray  # (E, 6): x0, y0, ex, ey, z_min, z_max
    edge_prism: IntArray  # (E,)
    prism_z: FloatArray  # (P, 2): z_min, z_max
    prism_bbox: FloatArray  # (P, 4): x_min, y_min, x_max, y_max
    prism_material: IntArray  # (P,): the index in MATERIALS
    poly_offsets: IntArray  # (P+1,)
    poly_xy: FloatArray  # (V, 2)
    poly_prev: IntArray  # (V,): index of the previous vertex of the same polygon


def _materials(world: World) -> IntArray:
    return _readonly(np.array([MATERIALS.index(p.material) for p in world.prisms], dtype=np.int64))


def _flatten(world: World) -> _Flat:
    n_p = len(world.prisms)
    polys = [p.footprint_xy_m for p in world.prisms]
    counts = np.array([len(xy) for xy in polys], dtype=np.int64)
    offsets = np.zeros(n_p + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    poly_xy = np.concatenate(polys).astype(np.float64) if n_p else np.zeros((0, 2))
    nxt = np.concatenate([np.roll(xy, -1, axis=0) for xy in polys]) if n_p else np.zeros((0, 2))
    prev = np.arange(len(poly_xy), dtype=np.int64) - 1
    prev[offsets[:-1]] = offsets[1:] - 1
    edge_prism = np.repeat(np.arange(n_p, dtype=np.int64), counts)
    prism_z = np.array([[p.z_min_m, p.z_max_m] for p in world.prisms], dtype=np.float64).reshape(n_p, 2)
    bbox = np.array(
        [[xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max(), xy[:, 1].max()] for xy in polys], dtype=np.float64
    ).reshape(n_p, 4)
    edge_geom = np.column_stack(
        [poly_xy[:, 0], poly_xy[:, 1], nxt[:, 0] - poly_xy[:, 0], nxt[:, 1] - poly_xy[:, 1], prism_z[edge_prism]]
    ).reshape(-1, 6)
    return _Flat(
        edge_geom=_readonly(edge_geom),
        edge_prism=_readonly(edge_prism),
        prism_z=_readonly(prism_z),
        prism_bbox=_readonly(bbox),
        prism_material=_materials(world),
        poly_offsets=_readonly(offsets),
        poly_xy=_readonly(poly_xy),
        poly_prev=_readonly(prev),
    )


def _csr(cells: IntArray, items: IntArray, n_cells: int) -> tuple[IntArray, IntArray]:
    """CSR (offsets (n_cells+1,), item ids) of (cell, item) pairs, items in ascending order per cell."""
    order = np.lexsort((items, cells))
    offsets = np.zeros(n_cells + 1, dtype=np.int64)
    np.cumsum(np.bincount(cells, minlength=n_cells), out=offsets[1:])
    return offsets, items[order].astype(np.int64)


@dataclass(frozen=True, eq=False)
class RaycastIndex:
    """Flattened prism arrays plus the 2D uniform grid of a world; build with :meth:`build`.

    Arrays are read-only; see :mod:`hoverfly.world._kernels` for their layout.  The grid has
    ``grid_shape = (nx, ny)`` cells of ``cfg.cell_size_m`` starting at ``grid_origin_xy_m``.
    """

    world: World
    cfg: RaycastConfig
    grid: FloatArray
    cell_edge_offsets: IntArray
    cell_edge_geom: FloatArray
    cell_edge_prism: IntArray
    cell_prism_offsets: IntArray
    cell_prism_ids: IntArray
    flat: _Flat

    def with_materials(self, rules: tuple[tuple[str, str], ...]) -> RaycastIndex:
        """This index with prism materials set by ``rules`` (:func:`hoverfly.world.model.with_materials`).

        The geometry and the grid are shared, not rebuilt; only the material codes change.
        """
        if not rules:
            return self
        world = with_materials(self.world, rules)
        flat = dataclasses.replace(self.flat, prism_material=_materials(world))
        return dataclasses.replace(self, world=world, flat=flat)

    @property
    def grid_shape(self) -> tuple[int, int]:
        return int(self.grid[3]), int(self.grid[4])

    @property
    def grid_origin_xy_m(self) -> tuple[float, float]:
        return float(self.grid[0]), float(self.grid[1])

    @staticmethod
    def build(world: World, cfg: RaycastConfig = RaycastConfig()) -> RaycastIndex:  # noqa: B008 (frozen)
        """Flatten the world's prisms and bin their faces and footprints into the grid."""
        flat = _flatten(world)
        cell = float(cfg.cell_size_m)
        x_min, y_min, x_max, y_max = world.bounds_xy_m()
        gx0 = x_min - _GRID_MARGIN_M
        gy0 = y_min - _GRID_MARGIN_M
        nx = max(1, math.ceil((x_max + _GRID_MARGIN_M - gx0) / cell))
        ny = max(1, math.ceil((y_max + _GRID_MARGIN_M - gy0) / cell))
        if nx * ny > _MAX_CELLS:
            raise ValueError(
                f"RaycastConfig.cell_size_m = {cell} gives a {nx} x {ny} grid over world {world.name!r} "
                f"(more than {_MAX_CELLS} cells); use a larger cell size"
            )
        n_cells = nx * ny
        pad = _kernels.BIN_PAD_M

        def cell_range(lo: float, hi: float, g0: float, n: int) -> tuple[int, int]:
            a = min(max(math.floor((lo - pad - g0) / cell), 0), n - 1)
            b = min(max(math.floor((hi + pad - g0) / cell), 0), n - 1)
            return a, b

        edge_cells: list[IntArray] = []
        edge_ids: list[IntArray] = []
        for k, (x0, y0, ex, ey, _, _) in enumerate(flat.edge_geom.tolist()):
            x1 = x0 + ex
            y1 = y0 + ey
            ix0, ix1 = cell_range(min(x0, x1), max(x0, x1), gx0, nx)
            iy0, iy1 = cell_range(min(y0, y1), max(y0, y1), gy0, ny)
            gx, gy = np.meshgrid(np.arange(ix0, ix1 + 1), np.arange(iy0, iy1 + 1))
            ix = gx.ravel()
            iy = gy.ravel()
            if ix.size > 1:
                # Separating-axis test of the segment against each padded cell box: the box
                # misses the segment's line iff all four corners lie strictly on one side.
                lx = gx0 + ix * cell - pad - x0
                hx = lx + cell + 2 * pad
                ly = gy0 + iy * cell - pad - y0
                hy = ly + cell + 2 * pad
                s = np.stack([ex * ly - ey * lx, ex * ly - ey * hx, ex * hy - ey * lx, ex * hy - ey * hx])
                keep = ~(np.all(s > 0, axis=0) | np.all(s < 0, axis=0))
                ix = ix[keep]
                iy = iy[keep]
            edge_cells.append(iy * nx + ix)
            edge_ids.append(np.full(ix.size, k, dtype=np.int64))

        prism_cells: list[IntArray] = []
        prism_ids: list[IntArray] = []
        for p, (bx0, by0, bx1, by1) in enumerate(flat.prism_bbox.tolist()):
            ix0, ix1 = cell_range(bx0, bx1, gx0, nx)
            iy0, iy1 = cell_range(by0, by1, gy0, ny)
            gx, gy = np.meshgrid(np.arange(ix0, ix1 + 1), np.arange(iy0, iy1 + 1))
            prism_cells.append((gy * nx + gx).ravel())
            prism_ids.append(np.full(gx.size, p, dtype=np.int64))

        empty = np.zeros(0, dtype=np.int64)
        e_off, e_ids = _csr(
            np.concatenate(edge_cells) if edge_cells else empty,
            np.concatenate(edge_ids) if edge_ids else empty,
            n_cells,
        )
        p_off, p_ids = _csr(
            np.concatenate(prism_cells) if prism_cells else empty,
            np.concatenate(prism_ids) if prism_ids else empty,
            n_cells,
        )
        return RaycastIndex(
            world=world,
            cfg=cfg,
            grid=_readonly(np.array([gx0, gy0, cell, nx, ny], dtype=np.float64)),
            cell_edge_offsets=_readonly(e_off),
            cell_edge_geom=_readonly(flat.edge_geom[e_ids].reshape(-1, 6)),
            cell_edge_prism=_readonly(flat.edge_prism[e_ids]),
            cell_prism_offsets=_readonly(p_off),
            cell_prism_ids=_readonly(p_ids),
            flat=flat,
        )


# ---------------------------------------------------------------------------------------
# Input validation (shared by the kernels' wrappers and the references)


def _as_rays(
    origins_world_m: ArrayLike, directions_world: ArrayLike, max_range_m: float
) -> tuple[FloatArray, FloatArray, float]:
    """Origins (M, 3) with M in {1, N}, directions (N, 3), as C-contiguous float64; range as float."""
    d = np.asarray(directions_world, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise ValueError(f"directions_world must have shape (N, 3), got shape {d.shape}")
    o = np.asarray(origins_world_m, dtype=np.float64)
    if o.shape == (3,):
        o = o.reshape(1, 3)
    elif o.ndim != 2 or o.shape[1] != 3 or o.shape[0] not in (1, d.shape[0]):
        raise ValueError(
            f"origins_world_m must have shape (3,), (1, 3) or (N, 3) with N = {d.shape[0]} "
            f"(the rows of directions_world), got shape {o.shape}"
        )
    try:
        r = float(max_range_m)
    except (TypeError, ValueError):
        raise ValueError(f"max_range_m must be a number > 0 (m), got {max_range_m!r}") from None
    if not r > 0:
        raise ValueError(f"max_range_m must be > 0 (m, +inf allowed), got {max_range_m!r}")
    return np.ascontiguousarray(o), np.ascontiguousarray(d), r


def _bad_ray_error(o: FloatArray, d: FloatArray, i: int) -> ValueError:
    oi = o[0 if o.shape[0] == 1 else i]
    if not np.all(np.isfinite(oi)):
        row = "" if o.shape[0] == 1 else f" row {i}"
        return ValueError(f"origins_world_m{row} is not finite: {oi.tolist()}")
    return ValueError(f"directions_world row {i} must be finite and non-zero, got {d[i].tolist()}")


# ---------------------------------------------------------------------------------------
# Ray casting

DEFAULT_SPECULAR_COS_MIN = 1.0
"""Glass and mirrors return a beam only when |cos(incidence)| exceeds this: 1.0 is never."""
DEFAULT_MAX_SURFACES = 8
"""Surfaces (glass passes, mirror bounces, the last hit) one beam may meet before it counts as lost."""


@dataclass(frozen=True)
class RayHits:
    """What each of N laser beams met; see :func:`cast_rays_detailed`.

    range_m (N,) the whole path to the returning surface (m; +inf for no return, 0 for an
    origin inside solid); hit (N,) int64 the returning or absorbing prism's index, or
    ``HIT_FLOOR`` (-2), ``HIT_CEILING`` (-3), ``NO_HIT`` (-1); cos_incidence (N,) |cos| of the
    angle between the beam and that surface's normal (nan for none); leg_m (N,) the distance
    along the original direction before the first mirror, or to the beam's end (+inf if none).
    """

    range_m: FloatArray
    hit: IntArray
    cos_incidence: FloatArray
    leg_m: FloatArray


HIT_FLOOR = _kernels.HIT_FLOOR
HIT_CEILING = _kernels.HIT_CEILING
NO_HIT = _kernels.NO_HIT


def _check_surfaces(specular_cos_min: float, max_surfaces: int) -> tuple[float, int]:
    c = float(specular_cos_min)
    if not (0.0 <= c <= 1.0):
        raise ValueError(f"specular_cos_min must be in [0, 1], got {specular_cos_min!r}")
    if isinstance(max_surfaces, bool) or not isinstance(max_surfaces, (int, np.integer)) or max_surfaces < 1:
        raise ValueError(f"max_surfaces must be an integer >= 1, got {max_surfaces!r}")
    return c, int(max_surfaces)


def cast_rays_detailed(
    index: RaycastIndex,
    origins_world_m: ArrayLike,
    directions_world: ArrayLike,
    max_range_m: float,
    specular_cos_min: float = DEFAULT_SPECULAR_COS_MIN,
    max_surfaces: int = DEFAULT_MAX_SURFACES,
) -> RayHits:
    """Laser beams through the world's materials: ranges, what returned them, incidence and first leg.

    origins_world_m (3,) or (1, 3) shared by all rays, or (N, 3); directions_world (N, 3), any
    non-zero length (normalised here), world frame.  Opaque surfaces, the floor and the ceiling
    return a beam; an absorber ends it with no return; glass and mirrors return it when
    |cos(incidence)| > ``specular_cos_min`` and otherwise pass it on (glass) or reflect it
    (mirror).  The range is the whole folded path, within ``max_range_m`` and at most
    ``max_surfaces`` surfaces.  With only opaque prisms this is :func:`cast_rays` exactly.
    """
    o, d, r = _as_rays(origins_world_m, directions_world, max_range_m)
    c, m = _check_surfaces(specular_cos_min, max_surfaces)
    n = d.shape[0]
    out = np.empty(n, dtype=np.float64)
    hit = np.empty(n, dtype=np.int64)
    cos_i = np.empty(n, dtype=np.float64)
    leg = np.empty(n, dtype=np.float64)
    f = index.flat
    bad = _kernels.cast_rays(
        o,
        d,
        r,
        index.world.floor_z_m,
        index.world.ceiling_z_m,
        index.grid,
        index.cell_edge_offsets,
        index.cell_edge_geom,
        index.cell_edge_prism,
        index.cell_prism_offsets,
        index.cell_prism_ids,
        f.prism_z,
        f.prism_bbox,
        f.prism_material,
        f.poly_offsets,
        f.poly_xy,
        c,
        m,
        out,
        hit,
        cos_i,
        leg,
    )
    if bad >= 0:
        raise _bad_ray_error(o, d, bad)
    return RayHits(out, hit, cos_i, leg)


def cast_rays(
    index: RaycastIndex, origins_world_m: ArrayLike, directions_world: ArrayLike, max_range_m: float
) -> FloatArray:
    """Distance (m) along each ray to the first surface, +inf if none within max_range_m.

    origins_world_m (3,) or (1, 3) shared by all rays, or (N, 3); directions_world (N, 3), any non-zero
    length (normalised here), world frame.  Returns (N,) float64; 0.0 for a ray whose origin
    is inside a prism, below the floor or above the ceiling.  Glass, mirrors and absorbers act
    as :func:`cast_rays_detailed` with its defaults says (glass and mirrors never return).
    """
    return cast_rays_detailed(index, origins_world_m, directions_world, max_range_m).range_m


def _pip_many(f: _Flat, px: FloatArray, py: FloatArray) -> NDArray[np.bool_]:
    """Even-odd point-in-polygon of points (n, P) against every prism footprint: (n, P) bool."""
    vp = f.edge_prism
    xi = f.poly_xy[:, 0]
    yi = f.poly_xy[:, 1]
    xj = xi[f.poly_prev]
    yj = yi[f.poly_prev]
    qx = px[:, vp]
    qy = py[:, vp]
    straddle = (yi > qy) != (yj > qy)
    with np.errstate(divide="ignore", invalid="ignore"):
        crosses = straddle & (qx < (xj - xi) * (qy - yi) / (yj - yi) + xi)
    counts = np.add.reduceat(crosses.astype(np.int32), f.poly_offsets[:-1], axis=1)
    return (counts & 1).astype(bool)


def _reference_inside(world: World, f: _Flat, o: FloatArray) -> NDArray[np.bool_]:
    """(n,) True where origin o (n, 3) is below the floor, above the ceiling or inside a prism."""
    out = (o[:, 2] < world.floor_z_m) | (o[:, 2] > world.ceiling_z_m)
    if f.prism_z.shape[0]:
        ox, oy, oz = o[:, 0:1], o[:, 1:2], o[:, 2:3]
        z_min, z_max = f.prism_z[:, 0], f.prism_z[:, 1]
        n_p = len(z_min)
        inside = (oz > z_min) & (oz < z_max) & _pip_many(f, np.repeat(ox, n_p, 1), np.repeat(oy, n_p, 1))
        out |= inside.any(axis=1)
    return out


def _reference_first(
    world: World, f: _Flat, o: FloatArray, u: FloatArray, skip: IntArray
) -> tuple[FloatArray, IntArray, FloatArray]:
    """First entered surface of rays o (n, 3) + t u (n, 3), ignoring prism skip[i] (-1: none).

    Returns t (n,) (+inf for none), the hit code (n,) and the surface's unit normal (n, 3).
    """
    n = u.shape[0]
    ox, oy, oz = o[:, 0:1], o[:, 1:2], o[:, 2:3]
    dx, dy, dz = u[:, 0:1], u[:, 1:2], u[:, 2:3]
    cands_t: list[FloatArray] = []
    cands_hit: list[IntArray] = []
    cands_n: list[FloatArray] = []
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        best = np.full(n, np.inf)
        code = np.full(n, _kernels.NO_HIT, dtype=np.int64)
        down = u[:, 2] < 0
        up = u[:, 2] > 0
        best[down] = (world.floor_z_m - o[down, 2]) / u[down, 2]
        best[up] = (world.ceiling_z_m - o[up, 2]) / u[up, 2]
        code[down] = _kernels.HIT_FLOOR
        code[up] = _kernels.HIT_CEILING
        cands_t.append(best)
        cands_hit.append(code)
        cands_n.append(np.tile([0.0, 0.0, 1.0], (n, 1)))
        if f.edge_geom.shape[0]:
            g = f.edge_geom
            ex, ey = g[:, 2], g[:, 3]
            denom = dx * ey - dy * ex
            wx = g[:, 0] - ox
            wy = g[:, 1] - oy
            num_t = wx * ey - wy * ex
            num_u = wx * dy - wy * dx
            ok = (denom < 0) & (num_t <= 0) & (num_u <= 0) & (num_u >= denom)
            t = np.where(ok, num_t / denom, np.inf)
            z = oz + t * dz
            ok &= (z >= g[:, 4]) & (z <= g[:, 5]) & (f.edge_prism[None, :] != skip[:, None])
            t = np.where(ok, t, np.inf)
            k = np.argmin(t, axis=1)
            cands_t.append(t[np.arange(n), k])
            cands_hit.append(f.edge_prism[k])
            el = np.hypot(ex[k], ey[k])
            cands_n.append(np.column_stack([ey[k] / el, -ex[k] / el, np.zeros(n)]))
        if f.prism_z.shape[0]:
            z_min, z_max = f.prism_z[:, 0], f.prism_z[:, 1]
            pid = np.arange(len(z_min))
            for zc, ok in (
                (z_max, (dz < 0) & (oz >= z_max)),  # top caps, from above
                (z_min, (dz > 0) & (oz <= z_min)),  # bottom caps, from below
            ):
                t = (zc - oz) / dz
                hit = ok & _pip_many(f, ox + t * dx, oy + t * dy) & (pid[None, :] != skip[:, None])
                t = np.where(hit, t, np.inf)
                k = np.argmin(t, axis=1)
                cands_t.append(t[np.arange(n), k])
                cands_hit.append(k.astype(np.int64))
                cands_n.append(np.tile([0.0, 0.0, 1.0], (n, 1)))
    T = np.column_stack(cands_t)
    which = np.argmin(T, axis=1)
    rows = np.arange(n)
    t_best = T[rows, which]
    hit_best = np.column_stack(cands_hit)[rows, which]
    normal = np.stack(cands_n, axis=1)[rows, which]
    hit_best[~np.isfinite(t_best)] = _kernels.NO_HIT
    return t_best, hit_best, normal


def _reference_chunk(
    world: World, f: _Flat, o: FloatArray, u: FloatArray, max_range_m: float, specular_cos_min: float, max_surfaces: int
) -> tuple[FloatArray, IntArray, FloatArray, FloatArray]:
    n = u.shape[0]
    result = np.full(n, np.inf)
    result_hit = np.full(n, _kernels.NO_HIT, dtype=np.int64)
    result_cos = np.full(n, np.nan)
    leg = np.full(n, -1.0)
    blocked = _reference_inside(world, f, o)
    active = ~blocked
    o = o.copy()
    u = u.copy()
    travelled = np.zeros(n)
    skip = np.full(n, _kernels.NO_HIT, dtype=np.int64)
    for _ in range(max_surfaces):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        t, hit, nrm = _reference_first(world, f, o[idx], u[idx], skip[idx])
        within = t <= max_range_m - travelled[idx]
        active[idx[~within]] = False
        idx, t, hit, nrm = idx[within], t[within], hit[within], nrm[within]
        cos_i = np.abs(np.sum(u[idx] * nrm, axis=1))
        mats = np.append(f.prism_material, _kernels.MAT_OPAQUE)  # hit < 0 (floor, ceiling) reads the last
        mat = mats[np.where(hit < 0, len(mats) - 1, hit)]
        specular = (mat == _kernels.MAT_GLASS) | (mat == _kernels.MAT_MIRROR)
        returns = (mat == _kernels.MAT_OPAQUE) | (specular & (cos_i > specular_cos_min))
        absorbed = mat == _kernels.MAT_ABSORBER
        r = idx[returns]
        result[r] = travelled[r] + t[returns]
        result_hit[r] = hit[returns]
        result_cos[r] = cos_i[returns]
        a = idx[absorbed]
        result_hit[a] = hit[absorbed]
        result_cos[a] = cos_i[absorbed]
        leg[a] = np.where(leg[a] < 0, travelled[a] + t[absorbed], leg[a])
        active[r] = False
        active[a] = False
        go = ~(returns | absorbed)
        c = idx[go]
        o[c] += t[go, None] * u[c]
        travelled[c] += t[go]
        skip[c] = hit[go]
        mirror = go & (mat == _kernels.MAT_MIRROR)
        mi = idx[mirror]
        leg[mi] = np.where(leg[mi] < 0, travelled[mi], leg[mi])
        dn = np.sum(u[mi] * nrm[mirror], axis=1)
        u[mi] -= 2.0 * dn[:, None] * nrm[mirror]
    result[blocked] = 0.0
    leg = np.where(leg < 0, result, leg)
    leg[blocked] = 0.0
    return result, result_hit, result_cos, leg


def cast_rays_detailed_reference(
    world: World,
    origins_world_m: ArrayLike,
    directions_world: ArrayLike,
    max_range_m: float,
    specular_cos_min: float = DEFAULT_SPECULAR_COS_MIN,
    max_surfaces: int = DEFAULT_MAX_SURFACES,
) -> RayHits:
    """Plain-numpy brute force over every face and cap of `world`; same semantics as :func:`cast_rays_detailed`."""
    o, d, r = _as_rays(origins_world_m, directions_world, max_range_m)
    c, m = _check_surfaces(specular_cos_min, max_surfaces)
    n = d.shape[0]
    norm = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    bad = ~(np.all(np.isfinite(np.broadcast_to(o, (n, 3))), axis=1) & (norm > 0) & (norm < np.inf))
    if bad.any():
        raise _bad_ray_error(o, d, int(np.argmax(bad)))
    o = np.broadcast_to(o, (n, 3))
    u = d / norm[:, None]
    f = _flatten(world)
    out = np.empty(n, dtype=np.float64)
    hit = np.empty(n, dtype=np.int64)
    cos_i = np.empty(n, dtype=np.float64)
    leg = np.empty(n, dtype=np.float64)
    chunk = max(1, _REFERENCE_CHUNK // max(1, f.edge_geom.shape[0]))
    for s in range(0, n, chunk):
        sl = slice(s, s + chunk)
        out[sl], hit[sl], cos_i[sl], leg[sl] = _reference_chunk(world, f, o[sl], u[sl], r, c, m)
    return RayHits(out, hit, cos_i, leg)


def cast_rays_reference(
    world: World, origins_world_m: ArrayLike, directions_world: ArrayLike, max_range_m: float
) -> FloatArray:
    """Plain-numpy brute force over every face and cap of `world`; same semantics as :func:`cast_rays`."""
    return cast_rays_detailed_reference(world, origins_world_m, directions_world, max_range_m).range_m


def _as_centres(centres_xy_m: ArrayLike) -> FloatArray:
    c = np.ascontiguousarray(np.asarray(centres_xy_m, dtype=np.float64).reshape(-1, 2))
    if not np.all(np.isfinite(c)):
        raise ValueError(f"centres_xy_m must be finite, got {c.tolist()}")
    return c


def cast_rays_cylinders(
    origins_world_m: ArrayLike,
    directions_world: ArrayLike,
    centres_xy_m: ArrayLike,
    radius_m: float,
    z_min_m: float,
    z_max_m: float,
) -> FloatArray:
    """Distance (m) along each ray to the nearest of K vertical cylinders (+inf for none).

    Closed-form ray / cylinder intersection (sides and both caps) for things that move and are
    few, such as people (:mod:`hoverfly.sim.people`), so they need no index.  origins_world_m
    (3,), (1, 3) or (N, 3); directions_world (N, 3) non-zero; centres_xy_m (K, 2) world m; all
    cylinders share radius_m and [z_min_m, z_max_m].  A ray starting inside a cylinder gets 0.
    """
    o, d, _ = _as_rays(origins_world_m, directions_world, math.inf)
    c = _as_centres(centres_xy_m)
    out = np.full(d.shape[0], np.inf)
    if c.shape[0]:
        bad = _kernels.cast_cylinders(o, d, c, float(radius_m), float(z_min_m), float(z_max_m), out)
        if bad >= 0:
            raise _bad_ray_error(o, d, bad)
    return out


def cast_rays_cylinders_reference(
    origins_world_m: ArrayLike,
    directions_world: ArrayLike,
    centres_xy_m: ArrayLike,
    radius_m: float,
    z_min_m: float,
    z_max_m: float,
) -> FloatArray:
    """Plain-numpy version of :func:`cast_rays_cylinders`, all rays against all cylinders at once."""
    o, d, _ = _as_rays(origins_world_m, directions_world, math.inf)
    c = _as_centres(centres_xy_m)
    n = d.shape[0]
    norm = np.linalg.norm(d, axis=1)
    bad = ~(np.all(np.isfinite(np.broadcast_to(o, (n, 3))), axis=1) & (norm > 0) & (norm < np.inf))
    if bad.any():
        raise _bad_ray_error(o, d, int(np.argmax(bad)))
    u = d / norm[:, None]
    if c.shape[0] == 0 or n == 0:
        return np.full(n, np.inf)
    o = np.broadcast_to(o, (n, 3))
    r2 = float(radius_m) ** 2
    wx = o[:, 0:1] - c[None, :, 0]  # (n, K)
    wy = o[:, 1:2] - c[None, :, 1]
    ux, uy, uz = u[:, 0:1], u[:, 1:2], u[:, 2:3]
    oz = o[:, 2:3]
    a = ux * ux + uy * uy
    b = wx * ux + wy * uy
    cc = wx * wx + wy * wy - r2
    inside_xy = cc <= 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - a * cc
        t_side = np.where((disc >= 0.0) & (a > 0.0), (-b - np.sqrt(np.maximum(disc, 0.0))) / a, np.inf)
        z_side = oz + t_side * uz
        t_side = np.where((t_side >= 0.0) & (z_side >= z_min_m) & (z_side <= z_max_m) & ~inside_xy, t_side, np.inf)
        best = t_side
        for zc, ok in ((z_max_m, (uz < 0.0) & (oz >= z_max_m)), (z_min_m, (uz > 0.0) & (oz <= z_min_m))):
            t = (zc - oz) / uz
            hx = wx + t * ux
            hy = wy + t * uy
            best = np.minimum(best, np.where(ok & (t >= 0.0) & (hx * hx + hy * hy <= r2), t, np.inf))
    inside = inside_xy & (oz >= z_min_m) & (oz <= z_max_m)
    best = np.where(inside, 0.0, best)
    return np.asarray(best.min(axis=1), dtype=np.float64)


# ---------------------------------------------------------------------------------------
# Collision check


def _as_cylinder(
    position_world_m: ArrayLike, radius_m: float, half_height_m: float
) -> tuple[float, float, float, float, float]:
    p = position_world_m
    if not (isinstance(p, np.ndarray) and p.shape == (3,)):
        p = np.asarray(p, dtype=np.float64)
        if p.shape != (3,):
            raise ValueError(f"position_world_m must have shape (3,), got shape {p.shape}")
    px, py, pz = float(p[0]), float(p[1]), float(p[2])
    r = float(radius_m)
    h = float(half_height_m)
    if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
        raise ValueError(f"position_world_m must be finite, got {[px, py, pz]}")
    if not (r >= 0 and math.isfinite(r)):
        raise ValueError(f"radius_m must be finite and >= 0 (m), got {radius_m!r}")
    if not (h >= 0 and math.isfinite(h)):
        raise ValueError(f"half_height_m must be finite and >= 0 (m), got {half_height_m!r}")
    return px, py, pz, r, h


def _describe(world: World, code: int) -> str | None:
    if code == _kernels.NO_HIT:
        return None
    if code == _kernels.HIT_FLOOR:
        return "floor"
    if code == _kernels.HIT_CEILING:
        return "ceiling"
    prism = world.prisms[code]
    label = repr(prism.name) if prism.name else f"#{code}"
    return f"prism {label} ({prism.kind})"


def collides(index: RaycastIndex, position_world_m: ArrayLike, radius_m: float, half_height_m: float) -> str | None:
    """What a vertical cylinder centred at position_world_m (3,) overlaps, or None if clear.

    The cylinder has radius radius_m and spans z +- half_height_m (m, world frame).  Checks the
    floor, then the ceiling, then the prisms (the lowest-indexed overlapped prism is named):
    returns "floor", "ceiling", "prism 'name' (kind)" (or "prism #i (kind)" for an unnamed
    prism).  Touching without overlap is clear.
    """
    px, py, pz, r, h = _as_cylinder(position_world_m, radius_m, half_height_m)
    f = index.flat
    code = _kernels.collides(
        px,
        py,
        pz,
        r,
        h,
        index.world.floor_z_m,
        index.world.ceiling_z_m,
        index.grid,
        index.cell_edge_offsets,
        index.cell_edge_geom,
        index.cell_edge_prism,
        index.cell_prism_offsets,
        index.cell_prism_ids,
        f.prism_z,
        f.prism_bbox,
        f.poly_offsets,
        f.poly_xy,
    )
    return _describe(index.world, int(code))


def collides_reference(world: World, position_world_m: ArrayLike, radius_m: float, half_height_m: float) -> str | None:
    """Plain-numpy brute force over every prism; same semantics as :func:`collides`."""
    px, py, pz, r, h = _as_cylinder(position_world_m, radius_m, half_height_m)
    z_lo = pz - h
    z_hi = pz + h
    if z_lo < world.floor_z_m:
        return _describe(world, _kernels.HIT_FLOOR)
    if z_hi > world.ceiling_z_m:
        return _describe(world, _kernels.HIT_CEILING)
    f = _flatten(world)
    if not world.prisms:
        return None
    z_ok = (z_lo < f.prism_z[:, 1]) & (z_hi > f.prism_z[:, 0])
    g = f.edge_geom
    ex, ey = g[:, 2], g[:, 3]
    wx = px - g[:, 0]
    wy = py - g[:, 1]
    s = np.clip((wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0, 1.0)
    qx = wx - s * ex
    qy = wy - s * ey
    near = np.zeros(len(world.prisms), dtype=bool)
    np.logical_or.at(near, f.edge_prism, qx * qx + qy * qy < r * r)
    inside = _pip_many(f, np.full((1, len(world.prisms)), px), np.full((1, len(world.prisms)), py))[0]
    hit = np.flatnonzero(z_ok & (near | inside))
    return _describe(world, int(hit[0])) if hit.size else None
