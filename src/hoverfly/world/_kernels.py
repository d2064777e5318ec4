"""Private numba kernels of the 3D ray caster and the cylinder collision check.

Call them only through :mod:`hoverfly.world.raycast`, which validates input and
holds the flattened arrays; :func:`hoverfly.world.raycast.cast_rays_reference` and
:func:`hoverfly.world.raycast.collides_reference` are the plain-numpy references
that the tests compare these kernels with.

Array layout (built by ``RaycastIndex.build``), all C-contiguous:

* ``grid`` (5,) float64: x0_m, y0_m, cell_m, nx, ny of the 2D uniform grid.
* ``cell_edge_offsets`` (nx*ny+1,) int64: CSR offsets, cell ``iy*nx+ix``.
* ``cell_edge_geom`` (K, 6) float64: per (cell, edge) entry x0, y0, ex, ey, z_min, z_max of a
  vertical face from (x0, y0) to (x0+ex, y0+ey), footprint counter-clockwise so the outward
  normal is (ey, -ex).
* ``cell_edge_prism`` (K,) int64: the prism of each entry.
* ``cell_prism_offsets`` (nx*ny+1,) int64 and ``cell_prism_ids`` (L,) int64: prisms whose
  footprint bounding box overlaps the cell (for the caps and the inside test).
* ``prism_z`` (P, 2) float64: z_min, z_max; ``prism_bbox`` (P, 4): x_min, y_min, x_max, y_max.
* ``prism_material`` (P,) int64: the prism's material code (``MAT_*``, the index in
  ``hoverfly.world.model.MATERIALS``).
* ``poly_offsets`` (P+1,) int64 and ``poly_xy`` (V, 2) float64: footprint vertices per prism.

Only faces a ray *enters* are tested (a face whose outward normal opposes the ray, a top
cap from above, a bottom cap from below); for a ray that starts outside every prism the
first surface it crosses is always an entry, so the culled first hit equals the full one.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# Slack (in ray distance, m) on the per-cell [t_enter, t_exit] window.  Traversal stops in
# the first cell whose window holds the best hit so far: every surface point within the
# window is within T_EPS_M of the cell, and the grid bins every face and footprint with a
# pad of BIN_PAD_M >> T_EPS_M, so no nearer hit can hide in a later cell.
T_EPS_M = 1e-9
BIN_PAD_M = 1e-6
# An xy direction component below this is treated as zero by the traversal only (the
# intersection maths uses the true value); over 1e3 m it moves < 1e-9 m << BIN_PAD_M.
_DIR_ZERO = 1e-12

NO_HIT = -1
HIT_FLOOR = -2
HIT_CEILING = -3

# Material codes: the index in hoverfly.world.model.MATERIALS.
MAT_OPAQUE = 0
MAT_GLASS = 1
MAT_MIRROR = 2
MAT_ABSORBER = 3


@numba.njit(cache=True, error_model="numpy")
def point_in_polygon(px: float, py: float, poly_xy: np.ndarray, start: int, stop: int) -> bool:
    """Even-odd crossing-number test of (px, py) against vertices poly_xy[start:stop]."""
    inside = False
    j = stop - 1
    for i in range(start, stop):
        xi = poly_xy[i, 0]
        yi = poly_xy[i, 1]
        xj = poly_xy[j, 0]
        yj = poly_xy[j, 1]
        if (yi > py) != (yj > py):
            if px < (xj - xi) * (py - yi) / (yj - yi) + xi:
                inside = not inside
        j = i
    return inside


@numba.njit(cache=True, error_model="numpy")
def cast_rays(
    origins: np.ndarray,
    directions: np.ndarray,
    max_range_m: float,
    floor_z_m: float,
    ceiling_z_m: float,
    grid: np.ndarray,
    cell_edge_offsets: np.ndarray,
    cell_edge_geom: np.ndarray,
    cell_edge_prism: np.ndarray,
    cell_prism_offsets: np.ndarray,
    cell_prism_ids: np.ndarray,
    prism_z: np.ndarray,
    prism_bbox: np.ndarray,
    prism_material: np.ndarray,
    poly_offsets: np.ndarray,
    poly_xy: np.ndarray,
    specular_cos_min: float,
    max_surfaces: int,
    out: np.ndarray,
    out_hit: np.ndarray,
    out_cos: np.ndarray,
    out_leg: np.ndarray,
) -> int:
    """Fill out (N,) with the range (m, +inf for none) of N laser beams, following materials.

    origins (M, 3) world m with M == 1 (shared) or M == N; directions (N, 3), any non-zero
    length (normalised here).  A beam meets surfaces in order: an opaque one (and the floor,
    the ceiling) returns it; an absorber ends it with no return; glass and mirrors return it
    when |cos(incidence)| > specular_cos_min, otherwise glass passes it on unchanged and a
    mirror reflects it (d - 2 (d.n) n).  The range is the whole path, up to max_range_m,
    over at most max_surfaces surfaces (none returned: +inf).  The leg after glass or a
    mirror ignores that prism (exact for convex ones).

    Per beam also: out_hit the returning (or absorbing) prism, HIT_FLOOR, HIT_CEILING or
    NO_HIT; out_cos |cos(incidence)| there (nan for none); out_leg the distance travelled
    along the original direction before the first mirror, or to the end of the beam (m; +inf
    if nothing ended it).  Returns -1, or the index of the first ray whose origin or direction
    is non-finite or whose direction has zero length (the outputs are then incomplete).
    """
    # One flat function on purpose: passing arrays to a non-inlined helper per ray costs
    # NRT reference-count atomics that dominated the run time (~80 ns per ray).
    inf = math.inf
    gx0 = grid[0]
    gy0 = grid[1]
    cell = grid[2]
    nx = int(grid[3])
    ny = int(grid[4])
    gx1 = gx0 + nx * cell
    gy1 = gy0 + ny * cell
    n = directions.shape[0]
    shared = origins.shape[0] == 1
    last_ox = math.nan
    last_oy = math.nan
    last_oz = math.nan
    blocked = False
    for i in range(n):
        j = 0 if shared else i
        ox = origins[j, 0]
        oy = origins[j, 1]
        oz = origins[j, 2]
        dx = directions[i, 0]
        dy = directions[i, 1]
        dz = directions[i, 2]
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not (norm > 0.0 and norm < inf and math.isfinite(ox) and math.isfinite(oy) and math.isfinite(oz)):
            return i
        dx /= norm
        dy /= norm
        dz /= norm

        # Is the origin inside solid (below the floor, above the ceiling, inside a prism)?
        if ox != last_ox or oy != last_oy or oz != last_oz:
            last_ox = ox
            last_oy = oy
            last_oz = oz
            blocked = oz < floor_z_m or oz > ceiling_z_m
            fx = (ox - gx0) / cell
            fy = (oy - gy0) / cell
            if not blocked and fx >= 0.0 and fx < nx and fy >= 0.0 and fy < ny:
                c = int(fy) * nx + int(fx)
                for k in range(cell_prism_offsets[c], cell_prism_offsets[c + 1]):
                    p = cell_prism_ids[k]
                    if not (oz > prism_z[p, 0] and oz < prism_z[p, 1]):
                        continue
                    if ox < prism_bbox[p, 0] or ox > prism_bbox[p, 2] or oy < prism_bbox[p, 1] or oy > prism_bbox[p, 3]:
                        continue
                    if point_in_polygon(ox, oy, poly_xy, poly_offsets[p], poly_offsets[p + 1]):
                        blocked = True
                        break
        if blocked:
            out[i] = 0.0
            out_hit[i] = NO_HIT
            out_cos[i] = math.nan
            out_leg[i] = 0.0
            continue

        travelled = 0.0
        skip = NO_HIT  # the prism a continued leg ignores (the glass or mirror it left)
        result = inf
        result_hit = NO_HIT
        result_cos = math.nan
        leg = -1.0
        for _surface in range(max_surfaces):
            remaining = max_range_m - travelled
            best = inf
            best_hit = NO_HIT
            # The surface's unit normal (any sign: only |cos| and the mirror image use it).
            bnx = 0.0
            bny = 0.0
            bnz = 0.0
            if dz < 0.0:
                best = (floor_z_m - oz) / dz
                best_hit = HIT_FLOOR
                bnz = 1.0
            elif dz > 0.0:
                best = (ceiling_z_m - oz) / dz
                best_hit = HIT_CEILING
                bnz = 1.0

            # Clip the ray's xy projection to the grid box (slab method).
            t0 = 0.0
            t1 = min(best, remaining)
            step_x = 0
            step_y = 0
            inv_dx = 0.0
            inv_dy = 0.0
            if abs(dx) > _DIR_ZERO:
                inv_dx = 1.0 / dx
                ta = (gx0 - ox) * inv_dx
                tb = (gx1 - ox) * inv_dx
                if ta > tb:
                    ta, tb = tb, ta
                t0 = max(t0, ta)
                t1 = min(t1, tb)
                step_x = 1 if dx > 0.0 else -1
            elif ox < gx0 or ox > gx1:
                t1 = -1.0
            if abs(dy) > _DIR_ZERO:
                inv_dy = 1.0 / dy
                ta = (gy0 - oy) * inv_dy
                tb = (gy1 - oy) * inv_dy
                if ta > tb:
                    ta, tb = tb, ta
                t0 = max(t0, ta)
                t1 = min(t1, tb)
                step_y = 1 if dy > 0.0 else -1
            elif oy < gy0 or oy > gy1:
                t1 = -1.0

            if t0 <= t1:
                ix = min(max(math.floor((ox + t0 * dx - gx0) / cell), 0), nx - 1)
                iy = min(max(math.floor((oy + t0 * dy - gy0) / cell), 0), ny - 1)
                t_enter = t0
                # 2D grid traversal after Amanatides & Woo (1987): visit the cells along the ray's
                # xy projection in order and stop at the first cell that holds the nearest hit.
                while True:
                    if step_x > 0:
                        tx = (gx0 + (ix + 1) * cell - ox) * inv_dx
                    elif step_x < 0:
                        tx = (gx0 + ix * cell - ox) * inv_dx
                    else:
                        tx = inf
                    if step_y > 0:
                        ty = (gy0 + (iy + 1) * cell - oy) * inv_dy
                    elif step_y < 0:
                        ty = (gy0 + iy * cell - oy) * inv_dy
                    else:
                        ty = inf
                    t_exit = min(tx, ty, t1)
                    lo = t_enter - T_EPS_M
                    hi = t_exit + T_EPS_M
                    c = iy * nx + ix
                    # z span of the ray inside this cell's window: a cheap reject for faces above
                    # or below it (desk tops under a level scan, say).
                    za = oz + lo * dz
                    zb = oz + hi * dz
                    if za > zb:
                        za, zb = zb, za

                    for k in range(cell_edge_offsets[c], cell_edge_offsets[c + 1]):
                        if cell_edge_geom[k, 5] < za or cell_edge_geom[k, 4] > zb:
                            continue
                        ex = cell_edge_geom[k, 2]
                        ey = cell_edge_geom[k, 3]
                        denom = dx * ey - dy * ex
                        if denom >= 0.0:  # leaving through this face, or parallel to it
                            continue
                        wx = cell_edge_geom[k, 0] - ox
                        wy = cell_edge_geom[k, 1] - oy
                        num_t = wx * ey - wy * ex
                        if num_t > 0.0:  # behind the origin
                            continue
                        num_u = wx * dy - wy * dx
                        if num_u > 0.0 or num_u < denom:  # outside the segment
                            continue
                        t = num_t / denom
                        if t >= best or t < lo or t > hi:
                            continue
                        z = oz + t * dz
                        if z < cell_edge_geom[k, 4] or z > cell_edge_geom[k, 5]:
                            continue
                        if cell_edge_prism[k] == skip:
                            continue
                        best = t
                        best_hit = cell_edge_prism[k]
                        el = math.sqrt(ex * ex + ey * ey)
                        bnx = ey / el
                        bny = -ex / el
                        bnz = 0.0

                    if dz != 0.0:
                        for k in range(cell_prism_offsets[c], cell_prism_offsets[c + 1]):
                            p = cell_prism_ids[k]
                            if dz < 0.0:
                                zc = prism_z[p, 1]
                                if oz < zc:
                                    continue
                            else:
                                zc = prism_z[p, 0]
                                if oz > zc:
                                    continue
                            t = (zc - oz) / dz
                            if t >= best or t < lo or t > hi:
                                continue
                            hx = ox + t * dx
                            hy = oy + t * dy
                            if (
                                hx < prism_bbox[p, 0]
                                or hx > prism_bbox[p, 2]
                                or hy < prism_bbox[p, 1]
                                or hy > prism_bbox[p, 3]
                            ):
                                continue
                            if p == skip:
                                continue
                            if point_in_polygon(hx, hy, poly_xy, poly_offsets[p], poly_offsets[p + 1]):
                                best = t
                                best_hit = p
                                bnx = 0.0
                                bny = 0.0
                                bnz = 1.0

                    if best <= hi or t_exit >= t1:
                        break
                    if tx <= ty:
                        ix += step_x
                        t_enter = tx
                        if ix < 0 or ix >= nx:
                            break
                    else:
                        iy += step_y
                        t_enter = ty
                        if iy < 0 or iy >= ny:
                            break

            if not best <= remaining:
                break  # nothing within range: no return
            cos_i = abs(dx * bnx + dy * bny + dz * bnz)
            mat = MAT_OPAQUE if best_hit < 0 else prism_material[best_hit]
            if mat == MAT_OPAQUE or ((mat == MAT_GLASS or mat == MAT_MIRROR) and cos_i > specular_cos_min):
                result = travelled + best
                result_hit = best_hit
                result_cos = cos_i
                break
            if mat == MAT_ABSORBER:
                result_hit = best_hit
                result_cos = cos_i
                if leg < 0.0:
                    leg = travelled + best
                break
            # Glass passes the beam on, a mirror reflects it: a new leg from the hit point.
            ox = ox + best * dx
            oy = oy + best * dy
            oz = oz + best * dz
            travelled += best
            skip = best_hit
            if mat == MAT_MIRROR:
                if leg < 0.0:
                    leg = travelled
                dn = dx * bnx + dy * bny + dz * bnz
                dx -= 2.0 * dn * bnx
                dy -= 2.0 * dn * bny
                dz -= 2.0 * dn * bnz
        out[i] = result
        out_hit[i] = result_hit
        out_cos[i] = result_cos
        if leg < 0.0:
            leg = result
        out_leg[i] = leg
    return -1


@numba.njit(cache=True, error_model="numpy")
def collides(
    px: float,
    py: float,
    pz: float,
    radius_m: float,
    half_height_m: float,
    floor_z_m: float,
    ceiling_z_m: float,
    grid: np.ndarray,
    cell_edge_offsets: np.ndarray,
    cell_edge_geom: np.ndarray,
    cell_edge_prism: np.ndarray,
    cell_prism_offsets: np.ndarray,
    cell_prism_ids: np.ndarray,
    prism_z: np.ndarray,
    prism_bbox: np.ndarray,
    poly_offsets: np.ndarray,
    poly_xy: np.ndarray,
) -> int:
    """What a vertical cylinder (centre p, radius, half-height; m) overlaps.

    Returns NO_HIT, HIT_FLOOR, HIT_CEILING, or the lowest index of an overlapped prism.
    Touching (zero-depth contact) is not an overlap.
    """
    z_lo = pz - half_height_m
    z_hi = pz + half_height_m
    if z_lo < floor_z_m:
        return HIT_FLOOR
    if z_hi > ceiling_z_m:
        return HIT_CEILING
    gx0 = grid[0]
    gy0 = grid[1]
    cell = grid[2]
    nx = int(grid[3])
    ny = int(grid[4])
    fx0 = math.floor((px - radius_m - gx0) / cell)
    fx1 = math.floor((px + radius_m - gx0) / cell)
    fy0 = math.floor((py - radius_m - gy0) / cell)
    fy1 = math.floor((py + radius_m - gy0) / cell)
    if fx1 < 0 or fy1 < 0 or fx0 >= nx or fy0 >= ny:
        return NO_HIT
    ix0 = max(int(fx0), 0)
    ix1 = min(int(fx1), nx - 1)
    iy0 = max(int(fy0), 0)
    iy1 = min(int(fy1), ny - 1)
    r2 = radius_m * radius_m
    found = NO_HIT
    # The disc overlaps a footprint iff an edge comes closer than the radius or the centre
    # is inside; every such edge is binned in a cell under the disc's bounding box.
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            c = iy * nx + ix
            for k in range(cell_edge_offsets[c], cell_edge_offsets[c + 1]):
                p = cell_edge_prism[k]
                if found != NO_HIT and p >= found:
                    continue
                if not (z_lo < cell_edge_geom[k, 5] and z_hi > cell_edge_geom[k, 4]):
                    continue
                ex = cell_edge_geom[k, 2]
                ey = cell_edge_geom[k, 3]
                wx = px - cell_edge_geom[k, 0]
                wy = py - cell_edge_geom[k, 1]
                s = (wx * ex + wy * ey) / (ex * ex + ey * ey)
                s = min(max(s, 0.0), 1.0)
                qx = wx - s * ex
                qy = wy - s * ey
                if qx * qx + qy * qy < r2:
                    found = p
    fx = (px - gx0) / cell
    fy = (py - gy0) / cell
    if fx >= 0.0 and fx < nx and fy >= 0.0 and fy < ny:
        c = int(fy) * nx + int(fx)
        for k in range(cell_prism_offsets[c], cell_prism_offsets[c + 1]):
            p = cell_prism_ids[k]
            if found != NO_HIT and p >= found:
                continue
            if not (z_lo < prism_z[p, 1] and z_hi > prism_z[p, 0]):
                continue
            if px < prism_bbox[p, 0] or px > prism_bbox[p, 2] or py < prism_bbox[p, 1] or py > prism_bbox[p, 3]:
                continue
            if point_in_polygon(px, py, poly_xy, poly_offsets[p], poly_offsets[p + 1]):
                found = p
    return found


@numba.njit(cache=True, error_model="numpy")
def cast_cylinders(
    origins: np.ndarray,
    directions: np.ndarray,
    centres_xy: np.ndarray,
    radius_m: float,
    z_min_m: float,
    z_max_m: float,
    out: np.ndarray,
) -> int:
    """Fill out (N,) with the distance (m) along each ray to the nearest of K vertical cylinders, +inf for none.

    origins (M, 3) with M in {1, N}; directions (N, 3) any non-zero length; centres_xy (K, 2);
    every cylinder has radius_m and spans [z_min_m, z_max_m].  Sides (entering only) and both
    caps; 0 for an origin inside a cylinder.  Returns -1, or the index of the first ray with a
    non-finite origin or direction or a zero direction (out is then incomplete).
    """
    inf = math.inf
    n = directions.shape[0]
    shared = origins.shape[0] == 1
    r2 = radius_m * radius_m
    for i in range(n):
        j = 0 if shared else i
        ox = origins[j, 0]
        oy = origins[j, 1]
        oz = origins[j, 2]
        ux = directions[i, 0]
        uy = directions[i, 1]
        uz = directions[i, 2]
        norm = math.sqrt(ux * ux + uy * uy + uz * uz)
        if not (norm > 0.0 and norm < inf and math.isfinite(ox) and math.isfinite(oy) and math.isfinite(oz)):
            return i
        ux /= norm
        uy /= norm
        uz /= norm
        a = ux * ux + uy * uy
        best = inf
        for k in range(centres_xy.shape[0]):
            wx = ox - centres_xy[k, 0]
            wy = oy - centres_xy[k, 1]
            c = wx * wx + wy * wy - r2
            if c <= 0.0:
                if oz >= z_min_m and oz <= z_max_m:
                    best = 0.0
                    break
            elif a > 0.0:
                b = wx * ux + wy * uy
                disc = b * b - a * c
                if disc >= 0.0:
                    t = (-b - math.sqrt(disc)) / a
                    if t >= 0.0 and t < best:
                        z = oz + t * uz
                        if z >= z_min_m and z <= z_max_m:
                            best = t
            if uz < 0.0 and oz >= z_max_m:
                t = (z_max_m - oz) / uz
            elif uz > 0.0 and oz <= z_min_m:
                t = (z_min_m - oz) / uz
            else:
                continue
            if t >= 0.0 and t < best:
                hx = wx + t * ux
                hy = wy + t * uy
                if hx * hx + hy * hy <= r2:
                    best = t
        out[i] = best
    return -1
