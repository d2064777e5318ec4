"""Dynamic-programming path planner on a cost map, after CARMEN's planner.

Bachrach, He and Roy (§5.4) plan with "the dynamic programming-based path planner in
the CARMEN robot navigation toolkit" (Montemerlo, Roy, Thrun, IROS 2003): a cost-to-goal
value is computed for every cell of the grid and the path follows its steepest descent
from the robot.  Here:

1. **Cost-to-goal** ``V`` over the 8-connected grid by Dijkstra's algorithm (exact; numba
   kernel :func:`hoverfly.planning._kernels.dijkstra`, reference
   :func:`cost_to_goal_reference` with ``heapq``).  A step from u to v costs
   ``L * (1 + (c_u + c_v) / 2)`` with L = res or sqrt(2) res and c the
   :class:`~hoverfly.planning.costmap.Costmap` cost; lethal cells are never entered and
   diagonal steps may not cut the corner of a lethal cell.  Step costs are symmetric, so
   one pass from the vehicle also gives the path cost to every candidate goal
   (:func:`cost_to_goal` from the start).
2. **Path** by steepest descent of V from the start cell (each step to the neighbour
   minimising V + step cost: an exact shortest path).
3. **Shortcutting**: greedy line of sight on the cost map; a straight segment replaces a
   stretch of the path only when it touches no cell costlier than the costliest cell of
   that stretch, so it keeps the clearance (and the avoidance of unknown space) of the
   DP path and never touches a lethal cell.
4. **Smoothing and timing**: the polyline is resampled every ``waypoint_spacing_m``,
   smoothed by a few passes of a discrete Laplacian (a point whose smoothed position lands
   in a lethal cell keeps its place), and timed: speed bounded by ``max_speed_mps``, by
   the lateral acceleration ``v^2 kappa <= max_accel_mps2`` at each vertex (kappa = turn
   angle / spacing), and by ``|dv/dt| <= max_accel_mps2`` (forward and backward passes of
   v_{i+1}^2 <= v_i^2 + 2 a ds), starting and ending at rest.

When the start cell is lethal (the vehicle drifted close to a wall) the path first
leaves to the nearest non-lethal cell within ``escape_radius_m``; a plan is refused
(with a reason) when there is none, when the goal is lethal or outside the map, or when
the goal cannot be reached.
"""

from __future__ import annotations

import enum
import heapq
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.planning import _kernels
from hoverfly.planning.costmap import Costmap
from hoverfly.transform import wrap_angle
from hoverfly.validation import ConfigError, check_number

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class PlannerConfig:
    """Planner and trajectory limits.

    ``smoothing_weight`` in [0, 0.5] is the Laplacian step per pass (0 = no smoothing),
    ``smoothing_passes`` the number of passes; ``escape_radius_m`` how far the planner
    looks for a non-lethal cell when the start is lethal.
    """

    max_speed_mps: float = 0.5
    max_accel_mps2: float = 0.5
    waypoint_spacing_m: float = 0.25
    smoothing_weight: float = 0.25
    smoothing_passes: int = 10
    escape_radius_m: float = 0.6

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_number(n, "max_speed_mps", self.max_speed_mps, 0.0, lo_open=True)
        check_number(n, "max_accel_mps2", self.max_accel_mps2, 0.0, lo_open=True)
        check_number(n, "waypoint_spacing_m", self.waypoint_spacing_m, 0.0, lo_open=True)
        check_number(n, "smoothing_weight", self.smoothing_weight, 0.0, 0.5)
        if not isinstance(self.smoothing_passes, int) or isinstance(self.smoothing_passes, bool):
            raise ConfigError(f"{n}.smoothing_passes = {self.smoothing_passes!r}: must be an integer in [0, 100]")
        if not 0 <= self.smoothing_passes <= 100:
            raise ConfigError(f"{n}.smoothing_passes = {self.smoothing_passes}: must be an integer in [0, 100]")
        check_number(n, "escape_radius_m", self.escape_radius_m, 0.0)


