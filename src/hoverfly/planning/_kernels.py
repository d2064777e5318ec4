"""Private numba kernels of the planner and the frontier scoring.

Call them only through :mod:`hoverfly.planning.dp` and :mod:`hoverfly.planning.frontiers`,
which validate input.  Plain-numpy / heapq references, compared with these kernels by the
tests: :func:`hoverfly.planning.dp.cost_to_goal_reference`,
:func:`hoverfly.planning.dp.descend_reference`, :func:`hoverfly.planning.dp.shortcut_reference`,
:func:`hoverfly.planning.frontiers.cast_scans_reference`,
:func:`hoverfly.planning.frontiers.visible_counts_reference`.

Conventions: arrays are (ny, nx) = (rows, cols), row growing with map y; positions are
in cell units with cell (r, c) covering x in [c, c + 1), y in [r, r + 1).

Moves (8-connected): a step from cell u to a non-lethal neighbour v costs
``length * (1 + (cost[u] + cost[v]) / 2)`` with length ``res`` (side) or ``sqrt(2) res``
(diagonal); a diagonal step is allowed only when both cells it squeezes between are
non-lethal (no cutting the corner of an inflated obstacle).  The mean of the two cell
costs makes a step cost the same both ways, so cost-to-goal from g equals cost-from-start
from g.
"""

from __future__ import annotations

import math

import numba
import numpy as np

DR = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
DC = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)


@numba.njit(cache=True)
def _sift_up(hkey: np.ndarray, hnode: np.ndarray, pos: np.ndarray, i: int, k: float, node: int) -> None:
    while i > 0:
        parent = (i - 1) >> 1
        if hkey[parent] <= k:
            break
        hkey[i] = hkey[parent]
        hnode[i] = hnode[parent]
        pos[hnode[i]] = i
        i = parent
    hkey[i] = k
    hnode[i] = node
    pos[node] = i


@numba.njit(cache=True)
def _sift_down(hkey: np.ndarray, hnode: np.ndarray, pos: np.ndarray, size: int, k: float, node: int) -> None:
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and hkey[child + 1] < hkey[child]:
            child += 1
        if hkey[child] >= k:
            break
        hkey[i] = hkey[child]
        hnode[i] = hnode[child]
        pos[hnode[i]] = i
        i = child
    hkey[i] = k
    hnode[i] = node
    pos[node] = i


@numba.njit(cache=True)
def dijkstra(cost: np.ndarray, src_r: int, src_c: int, stop_r: int, stop_c: int, res: float) -> np.ndarray:
    """Cost (m-weighted) from cell (src_r, src_c) to every cell of ``cost`` (ny, nx); +inf = unreachable.

    Dijkstra's algorithm with an indexed binary heap (decrease-key; keys stored in the
    heap for locality), exact.  When (stop_r, stop_c) is inside the grid the search stops
    once that cell is settled: then every cell whose value is below that cell's is exact
    and the others are upper bounds.  The source must be non-lethal.
    """
    ny, nx = cost.shape
    # A lethal border of one cell removes the bounds checks from the inner loop.
    w = nx + 2
    n = (ny + 2) * w
    c = np.full(n, np.inf)
    for r in range(ny):
        for q in range(nx):
            c[(r + 1) * w + q + 1] = cost[r, q]
    dist = np.full(n, np.inf)
    hkey = np.empty(n)
    hnode = np.empty(n, dtype=np.int64)
    pos = np.full(n, -1, dtype=np.int64)
    off = np.empty(8, dtype=np.int64)
    for k in range(8):
        off[k] = DR[k] * w + DC[k]
    stop = (stop_r + 1) * w + stop_c + 1 if (0 <= stop_r < ny and 0 <= stop_c < nx) else -1
    src = (src_r + 1) * w + src_c + 1
    dist[src] = 0.0
    hkey[0] = 0.0
    hnode[0] = src
    pos[src] = 0
    size = 1
    diag = res * math.sqrt(2.0)
    half_res = 0.5 * res
    half_diag = 0.5 * diag
    while size > 0:
        u = hnode[0]
        du = hkey[0]
        size -= 1
        pos[u] = -1
        if size > 0:
            _sift_down(hkey, hnode, pos, size, hkey[size], hnode[size])
        if u == stop:
            break
        cu = c[u]
        for k in range(8):
            v = u + off[k]
            cv = c[v]
            if cv == np.inf:
                continue
            if DR[k] != 0 and DC[k] != 0:
                if c[u + DC[k]] == np.inf or c[u + DR[k] * w] == np.inf:
                    continue
                nd = du + diag + half_diag * (cu + cv)
            else:
                nd = du + res + half_res * (cu + cv)
            # Settled cells never improve (their value is <= du < nd), so no "done" flags are needed.
            if nd < dist[v]:
                dist[v] = nd
                i = pos[v]
                if i < 0:
                    i = size
                    size += 1
                _sift_up(hkey, hnode, pos, i, nd, v)
    out = np.empty((ny, nx))
    for r in range(ny):
        for q in range(nx):
            out[r, q] = dist[(r + 1) * w + q + 1]
    return out


