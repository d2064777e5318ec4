"""The paper's §5.3 map experiment: how fast a vanished desk clears, capped vs uncapped grid.

Bachrach, He and Roy capped each grid cell's confidence so that "the map gets updated
rapidly in response to changes in height": without the cap, a cell hit n times must be
passed through about as many times before it reads free.  Here, with TRUE poses (so
only the map representation matters), a vehicle hovers in the simulated ``lab`` with
its UTM-30LX at 0.74 m, where the desk tops (0.72-0.75 m) are obstacles, for N scans;
then it climbs so the laser is at 1.2 m, where they vanish, and keeps scanning.  For a
capped grid (l in [-3.5, 3.5], the default GridConfig) and an uncapped one (l_max =
inf) the benchmark counts the scans at the new height until the desk cells read free,
and the fraction of desk cells still occupied after k scans.  Desk cells are the cells
occupied after the first phase that lie within one cell of a desk top's footprint.
Finally the maps are scored against the true occupancy at 1.2 m (precision / recall of
occupied cells, 1-cell tolerance, :mod:`hoverfly.eval.maps`).

Laser noise is on (1 cm to 10 m); the vehicle is still; one scan is one grid update.
Writes docs/img/map_capping.png.

Run:  .venv/bin/python benchmarks/map_capping.py   (about 10 s)
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hoverfly.eval.maps import MapScore, score_grid
from hoverfly.io.mapfiles import map_picture
from hoverfly.mapping.grid import GridConfig, OccupancyGrid, logit
from hoverfly.scan_matching.points import scan_points
from hoverfly.sim.config import LaserConfig, VehicleConfig
from hoverfly.sim.sensors import Laser
from hoverfly.sim.vehicle import VehicleState
from hoverfly.world.builtin import builtin_world
from hoverfly.world.occupancy import true_occupancy
from hoverfly.world.raycast import RaycastIndex

LOW_LASER_Z_M = 0.74
HIGH_LASER_Z_M = 1.2
HOVER_XY_M = (7.15, 5.0)  # between four desks
HOVER_YAW_RAD = 0.3
N_LOW_SCANS = (40, 400, 1200)  # 1 s, 10 s, 30 s of hover at 40 Hz
MAX_HIGH_SCANS = 3000
K_REPORT = (1, 5, 10, 12, 15, 20, 50, 100, 200, 500, 1000, 2000)
OUT_PNG = Path(__file__).resolve().parents[1] / "docs" / "img" / "map_capping.png"


def desk_cells(grid: OccupancyGrid, desks: list[tuple[float, float, float, float]]) -> np.ndarray:
    """(K, 2) world xy of the grid's occupied cell centres within one cell of a desk top."""
    occ = grid.occupied_points_xy()
    pad = grid.resolution_m
    keep = np.zeros(occ.shape[0], dtype=bool)
    for x0, y0, x1, y1 in desks:
        keep |= (occ[:, 0] > x0 - pad) & (occ[:, 0] < x1 + pad) & (occ[:, 1] > y0 - pad) & (occ[:, 1] < y1 + pad)
    return occ[keep]


def run(n_low: int, laser: Laser, desks: list[tuple[float, float, float, float]], truth_high: object) -> dict:
    vcfg = VehicleConfig()
    off_z = laser.cfg.offset_body_m[2]
    pose = np.array([HOVER_XY_M[0], HOVER_XY_M[1], HOVER_YAW_RAD])
    grids = {
        "capped": OccupancyGrid(GridConfig()),
        "uncapped": OccupancyGrid(GridConfig(l_max=math.inf, l_min=-math.inf)),
    }
    low = VehicleState.hovering(vcfg, np.array([*HOVER_XY_M, LOW_LASER_Z_M - off_z]), HOVER_YAW_RAD)
    high = VehicleState.hovering(vcfg, np.array([*HOVER_XY_M, HIGH_LASER_Z_M - off_z]), HOVER_YAW_RAD)
    for _ in range(n_low):
        pts = scan_points(laser.scan(low))
        for g in grids.values():
            g.insert_scan(pose, pts)
    cells = desk_cells(grids["capped"], desks)
    out: dict = {"n_low": n_low, "n_desk_cells": int(cells.shape[0])}
    frac: dict[str, list[float]] = {k: [1.0] for k in grids}
    not_occ: dict[str, int | None] = {k: None for k in grids}  # no desk cell reads occupied
    cleared: dict[str, int | None] = {k: None for k in grids}  # every desk cell reads free
    half: dict[str, int | None] = {k: None for k in grids}
    scores_at_20: dict[str, MapScore] = {}
    pics_at_20: dict[str, object] = {}
    for k in range(1, MAX_HIGH_SCANS + 1):
        pts = scan_points(laser.scan(high))
        for name, g in grids.items():
            g.insert_scan(pose, pts)  # both grids get every scan, so the final maps compare fairly
            if cleared[name] is not None:
                frac[name].append(0.0)
                continue
            lo = g.log_odds_at(cells)
            f = float(np.mean(lo > logit(g.cfg.occ_threshold)))
            frac[name].append(f)
            if half[name] is None and f <= 0.5:
                half[name] = k
            if not_occ[name] is None and f == 0.0:
                not_occ[name] = k
            if np.all(lo < logit(g.cfg.free_threshold)):
                cleared[name] = k
        if k == 20:
            for name, g in grids.items():
                scores_at_20[name] = score_grid(g, truth_high)  # type: ignore[arg-type]
                pics_at_20[name] = (map_picture(g.occupied_mask(), g.free_mask()), g.extent_xy_m())
        if all(v is not None for v in cleared.values()) and k >= 20:
            break
    out.update(frac=frac, cleared=cleared, not_occ=not_occ, half=half, scores_at_20=scores_at_20, pics_at_20=pics_at_20)
    out["scores_final"] = {name: score_grid(g, truth_high) for name, g in grids.items()}  # type: ignore[arg-type]
    out["grids"] = grids
    return out


