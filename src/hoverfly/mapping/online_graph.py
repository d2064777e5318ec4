"""A pose graph kept in flight beside the particle filter: loops closed as they happen (issue 19).

The RBPF of :mod:`hoverfly.mapping.rbpf` closes a loop only when a particle comes back inside its loop
window; on a long loop flown on laser odometry alone none may (docs/slam.md).  :func:`hoverfly.mapping.
posegraph.refine_trajectory` closes them after a log's whole pass.  :class:`OnlinePoseGraph` does the same
while the vehicle flies:

* a **node** per scan the RBPF processes, placed by the onboard odometry (the scan matcher's pose,
  its odometry frame) and chained to the node before by the odometry's step, with standard deviations
  ``step_std_xy_m + step_std_per_m`` x distance and ``step_std_theta_rad + step_std_per_rad`` x turn;
* **loop edges** searched for the new node only, as :func:`~hoverfly.mapping.posegraph.find_loops`
  does for every scan (``PoseGraphConfig``: candidates within ``candidate_radius_m`` at least
  ``loop_gap_scans`` nodes back, matched against their submap, the same score and inlier bounds);
* a match that would move the new node by more than ``gate_sigmas`` standard deviations of the odometry
  chain between the two nodes (plus ``gate_min_m``) is **gated** out: an alike room or door nearby;
* an edge is **confirmed** when :func:`~hoverfly.mapping.posegraph.consistent_loops` finds
  ``consistency_min`` others of the same return that ask for the same correction; unconfirmed edges of
  the last ``consistency_scans`` nodes wait for their confirmation;
* confirmed edges are taken in by a round at once after a stretch of more than ``fresh_nodes`` nodes
  without loops, and along a revisit (an edge every node) one round every ``round_every_nodes`` nodes;
* each confirmed edge triggers an **incremental round**: least squares
  (:func:`~hoverfly.mapping.posegraph.optimize_window`) over the nodes from ``window_margin_nodes`` before
  the oldest one the new edges touch, the nodes before held (older loop edges into the window keep their
  held end); every ``full_round_every``-th round is over the whole graph.

The graph's poses are in the world frame of the first node (the initial laser pose).  What it knows
beyond the odometry -- :meth:`OnlinePoseGraph.correction` -- is the newest node's pose when a loop edge was
confirmed within ``fresh_nodes`` nodes, with a covariance that grows with the odometry steps since.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hoverfly.mapping.posegraph import PoseGraphConfig, consistent_loops, loop_matches, optimize_window
from hoverfly.messages import ScanReference
from hoverfly.runtime.columns import ReferenceStore
from hoverfly.transform import se2_compose, se2_relative, wrap_angle
from hoverfly.validation import check_bool, check_int, check_number

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class OnlineGraphConfig:
    """The in-flight pose graph (see the module docstring); loop search and least squares from
    ``SlamConfig.pose_graph`` (:class:`~hoverfly.mapping.posegraph.PoseGraphConfig`)."""

    enabled: bool = True
    step_std_xy_m: float = 0.01
    step_std_per_m: float = 0.02
    step_std_theta_rad: float = math.radians(0.2)
    step_std_per_rad: float = 0.02
    fresh_nodes: int = 30
    window_margin_nodes: int = 50
    round_every_nodes: int = 5
    gate_sigmas: float = 3.0
    gate_min_m: float = 0.1
    full_round_every: int = 20

    def __post_init__(self) -> None:
        n = "OnlineGraphConfig"
        check_bool(n, "enabled", self.enabled)
        for name in ("step_std_xy_m", "step_std_theta_rad"):
            check_number(n, name, getattr(self, name), 0.0, lo_open=True)
        for name in ("step_std_per_m", "step_std_per_rad"):
            check_number(n, name, getattr(self, name), 0.0)
        check_int(n, "fresh_nodes", self.fresh_nodes, 1, 100_000)
        check_int(n, "full_round_every", self.full_round_every, 0, 100_000)
        check_int(n, "window_margin_nodes", self.window_margin_nodes, 0, 100_000)
        check_int(n, "round_every_nodes", self.round_every_nodes, 1, 100_000)
        check_number(n, "gate_sigmas", self.gate_sigmas, 0.0)
        check_number(n, "gate_min_m", self.gate_min_m, 0.0)


@dataclass(frozen=True)
class GraphCorrection:
    """The graph's pose (3,) of node ``node`` (world frame) and its covariance (3, 3), ``nodes_since_loop``
    odometry steps after the node of the newest confirmed loop edge."""

    node: int
    pose_xyt: FloatArray
    cov: FloatArray
    nodes_since_loop: int


@dataclass
class OnlineGraphCounters:
    nodes: int = 0
    loop_candidates: int = 0
    loop_matches: int = 0
    loop_gated: int = 0
    loop_edges: int = 0
    rounds: int = 0
    round_nodes_total: int = 0
    search_s: float = 0.0
    optimize_s: float = 0.0


class OnlinePoseGraph:
    """Nodes, chain and loop edges of a flight's pose graph, refined as loops are confirmed."""

    def __init__(self, cfg: OnlineGraphConfig, loops: PoseGraphConfig, initial_laser_pose_xyt: FloatArray) -> None:
        self.cfg = cfg
        self.loops = loops
        self._p0 = np.asarray(initial_laser_pose_xyt, dtype=np.float64).copy()
        self.poses: list[FloatArray] = []  # current estimate of each node, world frame
        self.scans = ReferenceStore()  # spilling columns: bounded memory on a long flight
        self.chain: list[FloatArray] = []  # odometry step i -> i + 1 (i's frame)
        self.chain_std: list[FloatArray] = []
        self.pairs: list[tuple[int, int]] = []  # confirmed loop edges (i, j)
        self.rel: list[FloatArray] = []
        self._pending: list[tuple[int, int, FloatArray]] = []  # found, awaiting confirmation
        self._last_odom: FloatArray | None = None
        self._first_odom: FloatArray | None = None
        self._last_loop_node: int | None = None  # the newest node when a round last took in new loop edges
        self._unrounded_from: int | None = None  # the oldest node of confirmed edges no round has taken in yet
        self.counters = OnlineGraphCounters()

    # ---------------------------------------------------------------------------- nodes
    def add(self, scan: ScanReference, odom_pose_xyt: FloatArray) -> bool:
        """A node for a processed scan at ``odom_pose_xyt`` (odometry frame); True when a loop edge was
        confirmed and the graph refined."""
        o = np.asarray(odom_pose_xyt, dtype=np.float64).copy()
        if self._first_odom is None:
            self._first_odom = o
        if self._last_odom is None:
            self.poses.append(self._p0.copy())
        else:
            d = np.asarray(se2_relative(self._last_odom, o), dtype=np.float64)
            d[2] = wrap_angle(d[2])
            c = self.cfg
            sxy = c.step_std_xy_m + c.step_std_per_m * math.hypot(float(d[0]), float(d[1]))
            sth = c.step_std_theta_rad + c.step_std_per_rad * abs(float(d[2]))
            self.chain.append(d)
            self.chain_std.append(np.array([sxy, sxy, sth]))
            self.poses.append(np.asarray(se2_compose(self.poses[-1], d), dtype=np.float64))
        self._last_odom = o
        self.scans.append(scan)
        self.counters.nodes += 1
        j = len(self.poses) - 1
        t0 = time.perf_counter()
        found = self._search(j)
        self.counters.search_s += time.perf_counter() - t0
        self._pending = [p for p in self._pending if j - p[1] <= self.loops.consistency_scans] + found
        return self._confirm()

    def _search(self, j: int) -> list[tuple[int, int, FloatArray]]:
        """Loop edges (i, j, relative pose i -> j) of node j (:func:`~hoverfly.mapping.posegraph.loop_matches`)
        that pass the gate."""
        tried, found = loop_matches(np.asarray(self.poses), self.scans, j, self.loops)
        self.counters.loop_candidates += tried
        self.counters.loop_matches += len(found)
        out = [(i, j, z) for i, z in found if self._plausible(i, j, z)]
        self.counters.loop_gated += len(found) - len(out)
        return out

    def _plausible(self, i: int, j: int, z: FloatArray) -> bool:
        """Whether the loop edge i -> j (relative pose ``z``) moves node j by no more than ``gate_sigmas``
        standard deviations of the chain between them, plus ``gate_min_m``: the chain's steps composed from
        i with their noise (first order, the heading's noise carried along the lever arm to j).  A match
        of a neighbouring room, door or column of the same shape (hallways: 30 rooms alike) asks for a
        move of metres where the odometry since can have drifted decimetres."""
        c = self.cfg
        if c.gate_sigmas <= 0.0:
            return True
        cov = np.zeros((3, 3))
        pose = np.zeros(3)
        for d, sd in zip(self.chain[i:j], self.chain_std[i:j], strict=True):
            cth, sth = math.cos(pose[2]), math.sin(pose[2])
            jac = np.array([[1.0, 0.0, -sth * d[0] - cth * d[1]], [0.0, 1.0, cth * d[0] - sth * d[1]], [0.0, 0.0, 1.0]])
            rot = np.array([[cth, -sth, 0.0], [sth, cth, 0.0], [0.0, 0.0, 1.0]])
            cov = jac @ cov @ jac.T + rot @ np.diag(sd**2) @ rot.T
            pose = np.asarray(se2_compose(pose, d), dtype=np.float64)
        # The move the edge asks of node j (in i's frame): where the edge puts j against where the chain does.
        move = z[:2] - np.asarray(se2_relative(self.poses[i], self.poses[j]))[:2]
        sxy = math.sqrt(max(float(np.trace(cov[:2, :2])), 0.0))
        return float(np.hypot(*move)) <= c.gate_sigmas * sxy + c.gate_min_m

    def _confirm(self) -> bool:
        """Confirm the pending edges that agree with others (:func:`consistent_loops`, against the pending and
        the confirmed edges of the last ``2 consistency_scans`` nodes); run a round when one is due."""
        j = len(self.poses) - 1
        if self._pending:
            x = np.asarray(self.poses)
            near = [k for k, (_, pj) in enumerate(self.pairs) if pj >= j - 2 * self.loops.consistency_scans]
            pend = np.array([(i, pj) for i, pj, _ in self._pending], dtype=np.int64)
            prel = np.array([z for _, _, z in self._pending])
            allp = np.vstack([np.array([self.pairs[k] for k in near], dtype=np.int64).reshape(-1, 2), pend])
            allr = np.vstack([np.array([self.rel[k] for k in near]).reshape(-1, 3), prel])
            ok = consistent_loops(x, allp, allr, self.loops)[len(near) :]
            new = [p for p, k in zip(self._pending, ok, strict=True) if k]
            self._pending = [p for p, k in zip(self._pending, ok, strict=True) if not k]
            for i, pj, z in new:
                self.pairs.append((i, pj))
                self.rel.append(z)
            if new:
                self.counters.loop_edges += len(new)
                oldest = min(i for i, _, _ in new)
                self._unrounded_from = oldest if self._unrounded_from is None else min(self._unrounded_from, oldest)
        if self._unrounded_from is None:
            return False
        # A return after a stretch without loops (the correction it brings may be large) is taken in at once;
        # along a revisit, whose edges come every node, one round every round_every_nodes.
        first_after_gap = self._last_loop_node is None or j - self._last_loop_node > self.cfg.fresh_nodes
        if not first_after_gap and j - self._last_loop_node < self.cfg.round_every_nodes:  # type: ignore[operator]
            return False
        self._round(self._unrounded_from)
        self._unrounded_from = None
        self._last_loop_node = j
        return True

    def finish(self) -> bool:
        """Take in the confirmed edges that wait for their round (the end of a flight); True if a round ran."""
        if self._unrounded_from is None:
            return False
        self._round(self._unrounded_from)
        self._unrounded_from = None
        self._last_loop_node = len(self.poses) - 1
        return True

    def _round(self, first: int) -> None:
        """Least squares over the nodes after ``window_margin_nodes`` before ``first`` (the oldest node the new
        edges touch), the nodes up to it held (:func:`~hoverfly.mapping.posegraph.optimize_window`); every
        ``full_round_every``-th round over every node but the first."""
        n = len(self.poses)
        t0 = time.perf_counter()
        self.counters.rounds += 1
        full = self.cfg.full_round_every > 0 and self.counters.rounds % self.cfg.full_round_every == 0
        k0 = 0 if full else max(0, first - self.cfg.window_margin_nodes)
        out, _ = optimize_window(
            np.asarray(self.poses),
            k0,
            np.asarray(self.chain),
            np.asarray(self.chain_std),
            self.loop_pairs(),
            np.asarray(self.rel).reshape(-1, 3),
            self.loops,
        )
        for k in range(k0 + 1, n):
            self.poses[k] = out[k]
        self.counters.round_nodes_total += n - k0 - 1
        self.counters.optimize_s += time.perf_counter() - t0

    # ---------------------------------------------------------------------------- what it knows
    def correction(self) -> GraphCorrection | None:
        """The newest node's pose and covariance when a loop edge was confirmed within ``fresh_nodes``
        nodes (None otherwise: the graph knows nothing the odometry does not)."""
        if self._last_loop_node is None or not self.poses:
            return None
        j = len(self.poses) - 1
        since = j - self._last_loop_node
        if since > self.cfg.fresh_nodes:
            return None
        var = np.array([self.loops.loop_std_xy_m**2, self.loops.loop_std_xy_m**2, self.loops.loop_std_theta_rad**2])
        for s in self.chain_std[self._last_loop_node : j]:
            var = var + s**2
        return GraphCorrection(j, self.poses[j].copy(), np.diag(var), since)

    def odometry_pose(self) -> FloatArray | None:
        """The newest node's pose by the odometry alone: its steps from the first node (world frame)."""
        if self._first_odom is None or self._last_odom is None:
            return None
        return np.asarray(se2_compose(self._p0, se2_relative(self._first_odom, self._last_odom)), dtype=np.float64)

    def trajectory(self) -> FloatArray:
        """(N, 3) the nodes' current poses."""
        return np.asarray(self.poses, dtype=np.float64).reshape(-1, 3)

    def loop_pairs(self) -> IntArray:
        return np.array(self.pairs, dtype=np.int64).reshape(-1, 2)
