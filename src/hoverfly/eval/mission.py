"""Metrics of a mission (exploration or operator goals): coverage over time, map quality, SLAM and planning."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from hoverfly.eval.coverage import explored_fraction, explored_fraction_of, reachable_free
from hoverfly.eval.estimation import interpolate_truth
from hoverfly.eval.flight import flight_metrics
from hoverfly.eval.maps import score_grid
from hoverfly.runtime.mission import Mission
from hoverfly.sim.simulate import FlightResult
from hoverfly.world.model import World
from hoverfly.world.occupancy import true_occupancy


class CoverageRecorder:
    """Explored fraction of the reachable free area (eval/coverage.py) and distance flown (the onboard
    estimate's path) every ``every_s`` simulated seconds: an observer of the mission, for evaluation."""

    def __init__(
        self, world: World, start: tuple[float, float, float, float], radius_m: float, every_s: float = 5.0
    ) -> None:
        self.truth = true_occupancy(world, start[2])
        self.reach = reachable_free(self.truth, start[:2], radius_m)
        self.every_s = every_s
        self.t_s: list[float] = []
        self.explored: list[float] = []
        self.distance_m: list[float] = []
        self._next = 0.0

    def __call__(self, t: float, m: Mission) -> None:
        if t + 1e-9 < self._next:
            return
        self._next = t + self.every_s
        p = np.array(m.stack.log.position_m).reshape(-1, 3)
        d = float(np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))) if len(p) > 1 else 0.0
        self.t_s.append(t)
        self.explored.append(explored_fraction_of(m.map.grid, self.truth, self.reach))
        self.distance_m.append(d)

    def metrics(self, m: Mission) -> dict[str, float]:
        self(math.inf, m)  # the final state
        self.t_s[-1] = m.t_s
        e = np.array(self.explored)
        out: dict[str, float] = {}
        for level in (0.9, 0.95):
            k = np.flatnonzero(e >= level)
            tag = f"{round(level * 100)}"
            out[f"time_to_{tag}pct_s"] = float(self.t_s[k[0]]) if k.size else math.nan
            out[f"distance_to_{tag}pct_m"] = float(self.distance_m[k[0]]) if k.size else math.nan
        return out

    def write_csv(self, path: Path) -> None:
        with path.open("w") as f:
            f.write("t_s,explored_fraction,distance_m\n")
            for t, e, d in zip(self.t_s, self.explored, self.distance_m, strict=True):
                f.write(f"{t:.2f},{e:.4f},{d:.3f}\n")


def _frontier_metrics(m: Mission) -> dict[str, Any]:
    """The explorer's state at the end: its last decision and the frontier regions it left out, and why."""
    ex = m.explorer
    if ex is None:
        return {}
    c = ex.counts
    return {
        "last_decision": m.log.last_reason,
        "frontier_regions_left": c.regions if c else 0,
        "frontier_regions_blacklisted": c.blacklisted if c else 0,
        "frontier_regions_unreachable": c.unreachable if c else 0,
        "frontier_regions_without_candidate": c.without_candidate if c else 0,
        "blacklist_discs": len(ex.blacklist),
        "blacklist_forgiven": ex.forgiven,
    }


def true_laser_xy(res: FlightResult, offset_body_m: Any, stamps: Any) -> Any:
    """(K, 2) the true laser position at ``stamps``: the body's, moved by the mount offset."""
    pos = interpolate_truth(res.stamps_s, res.positions_m, stamps)
    yaw = np.interp(stamps, res.stamps_s, np.unwrap(res.rpy_rad[:, 2]))
    off = np.asarray(offset_body_m, dtype=float)
    return np.column_stack(
        [
            pos[:, 0] + np.cos(yaw) * off[0] - np.sin(yaw) * off[1],
            pos[:, 1] + np.sin(yaw) * off[0] + np.cos(yaw) * off[1],
        ]
    )


def slam_metrics(m: Mission, res: FlightResult) -> dict[str, Any]:
    """SLAM's own error against the truth at each processed scan: the pose graph's pose of the scan as it
    was then (``slam_pos_error_*``), the best particle's (``slam_particle_pos_error_*``) and the onboard
    odometry's alone, with no correction (``odometry_pos_error_*``); loops closed, corrections refused."""
    out: dict[str, Any] = {
        "slam_loops_closed": m.log.loops_closed,
        "slam_corrections_refused": m.log.corrections_refused,
    }
    rows = m.log.slam_results
    names = ("slam_pos_error", "slam_particle_pos_error", "odometry_pos_error")
    if not rows or res.stamps_s.size == 0:
        out.update({f"{n}_{k}_m": math.nan for n in names for k in ("mean", "final")})
        return out
    stamps = np.array([r[0] for r in rows])
    ok = (stamps >= res.stamps_s[0]) & (stamps <= res.stamps_s[-1])
    true_xy = true_laser_xy(res, m.cfg.sim.laser.offset_body_m, stamps[ok])
    for name, col in zip(names, (2, 1, 3), strict=True):
        poses = [r[col] for r, k in zip(rows, ok, strict=True) if k]
        if not poses or any(p is None for p in poses):
            out[f"{name}_mean_m"] = out[f"{name}_final_m"] = math.nan
            continue
        e = np.hypot(*(np.array(poses)[:, :2] - true_xy).T)
        out[f"{name}_mean_m"] = float(e.mean())
        out[f"{name}_final_m"] = float(e[-1])
    return out


