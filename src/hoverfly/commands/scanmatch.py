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
import gzip
import math
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.config import HoverflyConfig, dump_config
from hoverfly.eval.trajectory import ate_se2, drift_per_10m, path_length_m, relative_errors, rot_drift_per_10m
from hoverfly.io.carmen_log import read_carmen_log
from hoverfly.io.flightlog import read_flight_log
from hoverfly.io.tum import Trajectory, write_tum
from hoverfly.messages import LaserScan
from hoverfly.rundir import write_metrics
from hoverfly.transform import se2_relative, wrap_angle

FloatArray = NDArray[np.float64]
FLIGHT_LOG_MAGIC = "# hoverfly flight log"


@dataclass(frozen=True)
class ScanLog:
    """The scans of a log and the poses to score them against (never shown to the matcher).

    ``reference_xyt`` (N, 3) or None; ``reference_kind`` is "corrected", "truth",
    "odometry" or "none"; ``duration_s`` is NaN when the log's stamps are not usable.
    """

    path: Path
    log_format: str
    scans: list[LaserScan]
    reference_xyt: FloatArray | None
    reference_kind: str
    stamps_from_log: bool
    duration_s: float


def _first_line(path: Path) -> str:
    with open(path, "rb") as f:
        head = f.read(4096)
    if head[:2] == b"\x1f\x8b":
        with gzip.open(path, "rb") as g:
            head = g.read(4096)
    return head.split(b"\n", 1)[0].decode("utf-8", errors="replace")


