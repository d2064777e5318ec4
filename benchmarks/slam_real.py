"""SLAM (hoverfly replay) on GMapping's corrected real logs: relation errors, real-time factor, peak memory.

Usage: .venv/bin/python benchmarks/slam_real.py [--all] [--particles N] [--modes laser,odometry] [--out runs/bench-slam]

Each (log, mode) runs in its own process (so ``peak_memory_mb`` is that run's) via
:func:`hoverfly.commands.replay.run_replay`.  Intel is scored on Kümmerle's relations with
both ends among the 910 scans (exact stamps from ``gfs/intel_corrected_log.json.gz``); the
others on relations sampled from the log's corrected trajectory (documented in the table).
Published figures (Kümmerle et al. 2009, RBPF with odometry, 50 particles) are printed beside.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

DATA = Path("/work/shared/data/real")
LOGS = [
    "intel",
    "aces",
    "acapulco",
    "belgioioso",
    "edmonton",
    "fhw",
    "freiburg-101",
    "freiburg-campus",
    "orebro",
    "seattle",
]
PUBLISHED = {"intel": "0.070 ± 0.083", "aces": "0.060 ± 0.049"}
INTEL_OFFSET_S = 976052857.337

RUN_ONE = """
import json, sys
from pathlib import Path
from hoverfly.commands.replay import default_replay_config, run_replay
a = json.loads(sys.argv[1])
m = run_replay(a["log"], Path(a["out"]), default_replay_config(a["particles"]), odometry=a["odometry"],
               relations_path=a["relations"], time_offset_s=a["offset"], gfs_json=a["gfs_json"], quiet=True)
"""


def run(name: str, odometry: bool, particles: int, out_root: Path) -> dict[str, object]:
    log = DATA / "carmen_corrected" / f"{name}-corrected.log.gz"
    args: dict[str, object] = {
        "log": str(log),
        "out": str(out_root / f"{name}-{'odometry' if odometry else 'laser'}"),
        "particles": particles,
        "odometry": odometry,
        "relations": None,
        "offset": 0.0,
        "gfs_json": None,
    }
    if name == "intel" and (DATA / "relations" / "intel.relations").exists():
        args["relations"] = str(DATA / "relations" / "intel.relations")
        args["offset"] = INTEL_OFFSET_S
        args["gfs_json"] = str(DATA / "gfs" / ("intel_gfs.json.gz" if odometry else "intel_corrected_log.json.gz"))
    subprocess.run([sys.executable, "-c", RUN_ONE, json.dumps(args)], check=True)
    return dict(json.loads((Path(str(args["out"])) / "metrics.json").read_text()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--all", action="store_true", help="all 10 corrected logs (default: Intel and ACES)")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--modes", default="laser,odometry")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-slam"))
    a = ap.parse_args()
    names = LOGS if a.all else LOGS[:2]

    def f(m: dict[str, object], k: str, fmt: str = "{:.3f}") -> str:
        v = m.get(k)
        return fmt.format(v) if isinstance(v, (int, float)) else "–"

    print(
        f"RBPF, {a.particles} particles; relations: Intel = Kümmerle's file (both ends among the scans), "
        "others = sampled from the corrected trajectory (pairs i, i+k, k in 1,2,5,10,20,50,100).\n"
    )
    print(
        "| log | mode | scans | relations (kind, n) | trans. error (m) | rot. error (°) | ATE (m) | realtime × "
        "| wall (s) | peak memory (MB) | published RBPF + odometry (m) |"
    )
    print("| --- | --- | ---: | --- | --- | --- | ---: | ---: | ---: | ---: | --- |", flush=True)
    for name in names:
        if not (DATA / "carmen_corrected" / f"{name}-corrected.log.gz").exists():
            print(f"skip {name}: log missing", file=sys.stderr)
            continue
        for mode in a.modes.split(","):
            m = run(name, mode == "odometry", a.particles, a.out)
            kind = "file" if m.get("relations_kind") == "file" else "sampled"
            print(
                f"| {name} | {mode} | {m.get('scans')} | {kind}, {m.get('relations_used')} | "
                f"{f(m, 'trans_error_mean_m')} ± {f(m, 'trans_error_std_m')} | "
                f"{f(m, 'rot_error_mean_deg', '{:.2f}')} ± {f(m, 'rot_error_std_deg', '{:.2f}')} | {f(m, 'ate_m')} | "
                f"{f(m, 'realtime_factor', '{:.1f}')} | {f(m, 'wall_s', '{:.0f}')} | "
                f"{f(m, 'peak_memory_mb', '{:.0f}')} | {PUBLISHED.get(name, '–')} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