@dataclass(frozen=True)
class Plan:
    """A timed path in the map (world x-y) frame.

    ``waypoints_xy`` (K, 2) m from the start to the goal, ``times_s`` (K,) s from the
    start (0 first), ``speeds_mps`` (K,) the speed profile at the waypoints (0 at both
    ends); ``length_m`` the polyline length; ``cost`` the DP cost of the path (m-weighted,
    from the start's non-lethal cell); ``cells_rc`` (M, 2) the raw descent path.
    """

    waypoints_xy: FloatArray
    times_s: FloatArray
    speeds_mps: FloatArray
    length_m: float
    cost: float
    cells_rc: IntArray

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    @property
    def goal_xy(self) -> FloatArray:
        return np.asarray(self.waypoints_xy[-1], dtype=np.float64)

    def sample(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """Position (2,) m and velocity (2,) m/s at ``t_s`` s after the start (clamped to the ends).

        Along each segment the speed varies linearly in time between its waypoint speeds
        (the trapezoid-consistent profile of the timing).
        """
        t = self.times_s
        if t_s <= 0.0 or t.shape[0] < 2:
            return self.waypoints_xy[0].copy(), np.zeros(2)
        if t_s >= t[-1]:
            return self.waypoints_xy[-1].copy(), np.zeros(2)
        i = int(np.searchsorted(t, t_s, side="right")) - 1
        i = min(max(i, 0), t.shape[0] - 2)
        dt = t[i + 1] - t[i]
        seg = self.waypoints_xy[i + 1] - self.waypoints_xy[i]
        ds = float(np.hypot(seg[0], seg[1]))
        if dt <= 0.0 or ds <= 0.0:
            return self.waypoints_xy[i + 1].copy(), np.zeros(2)
        tau = t_s - t[i]
        v0, v1 = self.speeds_mps[i], self.speeds_mps[i + 1]
        acc = (v1 - v0) / dt
        s = v0 * tau + 0.5 * acc * tau * tau
        u = seg / ds
        return self.waypoints_xy[i] + u * min(s, ds), u * (v0 + acc * tau)


def _cell(costmap: Costmap, xy_m: ArrayLike, what: str) -> tuple[int, int]:
    p = np.asarray(xy_m, dtype=np.float64).reshape(-1)
    if p.shape[0] < 2 or not np.all(np.isfinite(p[:2])):
        raise ValueError(f"{what} must be finite (x m, y m), got {xy_m!r}")
    rc = costmap.world_to_cell(p[:2])
    return int(rc[0]), int(rc[1])


def _escape(costmap: Costmap, rc: tuple[int, int], radius_m: float) -> tuple[int, int] | None:
    """The nearest non-lethal cell to ``rc`` within ``radius_m`` (``rc`` itself when non-lethal), else None."""
    if not bool(costmap.in_bounds(np.array(rc))):
        return None
    if math.isfinite(costmap.cost[rc]):
        return rc
    res = costmap.resolution_m
    k = math.ceil(radius_m / res) + 1
    ny, nx = costmap.shape
    r0, r1 = max(rc[0] - k, 0), min(rc[0] + k + 1, ny)
    c0, c1 = max(rc[1] - k, 0), min(rc[1] + k + 1, nx)
    ok = np.isfinite(costmap.cost[r0:r1, c0:c1])
    if not ok.any():
        return None
    rr, cc = np.nonzero(ok)
    d2 = (rr + r0 - rc[0]) ** 2 + (cc + c0 - rc[1]) ** 2
    j = int(np.argmin(d2))
    if math.sqrt(float(d2[j])) * res > radius_m:
        return None
    return int(rr[j] + r0), int(cc[j] + c0)


def cost_to_goal(costmap: Costmap, goal_xy: ArrayLike, escape_radius_m: float = 0.0) -> FloatArray:
    """(ny, nx) cost-to-goal (= cost-from-goal, step costs being symmetric) of every cell; +inf unreachable.

    ``goal_xy`` (2,) m in the map frame.  A goal in a lethal cell is moved to the nearest
    non-lethal cell within ``escape_radius_m``; with none, or outside the map, every cell
    is +inf.  Call it with the vehicle's position to get path costs to many goals at once.
    """
    rc = _cell(costmap, goal_xy, "cost_to_goal: goal_xy")
    src = _escape(costmap, rc, escape_radius_m)
    if src is None:
        return np.full(costmap.shape, math.inf)
    return np.asarray(
        _kernels.dijkstra(costmap.cost, src[0], src[1], -1, -1, float(costmap.resolution_m)), dtype=np.float64
    )


def _step_cost(cost: FloatArray, ur: int, uc: int, vr: int, vc: int, res: float) -> float:
    length = res * math.sqrt(2.0) if (ur != vr and uc != vc) else res
    return length * (1.0 + 0.5 * (float(cost[ur, uc]) + float(cost[vr, vc])))


def _moves(cost: FloatArray, r: int, c: int) -> list[tuple[int, int]]:
    ny, nx = cost.shape
    out = []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            vr, vc = r + dr, c + dc
            if not (0 <= vr < ny and 0 <= vc < nx) or not math.isfinite(cost[vr, vc]):
                continue
            if dr and dc and not (math.isfinite(cost[r, vc]) and math.isfinite(cost[vr, c])):
                continue
            out.append((vr, vc))
    return out


def cost_to_goal_reference(cost: FloatArray, goal_rc: tuple[int, int], resolution_m: float) -> FloatArray:
    """Plain-Python (heapq, lazy deletion) Dijkstra with the kernel's move rules; for tests and benchmarks."""
    ny, nx = cost.shape
    dist = np.full((ny, nx), math.inf)
    if not math.isfinite(cost[goal_rc]):
        return dist
    dist[goal_rc] = 0.0
    heap: list[tuple[float, int, int]] = [(0.0, goal_rc[0], goal_rc[1])]
    done = np.zeros((ny, nx), dtype=bool)
    while heap:
        d, r, c = heapq.heappop(heap)
        if done[r, c]:
            continue
        done[r, c] = True
        for vr, vc in _moves(cost, r, c):
            nd = d + _step_cost(cost, r, c, vr, vc, resolution_m)
            if nd < dist[vr, vc]:
                dist[vr, vc] = nd
                heapq.heappush(heap, (nd, vr, vc))
    return dist


def descend_reference(dist: FloatArray, cost: FloatArray, start_rc: tuple[int, int], resolution_m: float) -> IntArray:
    """Plain-Python steepest descent of ``dist`` from ``start_rc`` (reference of the kernel)."""
    r, c = start_rc
    if not math.isfinite(dist[r, c]):
        return np.zeros((0, 2), dtype=np.int64)
    out = [(r, c)]
    while dist[r, c] > 0.0:
        options = [(dist[v] + _step_cost(cost, r, c, v[0], v[1], resolution_m), v) for v in _moves(cost, r, c)]
        options = [o for o in options if math.isfinite(dist[o[1]])]
        if not options:
            return np.zeros((0, 2), dtype=np.int64)
        best = min(options, key=lambda o: o[0])[1]
        if dist[best] >= dist[r, c]:
            return np.zeros((0, 2), dtype=np.int64)
        r, c = best
        out.append((r, c))
    return np.asarray(out, dtype=np.int64)


def segment_max_cost_reference(cost: FloatArray, a_xy: tuple[float, float], b_xy: tuple[float, float]) -> float:
    """Largest cost over the closed cells that the segment a -> b ((x, y) cell units) touches (slab test per cell).

    Reference of :func:`hoverfly.planning._kernels.segment_max_cost`; cells outside the grid count +inf.
    """
    (sx, sy), (ex, ey) = a_xy, b_xy
    dx, dy = ex - sx, ey - sy
    ny, nx = cost.shape
    worst = -math.inf
    eps = 1e-9
    for r in range(math.floor(min(sy, ey)) - 1, math.floor(max(sy, ey)) + 2):
        for c in range(math.floor(min(sx, ex)) - 1, math.floor(max(sx, ex)) + 2):
            t0, t1 = 0.0, 1.0
            for d, s, lo in ((dx, sx, c), (dy, sy, r)):
                if d == 0.0:
                    if not (lo - eps <= s <= lo + 1 + eps):
                        t1 = -1.0
                else:
                    ta, tb = (lo - eps - s) / d, (lo + 1 + eps - s) / d
                    t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
            if t0 <= t1:
                if not (0 <= r < ny and 0 <= c < nx):
                    return math.inf
                worst = max(worst, float(cost[r, c]))
    return worst


def _centre(rc: IntArray) -> tuple[float, float]:
    return (float(rc[1]) + 0.5, float(rc[0]) + 0.5)


def shortcut_reference(path_rc: IntArray, cost: FloatArray) -> IntArray:
    """Plain-Python greedy line-of-sight shortcutting (reference of the kernel; same rule)."""
    k = path_rc.shape[0]
    if k == 0:
        return np.zeros(0, dtype=np.int64)
    keep = [0]
    i = 0
    while i < k - 1:
        j = i + 1
        limit = max(cost[tuple(path_rc[i])], cost[tuple(path_rc[j])])
        while j + 1 < k:
            limit2 = max(limit, cost[tuple(path_rc[j + 1])])
            seg = segment_max_cost_reference(cost, _centre(path_rc[i]), _centre(path_rc[j + 1]))
            if seg > limit2 + 1e-12:
                break
            j += 1
            limit = limit2
        keep.append(j)
        i = j
    return np.asarray(keep, dtype=np.int64)


def _resample(poly: FloatArray, spacing_m: float) -> FloatArray:
    seg = np.hypot(*np.diff(poly, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    if total <= 0.0:
        return poly[:1].copy()
    n = max(math.ceil(total / spacing_m), 1)
    si = np.linspace(0.0, total, n + 1)
    # Keep the corners of the shortcut polyline: they are where the line of sight was checked.
    si = np.unique(np.concatenate([si, s]))
    return np.column_stack([np.interp(si, s, poly[:, 0]), np.interp(si, s, poly[:, 1])])


def _to_cells(costmap: Costmap, pts: FloatArray) -> FloatArray:
    o = np.asarray(costmap.origin_xy_m)
    return np.ascontiguousarray((pts - o) / costmap.resolution_m, dtype=np.float64)


def _smooth(pts: FloatArray, costmap: Costmap, weight: float, passes: int) -> FloatArray:
    """Laplacian smoothing that never makes a segment touch a cell costlier than before.

    After each pass, the ends of every segment that now touches a costlier (or lethal)
    cell than the costliest of the two segments it came from are put back, until none
    does (the unsmoothed polyline always passes).
    """
    if pts.shape[0] < 3 or weight <= 0.0 or passes == 0:
        return pts
    p = pts.copy()
    for _ in range(passes):
        before = _kernels.polyline_max_costs(costmap.cost, _to_cells(costmap, p))
        q = p.copy()
        q[1:-1] += weight * (p[:-2] + p[2:] - 2.0 * p[1:-1])
        for _ in range(p.shape[0]):
            after = _kernels.polyline_max_costs(costmap.cost, _to_cells(costmap, q))
            # A segment's allowance: its own cost before this pass, or a neighbour's (the smoothed
            # segment may move into the stretch its neighbours covered).
            allow = before.copy()
            allow[1:] = np.maximum(allow[1:], before[:-1])
            allow[:-1] = np.maximum(allow[:-1], before[1:])
            bad = ~(after <= allow + 1e-12)
            if not bad.any():
                break
            idx = np.flatnonzero(bad)
            q[idx] = p[idx]
            q[idx + 1] = p[idx + 1]
        p = q
    return p


def _time(pts: FloatArray, cfg: PlannerConfig) -> tuple[FloatArray, FloatArray]:
    k = pts.shape[0]
    if k < 2:
        return np.zeros(k), np.zeros(k)
    d = np.diff(pts, axis=0)
    ds = np.hypot(d[:, 0], d[:, 1])
    vmax = np.full(k, cfg.max_speed_mps)
    if k > 2:
        h0 = np.arctan2(d[:-1, 1], d[:-1, 0])
        h1 = np.arctan2(d[1:, 1], d[1:, 0])
        turn = np.abs(wrap_angle(h1 - h0))
        arc = np.maximum(0.5 * (ds[:-1] + ds[1:]), 1e-9)
        kappa = turn / arc
        with np.errstate(divide="ignore"):
            vmax[1:-1] = np.minimum(vmax[1:-1], np.sqrt(cfg.max_accel_mps2 / np.maximum(kappa, 1e-12)))
    vmax[0] = vmax[-1] = 0.0
    v = vmax.copy()
    a = cfg.max_accel_mps2
    for i in range(k - 1):
        v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2 * a * ds[i]))
    for i in range(k - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * a * ds[i]))
    vm = v[:-1] + v[1:]
    dt = np.where(vm > 0.0, 2.0 * ds / np.maximum(vm, 1e-12), 0.0)
    return np.concatenate([[0.0], np.cumsum(dt)]), v


