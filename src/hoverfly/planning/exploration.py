"""Frontier exploration: choose where to fly next, keep that goal, know when to stop.

Two strategies, selectable by :attr:`ExplorerConfig.strategy`:

* ``"paper"`` (Bachrach, He, Roy §5.4): each frontier region's goal is its candidate
  pose with the largest I_UR + I_SU (:func:`hoverfly.planning.frontiers.choose_goals`);
  the vehicle flies to the *nearest* region's goal, nearest by path cost from one DP pass
  from the vehicle (:func:`hoverfly.planning.dp.cost_to_goal`, symmetric step costs).
* ``"nearest"`` (Yamauchi 1997): the goal is the frontier cell with the smallest path
  cost from the vehicle (among those with ``FrontierConfig.goal_clearance_m`` from obstacles
  when the region has any, else outside the inflation); no information terms.  Its yaw faces the region's unknown side.

Bookkeeping (all positions in the map frame):

* The current goal is kept until it is reached (within ``goal_reached_radius_m``), its
  frontier vanished (no frontier cell of a kept region within ``frontier_keep_radius_m``
  of it), it fell into an inflated cell (a wall appeared next to it), or a replan finds it
  unreachable; this avoids dithering between goals of similar cost as the map grows.
* Its plan is kept too (the decision carries the same :class:`~hoverfly.planning.dp.Plan`
  object) while it is younger than ``plan_keep_s``, the vehicle is within
  ``plan_keep_deviation_m`` of it and the rest of it touches no lethal cell of the new cost
  map: a new plan would start the vehicle's reference again from rest every second.
* A goal whose plan fails ``max_plan_failures`` times is blacklisted (a disc of
  ``blacklist_radius_m``), and so is a reached goal (what could be seen from there has been
  seen: a frontier that persists there is not observable from it).  Candidates that are
  unreachable when a goal is chosen are skipped, not blacklisted: the map grows, and a
  door closed by a phantom cell in one map is open in the next.
* While a goal and its plan are kept, the checks above run on windows of the map, not the whole of
  it: the frontiers within ``frontier_keep_radius_m`` of the goal from a window around the goal
  (wide enough that every small unknown component or frontier region the filters could drop lies
  inside it, so the answer is the whole map's), and the cost map from a window around the plan,
  the vehicle, the goal and ``keep_xy_m`` (the caller's current path) grown by ``window_margin_m``
  (obstacle distances up to that margin are exact there: the lethal, inflation and any clearance test
  below it are the whole map's).  The whole map is processed only when a goal is chosen or a plan
  made.  ``window_checks=False`` always processes the whole map (the reference the tests compare).
* Exploration ends (``done``) when no reachable, non-blacklisted frontier remains on
  ``done_confirmations`` consecutive updates (one wrong map must not end a mission); the
  decision's ``reason`` says why.

:class:`Explorer` holds only that state; the geometry is in the free functions of
:mod:`~hoverfly.planning.costmap`, :mod:`~hoverfly.planning.dp` and
:mod:`~hoverfly.planning.frontiers`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.planning import _kernels
from hoverfly.planning.costmap import Costmap, CostmapConfig, GridView, MapLike, as_view, build_costmap
from hoverfly.planning.dp import Plan, PlannerConfig, cost_to_goal, try_plan
from hoverfly.planning.frontiers import (
    FrontierConfig,
    FrontierGoal,
    FrontierRegion,
    best_candidate,
    extract_frontiers,
    sample_candidates,
    unknown_side_yaw,
)
from hoverfly.validation import ConfigError, check_number

FloatArray = NDArray[np.float64]

STRATEGIES = ("paper", "nearest")


class NoGoal(enum.Enum):
    """Why no goal was chosen; the value begins the decision's ``reason``."""

    TRAPPED = "vehicle is in lethal space with no free cell within the escape radius"
    NO_FRONTIER = "no reachable frontier remains"


