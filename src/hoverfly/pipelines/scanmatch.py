"""``hoverfly scanmatch``: laser-only odometry over a recorded log, scored against its reference.

The scan matcher sees the scans and nothing else: every pose in the log (corrected
poses, odometry, simulator truth) is ignored while matching and used only to score the
result afterwards.  The run folder gets ``config.yaml`` (written first),
``trajectory.tum`` (the laser's estimated pose per scan, in the odometry frame of the
first scan), ``reference.tum`` (corrected or true poses) or ``odometry.tum`` (the log's
odometry, when that is all it has), ``scans.csv`` (per scan: pose, ok, failure, score,
ms), ``map.png`` and ``metrics.json``.

Metrics (errors per consecutive scan pair, file order; :mod:`hoverfly.eval.trajectory`):
``rel_trans_error_{mean,std,median}_m``, ``rel_rot_error_{mean,std,median}_deg``, the
same over the pairs whose second scan matched (``*_ok_*``), ``drift_per_10m_m``
(KITTI-style, see :func:`hoverfly.eval.trajectory.drift_per_10m`),
``rot_drift_per_10m_deg``, ``ate_m`` (after SE(2) alignment), ``path_length_m`` of the
reference; timing ``ms_per_scan_median`` / ``ms_per_scan_p95`` (scans after the first,
whose time includes one-off compilation, reported as ``first_scan_ms``), ``wall_s``,
and where the log's stamps are usable ``log_duration_s`` and ``realtime_factor``.
``reference_kind`` says what the errors are measured against: "corrected" (a
GMapping-corrected log), "truth" (a hoverfly flight log) or "odometry" (a log with only
wheel odometry: then the "errors" compare two estimates, not an estimate with the truth).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly import signals
from hoverfly.config import HoverflyConfig, dump_config, with_run
from hoverfly.eval.trajectory import score_odometry
from hoverfly.io.logs import load_scan_log
from hoverfly.io.tum import write_tum_xyt
from hoverfly.progress import Progress
from hoverfly.rundir import write_metrics
from hoverfly.scan_matching.adapt import adapt_odometry, profile_scans

FloatArray = NDArray[np.float64]


def _write_scans_csv(
    path: Path,
    stamps: FloatArray,
    est: FloatArray,
    ok: list[bool],
    failures: list[str],
    scores: list[float],
    ms: list[float],
) -> None:
    with open(path, "w") as f:
        f.write("index,stamp_s,x_m,y_m,theta_rad,ok,score_per_point,ms,failure\n")
        for i in range(est.shape[0]):
            why = failures[i].replace(",", ";").replace("\n", " ")
            f.write(
                f"{i},{stamps[i]:.6f},{est[i, 0]:.5f},{est[i, 1]:.5f},{est[i, 2]:.6f},{int(ok[i])},"
                f"{scores[i]:.4f},{ms[i]:.3f},{why}\n"
            )


def run_scanmatch(
    log_path: str | Path,
    out: Path,
    cfg: HoverflyConfig,
    quiet: bool = False,
    plot: bool = True,
    **run: Any,
) -> dict[str, Any]:
    """Run laser odometry (``cfg.onboard.match`` and ``cfg.onboard.odometry``) over every scan of ``log_path``,
    ignoring all its poses, into run folder ``out``.

    ``run.max_scans`` stops after that many scans, ``run.fov_deg`` sets the field of view of FLASER scans,
    ``run.scan_topic`` (and ``imu_topic``, ``odom_topic``) a ROS bag's topics.
    Returns the metrics written to ``out/metrics.json``; ``ended`` is "complete", "interrupted" (Ctrl-C:
    the folder holds the scans done so far) or, if it raised, "crashed".
    """
    from hoverfly.scan_matching.matcher import ScanMatcher

    cfg = with_run(cfg, command="scanmatch", log=str(log_path), **run)
    max_scans, fov_deg = cfg.run.max_scans, cfg.run.fov_deg
    out.mkdir(parents=True, exist_ok=True)
    dump_config(cfg, out / "config.yaml")
    metrics: dict[str, Any] = {"log": str(log_path), "ended": "crashed"}
    try:
        log = load_scan_log(log_path, fov_deg, cfg.run.scan_topic, cfg.run.imu_topic, cfg.run.odom_topic)
    except BaseException as e:
        metrics["ended"] = signals.ended() if isinstance(e, KeyboardInterrupt) else "crashed"
        write_metrics(out, metrics)
        raise
    scans = log.scans if max_scans is None else log.scans[:max_scans]
    n = len(scans)
    metrics.update(
        {
            "log_format": log.log_format,
            "reference_kind": log.reference_kind,
            **{f"{k}_topic": v for k, v in log.topics.items()},
            "scans_in_log": len(log.scans),
            "beams": scans[0].n_beams,
            "strategy": cfg.onboard.match.strategy,
        }
    )
    if not quiet:
        print(f"hoverfly: laser odometry over {n} scans of {log.path} -> {out}", file=sys.stderr)
    if cfg.run.adapt and n > 1:
        profile = profile_scans(scans)
        match_cfg, odometry, why = adapt_odometry(cfg.onboard.match, cfg.onboard.odometry, profile)
        kind = "configured" if match_cfg == cfg.onboard.match else "wide"
        onboard = dataclasses.replace(cfg.onboard, match=match_cfg, odometry=odometry)
        cfg = dataclasses.replace(cfg, onboard=onboard, run=dataclasses.replace(cfg.run, adapt=False))
        dump_config(cfg, out / "config.yaml")
        metrics.update(
            {
                "adapted_matcher": kind,
                "probe_pairs_matched": profile.matched_pairs,
                "probe_step_p95_m": profile.step_p95_m,
                "probe_turn_p95_deg": profile.turn_p95_deg,
            }
        )
        if not quiet:
            print(f"hoverfly: {profile.line()}\nhoverfly: chose {why}", file=sys.stderr)
    matcher = ScanMatcher(cfg.onboard.match, cfg.onboard.odometry)
    poses: list[FloatArray] = []
    ok: list[bool] = []
    failures: list[str] = []
    kinds: list[str] = []
    scores: list[float] = []
    ms: list[float] = []
    bar = Progress(n, "scans", quiet)
    ended = "complete"
    t_wall = time.perf_counter()
    try:
        for scan in scans:
            signals.checkpoint()
            t0 = time.perf_counter()
            est = matcher.process(scan)
            ms.append((time.perf_counter() - t0) * 1e3)
            poses.append(np.asarray(est.pose_xyt, dtype=np.float64))
            ok.append(bool(est.ok))
            failures.append(est.failure_text)
            kinds.append(est.failure.value)
            scores.append(float(est.score))
            bar.update(len(poses), f"failed {ok.count(False)}")
    except KeyboardInterrupt:
        ended = signals.ended()
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        metrics["scans"] = len(poses)
        write_metrics(out, metrics)
        raise
    wall_s = time.perf_counter() - t_wall
    med = float(np.median(ms[1:] if len(ms) > 1 else ms)) if ms else math.nan
    bar.close(f"failed {ok.count(False)}  {med:.2f} ms/scan (median)")

    k = len(poses)
    est_xyt = np.array(poses, dtype=np.float64).reshape(-1, 3)
    stamps = np.array([s.stamp_s for s in scans[:k]], dtype=np.float64)
    ok_arr = np.array(ok, dtype=bool)
    write_tum_xyt(out / "trajectory.tum", stamps, est_xyt)
    _write_scans_csv(out / "scans.csv", stamps, est_xyt, ok, failures, scores, ms)
    ref = log.reference_xyt[:k] if log.reference_xyt is not None else None
    if ref is not None:
        write_tum_xyt(out / ("odometry.tum" if log.reference_kind == "odometry" else "reference.tum"), stamps, ref)

    timing = np.array(ms[1:] if k > 1 else ms)
    reasons: dict[str, int] = {}
    for kind in kinds:
        if kind:
            reasons[kind] = reasons.get(kind, 0) + 1
    metrics.update(
        {
            "ended": ended,
            "scans": k,
            "failed_scans": int((~ok_arr).sum()),
            "failure_reasons": ", ".join(f"{r}: {c}" for r, c in sorted(reasons.items())),
            "first_scan_ms": ms[0] if ms else math.nan,
            "ms_per_scan_median": float(np.median(timing)) if timing.size else math.nan,
            "ms_per_scan_p95": float(np.percentile(timing, 95)) if timing.size else math.nan,
            "ms_per_scan_mean": float(np.mean(timing)) if timing.size else math.nan,
            "wall_s": wall_s,
        }
    )
    if log.stamps_from_log and k > 1:
        dur = float(stamps.max() - stamps.min())
        metrics["log_duration_s"] = dur
        metrics["realtime_factor"] = dur / wall_s if wall_s > 0 else math.nan
    if ref is not None:
        metrics.update(score_odometry(est_xyt, ref, ok_arr))
    write_metrics(out, metrics)
    if plot and k > 0:
        from hoverfly.viz.scanmatch_plot import plot_scanmatch_map

        label = {"corrected": "corrected poses", "truth": "true poses", "odometry": "wheel odometry"}
        title = f"{log.path.name}: {k} scans, {int((~ok_arr).sum())} failed"
        if "rel_trans_error_mean_m" in metrics:
            title += (
                f"; per pair {metrics['rel_trans_error_mean_m']:.3f} m, {metrics['rel_rot_error_mean_deg']:.2f} deg;"
                f" drift {metrics['drift_per_10m_m']:.2f} m / 10 m"
            )
        plot_scanmatch_map(
            scans[:k],
            est_xyt,
            out / "map.png",
            ref,
            ~ok_arr,
            title,
            label.get(log.reference_kind, "reference"),
            cfg.onboard.match.range_max_m,
        )
    return metrics