def _fmt(xy: ArrayLike) -> str:
    p = np.asarray(xy, dtype=np.float64).reshape(-1)
    return f"({p[0]:.3f}, {p[1]:.3f})"


def nearest_reachable(
    costmap: Costmap, from_xy: ArrayLike, xy_m: ArrayLike, radius_m: float, escape_radius_m: float = 0.0
) -> FloatArray | None:
    """The point itself (2,) m when its cell is non-lethal, else the centre of the cell within ``radius_m``
    of it that is nearest to it among those reachable from ``from_xy`` (2,) m (one DP pass from there);
    None when there is none or the point lies outside the map.  For goals drawn into an obstacle."""
    p = np.asarray(xy_m, dtype=np.float64).reshape(-1)[:2]
    rc = _cell(costmap, p, "nearest_reachable: xy_m")
    if not bool(costmap.in_bounds(np.array(rc))):
        return None
    if math.isfinite(costmap.cost[rc]):
        return p.copy()
    res = costmap.resolution_m
    k = math.ceil(radius_m / res) + 1
    ny, nx = costmap.shape
    r0, r1 = max(rc[0] - k, 0), min(rc[0] + k + 1, ny)
    c0, c1 = max(rc[1] - k, 0), min(rc[1] + k + 1, nx)
    dist = cost_to_goal(costmap, from_xy, escape_radius_m)[r0:r1, c0:c1]
    rr, cc = np.nonzero(np.isfinite(dist))
    if rr.size == 0:
        return None
    d2 = (rr + r0 - rc[0]) ** 2 + (cc + c0 - rc[1]) ** 2
    j = int(np.argmin(d2))
    if math.sqrt(float(d2[j])) * res > radius_m:
        return None
    return np.asarray(costmap.cell_to_world(np.array([rr[j] + r0, cc[j] + c0])), dtype=np.float64)