@numba.njit(cache=True)
def descend(dist: np.ndarray, cost: np.ndarray, r0: int, c0: int, res: float) -> np.ndarray:
    """Cells (K, 2) int64 (row, col) from (r0, c0) to the cell where ``dist`` is 0, by steepest descent.

    Each step goes to the neighbour v minimising dist[v] + step(u, v) (the move rules of
    :func:`dijkstra`), i.e. along an exact shortest path of ``dist``.  Returns an empty
    array when (r0, c0) is unreachable or the descent gets stuck.
    """
    ny, nx = dist.shape
    out = np.empty((ny * nx, 2), dtype=np.int64)
    if not math.isfinite(dist[r0, c0]):
        return out[:0]
    r = r0
    c = c0
    m = 0
    out[0, 0] = r
    out[0, 1] = c
    m = 1
    diag = res * math.sqrt(2.0)
    while dist[r, c] > 0.0:
        best = np.inf
        br = -1
        bc = -1
        cu = cost[r, c]
        for k in range(8):
            vr = r + DR[k]
            vc = c + DC[k]
            if vr < 0 or vr >= ny or vc < 0 or vc >= nx:
                continue
            cv = cost[vr, vc]
            if not math.isfinite(cv) or not math.isfinite(dist[vr, vc]):
                continue
            if DR[k] != 0 and DC[k] != 0:
                if not (math.isfinite(cost[r, vc]) and math.isfinite(cost[vr, c])):
                    continue
                length = diag
            else:
                length = res
            val = dist[vr, vc] + length * (1.0 + 0.5 * (cu + cv))
            if val < best:
                best = val
                br = vr
                bc = vc
        if br < 0 or dist[br, bc] >= dist[r, c] or m >= ny * nx:
            return out[:0]
        r = br
        c = bc
        out[m, 0] = r
        out[m, 1] = c
        m += 1
    return out[:m].copy()


@numba.njit(cache=True)
def segment_max_cost(cost: np.ndarray, sx: float, sy: float, ex: float, ey: float) -> float:
    """Largest cost over the cells that the segment (sx, sy) -> (ex, ey) (cell units) touches.

    Exact traversal (Amanatides and Woo 1987); where the segment passes through a cell
    corner both cells beside the corner count as touched.  Cells outside the grid count +inf.
    """
    ny, nx = cost.shape
    r = math.floor(sy)
    c = math.floor(sx)
    r1 = math.floor(ey)
    c1 = math.floor(ex)
    if r < 0 or r >= ny or c < 0 or c >= nx or r1 < 0 or r1 >= ny or c1 < 0 or c1 >= nx:
        return np.inf
    dx = ex - sx
    dy = ey - sy
    worst = cost[r, c]
    step_c = 1 if dx > 0 else -1
    step_r = 1 if dy > 0 else -1
    t_dc = abs(1.0 / dx) if dx != 0.0 else np.inf
    t_dr = abs(1.0 / dy) if dy != 0.0 else np.inf
    t_mc = ((c + 1.0 - sx) if dx > 0 else (sx - c)) * t_dc if dx != 0.0 else np.inf
    t_mr = ((r + 1.0 - sy) if dy > 0 else (sy - r)) * t_dr if dy != 0.0 else np.inf
    steps = abs(r1 - r) + abs(c1 - c)
    while steps > 0 and min(t_mc, t_mr) <= 1.0 + 1e-9:
        if abs(t_mc - t_mr) <= 1e-9:
            # Through a corner: both side cells are touched.
            for rr, cc in ((r, c + step_c), (r + step_r, c)):
                if rr < 0 or rr >= ny or cc < 0 or cc >= nx:
                    return np.inf
                worst = max(worst, cost[rr, cc])
            c += step_c
            r += step_r
            t_mc += t_dc
            t_mr += t_dr
            steps -= 2
        elif t_mc < t_mr:
            c += step_c
            t_mc += t_dc
            steps -= 1
        else:
            r += step_r
            t_mr += t_dr
            steps -= 1
        if r < 0 or r >= ny or c < 0 or c >= nx:
            return np.inf
        worst = max(worst, cost[r, c])
        if not math.isfinite(worst):
            return worst
    return worst


