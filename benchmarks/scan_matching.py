"""Scan-matching speed: exhaustive vs exact multi-resolution search, on real and simulated scans.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/scan_matching.py [--pairs N]

For every dataset, consecutive scan pairs (simulated: random poses and offsets up to
+-0.2 m, +-5°) are matched with the paper's steps (7.5 mm, 0.15°) over

(a) the paper's ~15,000-candidate grid (21 x 21 x 35 candidates: +-7.5 cm, +-2.55°), and
(b) a +-0.5 m, +-20° window (133 x 133 x 267 = 4.7 million candidates),

by the exhaustive and the branch-and-bound search, on one core (the kernels are serial).
Times are the median ms per scan of the search alone (the reference's table is built
once per reference scan, timed separately as "table ms"), then the whole default match
(multires search + covariance + refinement, "match ms").  "agree" counts the pairs on
which both searches return the identical best candidate and score.  Real pairs are
centred on the log's own relative pose (standing in for an odometry/IMU prediction);
simulated pairs on zero.  Query points are thinned to 7.5 cm spacing (as the matcher does)
for both searches; the median number of points is shown.
"""

from __future__ import annotations

import argparse
import gzip
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TypeVar

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from hoverfly.io.carmen import parse_flaser
from hoverfly.scan_matching.config import MatchConfig
from hoverfly.scan_matching.likelihood import build_likelihood_table
from hoverfly.scan_matching.matcher import match_table
from hoverfly.scan_matching.points import beam_points, scan_points, thin_points
from hoverfly.scan_matching.search import SearchWindow, search_exhaustive, search_multires
from hoverfly.sim.config import LaserConfig, VehicleConfig
from hoverfly.sim.sensors import Laser
from hoverfly.sim.vehicle import VehicleState
from hoverfly.transform import se2_compose, se2_relative
from hoverfly.world.builtin import builtin_world
from hoverfly.world.raycast import RaycastIndex

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real"
CFG = MatchConfig()
GRID_A = replace(CFG, window_xy_m=0.075, window_theta_rad=math.radians(2.55))
GRID_B = replace(CFG, window_xy_m=0.5, window_theta_rad=math.radians(20.0))

Pair = tuple[np.ndarray, np.ndarray, np.ndarray]  # reference points, query points, search centre
T = TypeVar("T")


@dataclass(frozen=True)
class LogSpec:
    name: str
    path: Path
    range_max_m: float


LOGS = (
    LogSpec("intel (SICK 180/180°)", DATA / "carmen_corrected" / "intel-corrected.log.gz", 81.83),
    LogSpec("aces (SICK 180/180°)", DATA / "carmen_corrected" / "aces-corrected.log.gz", 50.0),
    LogSpec("laserazos (SICK 361/180°)", DATA / "scanmatch" / "laserazosSM3.log.gz", 8.0),
)


def log_pairs(spec: LogSpec, n_pairs: int) -> Iterator[Pair]:
    """Consecutive FLASER pairs: points of both and the log's relative pose as the centre."""
    prev: tuple[np.ndarray, np.ndarray] | None = None
    count = 0
    with gzip.open(spec.path, "rt") as f:
        for lineno, line in enumerate(f, start=1):
            if not line.startswith("FLASER "):
                continue
            c = parse_flaser(line.split(), f"{spec.path}:{lineno}", fov_rad=math.pi, range_max_m=spec.range_max_m)
            pts = beam_points(c.ranges_m, c.angle_min_rad, c.angle_increment_rad, 0.0, spec.range_max_m)
            pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= CFG.range_max_m]
            if prev is not None:
                yield prev[0], pts, se2_relative(prev[1], c.laser_pose)
                count += 1
                if count >= n_pairs:
                    return
            prev = (pts, c.laser_pose)


def sim_pairs(world_name: str, n_pairs: int, seed: int = 7) -> Iterator[Pair]:
    """Simulated UTM-30LX pairs (1081 beams, 270°, noise on) at random poses near the world's start."""
    world = builtin_world(world_name)
    laser = Laser(LaserConfig(), RaycastIndex.build(world), np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    s = world.start_xyz_yaw
    assert s is not None
    for _ in range(n_pairs):
        base = np.array([s[0] + rng.uniform(-0.5, 0.5), s[1] + rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi)])
        off = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), math.radians(rng.uniform(-5.0, 5.0))])
        scans = [
            laser.scan(VehicleState.hovering(VehicleConfig(), np.array([p[0], p[1], 1.0]), float(p[2])))
            for p in (base, se2_compose(base, off))
        ]
        yield scan_points(scans[0], CFG.range_max_m), scan_points(scans[1], CFG.range_max_m), np.zeros(3)