def main() -> None:
    t_start = time.perf_counter()
    world = builtin_world("lab")
    index = RaycastIndex.build(world)
    laser = Laser(LaserConfig(), index, np.random.default_rng(5))
    desks = []
    for p in world.prisms:
        if p.name.startswith("desk_") and p.name.endswith("_top"):
            fp = p.footprint_xy_m
            desks.append((float(fp[:, 0].min()), float(fp[:, 1].min()), float(fp[:, 0].max()), float(fp[:, 1].max())))
    truth_high = true_occupancy(world, HIGH_LASER_Z_M, resolution_m=0.05)
    cap = GridConfig()
    bound_free = math.ceil((cap.l_max - logit(cap.free_threshold)) / -cap.l_free)
    bound_occ = math.ceil((cap.l_max - logit(cap.occ_threshold)) / -cap.l_free)
    print(f"lab, true poses, laser at {LOW_LASER_Z_M} m for N scans, then at {HIGH_LASER_Z_M} m (desk tops vanish)")
    print(
        f"capped grid: l in [{cap.l_min}, {cap.l_max}], l_occ {cap.l_occ}, l_free {cap.l_free}: a capped cell stops "
        f"reading occupied after at most {bound_occ} passes and reads free after at most {bound_free}"
    )
    results = [run(n, laser, desks, truth_high) for n in N_LOW_SCANS]

    print()
    print("scans at the new height until half / all desk cells stop reading occupied, and until all read free")
    print(f"{'N at 0.74 m':>11} {'desk cells':>10} | {'capped':>6} {'':>6} {'':>6} | {'uncapped':>8} {'':>6} {'':>6}")
    print(f"{'':>11} {'':>10} | {'50%':>6} {'all':>6} {'free':>6} | {'50%':>8} {'all':>6} {'free':>6}")

    def cell(v: int | None) -> str:
        return str(v) if v is not None else f">{MAX_HIGH_SCANS}"

    for r in results:
        c, h, o = r["cleared"], r["half"], r["not_occ"]
        print(
            f"{r['n_low']:>11} {r['n_desk_cells']:>10} | {cell(h['capped']):>6} {cell(o['capped']):>6} "
            f"{cell(c['capped']):>6} | {cell(h['uncapped']):>8} {cell(o['uncapped']):>6} {cell(c['uncapped']):>6}"
        )
    print()
    print("fraction of desk cells still occupied after k scans at the new height")
    head = " ".join(f"{k:>6}" for k in K_REPORT)
    print(f"{'N':>5} {'grid':>9} {head}")
    for r in results:
        for name in ("capped", "uncapped"):
            f = r["frac"][name]
            vals = " ".join(f"{(f[k] if k < len(f) else 0.0):>6.2f}" for k in K_REPORT)
            print(f"{r['n_low']:>5} {name:>9} {vals}")
    print()
    print(f"map vs true occupancy at {HIGH_LASER_Z_M} m (occupied cells, 1-cell tolerance)")
    print(f"{'N':>5} {'grid':>9} | {'prec @20':>8} {'rec @20':>8} | {'prec end':>8} {'rec end':>8} {'explored m2':>11}")
    for r in results:
        for name in ("capped", "uncapped"):
            a, b = r["scores_at_20"][name], r["scores_final"][name]
            print(
                f"{r['n_low']:>5} {name:>9} | {a.precision:>8.3f} {a.recall:>8.3f} | "
                f"{b.precision:>8.3f} {b.recall:>8.3f} {b.explored_area_m2:>11.1f}"
            )
    mem = results[-1]["grids"]["capped"].memory_bytes()
    print(f"\ngrid memory {mem / 1e6:.2f} MB ({results[-1]['grids']['capped'].n_tiles} tiles) for the hover view")

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax = axes[0]
    colours = ("tab:green", "tab:blue", "tab:purple")
    for r, col in zip(results, colours, strict=True):
        for name, ls in (("capped", "-"), ("uncapped", "--")):
            f = np.array(r["frac"][name])
            ax.plot(np.arange(len(f)), f, ls, color=col, label=f"{name}, N = {r['n_low']}")
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlabel(f"scans at {HIGH_LASER_Z_M} m after N at {LOW_LASER_Z_M} m")
    ax.set_ylabel("fraction of desk cells still occupied")
    ax.set_title("capped confidence clears vanished desks (§5.3)")
    ax.axvline(bound_occ, color="grey", lw=0.8)
    ax.legend(fontsize=7)
    r = results[1]
    for ax, name in zip(axes[1:], ("capped", "uncapped"), strict=True):
        pic, (x0, y0, x1, y1) = r["pics_at_20"][name]
        ax.imshow(np.asarray(pic), extent=(x0, x1, y0, y1), interpolation="nearest")
        s = r["scores_at_20"][name]
        ax.set_title(
            f"{name}, 20 scans after climbing (N = {r['n_low']})\nprecision {s.precision:.2f}, "
            f"recall {s.recall:.2f} vs truth at {HIGH_LASER_Z_M} m",
            fontsize=9,
        )
        for dx0, dy0, dx1, dy1 in desks:
            ax.add_patch(plt.Rectangle((dx0, dy0), dx1 - dx0, dy1 - dy0, fill=False, ec="tab:orange", lw=0.6))
        ax.plot(*HOVER_XY_M, "r+")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    OUT_PNG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT_PNG, dpi=110)
    print(f"wrote {OUT_PNG}  ({time.perf_counter() - t_start:.1f} s)")


if __name__ == "__main__":
    main()
