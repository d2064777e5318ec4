"""Default scripted routes that fit a world, planned on the world's true occupancy.

Scripted flights exist before the autonomy stack does (and to excite the vehicle for
system identification), so they may use the truth: the route is planned on the
world's exact occupancy at flight height, inflated by the vehicle radius and a margin.
"""

from __future__ import annotations

import heapq

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from hoverfly.world.model import World
from hoverfly.world.occupancy import true_occupancy

FloatArray = NDArray[np.float64]


class RouteError(ValueError):
    """No route can be planned (e.g. the start is not in free space)."""


def _dijkstra(free: NDArray[np.bool_], start: tuple[int, int]) -> tuple[FloatArray, NDArray[np.int64]]:
    """8-connected shortest distances (cells) from start over free cells; parent index per cell (-1 none)."""
    ny, nx = free.shape
    dist = np.full(ny * nx, np.inf)
    parent = np.full(ny * nx, -1, dtype=np.int64)
    s = start[0] * nx + start[1]
    dist[s] = 0.0
    heap: list[tuple[float, int]] = [(0.0, s)]
    flat = free.ravel()
    steps = [
        (-1, -1, 1.4142135623730951),
        (-1, 0, 1.0),
        (-1, 1, 1.4142135623730951),
        (0, -1, 1.0),
        (0, 1, 1.0),
        (1, -1, 1.4142135623730951),
        (1, 0, 1.0),
        (1, 1, 1.4142135623730951),
    ]
    while heap:
        d, i = heapq.heappop(heap)
        if d > dist[i]:
            continue
        r, c = divmod(i, nx)
        for dr, dc, w in steps:
            rr, cc = r + dr, c + dc
            if 0 <= rr < ny and 0 <= cc < nx:
                j = rr * nx + cc
                if flat[j]:
                    nd = d + w
                    if nd < dist[j]:
                        dist[j] = nd
                        parent[j] = i
                        heapq.heappush(heap, (nd, j))
    return dist.reshape(ny, nx), parent


def _line_free(free: NDArray[np.bool_], a: tuple[int, int], b: tuple[int, int]) -> bool:
    n = int(max(abs(b[0] - a[0]), abs(b[1] - a[1]))) * 2 + 1
    rr = np.rint(np.linspace(a[0], b[0], n)).astype(int)
    cc = np.rint(np.linspace(a[1], b[1], n)).astype(int)
    return bool(np.all(free[rr, cc]))


def default_route(
    world: World,
    start_xy_m: tuple[float, float],
    height_m: float = 1.0,
    clearance_m: float = 0.7,
    legs: int = 3,
    resolution_m: float = 0.1,
) -> FloatArray:
    """Waypoints (K, 2) in metres: ``legs`` legs, each to the reachable point farthest from the
    last one along the free space and away from the legs already flown (so a ring corridor is
    flown round, not back and forth), keeping ``clearance_m`` from every obstacle at ``height_m``.
    """
    occ = true_occupancy(world, height_m, resolution_m)
    clear = ndimage.distance_transform_edt(~occ.occupied) * occ.resolution_m
    free = clear > clearance_m
    ox, oy = occ.origin_xy_m

    def cell_of(p: tuple[float, float]) -> tuple[int, int]:
        return int((p[1] - oy) / occ.resolution_m), int((p[0] - ox) / occ.resolution_m)

    def xy_of(c: tuple[int, int]) -> tuple[float, float]:
        return ox + (c[1] + 0.5) * occ.resolution_m, oy + (c[0] + 0.5) * occ.resolution_m

    start = cell_of(start_xy_m)
    ny, nx = free.shape
    if not (0 <= start[0] < ny and 0 <= start[1] < nx) or not free[start]:
        # Step to the nearest cell with enough clearance.
        cand = np.argwhere(free)
        if cand.size == 0:
            raise RouteError(f"world {world.name!r}: no free space with {clearance_m} m clearance at {height_m} m")
        k = int(np.argmin(np.hypot(cand[:, 0] - start[0], cand[:, 1] - start[1])))
        start = (int(cand[k, 0]), int(cand[k, 1]))
    waypoints: list[tuple[float, float]] = [xy_of(start)]
    cur = start
    flown = np.zeros(free.shape, dtype=bool)
    for _ in range(legs):
        dist, parent = _dijkstra(free, cur)
        finite = np.isfinite(dist)
        if finite.sum() <= 1:
            break
        # Go far, but away from where the route has already been: the score of a cell is its
        # path distance, capped by (a multiple of) its distance to the cells already flown.
        d_flown = ndimage.distance_transform_edt(~flown) if flown.any() else np.full(dist.shape, np.inf)
        score = np.where(finite, np.minimum(dist, 4.0 * d_flown), -1.0)
        far = np.unravel_index(int(np.argmax(score)), dist.shape)
        goal = (int(far[0]), int(far[1]))
        path = [goal]
        i = goal[0] * nx + goal[1]
        while parent[i] >= 0:
            i = int(parent[i])
            path.append(divmod(i, nx))
        path.reverse()
        for r, c in path:
            flown[r, c] = True
        # Shortcut the grid path into straight legs that stay in clear space.
        anchor = 0
        while anchor < len(path) - 1:
            j = len(path) - 1
            while j > anchor + 1 and not _line_free(free, path[anchor], path[j]):
                j = (anchor + j) // 2 if j - anchor > 8 else j - 1
            waypoints.append(xy_of(path[j]))
            anchor = j
        cur = goal
    return np.array(waypoints, dtype=np.float64)
