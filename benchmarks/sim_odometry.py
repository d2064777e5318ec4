"""Laser-only odometry on simulated flights, the ideal and the realistic model; prints a markdown table.

    .venv/bin/python benchmarks/sim_odometry.py --out runs/sim_odometry       # ideal and realistic, hallways, seed 1
    .venv/bin/python benchmarks/sim_odometry.py --models realistic --worlds hallways lab --seeds 1 2
    .venv/bin/python benchmarks/sim_odometry.py --models realistic --set sim.laser.mixed_pixel_probability=0.0

For each model (a preset), world and seed: ``hoverfly simulate --world W --seed S --preset M`` (the
scripted route, 1 m high, 0.6 m/s), then ``hoverfly scanmatch flight.log`` on every scan (no preset: at
40 Hz the probe keeps the flying matcher), and the same log thinned the way GMapping thinned the
corrected real logs (a scan kept when the true pose has moved 1 m or turned 0.5 rad since the last kept
one) through ``hoverfly scanmatch`` again (the probe then picks the wide matcher, as it does on every
corrected log).  Each run folder keeps its config.yaml, so the CLI repeats any of them.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from hoverfly.config import HoverflyConfig, build_config, with_run
from hoverfly.io.flightlog import read_flight_log
from hoverfly.pipelines.scanmatch import run_scanmatch
from hoverfly.pipelines.simulate import run_scripted_flight
from hoverfly.world.resolve import resolve_world

THIN_M = 1.0
THIN_RAD = 0.5


def thin_flight_log(src: Path, dst: Path, step_m: float = THIN_M, turn_rad: float = THIN_RAD) -> int:
    """Copy flight log ``src`` to ``dst`` keeping its header and only the scans GMapping would have kept.

    A scan is kept when its true pose has moved ``step_m`` or turned ``turn_rad`` since the last kept
    one (the first is kept).  Returns the number of scans kept.
    """
    poses = read_flight_log(src).scan_true_pose
    keep: list[bool] = []
    last: np.ndarray | None = None
    for p in poses:
        p = np.asarray(p)
        d = math.inf if last is None else float(np.hypot(*(p[:2] - last[:2])))
        turn = math.inf if last is None else abs(math.remainder(float(p[2] - last[2]), 2 * math.pi))
        keep.append(d >= step_m or turn >= turn_rad)
        if keep[-1]:
            last = p
    k = 0
    with open(src) as fin, open(dst, "w") as fout:
        for line in fin:
            if line.startswith("ROBOTLASER1"):
                if keep[k]:
                    fout.write(line)
                k += 1
            elif line.startswith(("#", "PARAM")):
                fout.write(line)
    return int(sum(keep))


def score_median(run: Path) -> float:
    with open(run / "scans.csv") as f:
        s = [float(r["score_per_point"]) for r in csv.DictReader(f)][1:]
    return float(np.median(s)) if s else math.nan


def one(model: str, world: str, seed: int, sets: dict[str, Any], out: Path) -> dict[str, Any]:
    cfg = build_config(model, (), sets)
    run = out / model / f"{world}-{seed}"
    t0 = time.perf_counter()
    sim = run_scripted_flight(resolve_world(world), run / "simulate", with_run(cfg, world=world), quiet=True, seed=seed)
    log = run / "simulate" / "flight.log"
    dense = run_scanmatch(log, run / "scanmatch", HoverflyConfig(), quiet=True, plot=False)
    kept = thin_flight_log(log, run / "thinned.log")
    sparse = run_scanmatch(run / "thinned.log", run / "scanmatch-thinned", HoverflyConfig(), quiet=True, plot=False)
    print(f"{model} {world} {seed}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return {
        "model": model,
        "world": world,
        "seed": seed,
        "distance_m": sim["distance_m"],
        "scans": dense["scans"],
        "dense": dense,
        "dense_score": score_median(run / "scanmatch"),
        "kept": kept,
        "sparse": sparse,
        "sparse_score": score_median(run / "scanmatch-thinned"),
    }


def table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| model | world, seed | path (m) | every scan: scans, failed | pairs > 10 cm or 2° | drift per 10 m (m) "
        "| rel. trans. error (mm) | median score | thinned: scans, failed | drift per 10 m (m) | rel. trans. error (m) "
        "| median (m) | median score |",
        "| --- | --- | ---: | --- | ---: | ---: | --- | ---: | --- | ---: | --- | ---: | ---: |",
    ]
    for r in rows:
        d, s = r["dense"], r["sparse"]
        lines.append(
            f"| {r['model']} | {r['world']}, {r['seed']} | {r['distance_m']:.1f} | {d['scans']}, {d['failed_scans']} "
            f"| {d['pairs_over_10cm_or_2deg']} | {d['drift_per_10m_m']:.3f} "
            f"| {1e3 * d['rel_trans_error_mean_m']:.1f} ± "
            f"{1e3 * d['rel_trans_error_std_m']:.1f} | {r['dense_score']:.3f} | {s['scans']}, {s['failed_scans']} "
            f"| {s['drift_per_10m_m']:.2f} | {s['rel_trans_error_mean_m']:.3f} ± {s['rel_trans_error_std_m']:.3f} "
            f"| {s['rel_trans_error_median_m']:.3f} | {r['sparse_score']:.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", default=["ideal", "realistic"], help="presets to fly")
    ap.add_argument("--worlds", nargs="+", default=["hallways"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--set", dest="sets", action="append", default=[], help="SECTION.FIELD=VALUE over the preset")
    ap.add_argument("--out", type=Path, default=Path("runs/sim_odometry"))
    args = ap.parse_args()
    import yaml

    sets = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.sets)}
    rows = [one(m, w, s, sets, args.out) for m in args.models for w in args.worlds for s in args.seeds]
    print(table(rows))


if __name__ == "__main__":
    main()
