"""Private numba kernels of the occupancy grid.

Call them only through :class:`hoverfly.mapping.grid.OccupancyGrid`, which validates
input.  :func:`hoverfly.mapping.grid.insert_rays_reference` is the plain-numpy
reference that a test compares with :func:`insert_rays`.

Conventions: a *window* is a dense float32 log-odds array (H, W) = (rows, cols); row
grows with map y and column with map x; window cell (r, c) covers x in [c, c + 1),
y in [r, r + 1) in window cell units.  Rays are given in those units.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def insert_rays(
    window: np.ndarray,
    sx: float,
    sy: float,
    ends: np.ndarray,
    hit: np.ndarray,
    l_occ: float,
    l_free: float,
    l_min: float,
    l_max: float,
    chunk: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Trace every ray from (sx, sy) to ends[i] (N, 2) through ``window`` and update it in place.

    Exact grid traversal (Amanatides and Woo 1987): every cell whose interior the segment
    crosses is visited.  Cells before the end cell are free; the end cell is occupied
    when ``hit[i]`` and free otherwise.  Each cell is updated at most once per call, an
    occupied mark taking priority over a free one; after the update the value is clipped
    to [l_min, l_max].  Returns ((5,) int64: row min, row max, col min, col max of the
    updated cells (-1 when none) and the number of cells updated; (H // chunk, W // chunk)
    bool: the chunk x chunk tiles holding an updated cell).
    """
    h, w = window.shape
    n = ends.shape[0]
    c0 = math.floor(sx)
    r0 = math.floor(sy)
    cap = 0
    for i in range(n):
        cap += abs(math.floor(ends[i, 0]) - c0) + abs(math.floor(ends[i, 1]) - r0) + 1
    cells = np.empty(cap, dtype=np.int64)
    marks = np.zeros((h, w), dtype=np.int8)
    m = 0
    for i in range(n):
        ex = ends[i, 0]
        ey = ends[i, 1]
        ce = math.floor(ex)
        re = math.floor(ey)
        c = c0
        r = r0
        dx = ex - sx
        dy = ey - sy
        step_c = 1 if dx > 0 else -1
        step_r = 1 if dy > 0 else -1
        if dx != 0.0:
            t_dc = abs(1.0 / dx)
            t_mc = ((c + 1.0 - sx) if dx > 0 else (sx - c)) * t_dc
        else:
            t_dc = math.inf
            t_mc = math.inf
        if dy != 0.0:
            t_dr = abs(1.0 / dy)
            t_mr = ((r + 1.0 - sy) if dy > 0 else (sy - r)) * t_dr
        else:
            t_dr = math.inf
            t_mr = math.inf
        steps = abs(ce - c0) + abs(re - r0)
        for _ in range(steps):
            # The cell just left is free.
            if 0 <= r < h and 0 <= c < w and marks[r, c] == 0:
                marks[r, c] = 1
                cells[m] = r * w + c
                m += 1
            # Never step past the end cell along an axis, whatever rounding says.
            if c == ce:
                step_x = False
            elif r == re:
                step_x = True
            else:
                step_x = t_mc < t_mr
            if step_x:
                c += step_c
                t_mc += t_dc
            else:
                r += step_r
                t_mr += t_dr
        if 0 <= r < h and 0 <= c < w:
            if hit[i]:
                if marks[r, c] == 0:
                    cells[m] = r * w + c
                    m += 1
                marks[r, c] = 2
            elif marks[r, c] == 0:
                marks[r, c] = 1
                cells[m] = r * w + c
                m += 1
    out = np.full(5, -1, dtype=np.int64)
    out[4] = m
    touched = np.zeros((h // chunk, w // chunk), dtype=np.bool_)
    if m == 0:
        return out, touched
    rmin = h
    rmax = -1
    cmin = w
    cmax = -1
    for k in range(m):
        idx = cells[k]
        r = idx // w
        c = idx - r * w
        v = float(window[r, c]) + (l_occ if marks[r, c] == 2 else l_free)
        if v > l_max:
            v = l_max
        elif v < l_min:
            v = l_min
        window[r, c] = v
        touched[r // chunk, c // chunk] = True
        rmin = min(rmin, r)
        rmax = max(rmax, r)
        cmin = min(cmin, c)
        cmax = max(cmax, c)
    out[0] = rmin
    out[1] = rmax
    out[2] = cmin
    out[3] = cmax
    return out, touched
