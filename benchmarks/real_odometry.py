"""Laser-only odometry on every real CARMEN log in ../shared/data/real; prints markdown tables.

    .venv/bin/python benchmarks/real_odometry.py                    # default matcher settings (no preset)
    .venv/bin/python benchmarks/real_odometry.py --preset wide      # the `wide` preset (hoverfly/presets/wide.yaml)
    .venv/bin/python benchmarks/real_odometry.py --preset both --out runs/real_odometry

Each log runs through ``hoverfly.pipelines.scanmatch.run_scanmatch`` (what ``hoverfly
scanmatch LOG --out DIR`` calls), ignoring every pose in the log; each run folder keeps
its config.yaml, so ``hoverfly scanmatch LOG --config DIR/config.yaml`` repeats one run.
Errors are per consecutive scan pair against the log's corrected poses (laserazosSM3:
against its wheel odometry, which is no ground truth).
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from hoverfly.config import HoverflyConfig, preset_config
from hoverfly.io.carmen_log import read_carmen_log
from hoverfly.io.tum import read_tum
from hoverfly.pipelines.scanmatch import run_scanmatch
from hoverfly.transform import se2_relative, wrap_angle

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
if not REAL.exists():
    REAL = Path("/work/shared/data/real")
LOGS = [
    *(
        f"carmen_corrected/{b}-corrected.log.gz"
        for b in (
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
        )
    ),
    "scanmatch/laserazosSM3.log.gz",
]


INTEL_TO_RELATIONS_S = 976052857.337  # README: intel-corrected time + this = intel.relations time


def intel_relations_error(run_dir: Path) -> str:
    """Laser odometry of Intel scored on Kümmerle et al.'s own relations whose both ends are scans of the log.

    Scan stamps are matched to the exact unix stamps of gfs/intel_corrected_log.json.gz
    (nearest), and a relation (t1, t2, x, y, yaw) is used when both stamps are scans.
    """
    rel_path = REAL / "relations" / "intel.relations"
    json_path = REAL / "gfs" / "intel_corrected_log.json.gz"
    log_path = REAL / "carmen_corrected" / "intel-corrected.log.gz"
    if not (rel_path.exists() and json_path.exists() and (run_dir / "trajectory.tum").exists()):
        return "Intel on Kümmerle's relations: skipped (relations, JSON or run missing)"
    exact = np.array([float(k) for k in json.loads(gzip.open(json_path).read())["map"]])
    t_log = read_carmen_log(log_path).raw_stamps_s + INTEL_TO_RELATIONS_S
    order = np.argsort(exact)
    j = np.clip(np.searchsorted(exact[order], t_log), 1, exact.size - 1)
    cand = np.stack([order[j - 1], order[j]])
    key = cand[np.argmin(np.abs(exact[cand] - t_log), axis=0), np.arange(t_log.size)]
    scan_at = {round(float(exact[k]), 4): i for i, k in enumerate(key)}
    rel = np.loadtxt(rel_path).reshape(-1, 8)
    pairs, meas = [], []
    for r in rel:
        a, b = scan_at.get(round(float(r[0]), 4)), scan_at.get(round(float(r[1]), 4))
        if a is not None and b is not None:
            pairs.append((a, b))
            meas.append((r[2], r[3], r[7]))
    tr = read_tum(run_dir / "trajectory.tum")
    est = np.column_stack([tr.positions_m[:, :2], tr.rpy_rad[:, 2]])
    ref = read_carmen_log(log_path).laser_pose_xyt
    pr, ms = np.array(pairs), np.array(meas)
    out = []
    for name, xyt in (("laser odometry", est), ("the log's corrected poses", ref)):
        e = se2_relative(ms, se2_relative(xyt[pr[:, 0]], xyt[pr[:, 1]]))
        t, r = np.hypot(e[:, 0], e[:, 1]), np.degrees(np.abs(wrap_angle(e[:, 2])))
        out.append(
            f"{name}: {t.mean():.3f} ± {t.std():.3f} m (median {np.median(t):.3f}), {r.mean():.2f} ± {r.std():.2f}°"
        )
    gaps = np.abs(pr[:, 1] - pr[:, 0])
    return (
        f"Intel on Kümmerle's relations ({len(pairs)} of {rel.shape[0]} have both ends among the scans; "
        f"{int(np.sum(gaps == 1))} of them join consecutive scans, the longest spans {int(gaps.max())} scans): "
        + "; ".join(out)
    )


def matcher_config(name: str) -> HoverflyConfig:
    """``default``: the defaults, as ``hoverfly scanmatch`` runs without ``--preset``; else that preset."""
    return HoverflyConfig() if name == "default" else preset_config(name)


def _f(v: Any, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return format(v, fmt)


def table(rows: list[tuple[str, dict[str, Any]]]) -> str:
    head = (
        "| log | scans | beams | step median / max (m, °) | failed scans | rel. trans. error (m) | "
        "rel. rot. error (°) | median trans. error (m) | drift per 10 m (m) | ms/scan median (p95) |\n"
        "| --- | ---: | ---: | --- | ---: | --- | --- | ---: | ---: | --- |"
    )
    lines = [head]
    notes = []
    for name, m in rows:
        if "error" in m:
            lines.append(f"| {name} | crashed at scan {m.get('scans', 0) + 1} (note {len(notes) + 1}) |" + " |" * 8)
            notes.append(f"{len(notes) + 1}. {name}: {m['error']}")
            continue
        ref = " (vs odometry)" if m.get("reference_kind") == "odometry" else ""
        step = (
            f"{_f(m.get('ref_step_median_m'), '.2f')} / {_f(m.get('ref_step_max_m'), '.2f')}, "
            f"{_f(m.get('ref_turn_median_deg'), '.0f')} / {_f(m.get('ref_turn_max_deg'), '.0f')}"
        )
        lines.append(
            f"| {name}{ref} | {m['scans']} | {m['beams']} | {step} | {m['failed_scans']} | "
            f"{_f(m.get('rel_trans_error_mean_m'), '.3f')} ± {_f(m.get('rel_trans_error_std_m'), '.3f')} | "
            f"{_f(m.get('rel_rot_error_mean_deg'), '.2f')} ± {_f(m.get('rel_rot_error_std_deg'), '.2f')} | "
            f"{_f(m.get('rel_trans_error_median_m'), '.3f')} | {_f(m.get('drift_per_10m_m'), '.2f')} | "
            f"{_f(m.get('ms_per_scan_median'), '.1f')} ({_f(m.get('ms_per_scan_p95'), '.1f')}) |"
        )
    return "\n".join(lines + (["", *notes] if notes else []))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=["default", "wide", "both"], default="default")
    ap.add_argument("--out", type=Path, default=Path("runs/real_odometry"), help="parent of the run folders")
    ap.add_argument("--max-scans", type=int, default=None, help="only the first N scans of each log")
    ap.add_argument("--only", default="", help="comma-separated substrings of log names to run")
    args = ap.parse_args()
    presets = ["default", "wide"] if args.preset == "both" else [args.preset]
    wanted = [s for s in args.only.split(",") if s]
    for preset in presets:
        cfg = matcher_config(preset)
        rows: list[tuple[str, dict[str, Any]]] = []
        for rel in LOGS:
            path = REAL / rel
            name = path.name.replace(".log.gz", "")
            if wanted and not any(w in name for w in wanted):
                continue
            if not path.exists():
                print(f"skip {path}: missing", file=sys.stderr)
                continue
            t0 = time.perf_counter()
            run = args.out / preset / name
            try:
                m = run_scanmatch(path, run, cfg, max_scans=args.max_scans, quiet=True)
            except Exception as e:  # a crash is a result too: report it in the table
                m = json.loads((run / "metrics.json").read_text())
                m["error"] = f"{type(e).__name__}: {e}"
                m.setdefault("failed_scans", "–")
                m.setdefault("beams", "–")
            print(
                f"[{preset}] {name}: {m['scans']} scans, {m['failed_scans']} failed, {time.perf_counter() - t0:.1f} s",
                file=sys.stderr,
                flush=True,
            )
            rows.append((name, m))
        sm, od = cfg.onboard.match, cfg.onboard.odometry
        print(
            f"\n### preset `{preset}`: window ±{sm.window_xy_m} m ±{math.degrees(sm.window_theta_rad):.0f}°, "
            f"steps {sm.step_xy_m * 100:.2g} cm / {math.degrees(sm.step_theta_rad):.2g}°, "
            f"keyframes {od.keyframe_policy}, prediction {od.prediction}, {sm.strategy}\n"
        )
        print(table(rows))
        if any(name == "intel-corrected" and "error" not in m for name, m in rows) and args.max_scans is None:
            print("\n" + intel_relations_error(args.out / preset / "intel-corrected"))
        sys.stdout.flush()


if __name__ == "__main__":
    main()
