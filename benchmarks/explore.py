"""Issue 6: the paper's three experiments end to end, and the paper's exploration strategy against
nearest-frontier exploration.

``--experiments`` (paper §6): every level flying in the simulator, no prior map --
* lobby (§6.1): an operator's goals across the atrium, clicked in advance (the tour below), 8 min budget;
* lab (§6.2): the cluttered lab at 0.6 m, where desk tops, chair backs and robots appear and vanish
  with the vehicle's tilt, an operator's tour, 6 min budget;
* hallways (§6.3): autonomous exploration (the paper's strategy), 10 min budget.

``--compare``: the paper's strategy (frontier goals by I_UR + I_SU) against nearest-frontier
(Yamauchi 1997) in the same worlds and seeds: time and distance to 90 % and 95 % of the reachable
free area, the localization error, how each run ended.  It runs the campaign
``benchmarks/campaigns/explore_compare.yaml`` with the flags' worlds, seeds and budget under
``--out``/compare (``hoverfly campaign`` runs the same spec; a rerun flies only what is not done;
the campaign's summary adds confidence intervals and the paired Wilcoxon test).

Each run writes its folder under ``--out`` (map, Figure 7 plot, trajectories, metrics.json,
coverage.csv); the tables are printed.

Run:
  .venv/bin/python benchmarks/explore.py --experiments
  .venv/bin/python benchmarks/explore.py --compare --worlds hallways --seeds 1 2 3 4 5 [--jobs 2]
  .venv/bin/python benchmarks/explore.py --realtime --worlds hallways --seeds 1 2 3 4 5

``--realtime``: the issue's speed target, `hoverfly explore --world hallways` at >= 5x real time: the
defaults on each seed, one run at a time (nothing else of this benchmark running), and the reference
build (SLAM in the flight's process, planning checks on the whole map) on the first seed, same flight.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import yaml

from hoverfly.config import HoverflyConfig, build_config, preset_config
from hoverfly.pipelines.explore import run_explore
from hoverfly.world.builtin import builtin_world

LOBBY_TOUR = "14,13;26,12;38,12;48,14;44,20;32,20;21,27;12,19;20,6;33,7;47,8;50,18;40,26;26,22;8,16"
LAB_TOUR = "3.6,7.7;3.6,3.7;9.9,1.5;16.0,3.0;18.0,7.5;16.0,12.0;10.0,12.8;3.9,12.0;1.5,7.5"

PAPER = {
    "lobby": "8 min, 208.6 m (operator goals)",
    "lab": "6 min, 44.6 m (low altitude, clutter)",
    "hallways": "7 min, 75.8 m (autonomous exploration)",
}

COLS = [
    "ended",
    "duration_s",
    "distance_m",
    "explored_fraction",
    "time_to_95pct_s",
    "distance_to_95pct_m",
    "collisions",
    "pos_error_mean_m",
    "pos_error_max_m",
    "map_precision",
    "map_recall",
    "goals",
    "realtime_factor",
]


def one(world: str, out: Path, seed: int, cfg: HoverflyConfig | None = None, **run: Any) -> dict[str, Any]:
    """One ``hoverfly explore`` run: ``cfg`` (default: the ``flight`` preset, as the CLI flies) with the run
    inputs ``run`` (RunConfig fields: ``goals``, ``duration_s``, ...)."""
    cfg = cfg or preset_config("flight")
    out.mkdir(parents=True, exist_ok=True)
    m = run_explore(builtin_world(world), out, cfg, seed=seed, quiet=True, **run)
    strategy = cfg.exploration.strategy
    print(f"{world} seed {seed} {strategy}: " + json.dumps({k: m.get(k) for k in COLS}), flush=True)
    return m


def strategy_config(strategy: str) -> HoverflyConfig:
    """The ``flight`` preset exploring with ``strategy`` ("paper" or "nearest")."""
    return build_config("flight", overrides={"exploration.strategy": strategy})


def fmt(v: Any) -> str:
    if isinstance(v, float):
        return "–" if math.isnan(v) else f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"
    return str(v)


def experiments(a: argparse.Namespace) -> None:
    rows = {
        "lobby": one("lobby", a.out / "lobby", 1, goals=LOBBY_TOUR, duration_s=480.0),
        "lab": one(
            "lab",
            a.out / "lab",
            1,
            build_config("flight", overrides={"mission.height_m": 0.6}),
            goals=LAB_TOUR,
            duration_s=360.0,
        ),
        "hallways": one("hallways", a.out / "hallways", 1, strategy_config("paper"), duration_s=600.0),
    }
    print("\n| experiment | " + " | ".join(COLS) + " | paper |")
    print("|" + " --- |" * (len(COLS) + 2))
    for k, m in rows.items():
        print(f"| {k} | " + " | ".join(fmt(m.get(c, math.nan)) for c in COLS) + f" | {PAPER[k]} |")


def compare(a: argparse.Namespace) -> None:
    """benchmarks/campaigns/explore_compare.yaml with the worlds, seeds and budget of the flags, as a campaign
    under ``--out``/compare (resumable: a rerun flies only the runs not done), then the table."""
    from hoverfly.campaign import load_results, run_campaign, spec_from_dict

    path = Path(__file__).parent / "campaigns" / "explore_compare.yaml"
    data = yaml.safe_load(path.read_text())
    data["axes"] = {"worlds": list(a.worlds), "strategies": ["paper", "nearest"], "seeds": list(a.seeds)}
    data["set"]["duration_s"] = a.max_duration
    out = a.out / "compare"
    result = run_campaign(spec_from_dict(data, str(path), path.parent), out, jobs=a.jobs)
    table: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in load_results(out):
        if r.metrics is not None:
            table.setdefault((r.params["world"], r.params["strategy"]), []).append(r.metrics)
    keys = [
        "time_to_95pct_s",
        "distance_to_95pct_m",
        "time_to_90pct_s",
        "explored_fraction",
        "pos_error_mean_m",
        "pos_error_max_m",
        "realtime_factor",
    ]
    print(
        f"\n{result.done + result.skipped} of {result.jobs} runs done (campaign folder {out}, summary in {out}/summary)"
    )
    print("\n| world | strategy | runs | complete | collisions | " + " | ".join(keys) + " |")
    print("|" + " --- |" * (len(keys) + 5))
    for (world, strategy), ms in table.items():
        cells = []
        for k in keys:
            vals = [float(m[k]) if isinstance(m.get(k), (int, float)) else math.nan for m in ms]
            ok = [v for v in vals if math.isfinite(v)]
            cells.append(
                f"{statistics.mean(ok):.3g} ± {statistics.pstdev(ok):.2g} ({len(ok)}/{len(vals)})" if ok else "–"
            )
        done = sum(m["ended"] == "complete" for m in ms)
        coll = sum(int(m["collisions"]) for m in ms)
        print(f"| {world} | {strategy} | {len(ms)} | {done} | {coll} | " + " | ".join(cells) + " |")


def realtime(a: argparse.Namespace) -> None:
    """``hoverfly explore --world W`` (the paper's strategy, the defaults) on each seed, one run at a time,
    and on the first seed the reference build of the same mission: SLAM inline in the flight loop's process
    and every planning check on the whole map (``slam.run_in: inline``,
    ``exploration.window_checks: false`` over the ``flight`` preset).  Both must fly the same flight
    (checked: same distance and
    coverage); the ratio of their wall times is the speed-up.  CPU: the flight process's and its SLAM
    worker's, from getrusage."""
    import resource

    def cpu(who: int) -> float:
        r = resource.getrusage(who)
        return float(r.ru_utime + r.ru_stime)

    def run(world: str, seed: int, reference: bool) -> dict[str, Any]:
        overrides = {"slam.run_in": "inline", "exploration.window_checks": False} if reference else {}
        cfg = build_config("flight", overrides=overrides)
        c0, k0 = cpu(resource.RUSAGE_SELF), cpu(resource.RUSAGE_CHILDREN)
        tag = "reference" if reference else "default"
        m = one(world, a.out / f"rt_{world}_{tag}_{seed}", seed, cfg, duration_s=a.max_duration)
        m["cpu_flight_s"] = cpu(resource.RUSAGE_SELF) - c0
        m["cpu_slam_worker_s"] = cpu(resource.RUSAGE_CHILDREN) - k0
        return m

    for world in a.worlds:
        rows = [run(world, seed, False) for seed in a.seeds]
        ref = run(world, a.seeds[0], True)
        print("\n| seed | ended | explored | coll. | distance (m) | wall (s) | x real time | CPU (s) flight / worker |")
        print("| ---: | --- | ---: | ---: | ---: | ---: | ---: | --- |")
        for seed, m in [*zip(a.seeds, rows, strict=True), (f"{a.seeds[0]} (reference)", ref)]:
            print(
                f"| {seed} | {m['ended']} | {100 * m['explored_fraction']:.1f} % | {m['collisions']} | "
                f"{m['distance_m']:.1f} | {m['wall_s']:.1f} | {m['realtime_factor']:.2f} | "
                f"{m['cpu_flight_s']:.1f} / {m['cpu_slam_worker_s']:.1f} |"
            )
        rt = [float(m["realtime_factor"]) for m in rows]
        ok = sum(m["explored_fraction"] >= 0.95 and m["collisions"] == 0 for m in rows)
        same = ref["distance_m"] == rows[0]["distance_m"] and ref["explored_fraction"] == rows[0]["explored_fraction"]
        print(
            f"\n{world}: x real time median {statistics.median(rt):.2f} (min {min(rt):.2f}, max {max(rt):.2f}) "
            f"over {len(rt)} seeds; >= 95 % explored with 0 collisions on {ok} of {len(rows)}; "
            f"speed-up over the reference build on seed {a.seeds[0]}: {ref['wall_s'] / rows[0]['wall_s']:.2f}x "
            f"({'the same flight' if same else 'a DIFFERENT flight'})"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--experiments", action="store_true")
    ap.add_argument("--compare", action="store_true")
    ap.add_argument("--realtime", action="store_true", help="x real time of the defaults, seeds one at a time")
    ap.add_argument("--worlds", nargs="+", default=["hallways"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    ap.add_argument("--max-duration", type=float, default=600.0)
    ap.add_argument("--out", type=Path, default=Path("runs/bench_explore"))
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time for --compare (each its own process)")
    a = ap.parse_args()
    if not (a.experiments or a.compare or a.realtime):
        ap.error("give --experiments, --compare and/or --realtime")
    if a.experiments:
        experiments(a)
    if a.compare:
        compare(a)
    if a.realtime:
        realtime(a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