def failsafe_metrics(m: Mission) -> dict[str, Any]:
    """The failsafe events (runtime/mission.py) flat: ``failsafe_events`` "t_s kind; ..." in order, their
    count, and the first hold's or SLAM event's reason."""
    ev = m.events
    return {
        "failsafe_events": "; ".join(f"{t:.1f} {kind}" for t, kind, _ in ev),
        "failsafe_event_count": len(ev),
        "failsafe_reason": ev[0][2] if ev else "",
        "failsafe_first_t_s": ev[0][0] if ev else math.nan,
    }


def write_failsafe_events(path: Path, m: Mission) -> None:
    """``failsafe_events.csv``: t_s, event, reason (one row per event)."""
    with path.open("w") as f:
        f.write("t_s,event,reason\n")
        for t, kind, reason in m.events:
            f.write(f'{t:.3f},{kind},"{reason.replace(chr(34), chr(39))}"\n')


def mission_metrics(
    world: World, m: Mission, res: FlightResult, start: tuple[float, float, float, float]
) -> dict[str, Any]:
    """The mission's metrics (flat, units in the names)."""
    fm = flight_metrics(res, m.stack, 0, m.stack.reference.reached)
    truth = true_occupancy(world, start[2])
    out: dict[str, Any] = {
        "ended": m.ended,
        "ended_reason": m.reason,
        "duration_s": fm["duration_s"],
        "distance_m": fm["distance_m"],
        "collisions": fm["collisions"],
        "collision_what": fm["collision_what"],
        "pos_error_mean_m": fm.get("pos_error_mean_m", math.nan),
        "pos_error_max_m": fm.get("pos_error_max_m", math.nan),
        "horizontal_pos_error_mean_m": fm.get("horizontal_pos_error_mean_m", math.nan),
        "vel_error_mean_mps": fm.get("vel_error_mean_mps", math.nan),
        "nees_fraction_in_bounds": fm.get("nees_fraction_in_bounds", math.nan),
    }
    grid = m.map.grid
    if grid.shape != (0, 0):
        sc = score_grid(grid, truth)
        out.update(
            {
                "explored_fraction": explored_fraction(grid, truth, start[:2], m.cfg.sim.vehicle.radius_m),
                "map_precision": sc.precision,
                "map_recall": sc.recall,
                "explored_area_m2": sc.explored_area_m2,
            }
        )
    else:
        out.update({"explored_fraction": 0.0, "map_precision": math.nan, "map_recall": math.nan})
    slam = m.slam
    out.update(
        {
            "goals": len(m.log.goals_xyt),
            "plans": len(m.log.plans),
            "reactive_stops": m.log.reactive_stops,
            "reactive_backoffs": m.log.reactive_backoffs,
            "look_arounds": m.log.look_arounds,
            **_frontier_metrics(m),
            "goals_skipped": len(m.log.skipped_goals),
            "slam_scans": len(slam.compute_s) if slam else 0,
            "slam_compute_mean_s": float(np.mean(slam.compute_s)) if slam and slam.compute_s else math.nan,
            "slam_latency_mean_s": float(np.mean(slam.latency_s)) if slam and slam.latency_s else math.nan,
            "slam_wait_s": slam.wait_s if slam else 0.0,
            "slam_corrections_applied": len(m.log.corrections),
            "slam_corrections_skipped": m.log.corrections_skipped,
            **slam_metrics(m, res),
            "slam_disagreement_mean_m": float(np.mean(m.log.slam_disagreement_m))
            if m.log.slam_disagreement_m
            else math.nan,
            "map_rebuilds": m.map.rebuilds,
            "planning_compute_mean_s": float(np.mean(m.log.planning_compute_s))
            if m.log.planning_compute_s
            else math.nan,
            "slam_state": m.slam_state if slam else "off",
            "slam_results_stale": m.slam_results_stale,
            "slam_scans_dropped": slam.scans_dropped if slam else 0,
            **failsafe_metrics(m),
            "scan_matches_failed": fm["scan_matches_failed"],
            "wall_s": fm["wall_s"],
            "realtime_factor": fm["realtime_factor"],
        }
    )
    return out
