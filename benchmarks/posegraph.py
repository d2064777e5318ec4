"""Pose-graph least squares (issue 19): Gauss-Newton on the sparse normal equations with the analytic
Jacobian (``optimize_poses`` now) against scipy's trust-region least squares with finite differences over
the same sparsity (what it did before), and an incremental round (``optimize_window``) against the whole.

A ring of N poses (``--nodes``, default 1000, 0.4 m apart: a 400 m flight's nodes at the RBPF's update
distance) whose odometry steps each lose 0.1° of heading and 0.5 % of their length, with a loop edge from
every 5th node of each lap after the first to the lap before (the truth's relative poses).  Each variant
is timed ``--repeats`` times in this process; the medians and their ratio are printed.  The new solver
must end at a cost no higher than the reference's (exit code 1 otherwise).

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/posegraph.py [--nodes 1000] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from hoverfly.mapping.posegraph import PoseGraphConfig, _EdgeProblem, optimize_poses, optimize_window
from hoverfly.transform import se2_compose, se2_relative, wrap_angle


def ring(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(truth (n, 3), odometry poses (n, 3), loop pairs (K, 2), loop relative poses (K, 3))."""
    per_lap = 240  # 96 m at 0.4 m
    a = np.arange(n) * 2 * math.pi / per_lap
    r = 96.0 / (2 * math.pi)
    truth = np.column_stack([r * np.cos(a), r * np.sin(a), wrap_angle(a + math.pi / 2)])
    steps = np.asarray(se2_relative(truth[:-1], truth[1:]))
    steps[:, :2] *= 1.005
    steps[:, 2] += math.radians(0.1)
    odom = [truth[0]]
    for d in steps:
        odom.append(se2_compose(odom[-1], d))
    j = np.arange(per_lap, n, 5)
    i = j - per_lap
    pairs = np.column_stack([i, j])
    rel = np.asarray(se2_relative(truth[i], truth[j]))
    return truth, np.array(odom), pairs, rel


def optimize_numeric(
    x0: np.ndarray, chain: np.ndarray, pairs: np.ndarray, rel: np.ndarray, cfg: PoseGraphConfig
) -> tuple[np.ndarray, float]:
    """The reference: the same problem with finite differences over the Jacobian's sparsity."""
    n = x0.shape[0]
    a = np.concatenate([np.arange(n - 1), pairs[:, 0]])
    b = np.concatenate([np.arange(1, n), pairs[:, 1]])
    z = np.vstack([chain, rel])
    w = np.vstack(
        [
            np.tile([1 / cfg.chain_std_xy_m, 1 / cfg.chain_std_xy_m, 1 / cfg.chain_std_theta_rad], (n - 1, 1)),
            np.tile([1 / cfg.loop_std_xy_m, 1 / cfg.loop_std_xy_m, 1 / cfg.loop_std_theta_rad], (pairs.shape[0], 1)),
        ]
    )
    p = _EdgeProblem(x0[:1], a, b, z, w)
    sparsity = coo_matrix((np.ones(p._rows.size), (p._rows, p._cols)), shape=p._shape).tocsr()
    sol = least_squares(
        p.residuals,
        x0[1:].ravel(),
        jac_sparsity=sparsity,
        loss="soft_l1",
        f_scale=cfg.robust_scale,
        method="trf",
        x_scale="jac",
        max_nfev=cfg.max_evaluations,
    )
    return np.vstack([x0[0], sol.x.reshape(-1, 3)]), float(sol.cost)


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--nodes", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    cfg = PoseGraphConfig()
    truth, odom, pairs, rel = ring(a.nodes)
    chain = np.asarray(se2_relative(odom[:-1], odom[1:]))
    times: dict[str, list[float]] = {"numeric": [], "analytic": [], "incremental": []}
    out: dict[str, np.ndarray] = {}
    cost: dict[str, float] = {}
    # The incremental round of the newest edge (a lap back): from 50 nodes before its old node, the rest held.
    k0 = max(0, int(pairs[-1, 0]) - 50)
    sd = np.tile([cfg.chain_std_xy_m, cfg.chain_std_xy_m, cfg.chain_std_theta_rad], (a.nodes - 1, 1))
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        out["numeric"], cost["numeric"] = optimize_numeric(odom, chain, pairs, rel, cfg)
        times["numeric"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        out["analytic"], cost["analytic"] = optimize_poses(odom, chain, pairs, rel, cfg)
        times["analytic"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        optimize_window(out["analytic"], k0, chain, sd, pairs, rel, cfg)
        times["incremental"].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    diff = float(np.hypot(*(out["numeric"][:, :2] - out["analytic"][:, :2]).T).max())
    err = {k: float(np.hypot(*(out[k][:, :2] - truth[:, :2]).T).mean()) for k in ("numeric", "analytic")}
    odo = float(np.hypot(*(odom[:, :2] - truth[:, :2]).T).mean())
    print(f"{a.nodes} nodes, {pairs.shape[0]} loop edges, median of {a.repeats}:")
    print(f"  trust region, finite differences (reference): {1e3 * med['numeric']:9.1f} ms, cost {cost['numeric']:.4f}")
    print(
        f"  Gauss-Newton, analytic Jacobian:              {1e3 * med['analytic']:9.1f} ms, cost {cost['analytic']:.4f}"
        f"  ({med['numeric'] / med['analytic']:.0f}x faster)"
    )
    print(f"  incremental round ({a.nodes - k0 - 1} free nodes):        {1e3 * med['incremental']:9.1f} ms")
    print(
        f"  mean error {err['analytic']:.3f} m (reference {err['numeric']:.3f} m, odometry {odo:.3f} m); "
        f"the two differ by {1e3 * diff:.1f} mm at most"
    )
    if cost["analytic"] > cost["numeric"] * (1 + 1e-6):
        print("Gauss-Newton ended at a higher cost than the reference", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
