"""Exploration over the building corpus (issue 23): explored fraction against time, path length,
collisions and the reason each run ended, with the held-apart buildings in their own column.

A simple loop, not the campaign tool (being built elsewhere): each run is one ``hoverfly explore``
subprocess (its SLAM worker is a process of its own), ``--jobs`` at a time; each writes its run folder
under ``--out``, and ``--out/runs.jsonl`` collects one row per run, so an interrupted campaign resumes
where it stopped.  The corpus (``hoverfly.world.generate``): ``CORPUS`` (kinds x seeds 1-6, used for
development) and ``HELD_APART`` (kinds x seeds 901-903, never used for a choice, ``--held-apart``); a
building ``real:intel`` is the floor plan ``benchmarks/plans/real/intel.yaml`` (made by
``benchmarks/real_floorplans.py``), started at the log's first pose.

Run:
  .venv/bin/python benchmarks/corpus_explore.py --out runs/corpus --max-duration 1200 --seeds 1 2 --jobs 2
  .venv/bin/python benchmarks/corpus_explore.py --out runs/corpus --buildings office-1 lab-2 real:intel --seeds 1
  .venv/bin/python benchmarks/corpus_explore.py --out runs/corpus --table     # the tables of what ran
  .venv/bin/python benchmarks/corpus_explore.py --out runs/before --src /tmp/old/src ...  # another build
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from hoverfly.world.files import save_world_file
from hoverfly.world.generate import CORPUS, HELD_APART, generate_world

KEYS = [
    "ended",
    "ended_reason",
    "duration_s",
    "distance_m",
    "explored_fraction",
    "time_to_90pct_s",
    "distance_to_90pct_m",
    "collisions",
    "collision_what",
    "reactive_stops",
    "pos_error_mean_m",
    "nees_fraction_in_bounds",
    "realtime_factor",
]
FRACTIONS_AT_S = (300.0, 600.0, 900.0, 1200.0)


def _name(kind: str, seed: int) -> str:
    return f"{kind}-{seed}"


def _world_file(out: Path, name: str) -> tuple[Path, str | None]:
    """The world file of a building name ("office-3" or "real:intel") and its --start (None: the world's)."""
    if name.startswith("real:"):
        plans = Path(os.environ.get("HOVERFLY_PLANS", Path(__file__).resolve().parent / "plans" / "real"))
        return plans / f"{name[5:]}.yaml", "real"
    kind, seed = name.rsplit("-", 1)
    path = out / "worlds" / f"{name}.yaml"
    if not path.is_file():
        save_world_file(generate_world(kind, int(seed)), path)
    return path, None


def _coverage_at(run: Path) -> dict[str, float]:
    out: dict[str, float] = {}
    try:
        rows = [line.split(",") for line in (run / "coverage.csv").read_text().splitlines()[1:]]
    except OSError:
        return out
    t = [float(r[0]) for r in rows]
    e = [float(r[1]) for r in rows]
    for at in FRACTIONS_AT_S:
        k = [i for i, ti in enumerate(t) if ti <= at + 1e-6]
        out[f"explored_at_{int(at)}s"] = e[k[-1]] if k else math.nan
    return out


def _start_of_real(world: Path) -> str:
    """The log's first pose, written beside the plan by benchmarks/real_floorplans.py ("x,y,yaw")."""
    return world.with_suffix(".start").read_text().strip()


def run_one(
    out: Path, name: str, seed: int, max_duration: float, strategy: str, extra: list[str], src: Path | None = None
) -> subprocess.Popen:
    world, start = _world_file(out, name)
    run = out / f"{name.replace(':', '_')}_{strategy}_s{seed}"
    cmd = [
        sys.executable,
        "-m",
        "hoverfly.cli",
        "explore",
        "--world",
        str(world),
        "--seed",
        str(seed),
        "--max-duration",
        str(max_duration),
        "--strategy",
        strategy,
        "--out",
        str(run),
        *extra,
    ]
    if start == "real":
        cmd += ["--start", _start_of_real(world)]
    log = open(out / f"{run.name}.txt", "w")
    env = dict(os.environ)
    if src is not None:  # fly another build of hoverfly (a before/after comparison): its src/ folder
        env["PYTHONPATH"] = str(src)
        env["NUMBA_CACHE_DIR"] = str(out / ".numba_cache")
    p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    p.run_dir = run  # type: ignore[attr-defined]
    p.log_file = log  # type: ignore[attr-defined]
    p.meta = {"building": name, "seed": seed, "strategy": strategy, "held_apart": _held(name)}  # type: ignore[attr-defined]
    return p


def _held(name: str) -> bool:
    if name.startswith("real:"):
        return False
    kind, seed = name.rsplit("-", 1)
    return (kind, int(seed)) in HELD_APART


def _done(out: Path) -> set[tuple[str, int, str]]:
    path = out / "runs.jsonl"
    if not path.is_file():
        return set()
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {(r["building"], r["seed"], r["strategy"]) for r in rows}


def fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 10 else f"{v:.0f}"
    return str(v)


def table(out: Path) -> None:
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines() if line.strip()]
    cols = ["ended", "duration_s", "distance_m", "explored_fraction", "explored_at_300s", "explored_at_600s"]
    cols += ["time_to_90pct_s", "collisions", "reactive_stops", "pos_error_mean_m", "nees_fraction_in_bounds"]
    print("| building | seed | strategy | set | " + " | ".join(cols) + " | ended_reason |")
    print("|" + " --- |" * (len(cols) + 5))
    for r in sorted(rows, key=lambda r: (r["held_apart"], r["building"], r["seed"], r["strategy"])):
        sset = "held apart" if r["held_apart"] else "development"
        why = str(r.get("ended_reason", ""))[:90]
        print(
            f"| {r['building']} | {r['seed']} | {r['strategy']} | {sset} | "
            + " | ".join(fmt(r.get(c)) for c in cols)
            + f" | {why} |"
        )
    print()
    head = "| set | strategy | runs | collisions (runs) | >= 90 % explored | complete | explored (median) |"
    print(head + " 90 % at (s, median) |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for held in (False, True):
        for strategy in sorted({r["strategy"] for r in rows}):
            sel = [r for r in rows if r["held_apart"] == held and r["strategy"] == strategy]
            if not sel:
                continue
            hit = sum(1 for r in sel if (r.get("collisions") or 0) > 0)
            ok90 = sum(1 for r in sel if (r.get("explored_fraction") or 0.0) >= 0.9)
            comp = sum(1 for r in sel if r.get("ended") == "complete")
            ex = sorted(float(r.get("explored_fraction") or 0.0) for r in sel)
            t90 = sorted(float(r["time_to_90pct_s"]) for r in sel if r.get("time_to_90pct_s") is not None)
            med = ex[len(ex) // 2]
            t90m = fmt(t90[len(t90) // 2]) if t90 else "–"
            name = "held apart" if held else "development"
            print(f"| {name} | {strategy} | {len(sel)} | {hit} | {ok90} | {comp} | {med:.3f} | {t90m} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/corpus"))
    ap.add_argument("--buildings", nargs="*", default=None, help="e.g. office-1 lab-2 real:intel (default: corpus)")
    ap.add_argument("--held-apart", action="store_true", help="also fly the held-apart buildings")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--strategies", nargs="+", default=["paper"])
    ap.add_argument("--max-duration", type=float, default=1200.0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--table", action="store_true", help="print the tables of runs.jsonl and exit")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="passed to hoverfly explore")
    ap.add_argument("--src", type=Path, default=None, help="fly the hoverfly in this src/ folder (before/after)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if a.table:
        table(a.out)
        return 0
    names = a.buildings if a.buildings else [_name(k, s) for k, s in CORPUS]
    if a.held_apart:
        names += [_name(k, s) for k, s in HELD_APART]
    done = _done(a.out)
    todo = [(n, s, st) for n in names for s in a.seeds for st in a.strategies if (n, s, st) not in done]
    extra = [x for kv in a.sets for x in ("--set", kv)]
    running: list[subprocess.Popen] = []
    t0 = time.time()
    while todo or running:
        while todo and len(running) < a.jobs:
            name, seed, strategy = todo.pop(0)
            running.append(run_one(a.out, name, seed, a.max_duration, strategy, extra, a.src))
        time.sleep(2.0)
        for p in [p for p in running if p.poll() is not None]:
            running.remove(p)
            p.log_file.close()  # type: ignore[attr-defined]
            row: dict[str, Any] = dict(p.meta)  # type: ignore[attr-defined]
            try:
                m = json.loads((p.run_dir / "metrics.json").read_text())  # type: ignore[attr-defined]
            except (OSError, ValueError):
                m = {"ended": "crashed", "ended_reason": f"exit code {p.returncode}, no metrics.json"}
            row.update({k: m.get(k) for k in KEYS})
            row.update(_coverage_at(p.run_dir))  # type: ignore[attr-defined]
            with (a.out / "runs.jsonl").open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(
                f"[{time.time() - t0:6.0f} s] " + json.dumps({k: row.get(k) for k in ["building", "seed", *KEYS[:8]]}),
                flush=True,
            )
    table(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