def timed_ms(f: Callable[[], T], reps: int) -> tuple[float, T]:
    """The shortest of ``reps`` >= 1 wall times (ms) of f(), and its result."""
    best = math.inf
    for _ in range(reps):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best * 1e3, out


@dataclass
class Row:
    name: str
    pairs: int = 0
    points: list[int] = field(default_factory=list)
    table_ms: list[float] = field(default_factory=list)
    match_ms: list[float] = field(default_factory=list)
    exh_ms: dict[str, list[float]] = field(default_factory=lambda: {"a": [], "b": []})
    mres_ms: dict[str, list[float]] = field(default_factory=lambda: {"a": [], "b": []})
    agree: dict[str, int] = field(default_factory=lambda: {"a": 0, "b": 0})


def measure(row: Row, ref: np.ndarray, pts: np.ndarray, centre: np.ndarray) -> None:
    """Add one pair's timings and agreement to ``row``."""
    q = thin_points(pts, CFG.point_min_spacing_m)
    if q.shape[0] < CFG.min_points or ref.shape[0] < CFG.min_points:
        return
    t_ms, table = timed_ms(lambda: build_likelihood_table(ref, CFG), 1)
    row.pairs += 1
    row.points.append(int(q.shape[0]))
    row.table_ms.append(t_ms)
    row.match_ms.append(timed_ms(lambda: match_table(table, pts, centre, CFG), 3)[0])
    for key, grid in (("a", GRID_A), ("b", GRID_B)):
        win = SearchWindow.from_config(centre, grid)
        e_ms, e = timed_ms(lambda w=win: search_exhaustive(table, q, w), 3 if key == "a" else 1)  # type: ignore[misc]
        r_ms, r = timed_ms(lambda w=win: search_multires(table, q, w), 3)  # type: ignore[misc]
        row.exh_ms[key].append(e_ms)
        row.mres_ms[key].append(r_ms)
        row.agree[key] += int(e.offset_steps == r.offset_steps and e.score == r.score)


def run(name: str, pairs: Iterator[Pair]) -> Row:
    row = Row(name)
    for ref, pts, centre in pairs:
        measure(row, ref, pts, centre)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=40, help="scan pairs per dataset (default 40)")
    args = ap.parse_args()
    na = SearchWindow.from_config(np.zeros(3), GRID_A)
    nb = SearchWindow.from_config(np.zeros(3), GRID_B)
    print(f"(a) {na.shape[1]} x {na.shape[2]} x {na.shape[0]} = {na.n_candidates} candidates (+-7.5 cm, +-2.55°)")
    print(f"(b) {nb.shape[1]} x {nb.shape[2]} x {nb.shape[0]} = {nb.n_candidates} candidates (+-0.5 m, +-20°)")
    print(
        f"steps {CFG.step_xy_m * 1e3:.1f} mm, {math.degrees(CFG.step_theta_rad):.2f}°; table {CFG.table_resolution_m} m"
    )
    print("warming up numba ...", flush=True)
    run("warm-up", sim_pairs("room", 1))
    rows: list[Row] = []
    for spec in LOGS:
        if not spec.path.exists():
            print(f"skipping {spec.name}: {spec.path} not found")
            continue
        rows.append(run(spec.name, log_pairs(spec, args.pairs)))
    for w in ("room", "lab"):
        rows.append(run(f"sim UTM-30LX {w}", sim_pairs(w, args.pairs)))

    def med(v: list[float] | list[int]) -> float:
        return float(np.median(v)) if v else math.nan

    head = (
        f"{'dataset':<27} {'pairs':>5} {'pts':>5} {'table':>6} {'match':>6} | "
        f"{'(a) exh':>8} {'mres':>6} {'ratio':>6} {'agree':>6} | {'(b) exh':>8} {'mres':>6} {'ratio':>6} {'agree':>6}"
    )
    print()
    print("median ms per scan (search only for (a), (b); table = build per reference; match = default matcher)")
    print(head)
    print("-" * len(head))
    for r in rows:
        ea, ma, eb, mb = (med(d[k]) for k in ("a", "b") for d in (r.exh_ms, r.mres_ms))
        print(
            f"{r.name:<27} {r.pairs:>5} {med(r.points):>5.0f} {med(r.table_ms):>6.2f} {med(r.match_ms):>6.2f} | "
            f"{ea:>8.3f} {ma:>6.3f} {ea / ma:>5.1f}x {r.agree['a']:>3}/{r.pairs:<2} | "
            f"{eb:>8.1f} {mb:>6.2f} {eb / mb:>5.0f}x {r.agree['b']:>3}/{r.pairs:<2}"
        )
    print()
    print("targets: (a) <= 1 ms median on one core (paper: ~5 ms); (b) multires <= 5 ms, >= 30x exhaustive, same poses")


if __name__ == "__main__":
    main()