def load_scan_log(path: str | Path, fov_deg: float | None = None) -> ScanLog:
    """A hoverfly flight log or a ROS 1 bag (both detected by their first line), or a CARMEN log (FLASER / ROBOTLASER1).

    A ROS bag gives the scans of its only sensor_msgs/LaserScan topic and has no reference
    (``reference_kind`` "none"); it carries its own scan geometry, so ``fov_deg`` must be None.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such log")
    first = _first_line(p)
    if first.startswith("#ROSBAG"):  # the bag reader takes "#ROSBAG V2.0" and names any other version
        from hoverfly.io.rosbag1 import bag_topics, read_rosbag_laserscans

        if fov_deg is not None:
            raise ValueError(f"{p}: fov_deg = {fov_deg}: a ROS bag's scans carry their own geometry; leave it unset")
        bag_scans = read_rosbag_laserscans(p)
        if not bag_scans:
            raise ValueError(f"{p}: ROS bag holds no laser scan")
        topic = next(t for t, ty in bag_topics(p).items() if ty == "sensor_msgs/LaserScan")
        t = np.array([s.stamp_s for s in bag_scans])
        usable = bool(np.all(np.isfinite(t)) and np.all(t > 0.0) and np.unique(t).size >= 0.9 * t.size)
        return ScanLog(
            p,
            f"ROS bag {topic} (sensor_msgs/LaserScan)",
            bag_scans,
            None,
            "none",
            usable,
            float(t.max() - t.min()) if usable else math.nan,
        )
    if first.startswith(FLIGHT_LOG_MAGIC):
        fl = read_flight_log(p)
        if not fl.scans:
            raise ValueError(f"{p}: flight log holds no laser scan")
        t = np.array([s.stamp_s for s in fl.scans])
        return ScanLog(
            p,
            "hoverfly flight log",
            fl.scans,
            np.array(fl.scan_true_pose, dtype=np.float64).reshape(-1, 3),
            "truth",
            True,
            float(t.max() - t.min()),
        )
    log = read_carmen_log(p, fov_deg=fov_deg)
    kind = "corrected" if log.corrected else "odometry"
    return ScanLog(
        p,
        "CARMEN " + "+".join(log.laser_types),
        log.scans,
        log.laser_pose_xyt,
        kind,
        log.stamps_from_log,
        log.duration_s,
    )


def _progress(n_total: int, quiet: bool, every_s: float = 2.0) -> Any:
    tty = sys.stderr.isatty()
    state = {"last": -math.inf}

    def report(i: int, ms: list[float], failed: int, final: bool = False) -> None:
        now = time.perf_counter()
        if quiet or (not final and now - state["last"] < every_s):
            return
        state["last"] = now
        med = float(np.median(ms[1:] if len(ms) > 1 else ms)) if ms else math.nan
        msg = f"  scans {i:6d} / {n_total}  {med:7.2f} ms/scan (median)  failed {failed}"
        print(("\r" + msg) if tty else msg, end="\n" if (final or not tty) else "", file=sys.stderr, flush=True)

    return report


def _stats(prefix: str, values: FloatArray, unit: str, scale: float = 1.0) -> dict[str, float]:
    if values.size == 0:
        return {}
    v = values * scale
    return {
        f"{prefix}_mean_{unit}": float(np.mean(v)),
        f"{prefix}_std_{unit}": float(np.std(v)),
        f"{prefix}_median_{unit}": float(np.median(v)),
        f"{prefix}_max_{unit}": float(np.max(v)),
    }


def score_trajectory(est_xyt: FloatArray, ref_xyt: FloatArray, ok: NDArray[np.bool_]) -> dict[str, float]:
    """Flat error metrics of ``est_xyt`` (N, 3) against ``ref_xyt`` (N, 3); ``ok`` (N,) marks matched scans."""
    m: dict[str, float] = {}
    if est_xyt.shape[0] < 2:
        return m
    t_err, r_err = relative_errors(est_xyt, ref_xyt)
    m.update(_stats("rel_trans_error", t_err, "m"))
    m.update(_stats("rel_rot_error", r_err, "deg", math.degrees(1.0)))
    ok_pair = ok[1:]
    if ok_pair.any():
        m["rel_trans_error_mean_ok_m"] = float(np.mean(t_err[ok_pair]))
        m["rel_rot_error_mean_ok_deg"] = math.degrees(float(np.mean(r_err[ok_pair])))
    m["pairs"] = int(t_err.size)
    m["pairs_over_10cm_or_2deg"] = int(np.sum((t_err > 0.10) | (r_err > math.radians(2.0))))
    m["drift_per_10m_m"] = drift_per_10m(est_xyt, ref_xyt)
    m["rot_drift_per_10m_deg"] = math.degrees(rot_drift_per_10m(est_xyt, ref_xyt))
    m["ate_m"] = ate_se2(est_xyt, ref_xyt)[0]
    m["path_length_m"] = path_length_m(ref_xyt)
    d = se2_relative(ref_xyt[:-1], ref_xyt[1:])
    step = np.hypot(d[:, 0], d[:, 1])
    turn = np.degrees(np.abs(wrap_angle(d[:, 2])))
    m["ref_step_median_m"] = float(np.median(step))
    m["ref_step_max_m"] = float(np.max(step))
    m["ref_turn_median_deg"] = float(np.median(turn))
    m["ref_turn_max_deg"] = float(np.max(turn))
    return m


def _write_tum(path: Path, stamps_s: FloatArray, xyt: FloatArray) -> None:
    n = xyt.shape[0]
    pos = np.column_stack([xyt[:, 0], xyt[:, 1], np.zeros(n)])
    rpy = np.column_stack([np.zeros(n), np.zeros(n), xyt[:, 2]])
    write_tum(path, Trajectory(stamps_s, pos, rpy))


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
    fov_deg: float | None = None,
    strategy: str | None = None,
    max_scans: int | None = None,
    quiet: bool = False,
    plot: bool = True,
) -> dict[str, Any]:
    """Run laser odometry over every scan of ``log_path`` (ignoring all its poses) into run folder ``out``.

    ``strategy`` ("multires" or "exhaustive") overrides ``cfg.match.strategy``;
    ``max_scans`` stops after that many scans.  Returns the metrics written to
    ``out/metrics.json``; ``ended`` is "complete", "interrupted" (Ctrl-C: the folder holds
    the scans done so far) or, if it raised, "crashed".
    """
    from hoverfly.scan_matching.matcher import ScanMatcher

    if strategy is not None:
        cfg = dataclasses.replace(cfg, match=dataclasses.replace(cfg.match, strategy=strategy))  # type: ignore[arg-type]
    if max_scans is not None and max_scans < 1:
        raise ValueError(f"max_scans = {max_scans}: must be >= 1")
    out.mkdir(parents=True, exist_ok=True)
    dump_config(cfg, out / "config.yaml")
    metrics: dict[str, Any] = {"log": str(log_path), "ended": "crashed"}
    try:
        log = load_scan_log(log_path, fov_deg)
    except BaseException as e:
        metrics["ended"] = "interrupted" if isinstance(e, KeyboardInterrupt) else "crashed"
        write_metrics(out, metrics)
        raise
    scans = log.scans if max_scans is None else log.scans[:max_scans]
    n = len(scans)
    metrics.update(
        {
            "log_format": log.log_format,
            "reference_kind": log.reference_kind,
            "scans_in_log": len(log.scans),
            "beams": scans[0].n_beams,
            "strategy": cfg.match.strategy,
        }
    )
    if not quiet:
        print(f"hoverfly: laser odometry over {n} scans of {log.path} -> {out}", file=sys.stderr)
    matcher = ScanMatcher(cfg.match, cfg.odometry)
    poses: list[FloatArray] = []
    ok: list[bool] = []
    failures: list[str] = []
    kinds: list[str] = []
    scores: list[float] = []
    ms: list[float] = []
    report = _progress(n, quiet)
    ended = "complete"
    t_wall = time.perf_counter()
    try:
        for scan in scans:
            t0 = time.perf_counter()
            est = matcher.process(scan)
            ms.append((time.perf_counter() - t0) * 1e3)
            poses.append(np.asarray(est.pose_xyt, dtype=np.float64))
            ok.append(bool(est.ok))
            failures.append(est.failure_text)
            kinds.append(est.failure.value)
            scores.append(float(est.score))
            report(len(poses), ms, ok.count(False))
    except KeyboardInterrupt:
        ended = "interrupted"
    except Exception:
        (out / "error.txt").write_text(traceback.format_exc())
        metrics["scans"] = len(poses)
        write_metrics(out, metrics)
        raise
    wall_s = time.perf_counter() - t_wall
    report(len(poses), ms, ok.count(False), final=True)

    k = len(poses)
    est_xyt = np.array(poses, dtype=np.float64).reshape(-1, 3)
    stamps = np.array([s.stamp_s for s in scans[:k]], dtype=np.float64)
    ok_arr = np.array(ok, dtype=bool)
    _write_tum(out / "trajectory.tum", stamps, est_xyt)
    _write_scans_csv(out / "scans.csv", stamps, est_xyt, ok, failures, scores, ms)
    ref = log.reference_xyt[:k] if log.reference_xyt is not None else None
    if ref is not None:
        _write_tum(out / ("odometry.tum" if log.reference_kind == "odometry" else "reference.tum"), stamps, ref)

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
        metrics.update(score_trajectory(est_xyt, ref, ok_arr))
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
            cfg.match.range_max_m,
        )
    return metrics