@numba.njit(cache=True)
def polyline_max_costs(cost: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(K - 1,) :func:`segment_max_cost` of each segment of the polyline ``pts`` (K, 2) (x, y cell units)."""
    k = pts.shape[0]
    out = np.empty(max(k - 1, 0))
    for i in range(k - 1):
        out[i] = segment_max_cost(cost, pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1])
    return out


@numba.njit(cache=True)
def shortcut(path_rc: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Indices (M,) int64 into ``path_rc`` (K, 2) of the vertices kept by greedy line-of-sight shortcutting.

    From vertex i, j advances while the straight segment i -> j touches no cell costlier
    than the costliest cell of the original path between i and j (so a shortcut is never
    closer to an obstacle, nor deeper into unknown space, than the path it replaces, and
    never lethal); the last such j is kept and the search restarts there.
    """
    k = path_rc.shape[0]
    keep = np.empty(k, dtype=np.int64)
    m = 0
    if k == 0:
        return keep[:0]
    keep[0] = 0
    m = 1
    i = 0
    while i < k - 1:
        limit = cost[path_rc[i, 0], path_rc[i, 1]]
        j = i + 1
        limit = max(limit, cost[path_rc[j, 0], path_rc[j, 1]])
        best = j
        while j + 1 < k:
            limit2 = max(limit, cost[path_rc[j + 1, 0], path_rc[j + 1, 1]])
            seg = segment_max_cost(
                cost, path_rc[i, 1] + 0.5, path_rc[i, 0] + 0.5, path_rc[j + 1, 1] + 0.5, path_rc[j + 1, 0] + 0.5
            )
            if seg > limit2 + 1e-12:
                break
            j += 1
            limit = limit2
            best = j
        keep[m] = best
        m += 1
        i = best
    return keep[:m].copy()


@numba.njit(cache=True)
def cast_scans(
    occupied: np.ndarray, unknown: np.ndarray, poses: np.ndarray, rel_angles: np.ndarray, max_range_cells: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cast a planar scan from each pose (P, 3) (x, y in cell units, yaw rad) at beam angles (N,) rad.

    Exact traversal from the pose; a beam stops at the first occupied cell it enters
    (the sensor's own cell never stops it) and otherwise at ``max_range_cells``; it
    passes through unknown cells.  Returns ranges (P, N) in cell units (the entry
    distance into the occupied cell, or ``max_range_cells``), hit (P, N) bool, and the
    number of distinct unknown cells (P,) int64 that each pose's beams enter before
    stopping within range (the sensor's cell included).  Cells outside the window stop
    the beam as if at max range; callers pass a window that covers the range.
    """
    ny, nx = occupied.shape
    p_n = poses.shape[0]
    n = rel_angles.shape[0]
    ranges = np.full((p_n, n), max_range_cells)
    hits = np.zeros((p_n, n), dtype=np.bool_)
    counts = np.zeros(p_n, dtype=np.int64)
    stamp = np.zeros((ny, nx), dtype=np.int64)
    for p in range(p_n):
        sx = poses[p, 0]
        sy = poses[p, 1]
        mark = p + 1
        cnt = 0
        for i in range(n):
            a = poses[p, 2] + rel_angles[i]
            dx = math.cos(a)
            dy = math.sin(a)
            c = math.floor(sx)
            r = math.floor(sy)
            if r < 0 or r >= ny or c < 0 or c >= nx:
                continue
            if unknown[r, c] and stamp[r, c] != mark:
                stamp[r, c] = mark
                cnt += 1
            step_c = 1 if dx > 0 else -1
            step_r = 1 if dy > 0 else -1
            t_dc = abs(1.0 / dx) if dx != 0.0 else np.inf
            t_dr = abs(1.0 / dy) if dy != 0.0 else np.inf
            t_mc = ((c + 1.0 - sx) if dx > 0 else (sx - c)) * t_dc if dx != 0.0 else np.inf
            t_mr = ((r + 1.0 - sy) if dy > 0 else (sy - r)) * t_dr if dy != 0.0 else np.inf
            while True:
                if t_mc < t_mr:
                    t = t_mc
                    c += step_c
                    t_mc += t_dc
                else:
                    t = t_mr
                    r += step_r
                    t_mr += t_dr
                if t >= max_range_cells:
                    break
                if r < 0 or r >= ny or c < 0 or c >= nx:
                    break
                if occupied[r, c]:
                    ranges[p, i] = t
                    hits[p, i] = True
                    break
                if unknown[r, c] and stamp[r, c] != mark:
                    stamp[r, c] = mark
                    cnt += 1
        counts[p] = cnt
    return ranges, hits, counts


@numba.njit(cache=True)
def visible_counts(blocked: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(K,) int64: for each source point (K, 2) (x, y cell units), how many target points (M, 2) it sees.

    A target is seen when the straight segment to it touches no blocked cell (``blocked``
    (ny, nx) float64, +inf = blocked, else finite): :func:`segment_max_cost` is finite.
    """
    k = src.shape[0]
    m = dst.shape[0]
    out = np.zeros(k, dtype=np.int64)
    for i in range(k):
        cnt = 0
        for j in range(m):
            if math.isfinite(segment_max_cost(blocked, src[i, 0], src[i, 1], dst[j, 0], dst[j, 1])):
                cnt += 1
        out[i] = cnt
    return out


@numba.njit(cache=True)
def distance_sq(obstacle: np.ndarray) -> np.ndarray:
    """(ny, nx) squared Euclidean distance (cells^2) from each cell centre to the nearest obstacle cell's
    centre (0 on obstacles, +inf when there is none); exact, Felzenszwalb & Huttenlocher (2012): the
    distance along each column by two sweeps, then per row the lower envelope of the parabolas
    (q - p)^2 + g(p)^2."""
    ny, nx = obstacle.shape
    inf = math.inf
    g = np.empty((ny, nx), dtype=np.float64)
    last = np.full(nx, -1, dtype=np.int64)
    for r in range(ny):
        for c in range(nx):
            if obstacle[r, c]:
                last[c] = r
            g[r, c] = float(r - last[c]) if last[c] >= 0 else inf
    last[:] = -1
    for r in range(ny - 1, -1, -1):
        for c in range(nx):
            if obstacle[r, c]:
                last[c] = r
            if last[c] >= 0:
                d = float(last[c] - r)
                if d < g[r, c]:
                    g[r, c] = d
    out = np.empty((ny, nx), dtype=np.float64)
    v = np.empty(nx, dtype=np.int64)
    z = np.empty(nx + 1, dtype=np.float64)
    f = np.empty(nx, dtype=np.float64)
    for r in range(ny):
        for c in range(nx):
            f[c] = g[r, c] * g[r, c]
        k = -1
        for q in range(nx):
            if f[q] == inf:
                continue
            s = -inf
            while k >= 0:
                p = v[k]
                s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
                if s <= z[k]:
                    k -= 1
                else:
                    break
            k += 1
            v[k] = q
            z[k] = s if k > 0 else -inf
            z[k + 1] = inf
        if k < 0:
            out[r, :] = inf
            continue
        j = 0
        for q in range(nx):
            while z[j + 1] < q:
                j += 1
            p = v[j]
            out[r, q] = (q - p) * (q - p) + f[p]
    return out


@numba.njit(cache=True)
def dilate_square(mask: np.ndarray, k: int) -> np.ndarray:
    """(ny, nx) bool: cells within Chebyshev distance k of a True cell of ``mask`` (a (2k + 1)^2 square
    dilation, outside the array counting False); separable, a running count per row then per column."""
    ny, nx = mask.shape
    tmp = np.zeros((ny, nx), dtype=np.bool_)
    for r in range(ny):
        cnt = 0
        for c in range(min(k, nx)):
            cnt += mask[r, c]
        for c in range(nx):
            if c + k < nx:
                cnt += mask[r, c + k]
            if c - k - 1 >= 0:
                cnt -= mask[r, c - k - 1]
            tmp[r, c] = cnt > 0
    out = np.zeros((ny, nx), dtype=np.bool_)
    cnt_c = np.zeros(nx, dtype=np.int64)
    for r in range(min(k, ny)):
        for c in range(nx):
            cnt_c[c] += tmp[r, c]
    for r in range(ny):
        if r + k < ny:
            for c in range(nx):
                cnt_c[c] += tmp[r + k, c]
        if r - k - 1 >= 0:
            for c in range(nx):
                cnt_c[c] -= tmp[r - k - 1, c]
        for c in range(nx):
            out[r, c] = cnt_c[c] > 0
    return out


@numba.njit(cache=True)
def cell_costs(
    distance: np.ndarray,
    unknown: np.ndarray,
    weight: float,
    inflation: float,
    decay: float,
    unknown_cost: float,
    margin: float,
    margin_cost: float,
    lethal: float,
) -> np.ndarray:
    """(ny, nx) the cost map's cell costs from the obstacle distance (m); see
    :func:`hoverfly.planning.costmap.cell_costs_reference` for the definition."""
    ny, nx = distance.shape
    out = np.empty((ny, nx), dtype=np.float64)
    for r in range(ny):
        for c in range(nx):
            d = distance[r, c]
            if d <= lethal + 1e-9:
                out[r, c] = math.inf
                continue
            x = -(d - inflation) / decay
            v = weight * math.exp(x) if x < 709.0 else math.inf
            if unknown[r, c]:
                v += unknown_cost
            if d <= inflation + 1e-9:
                depth = (inflation - d) / margin if margin > 0.0 else 0.0
                v += margin_cost * (1.0 + min(max(depth, 0.0), 1.0))
            out[r, c] = v
    return out