@dataclass(frozen=True)
class ExplorerConfig:
    """Exploration parameters; nests the cost map, planner and frontier configs.

    ``replan_period_s``: calls to :meth:`Explorer.update` closer together than this
    return the previous decision (0 = replan every call).
    """

    strategy: Literal["paper", "nearest"] = "paper"
    replan_period_s: float = 1.0
    goal_reached_radius_m: float = 0.4
    blacklist_radius_m: float = 0.75
    max_plan_failures: int = 3
    frontier_keep_radius_m: float = 2.0
    plan_keep_s: float = 10.0
    plan_keep_deviation_m: float = 0.5
    done_confirmations: int = 3
    forgive_blacklist: bool = False
    squeeze_radius_m: float = 0.0
    window_checks: bool = True
    window_margin_m: float = 1.5
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    frontier: FrontierConfig = field(default_factory=FrontierConfig)

    def __post_init__(self) -> None:
        n = type(self).__name__
        if self.strategy not in STRATEGIES:
            raise ConfigError(f"{n}.strategy = {self.strategy!r}: must be one of {', '.join(STRATEGIES)}")
        check_number(n, "replan_period_s", self.replan_period_s, 0.0)
        check_number(n, "goal_reached_radius_m", self.goal_reached_radius_m, 0.0, lo_open=True)
        check_number(n, "blacklist_radius_m", self.blacklist_radius_m, 0.0)
        if not isinstance(self.max_plan_failures, int) or isinstance(self.max_plan_failures, bool):
            raise ConfigError(f"{n}.max_plan_failures = {self.max_plan_failures!r}: must be an integer >= 1")
        if self.max_plan_failures < 1:
            raise ConfigError(f"{n}.max_plan_failures = {self.max_plan_failures}: must be an integer >= 1")
        check_number(n, "frontier_keep_radius_m", self.frontier_keep_radius_m, 0.0, lo_open=True)
        check_number(n, "plan_keep_s", self.plan_keep_s, 0.0)
        check_number(n, "plan_keep_deviation_m", self.plan_keep_deviation_m, 0.0, lo_open=True)
        if not isinstance(self.done_confirmations, int) or isinstance(self.done_confirmations, bool):
            raise ConfigError(f"{n}.done_confirmations = {self.done_confirmations!r}: must be an integer >= 1")
        if self.done_confirmations < 1:
            raise ConfigError(f"{n}.done_confirmations = {self.done_confirmations}: must be an integer >= 1")
        if not self.window_margin_m >= self.costmap.inflation_m:
            raise ConfigError(
                f"{n}.window_margin_m = {self.window_margin_m}: must be >= the cost map's inflation "
                f"({self.costmap.inflation_m} m)"
            )
        if not isinstance(self.forgive_blacklist, bool):
            raise ConfigError(f"{n}.forgive_blacklist = {self.forgive_blacklist!r}: must be true or false")
        for name, cls in (("costmap", CostmapConfig), ("planner", PlannerConfig), ("frontier", FrontierConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"{n}.{name}: expected a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        check_number(n, "squeeze_radius_m", self.squeeze_radius_m, 0.0, self.costmap.vehicle_radius_m)


@dataclass(frozen=True)
class ExplorationDecision:
    """What :meth:`Explorer.update` decided at ``t_s``.

    ``goal_xyt`` (3,) (x m, y m, yaw rad) or None; ``plan`` to it or None (no goal, or
    planning failed this time); ``done`` True when exploration is over; ``reason`` a
    human-readable account; ``no_goal`` why no goal was chosen on this update (None if one
    was, or none was sought); ``goals`` every candidate goal considered (for plots);
    ``costmap`` the cost map the decision was made on.
    """

    t_s: float
    goal_xyt: FloatArray | None
    plan: Plan | None
    done: bool
    reason: str
    goals: tuple[FrontierGoal, ...] = ()
    costmap: Costmap | None = None
    no_goal: NoGoal | None = None
    frontier_counts: FrontierCounts | None = None


@dataclass(frozen=True)
class FrontierCounts:
    """The frontier regions of the last goal choice: all of them, and those left out because every candidate
    was blacklisted, none was reachable, or none was free and observable."""

    regions: int
    blacklisted: int
    unreachable: int
    without_candidate: int


@dataclass
class _Goal:
    pose_xyt: FloatArray
    failures: int = 0
    plan: Plan | None = None
    plan_t_s: float = 0.0
    clearance_m: float = math.inf  # the least obstacle distance a goal may keep (below: choose again)
    squeeze: bool = False  # planned on the squeeze cost map (ExplorerConfig.squeeze_radius_m)


class Explorer:
    """Stateful exploration: current goal, blacklist, plan failures (module docstring)."""

    def __init__(self, cfg: ExplorerConfig | None = None, seed: int = 0) -> None:
        self.cfg = cfg or ExplorerConfig()
        self.rng = np.random.default_rng(seed)
        self.goal: _Goal | None = None
        self.blacklist: list[FloatArray] = []
        self.reached: list[FloatArray] = []
        self.last: ExplorationDecision | None = None
        self._failures: list[tuple[FloatArray, int]] = []
        self._none_left = 0  # consecutive updates that found no reachable frontier
        self._forgiven: list[FloatArray] = []  # blacklist discs lifted once (forgive_blacklist)
        self.forgiven = 0
        self.counts: FrontierCounts | None = None

    # ------------------------------------------------------------------ bookkeeping

    def is_blacklisted(self, xy_m: ArrayLike) -> bool:
        """Whether the point (2,) m (or a pose (3,)) lies in a blacklisted disc."""
        p = np.asarray(xy_m, dtype=np.float64).reshape(-1)[:2]
        return bool(self._blacklisted_mask(p[None, :])[0])

    def _blacklisted_mask(self, xy_m: FloatArray) -> NDArray[np.bool_]:
        """(K,) whether each point (K, 2) m lies in a blacklisted disc."""
        out = np.zeros(xy_m.shape[0], dtype=bool)
        r2 = self.cfg.blacklist_radius_m**2
        for b in self.blacklist:
            out |= (xy_m[:, 0] - b[0]) ** 2 + (xy_m[:, 1] - b[1]) ** 2 <= r2
        return out

    def _blacklist(self, xy_m: FloatArray) -> None:
        self.blacklist.append(np.asarray(xy_m[:2], dtype=np.float64).copy())

    def _fail(self, xy_m: FloatArray) -> int:
        """Count a plan failure for the goal at ``xy_m`` (matched within the blacklist radius); returns the count."""
        r = max(self.cfg.blacklist_radius_m, 1e-6)
        for i, (p, n) in enumerate(self._failures):
            if float(np.hypot(*(p - xy_m[:2]))) <= r:
                self._failures[i] = (p, n + 1)
                return n + 1
        self._failures.append((np.asarray(xy_m[:2], dtype=np.float64).copy(), 1))
        return 1

    def _decide(
        self,
        t_s: float,
        reason: str,
        goal: FloatArray | None = None,
        plan: Plan | None = None,
        done: bool = False,
        goals: tuple[FrontierGoal, ...] = (),
        costmap: Costmap | None = None,
        no_goal: NoGoal | None = None,
    ) -> ExplorationDecision:
        d = ExplorationDecision(
            t_s, None if goal is None else goal.copy(), plan, done, reason, goals, costmap, no_goal, self.counts
        )
        self.last = d
        return d

    def squeeze_costmap_config(self) -> CostmapConfig:
        """The cost map a vehicle squeezes through on when nothing is reachable otherwise: lethal only within
        ``squeeze_radius_m``, the band up to the same inflation costly (the path crosses at the middle)."""
        c = self.cfg.costmap
        r = self.cfg.squeeze_radius_m
        return dataclasses.replace(c, vehicle_radius_m=r, margin_m=c.inflation_m - r, margin_lethal=False)

    def report_blocked(self) -> str:
        """The caller's reactive check stopped the vehicle on its way to the current goal: that counts as a
        failure of the goal's plan (blacklisted after ``max_plan_failures``).  Returns what was done."""
        if self.goal is None:
            return "no goal"
        n = self._fail(self.goal.pose_xyt)
        if n >= self.cfg.max_plan_failures:
            self._blacklist(self.goal.pose_xyt)
            self.goal = None
            return f"blocked ({n}/{self.cfg.max_plan_failures}): goal blacklisted"
        self.goal.plan = None
        return f"blocked ({n}/{self.cfg.max_plan_failures})"

    def reopen(self) -> None:
        """Forget the end confirmations so far: the caller looks around before it accepts an end."""
        self._none_left = 0
        if self.last is not None and self.last.done:
            self.last = dataclasses.replace(self.last, done=False)

    def _forgive(self) -> int:
        """Lift the blacklist discs not lifted before (a frontier left near a reached goal may be seen from
        elsewhere once the map has grown); a disc blacklisted again where one was lifted stays.  Returns how
        many were lifted."""
        r2 = self.cfg.blacklist_radius_m**2
        keep: list[FloatArray] = []
        lift: list[FloatArray] = []
        for b in self.blacklist:
            again = any(float((b[0] - f[0]) ** 2 + (b[1] - f[1]) ** 2) <= r2 for f in self._forgiven)
            (keep if again else lift).append(b)
        self.blacklist = keep
        self._forgiven += lift
        self._failures = []
        self.forgiven += len(lift)
        return len(lift)

    # ------------------------------------------------------------------ goal choice

    @staticmethod
    def _inflated_at(costmap: Costmap, xy_m: FloatArray, clearance_m: float = math.inf) -> bool:
        """Whether the point (2,) m lies outside the map or in an inflated cell (lethal or margin band), or closer
        than ``clearance_m`` to an obstacle when that is less than the inflation."""
        rc = costmap.world_to_cell(np.asarray(xy_m[:2], dtype=np.float64))
        if not bool(costmap.in_bounds(rc)):
            return True
        r, c = int(rc[0]), int(rc[1])
        keep = min(costmap.cfg.inflation_m, clearance_m)
        return not math.isfinite(costmap.cost[r, c]) or costmap.distance_m[r, c] <= keep + 1e-9

    def _goal_clearance(self, costmap: Costmap, xy_m: FloatArray) -> float:
        """The clearance a new goal must keep: the inflation, or ``frontier.goal_min_clearance_m`` for a goal
        chosen in the margin band (a frontier in clutter or behind a narrow door)."""
        rc = costmap.world_to_cell(np.asarray(xy_m[:2], dtype=np.float64))
        d = float(costmap.distance_m[int(rc[0]), int(rc[1])]) if bool(costmap.in_bounds(rc)) else 0.0
        floor = self.cfg.frontier.goal_min_clearance_m
        return math.inf if d > costmap.cfg.inflation_m + 1e-9 or floor <= 0.0 else floor

    def _plan_still_valid(self, costmap: Costmap, pose: FloatArray, t_s: float) -> bool:
        """Whether the current goal's plan can be flown on: younger than ``plan_keep_s``, the vehicle within
        ``plan_keep_deviation_m`` of it, and its remaining path clear of lethal cells on ``costmap``."""
        g = self.goal
        cfg = self.cfg
        if g is None or g.plan is None or t_s - g.plan_t_s >= cfg.plan_keep_s:
            return False
        wp = g.plan.waypoints_xy
        if wp.shape[0] < 2:
            return False
        # The nearest point of the polyline to the vehicle, then the path on from there.
        a, b = wp[:-1], wp[1:]
        ab = b - a
        u = np.clip(np.sum((pose[:2] - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0.0, 1.0)
        near = a + u[:, None] * ab
        d = np.hypot(near[:, 0] - pose[0], near[:, 1] - pose[1])
        k = int(np.argmin(d))
        if d[k] > cfg.plan_keep_deviation_m:
            return False
        rest = np.vstack([near[k], wp[k + 1 :]])
        cells = (rest - np.asarray(costmap.origin_xy_m)) / costmap.resolution_m
        worst = _kernels.polyline_max_costs(costmap.cost, np.ascontiguousarray(cells, dtype=np.float64))
        return bool(np.all(np.isfinite(worst)))

    def _frontier_near(self, regions: list[FrontierRegion], view: GridView, xy: FloatArray) -> bool:
        r = self.cfg.frontier_keep_radius_m
        for region in regions:
            c = view.centre_of(region.cells_rc)
            if np.any(np.hypot(c[:, 0] - xy[0], c[:, 1] - xy[1]) <= r):
                return True
        return False

    def _choose(
        self, view: GridView, costmap: Costmap, regions: list[FrontierRegion], pose: FloatArray, cov: FloatArray
    ) -> tuple[FloatArray | None, tuple[FrontierGoal, ...], str, NoGoal | None]:
        """(goal pose or None, the candidates, reason, why there is no goal or None)."""
        dist = cost_to_goal(costmap, pose[:2], self.cfg.planner.escape_radius_m)
        if not np.any(np.isfinite(dist)):
            return None, (), NoGoal.TRAPPED.value, NoGoal.TRAPPED
        goals: list[FrontierGoal] = []
        n_black = n_unreach = n_empty = n_skipped = 0
        best: tuple[float, FloatArray] | None = None
        if self.cfg.strategy == "nearest":
            for region in regions:
                cells = region.cells_rc
                xy = view.centre_of(cells)
                keep = ~self._blacklisted_mask(xy)
                if not keep.any():
                    n_black += 1
                    continue
                room = costmap.distance_m[cells[:, 0], cells[:, 1]]
                d = np.where(keep & (room > costmap.cfg.inflation_m + 1e-9), dist[cells[:, 0], cells[:, 1]], math.inf)
                floor = self.cfg.frontier.goal_min_clearance_m
                if floor > 0.0 and not np.isfinite(d).any():
                    # In clutter or behind a narrow door: the margin band (see FrontierConfig).
                    d = np.where(keep & (room > floor + 1e-9), dist[cells[:, 0], cells[:, 1]], math.inf)
                # Prefer frontier cells with goal_clearance_m from obstacles (as the paper's candidates).
                roomy = np.where(room > self.cfg.frontier.goal_clearance_m, d, math.inf)
                if np.isfinite(roomy).any():
                    d = roomy
                k = int(np.argmin(d))
                if not math.isfinite(d[k]):
                    n_unreach += 1
                    continue
                yaw = float(unknown_side_yaw(region, view, xy[k : k + 1])[0])
                pose_g = np.array([xy[k, 0], xy[k, 1], yaw])
                dist_m = float(np.hypot(*(xy[k] - pose[:2])))
                goals.append(
                    FrontierGoal(
                        pose_g, region.region_id, 0.0, 0.0, -float(d[k]), region.size_cells, region.centroid_xy, dist_m
                    )
                )
                if best is None or d[k] < best[0]:
                    best = (float(d[k]), pose_g)
        else:
            # Each region's candidates and their path costs first (cheap), then the information
            # scores (the expensive part) region by region in order of their cheapest candidate:
            # once that lower bound reaches the best goal's cost no farther region can win.
            staged = []
            for region in regions:
                cand = sample_candidates(
                    region, view, costmap, self.cfg.frontier.samples_per_region, self.rng, self.cfg.frontier
                )
                if cand.shape[0] == 0:
                    n_empty += 1
                    continue
                fresh = ~self._blacklisted_mask(cand[:, :2])
                if not fresh.any():
                    n_black += 1
                    continue
                cand = cand[fresh]
                rc = costmap.world_to_cell(cand[:, :2])
                cost = dist[rc[:, 0], rc[:, 1]]
                ok = np.isfinite(cost)
                if not ok.any():
                    # Not blacklisted: unreachable on this map is not unreachable (the map grows, a
                    # phantom cell in a door clears); a goal is blacklisted only when its plans fail.
                    n_unreach += 1
                    continue
                staged.append((float(cost[ok].min()), region, cand[ok], cost[ok]))
            staged.sort(key=lambda item: item[0])
            for lower, region, cand, cost in staged:
                if best is not None and lower >= best[0]:
                    n_skipped += 1
                    continue
                g = best_candidate(view, region, cand, pose, cov, self.cfg.frontier)
                goals.append(g)
                k = int(np.flatnonzero(np.all(cand == g.pose_xyt, axis=1))[0])
                if best is None or cost[k] < best[0]:
                    best = (float(cost[k]), g.pose_xyt)
        self.counts = FrontierCounts(len(regions), n_black, n_unreach, n_empty)
        if best is None:
            why = f"{NoGoal.NO_FRONTIER.value} ({len(regions)} frontier regions: {n_black} blacklisted, "
            why += f"{n_unreach} unreachable"
            why += f", {n_empty} without a free, observable candidate)" if self.cfg.strategy == "paper" else ")"
            return None, tuple(goals), why, NoGoal.NO_FRONTIER
        why = f"new goal at path cost {best[0]:.2f} ({len(regions)} frontier regions"
        if self.cfg.strategy == "paper":
            why += f", {len(goals)} scored, {n_skipped} farther skipped"
        return best[1], tuple(goals), why + ")", None

    # ------------------------------------------------------------------ the step

    def update(
        self,
        map_: MapLike,
        pose_xyt: ArrayLike,
        cov_xyt: ArrayLike | None = None,
        t_s: float = 0.0,
        keep_xy_m: ArrayLike | None = None,
    ) -> ExplorationDecision:
        """Decide the goal and plan for the vehicle at ``pose_xyt`` (3,) (x m, y m, yaw rad, map frame).

        ``map_`` is a :class:`GridView` or an :class:`~hoverfly.mapping.grid.OccupancyGrid`;
        ``cov_xyt`` (3, 3) the pose covariance (default: the frontier config's minimum
        sigmas only); ``t_s`` the time, for ``replan_period_s``; ``keep_xy_m`` (K, 2) points the
        caller will test on the decision's cost map (its current path): a windowed cost map covers them.
        """
        cfg = self.cfg
        if self.last is not None and not self.last.done and t_s - self.last.t_s < cfg.replan_period_s:
            return self.last
        pose = np.asarray(pose_xyt, dtype=np.float64).reshape(-1)
        if pose.shape[0] != 3 or not np.all(np.isfinite(pose)):
            raise ValueError(
                f"Explorer.update: pose_xyt must be 3 finite numbers (x m, y m, yaw rad), got {pose_xyt!r}"
            )
        cov = np.zeros((3, 3)) if cov_xyt is None else np.asarray(cov_xyt, dtype=np.float64)
        view = as_view(map_)
        if not view.free.any():
            # A map with no free cell yet (the first scans) has no frontier either; that is not the end.
            return self._decide(t_s, "the map has no free cells yet")
        # The whole map's cost map and frontiers, each made on first use (a kept plan may need neither).
        whole_costmap: Costmap | None = None
        whole_squeeze: Costmap | None = None
        whole_regions: list[FrontierRegion] | None = None

        def full_costmap() -> Costmap:
            nonlocal whole_costmap
            if whole_costmap is None:
                whole_costmap = build_costmap(view, cfg.costmap)
            return whole_costmap

        def squeeze_costmap() -> Costmap:
            nonlocal whole_squeeze
            if whole_squeeze is None:
                whole_squeeze = build_costmap(view, self.squeeze_costmap_config())
            return whole_squeeze

        def goal_costmap() -> Costmap:
            return squeeze_costmap() if self.goal is not None and self.goal.squeeze else full_costmap()

        def full_regions() -> list[FrontierRegion]:
            nonlocal whole_regions
            if whole_regions is None:
                whole_regions = extract_frontiers(view, cfg.frontier)
            return whole_regions

        notes = []
        if self.goal is not None:
            g = self.goal.pose_xyt
            if float(np.hypot(*(g[:2] - pose[:2]))) <= cfg.goal_reached_radius_m:
                self.reached.append(g[:2].copy())
                self._blacklist(g)
                notes.append("goal reached")
                self.goal = None
            elif not (
                self._frontier_near(*self._regions_near(view, g[:2]), g)
                if cfg.window_checks
                else (self._frontier_near(full_regions(), view, g))
            ):
                notes.append("goal's frontier vanished")
                self.goal = None
        goals: tuple[FrontierGoal, ...] = self.last.goals if self.last is not None else ()
        for _ in range(3):
            if self.goal is None:
                new, goals, why, no_goal = self._choose(view, full_costmap(), full_regions(), pose, cov)
                notes.append(why)
                if (
                    new is None
                    and no_goal is NoGoal.NO_FRONTIER
                    and cfg.forgive_blacklist
                    and self.counts is not None
                    and self.counts.blacklisted > 0
                ):
                    lifted = self._forgive()
                    if lifted:
                        # Not the end while a blacklisted frontier may still be seen from somewhere else.
                        notes.append(f"lifted {lifted} blacklist discs once")
                        new, goals, why, no_goal = self._choose(view, full_costmap(), full_regions(), pose, cov)
                        notes.append(why)
                squeeze = False
                counts = self.counts
                if (
                    new is None
                    and no_goal is NoGoal.NO_FRONTIER
                    and cfg.squeeze_radius_m > 0.0
                    and counts is not None
                    and counts.unreachable > 0
                ):
                    # Frontiers beyond a door that phantom cells narrowed below the vehicle's clearance: the
                    # vehicle came through such doors, so try the squeeze cost map before giving up on them.
                    s_new, s_goals, s_why, _ = self._choose(view, squeeze_costmap(), full_regions(), pose, cov)
                    self.counts = counts
                    if s_new is not None:
                        notes.append(f"squeezing: {s_why}")
                        new, goals, no_goal, squeeze = s_new, s_goals, None, True
                if new is None:
                    # The end only when it persists over done_confirmations updates: a map that is
                    # briefly wrong (a phantom cell closing a door) must not end the mission.
                    none_left = no_goal is NoGoal.NO_FRONTIER
                    self._none_left = self._none_left + 1 if none_left else 0
                    done = self._none_left >= cfg.done_confirmations
                    if none_left and not done:
                        notes.append(f"confirming the end ({self._none_left}/{cfg.done_confirmations})")
                    return self._decide(
                        t_s, "; ".join(notes), done=done, goals=goals, costmap=full_costmap(), no_goal=no_goal
                    )
                self._none_left = 0
                self.goal = _Goal(new, clearance_m=self._goal_clearance(full_costmap(), new), squeeze=squeeze)
            fresh = whole_squeeze is None if self.goal.squeeze else whole_costmap is None
            costmap = self._check_costmap(view, pose, keep_xy_m, t_s) if fresh else None
            costmap = costmap or goal_costmap()
            if self._inflated_at(costmap, self.goal.pose_xyt, self.goal.clearance_m):
                # The map grew a wall next to the goal: choose again (not a planning failure).
                notes.append("goal now in an inflated cell")
                self.goal = None
                continue
            if self._plan_still_valid(costmap, pose, t_s):
                assert self.goal.plan is not None
                notes.append("plan kept")
                return self._decide(
                    t_s, "; ".join(notes), self.goal.pose_xyt, self.goal.plan, goals=goals, costmap=costmap
                )
            plan, refusal = try_plan(goal_costmap(), pose[:2], self.goal.pose_xyt[:2], cfg.planner)
            if plan is not None:
                self.goal.plan, self.goal.plan_t_s = plan, t_s
                return self._decide(
                    t_s, "; ".join(notes), self.goal.pose_xyt, plan, goals=goals, costmap=goal_costmap()
                )
            n = self._fail(self.goal.pose_xyt)
            notes.append(f"plan failed ({n}/{cfg.max_plan_failures}): {refusal}")
            if n >= cfg.max_plan_failures:
                self._blacklist(self.goal.pose_xyt)
                notes.append("goal blacklisted")
            self.goal = None
        return self._decide(t_s, "; ".join(notes), goals=goals, costmap=full_costmap())

    def _regions_near(self, view: GridView, xy: FloatArray) -> tuple[list[FrontierRegion], GridView]:
        """The frontier regions of a window around ``xy`` (2,) m, and the window: the regions' cells within
        ``frontier_keep_radius_m`` of it are the whole map's (see the module docstring)."""
        f = self.cfg.frontier
        cells = max(f.min_unknown_cells, f.min_region_cells) + f.wall_gap_cells + 4
        margin = self.cfg.frontier_keep_radius_m + view.resolution_m * cells
        win = view.window(xy - margin, xy + margin)
        return extract_frontiers(win, f), win

    def _check_costmap(
        self, view: GridView, pose: FloatArray, keep_xy_m: ArrayLike | None, t_s: float
    ) -> Costmap | None:
        """A cost map of the window that the kept plan's checks need, or None when the plan cannot be kept
        (then the whole map's is needed anyway)."""
        g = self.goal
        cfg = self.cfg
        if not cfg.window_checks or g is None or g.plan is None or t_s - g.plan_t_s >= cfg.plan_keep_s:
            return None
        pts = [g.plan.waypoints_xy, pose[None, :2], g.pose_xyt[None, :2]]
        if keep_xy_m is not None:
            pts.append(np.asarray(keep_xy_m, dtype=np.float64).reshape(-1, 2))
        allp = np.vstack(pts)
        m = cfg.window_margin_m + 2.0 * view.resolution_m
        try:
            win = view.window(allp.min(axis=0) - m, allp.max(axis=0) + m)
        except ValueError:
            return None
        return build_costmap(win, self.squeeze_costmap_config() if g.squeeze else cfg.costmap)