class PlanFailure(enum.Enum):
    """Why :func:`try_plan` refused a plan."""

    GOAL_OUTSIDE_MAP = "goal_outside_map"
    GOAL_LETHAL = "goal_lethal"
    START_OUTSIDE_MAP = "start_outside_map"
    START_TRAPPED = "start_trapped"
    """The start cell is lethal and no free cell lies within ``escape_radius_m``."""
    UNREACHABLE = "unreachable"
    DESCENT_FAILED = "descent_failed"


@dataclass(frozen=True)
class PlanRefusal:
    """A refused plan: its ``kind`` and a human-readable ``detail`` (what ``str()`` gives)."""

    kind: PlanFailure
    detail: str

    def __str__(self) -> str:
        return self.detail


def try_plan(
    costmap: Costmap, start_xy: ArrayLike, goal_xy: ArrayLike, cfg: PlannerConfig | None = None
) -> tuple[Plan | None, PlanRefusal | None]:
    """(plan, None) or (None, why): :func:`plan` with the reason a plan was refused."""
    cfg = cfg or PlannerConfig()
    s_rc = _cell(costmap, start_xy, "plan: start_xy")
    g_rc = _cell(costmap, goal_xy, "plan: goal_xy")
    if not bool(costmap.in_bounds(np.array(g_rc))):
        return None, PlanRefusal(PlanFailure.GOAL_OUTSIDE_MAP, f"goal {_fmt(goal_xy)} m is outside the map")
    if not math.isfinite(costmap.cost[g_rc]):
        return None, PlanRefusal(PlanFailure.GOAL_LETHAL, f"goal {_fmt(goal_xy)} m is in a lethal cell")
    if not bool(costmap.in_bounds(np.array(s_rc))):
        return None, PlanRefusal(PlanFailure.START_OUTSIDE_MAP, f"start {_fmt(start_xy)} m is outside the map")
    s_free = _escape(costmap, s_rc, cfg.escape_radius_m)
    if s_free is None:
        return None, PlanRefusal(
            PlanFailure.START_TRAPPED,
            f"start is lethal and no free cell lies within escape_radius_m = {cfg.escape_radius_m}",
        )
    res = float(costmap.resolution_m)
    dist = _kernels.dijkstra(costmap.cost, g_rc[0], g_rc[1], s_free[0], s_free[1], res)
    if not math.isfinite(dist[s_free]):
        return None, PlanRefusal(PlanFailure.UNREACHABLE, "goal unreachable from the start on the cost map")
    cells = _kernels.descend(dist, costmap.cost, s_free[0], s_free[1], res)
    if cells.shape[0] == 0:
        return None, PlanRefusal(PlanFailure.DESCENT_FAILED, "steepest descent of the cost-to-goal failed")
    keep = _kernels.shortcut(cells, costmap.cost)
    poly = costmap.cell_to_world(cells[keep])
    start = np.asarray(start_xy, dtype=np.float64).reshape(-1)[:2]
    goal = np.asarray(goal_xy, dtype=np.float64).reshape(-1)[:2]
    # The exact start and goal replace the centres of their cells.
    poly = np.vstack([start, poly[1:-1], goal]) if poly.shape[0] >= 2 else np.vstack([start, goal])
    if s_free != s_rc:
        poly = np.vstack([start, costmap.cell_to_world(np.array(s_free)), poly[1:]])
    pts = _resample(poly, cfg.waypoint_spacing_m)
    pts = _smooth(pts, costmap, cfg.smoothing_weight, cfg.smoothing_passes)
    pts[0], pts[-1] = start, goal
    times, speeds = _time(pts, cfg)
    length = float(np.sum(np.hypot(*np.diff(pts, axis=0).T))) if pts.shape[0] > 1 else 0.0
    return (
        Plan(
            waypoints_xy=pts,
            times_s=times,
            speeds_mps=speeds,
            length_m=length,
            cost=float(dist[s_free]),
            cells_rc=cells,
        ),
        None,
    )


def plan(costmap: Costmap, start_xy: ArrayLike, goal_xy: ArrayLike, cfg: PlannerConfig | None = None) -> Plan | None:
    """A timed, smoothed path from ``start_xy`` to ``goal_xy`` ((2,) m, map frame), or None when refused.

    See the module docstring for the method; :func:`try_plan` also returns why.
    """
    return try_plan(costmap, start_xy, goal_xy, cfg)[0]


__all__ = [
    "Plan",
    "PlanFailure",
    "PlanRefusal",
    "PlannerConfig",
    "cost_to_goal",
    "cost_to_goal_reference",
    "descend_reference",
    "nearest_reachable",
    "plan",
    "segment_max_cost_reference",
    "shortcut_reference",
    "try_plan",
]
