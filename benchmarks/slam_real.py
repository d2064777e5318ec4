"""SLAM (hoverfly replay) on GMapping's corrected real logs: relation errors, real-time factor, peak memory.

Usage: .venv/bin/python benchmarks/slam_real.py [--all | --logs intel,aces] [--seeds 0,1,2] [--seeds-for intel,aces]
       [--particles N] [--modes laser,odometry] [--threads N] [--out runs/bench-slam] [--pictures docs/img]
       [--rbpf FIELD=VALUE ...] [--pose-graph | --no-pose-graph] [--max-scans N] [--jobs N]

Each (log, mode) is a campaign (:mod:`hoverfly.campaign`, the spec of :func:`campaign_spec`, as
``benchmarks/campaigns/aces100.yaml`` writes the 100-seed ACES study) under ``--out/<log>-<mode>``,
one run folder per seed, each run in its own process (so ``peak_memory_mb`` is that run's); a
rerun replays only the seeds not done, and ``--jobs N`` runs N at a time.  Intel is scored on
Kümmerle's relations with both ends among the 910 scans (exact stamps from
``gfs/intel_corrected_log.json.gz``); the others on relations sampled from the log's corrected
trajectory (documented in the table).  Published figures (Kümmerle et al. 2009, RBPF with
odometry, 50 particles) are printed beside.

Two relation columns.  "relations" is what ``hoverfly replay`` scores (Intel: Kümmerle's file;
others: pairs (i, i + k), k in 1, 2, 5, 10, 20, 50, 100 scans, which punish slow bends).
"near pairs" (``near_*`` in the run's metrics.json, :func:`hoverfly.eval.relations.near_pair_errors`)
is every pair of scans whose corrected positions are at most 1 m apart, consecutive scans and
revisits alike, which is how Kümmerle's relations are made, so this column is the one comparable
with the published figures.

With several seeds (``--seeds``, applied to the logs of ``--seeds-for``, default Intel and
ACES; the others run the first seed) a row gives the mean over seeds and, in brackets, the
range (min-max) of the per-seed means.

Each run's config is the ``replay`` preset (``hoverfly replay``'s) with the flags over it; the run
folder's config.yaml repeats it (``hoverfly replay LOG --config DIR/config.yaml``).  ``--threads`` sets
``slam.rbpf.threads`` (default: the config's, min(2, CPUs)); ``--max-scans N`` replays only the first N
scans of each log (a quick check, not a result).  The real-time factor depends on what else runs on
the machine (``--jobs 2`` on two cores lowers it): each (log, mode) prints, on stderr, the 1-minute
load average before it starts and after it ends.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hoverfly.config import build_config
from hoverfly.mapping.rbpf import RbpfConfig
from hoverfly.validation import ConfigError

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

NEAR_M = 1.0  # hoverfly.eval.relations.near_pair_errors's default, as hoverfly replay scores


def config_overrides(
    particles: int, threads: int | None, rbpf: dict[str, object], odometry: bool, pose_graph: bool
) -> dict[str, object]:
    """Dotted overrides of the ``replay`` preset (``hoverfly replay``'s config): ``particles``, ``threads``
    (None: the preset's), the RbpfConfig fields ``rbpf``, the log's odometry and the pose graph on or off."""
    over: dict[str, object] = {"slam.rbpf.particles": particles}
    if threads is not None:
        over["slam.rbpf.threads"] = threads
    over.update({f"slam.rbpf.{k}": v for k, v in rbpf.items()})  # after: --rbpf wins, as it did
    over["replay.odometry"] = odometry
    over["replay.pose_graph"] = pose_graph
    return over


def campaign_spec(
    name: str,
    odometry: bool,
    seeds: list[int],
    particles: int,
    threads: int | None = None,
    rbpf: dict[str, object] | None = None,
    pose_graph: bool = False,
    max_scans: int | None = None,
) -> dict[str, object]:
    """The campaign spec (as benchmarks/campaigns/aces100.yaml writes it) of one log and mode over ``seeds``:
    the replay preset with :func:`config_overrides`; Intel scored on Kümmerle's relations with exact stamps."""
    entry: dict[str, object] = {"log": str(DATA / "carmen_corrected" / f"{name}-corrected.log.gz")}
    if name == "intel" and (DATA / "relations" / "intel.relations").exists():
        entry["relations"] = str(DATA / "relations" / "intel.relations")
        entry["time_offset_s"] = INTEL_OFFSET_S
        entry["gfs_json"] = str(DATA / "gfs" / ("intel_gfs.json.gz" if odometry else "intel_corrected_log.json.gz"))
    over = config_overrides(particles, threads, rbpf or {}, odometry, pose_graph)
    if max_scans is not None:
        over["run.max_scans"] = max_scans
    return {
        "name": f"{name}-{'odometry' if odometry else 'laser'}",
        "pipeline": "replay",
        "preset": "replay",
        "set": over,
        "axes": {"logs": {name: entry}, "seeds": seeds},
        "metrics": ["near_trans_error_mean_m", "trans_error_mean_m", "ate_m", "realtime_factor", "wall_s"],
    }


def run(name: str, odometry: bool, seeds: list[int], out_root: Path, jobs: int, **kw: Any) -> list[dict[str, Any]]:
    """The runs of one log and mode over ``seeds``, as a campaign under ``out_root/<log>-<mode>`` (each run in its
    own process, so ``peak_memory_mb`` is that run's; resumable: a rerun replays only the seeds not done)."""
    from hoverfly.campaign import load_results, run_campaign, spec_from_dict

    spec = spec_from_dict(campaign_spec(name, odometry, seeds, **kw), "slam_real.py")
    out = out_root / str(spec.name)
    load_before = os.getloadavg()[0]
    run_campaign(spec, out, jobs=jobs)
    results = load_results(out)
    for r in results:
        if r.metrics is None:
            print(f"{name} seed {r.seed}: {r.state} ({r.reason}): left out", file=sys.stderr)
    print(f"{spec.name}: 1-min load {load_before:.2f} before, {os.getloadavg()[0]:.2f} after", file=sys.stderr)
    return [dict(r.metrics, folder=str(out / r.name)) for r in results if r.metrics is not None]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--all", action="store_true", help="all 10 corrected logs (default: Intel and ACES)")
    ap.add_argument("--logs", default="", help="comma-separated log names (overrides --all)")
    ap.add_argument("--seeds", default="0", help="comma-separated seeds for the logs of --seeds-for")
    ap.add_argument("--seeds-for", default="intel,aces")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--modes", default="laser,odometry")
    ap.add_argument("--threads", type=int, default=None, help="slam.rbpf.threads (default: the config's)")
    ap.add_argument("--max-scans", type=int, default=None, help="only the first N scans of each log (quick check)")
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time (each its own process; default 1)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-slam"))
    ap.add_argument(
        "--rbpf",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a top-level RbpfConfig field (slam.rbpf.FIELD, YAML value), "
        "e.g. --rbpf local_map_old_scans=true;"
        " repeatable",
    )
    ap.add_argument(
        "--pictures",
        type=Path,
        default=None,
        help="also write DIR/slam_<log>_laser.png from each log's first laser-only run (e.g. docs/img)",
    )
    ap.add_argument(
        "--pose-graph",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="refine each run's best trajectory with hoverfly.mapping.posegraph, as hoverfly replay does by default "
        "(--no-pose-graph: the filter alone)",
    )
    a = ap.parse_args()
    names = a.logs.split(",") if a.logs else (LOGS if a.all else LOGS[:2])
    seeds = [int(v) for v in a.seeds.split(",")]
    multi = set(a.seeds_for.split(","))
    overrides = parse_overrides(a.rbpf)

    def stat(ms: list[dict[str, object]], k: str, fmt: str) -> str:
        v = [float(m[k]) for m in ms if isinstance(m.get(k), (int, float)) and np.isfinite(float(m[k]))]  # type: ignore[arg-type]
        if not v:
            return "–"
        if len(v) == 1:
            return fmt.format(v[0])
        return f"{fmt.format(np.mean(v))} [{fmt.format(min(v))}-{fmt.format(max(v))}]"

    print(
        f"RBPF, {a.particles} particles{', pose graph' if a.pose_graph else ''}"
        f"{f', first {a.max_scans} scans of each log' if a.max_scans else ''}; "
        "relations: Intel = Kümmerle's file (both ends among the scans), "
        "others = sampled from the corrected trajectory (pairs i, i+k, k in 1,2,5,10,20,50,100); "
        f"near pairs = corrected positions <= {NEAR_M} m apart.\n"
    )
    print(
        "| log | mode | seeds | scans | relations (kind, n) | trans. error (m) | rot. error (°) | near pairs (n) "
        "| near trans. error (m) | near rot. error (°) | ATE (m) | realtime × | wall (s) | peak memory (MB) "
        "| published RBPF + odometry (m) |"
    )
    print(
        "| --- | --- | ---: | ---: | --- | --- | --- | ---: | --- | --- | ---: | ---: | ---: | ---: | --- |", flush=True
    )
    pictures: list[tuple[Path, Path]] = []
    for name in names:
        if not (DATA / "carmen_corrected" / f"{name}-corrected.log.gz").exists():
            print(f"skip {name}: log missing", file=sys.stderr)
            continue
        for mode in a.modes.split(","):
            ms = run(
                name,
                mode == "odometry",
                seeds if name in multi else seeds[:1],
                a.out,
                a.jobs,
                particles=a.particles,
                threads=a.threads,
                rbpf=overrides,
                pose_graph=a.pose_graph,
                max_scans=a.max_scans,
            )
            if not ms:
                continue
            m = ms[0]
            kind = "file" if m.get("relations_kind") == "file" else "sampled"
            print(
                f"| {name} | {mode} | {len(ms)} | {m.get('scans')} | {kind}, {m.get('relations_used')} | "
                f"{stat(ms, 'trans_error_mean_m', '{:.3f}')} ± {stat(ms, 'trans_error_std_m', '{:.3f}')} | "
                f"{stat(ms, 'rot_error_mean_deg', '{:.2f}')} | {m.get('near_relations_used')} | "
                f"{stat(ms, 'near_trans_error_mean_m', '{:.3f}')} ± {stat(ms, 'near_trans_error_std_m', '{:.3f}')} | "
                f"{stat(ms, 'near_rot_error_mean_deg', '{:.2f}')} | {stat(ms, 'ate_m', '{:.3f}')} | "
                f"{stat(ms, 'realtime_factor', '{:.1f}')} | {stat(ms, 'wall_s', '{:.0f}')} | "
                f"{stat(ms, 'peak_memory_mb', '{:.0f}')} | {PUBLISHED.get(name, '–')} |",
                flush=True,
            )
            if a.pictures is not None and mode == "laser":
                pictures.append((Path(str(m["folder"])) / "map.png", a.pictures / f"slam_{name}_laser.png"))
    # Only after every run: a run's peak memory (ru_maxrss) includes its parent's, which a picture would raise.
    for src, dest in pictures:
        write_picture(src, dest)


def parse_overrides(items: list[str]) -> dict[str, object]:
    """``FIELD=VALUE`` strings as RbpfConfig overrides (values parsed as YAML); exits naming a bad one."""
    fields = {f.name for f in dataclasses.fields(RbpfConfig)}
    out: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--rbpf {item!r}: expected FIELD=VALUE with FIELD one of RbpfConfig's fields")
        out[key] = yaml.safe_load(value)
    if out:
        try:  # a bad value fails here, named
            build_config("replay", overrides={f"slam.rbpf.{k}": v for k, v in out.items()})
        except ConfigError as e:
            raise SystemExit(f"--rbpf: {e}") from None
    return out


def write_picture(map_png: Path, dest: Path, max_px: int = 1400, colours: int = 32) -> None:
    """``map_png`` (a run's map.png) cropped to its mapped area (cells not unknown grey, plus a 10 px margin),
    shrunk to at most ``max_px`` on its longer side and quantised to ``colours`` colours, as ``dest``."""
    from PIL import Image

    im = Image.open(map_png).convert("RGB")
    a = np.asarray(im)
    unknown = np.all(a == a[0, 0], axis=2)
    rows = np.flatnonzero(~unknown.all(axis=1))
    cols = np.flatnonzero(~unknown.all(axis=0))
    if rows.size and cols.size:
        m = 10
        im = im.crop(
            (
                max(0, int(cols[0]) - m),
                max(0, int(rows[0]) - m),
                min(a.shape[1], int(cols[-1]) + m + 1),
                min(a.shape[0], int(rows[-1]) + m + 1),
            )
        )
    scale = min(1.0, max_px / max(im.size))
    if scale < 1.0:
        im = im.resize((max(1, round(im.size[0] * scale)), max(1, round(im.size[1] * scale))), Image.Resampling.LANCZOS)
    dest.parent.mkdir(parents=True, exist_ok=True)
    im.quantize(colors=colours).save(dest, optimize=True)
    print(f"picture: {dest} ({dest.stat().st_size // 1024} kB)", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
