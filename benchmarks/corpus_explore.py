"""Tables and a plot of an exploration campaign over the building corpus (issue 23), each set of
buildings in its own column: the development buildings (generated, ``hoverfly.world.generate.CORPUS``,
where the mechanisms were chosen), the floor plans of real logs (``benchmarks/plans/real``) and the
held-apart buildings (``HELD_APART``, never used for a choice).

The runs are a campaign (``benchmarks/campaigns/corpus.yaml``, any strategy or seed axes):

  hoverfly campaign benchmarks/campaigns/corpus.yaml --out runs/corpus --jobs 2
  .venv/bin/python benchmarks/corpus_explore.py runs/corpus            # tables (markdown) + corpus_coverage.png
  .venv/bin/python benchmarks/corpus_explore.py runs/corpus runs/corpus_nearest   # both strategies, paired

With several folders (say the paper's strategy and nearest-frontier, ``corpus_nearest.yaml``), the runs of all
are pooled and the summary is written to the first; ``--paired`` keeps only the (building, seed) pairs that
every strategy finished, so a campaign stopped early still compares like with like.

Runs that were stopped or crashed (``ended`` interrupted, terminated, crashed) are left out: the campaign
runs them again.  Per run: how it ended and why, explored fraction at 300/600/900/1200 s, time and path to 90 %,
collisions, reactive stops, the estimate's error and consistency.  Per set and strategy: runs, runs
with a collision, runs at >= 90 % explored within 1200 s, completed runs, median explored fraction.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from hoverfly.world.builtin import BUILTIN_WORLDS
from hoverfly.world.generate import HELD_APART
from hoverfly.world.resolve import GENERATED_NAME

SETS = ("development", "real plans", "held apart", "built-in")
AT_S = (300.0, 600.0, 900.0, 1200.0)
TARGET_FRACTION = 0.9
TARGET_S = 1200.0
UNFINISHED = ("interrupted", "terminated", "crashed")


def building_set(world: str) -> str:
    if world in BUILTIN_WORLDS:
        return "built-in"
    m = GENERATED_NAME.match(world)
    if m is None:
        return "real plans"
    return "held apart" if (m.group(1), int(m.group(2))) in HELD_APART else "development"


def coverage(run: Path) -> tuple[list[float], list[float]]:
    try:
        lines = (run / "coverage.csv").read_text().splitlines()[1:]
    except OSError:
        return [], []
    rows = [line.split(",") for line in lines if line]
    return [float(r[0]) for r in rows], [float(r[1]) for r in rows]


def explored_at(t: list[float], e: list[float], at: float) -> float:
    k = [i for i, ti in enumerate(t) if ti <= at + 1e-6]
    return e[k[-1]] if k else math.nan


def load_runs(folder: Path) -> list[dict[str, Any]]:
    rows = []
    for job in sorted(folder.glob("*/job.json")):
        run = job.parent
        params = json.loads(job.read_text())["params"]
        try:
            m = json.loads((run / "metrics.json").read_text())
        except (OSError, ValueError):
            continue  # not run yet, or running
        if m.get("ended") in UNFINISHED:
            continue  # stopped or crashed: the campaign runs it again on its next call
        world = str(params.get("world", m.get("world", run.name)))
        t, e = coverage(run)
        row: dict[str, Any] = {
            "building": world,
            "seed": int(params.get("seed", m.get("seed", 0))),
            "strategy": str(params.get("strategy", m.get("strategy", "paper"))),
            "set": building_set(world),
            "t": t,
            "e": e,
            **m,
        }
        # 90 % within the 20 minutes: the coverage curve, not the run's end (a run may fly on after).
        row["reached_target"] = bool(t) and explored_at(t, e, TARGET_S) >= TARGET_FRACTION
        for at in AT_S:
            row[f"explored_at_{int(at)}s"] = explored_at(t, e, at)
        rows.append(row)
    return rows


def fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 10 else f"{v:.0f}"
    return str(v)


def runs_table(rows: list[dict[str, Any]]) -> str:
    cols = ["ended", "duration_s", "distance_m", "explored_fraction", "explored_at_300s", "explored_at_600s"]
    cols += ["time_to_90pct_s", "collisions", "reactive_stops", "pos_error_mean_m", "nees_fraction_in_bounds"]
    out = ["| building | seed | strategy | set | " + " | ".join(cols) + " | ended_reason |"]
    out.append("|" + " --- |" * (len(cols) + 5))
    for r in sorted(rows, key=lambda r: (SETS.index(r["set"]), r["building"], r["seed"], r["strategy"])):
        why = str(r.get("ended_reason", "")).replace("|", "/")[:100]
        cells = " | ".join(fmt(r.get(c)) for c in cols)
        out.append(f"| {r['building']} | {r['seed']} | {r['strategy']} | {r['set']} | {cells} | {why} |")
    return "\n".join(out)


def sets_table(rows: list[dict[str, Any]]) -> str:
    out = [
        "| set | strategy | runs | runs with a collision | >= 90 % within 1200 s | complete "
        "| explored (median) | 90 % at (s, median) | path to 90 % (m, median) | estimate error (m, median) |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]

    def median(v: list[float]) -> float:
        v = sorted(x for x in v if x is not None and not math.isnan(x))
        return math.nan if not v else (v[len(v) // 2] if len(v) % 2 else 0.5 * (v[len(v) // 2 - 1] + v[len(v) // 2]))

    groups = [*SETS, "all"]
    for group in groups:
        for strategy in sorted({r["strategy"] for r in rows}):
            sel = [r for r in rows if (group == "all" or r["set"] == group) and r["strategy"] == strategy]
            if not sel:
                continue
            n = len(sel)
            hit = sum(1 for r in sel if (r.get("collisions") or 0) > 0)
            ok = sum(1 for r in sel if r["reached_target"])
            comp = sum(1 for r in sel if r.get("ended") == "complete")
            ex = median([float(r.get("explored_fraction") or 0.0) for r in sel])
            t90 = median([float(r["time_to_90pct_s"]) for r in sel if r.get("time_to_90pct_s") is not None])
            d90 = median([float(r["distance_to_90pct_m"]) for r in sel if r.get("distance_to_90pct_m") is not None])
            err = median([float(r["pos_error_mean_m"]) for r in sel if r.get("pos_error_mean_m") is not None])
            out.append(
                f"| {group} ({len({r['building'] for r in sel})} buildings) | {strategy} | {n} | {hit} | "
                f"{ok} ({100.0 * ok / n:.0f} %) | {comp} | {ex:.3f} | {fmt(t90)} | {fmt(d90)} | {fmt(err)} |"
            )
    return "\n".join(out)


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    grid = np.arange(0.0, TARGET_S + 1.0, 10.0)
    present = [g for g in SETS if any(r["set"] == g for r in rows)]
    fig, axes = plt.subplots(1, len(present), figsize=(4.2 * len(present), 3.6), sharey=True, squeeze=False)
    for ax, group in zip(axes[0], present, strict=True):
        for strategy in sorted({r["strategy"] for r in rows}):
            sel = [r for r in rows if r["set"] == group and r["strategy"] == strategy and r["t"]]
            if not sel:
                continue
            # A run that ended holds its last fraction to the end of the budget.
            curves = np.array([np.interp(grid, r["t"], r["e"], left=0.0, right=r["e"][-1]) for r in sel])
            for c in curves:
                ax.plot(grid / 60.0, c, lw=0.5, alpha=0.35, color="C0" if strategy == "paper" else "C1")
            ax.plot(
                grid / 60.0,
                np.median(curves, axis=0),
                lw=2,
                label=f"{strategy} median ({len(sel)} runs)",
                color="C0" if strategy == "paper" else "C1",
            )
        ax.axhline(TARGET_FRACTION, color="k", lw=0.6, ls="--")
        ax.set_title(group)
        ax.set_xlabel("flight time (min)")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axes[0][0].set_ylabel("explored fraction")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", type=Path, nargs="+", help="campaign folders (hoverfly campaign ... --out FOLDER)")
    ap.add_argument("--runs", action="store_true", help="also print one row per run")
    ap.add_argument("--paired", action="store_true", help="only the (building, seed) runs every strategy finished")
    a = ap.parse_args()
    rows = [r for folder in a.folders for r in load_runs(folder)]
    if not rows:
        names = ", ".join(str(f) for f in a.folders)
        print(f"{names}: no finished run (no */job.json with a metrics.json)", file=sys.stderr)
        return 2
    if a.paired:
        strategies = {r["strategy"] for r in rows}
        done: dict[tuple[str, int], set[str]] = {}
        for r in rows:
            done.setdefault((r["building"], r["seed"]), set()).add(r["strategy"])
        rows = [r for r in rows if done[(r["building"], r["seed"])] == strategies]
        if not rows:
            print("--paired: no (building, seed) was finished by every strategy", file=sys.stderr)
            return 2
    text = sets_table(rows)
    if a.runs:
        text = runs_table(rows) + "\n\n" + text
    print(text)
    out = a.folders[0] / "summary"
    out.mkdir(exist_ok=True)
    (out / "corpus.md").write_text(runs_table(rows) + "\n\n" + sets_table(rows) + "\n")
    plot(rows, out / "corpus_coverage.png")
    print(f"\nwrote {out / 'corpus.md'} and {out / 'corpus_coverage.png'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
