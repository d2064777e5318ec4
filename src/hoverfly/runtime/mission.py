"""Missions: every level of the paper's Figure 3 wired together (:mod:`hoverfly.harness` flies them in the simulator).

Real-time level (every sensor event, no waiting): the :class:`~hoverfly.runtime.onboard.OnboardStack`
(scan matcher, EKF, position controller).  High level, asynchronous, with latency:

* **SLAM** (:mod:`hoverfly.runtime.slam`): the scans the scan matcher has placed are offered to the
  RBPF (:mod:`hoverfly.mapping.rbpf`) with the matcher's relative motion as the motion model
  (paper §5.3: no wheel odometry), in a worker process by default.  When a scan is processed, its
  result -- the best particle's pose of that scan and the particles' spread -- is released
  ``latency`` later in simulated time (a fixed delay, by default 1 s as the paper's 1-2 s, or the
  compute time measured), and then goes to the EKF as a correction of the laser pose at the scan's
  stamp, re-propagated through the state history (§5.3).  The controller never waits for it.
* **Map** (:class:`MapBuilder`): the capped occupancy grid the planner uses, from the
  processed scans at the SLAM poses, updated as results arrive; rebuilt from every scan when
  the best trajectory moved (a loop closed or the best particle changed).
* **Planning** (``planning_rate_hz``, result after ``planning_latency``): the explorer
  (:mod:`hoverfly.planning.exploration`, frontiers weighted by I_UR + I_SU, or the nearest
  frontier) or a list of operator goals, planned on the cost map by dynamic programming; the
  path becomes the controller's reference.  A reactive check on every raw scan stops the
  vehicle (holds its position and replans) when anything is inside the safety radius.

A mission ends ``complete`` (no reachable frontier remains, or every goal was visited),
``timeout``, ``collision`` (the simulator's truth), ``landed_failsafe`` (the failsafes below
landed it), ``lost`` (only with ``failsafe: false``: the estimate was lost, see below) or
``landed`` (the operator said so).

Failsafes (``MissionConfig.failsafe``, on by default; docs/failsafes.md):

* **Estimate lost or laser gone: hold, then land.**  The estimate is lost when its horizontal
  position std exceeds ``lost_std_m`` or ``lost_failed_scans`` consecutive scans failed to match;
  the laser is gone when no scan with at least ``failsafe_min_returns`` returns arrived for
  ``failsafe_laser_timeout_s``.  The vehicle then holds where it thinks it is (no planning, no
  reactive moves); if every condition clears within ``failsafe_hold_s`` it resumes the path it
  was flying, else it descends at ``failsafe_descent_mps`` until it touches the floor (the
  simulator reports the contact, :attr:`Mission.landing`) and the mission ends ``landed_failsafe``.
  With ``failsafe: false`` a lost estimate ends the mission ``lost`` at once (the earlier behaviour).
* **SLAM stalled, late or dead: fly on the onboard estimate.**  SLAM is stalled when a scan offered
  to it stays unanswered for its latency plus ``slam_stall_timeout_s``; a result that late is stale
  and skipped (it would move the estimate to where the vehicle was long ago); a worker that died
  (:class:`~hoverfly.runtime.slam.SlamWorkerError`) is dropped.  Corrections stop, the map is built
  from the onboard estimate, and the mission goes on.

Each failsafe step is an event ``(t_s, kind, reason)`` in :attr:`Mission.events` (the flight log's
``EVENT`` lines and ``failsafe_events`` in metrics.json): ``failsafe_hold``, ``failsafe_resume``,
``failsafe_land``, ``touchdown``, ``slam_stalled``, ``slam_late``, ``slam_resumed``, ``slam_lost``.

Operator commands (:meth:`Mission.send`, from any thread, e.g. the ground station's) wait in a
thread-safe inbox that the control tick empties; a mission sent none flies exactly as before.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.control.model import LinearModel
from hoverfly.control.reference import PathReference, PathReferenceConfig
from hoverfly.estimation.history import CorrectionResult
from hoverfly.mapping.grid import GridConfig, OccupancyGrid, logit
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan
from hoverfly.planning.costmap import Costmap, as_view, build_costmap
from hoverfly.planning.dp import Plan, nearest_reachable, try_plan
from hoverfly.planning.exploration import ExplorationDecision, Explorer
from hoverfly.planning.reactive import ReactiveConfig, backoff_step, check_motion, check_scan
from hoverfly.runtime.columns import ScanRows
from hoverfly.runtime.onboard import OnboardStack
from hoverfly.runtime.scheduler import DelayedQueue, LatencyConfig
from hoverfly.runtime.slam import SlamFaults, SlamModule, SlamResult, SlamWorker, SlamWorkerError, make_slam
from hoverfly.transform import wrap_angle
from hoverfly.validation import ConfigError, check_bool, check_int, check_number

if TYPE_CHECKING:
    from hoverfly.config import HoverflyConfig
    from hoverfly.sim.config import FaultSpec

FloatArray = NDArray[np.float64]

ENDINGS = ("complete", "timeout", "collision", "lost", "interrupted", "terminated", "landed", "landed_failsafe")
FAILSAFE_EVENTS = (
    "failsafe_hold",
    "failsafe_resume",
    "failsafe_land",
    "touchdown",
    "slam_stalled",
    "slam_late",
    "slam_resumed",
    "slam_lost",
)
LAND_BELOW_M = 0.5  # the descent aims this far below the estimate's floor: it ends at the contact
OPERATOR_COMMANDS = ("goal", "clear", "explore", "no-explore", "hold", "resume", "land")


@dataclass(frozen=True)
class MissionConfig:
    """A mission's high level: SLAM, exploration (its cost map and planner), reactive check, rates.

    ``map_source``: the planner's map is built from every ``map_every_scans``-th matched scan at the
    onboard estimate's laser pose ("estimate", default: the scan matcher keeps it to centimetres over
    the 96 m of ``hallways``, and the SLAM corrections that disagree with it move it), or from the
    SLAM-processed scans at the best particle's poses ("slam", the paper's GMapping map; measured
    less precise in flight: docs/results.md).

    The failsafes (module docstring): ``failsafe`` on or off, ``failsafe_laser_timeout_s`` and
    ``failsafe_min_returns`` (the laser is gone), ``failsafe_hold_s`` (hold before landing),
    ``failsafe_descent_mps`` (the landing's descent), ``slam_stall_timeout_s`` (SLAM stalled or late
    beyond its latency)."""

    # Inside the cost map's inflation, so a path through a 0.9 m door (0.45 m to each jamb) does not trigger it.
    reactive: ReactiveConfig = field(default_factory=lambda: ReactiveConfig(safety_radius_m=0.30))
    planning_rate_hz: float = 1.0
    planning_latency: LatencyConfig = field(default_factory=lambda: LatencyConfig("fixed", 0.2))
    height_m: float = 1.0
    cruise_speed_mps: float = 0.5
    goal_radius_m: float = 0.4
    waypoint_radius_m: float = 0.3
    lateral_accel_max_mps2: float = 0.3
    goal_snap_m: float = 1.0
    goal_skip_failures: int = 30
    lost_std_m: float = 0.5
    lost_failed_scans: int = 80
    reactive_hold_s: float = 1.0
    map_source: str = "estimate"
    map_every_scans: int = 10
    slow_clearance_m: float = 0.4
    slow_speed_mps: float = 0.15
    # Issue 23: the reactive check against the motion (planning/reactive.py check_motion; "radius": the
    # plain radius check), how far a vehicle that came too close backs off, and the path follower's limits
    # in tight places (control/reference.py): lead on the vehicle, heading rate, turning before moving.
    reactive_check: str = "motion"
    reactive_backoff_m: float = 0.1
    reference_lead_m: float = 0.3
    yaw_rate_max_radps: float = 1.0
    turn_first_rad: float = 1.0
    brake_mps2: float = 0.3
    look_around_m: float = 1.5
    failsafe: bool = True
    failsafe_laser_timeout_s: float = 0.5
    failsafe_min_returns: int = 20
    failsafe_hold_s: float = 3.0
    failsafe_descent_mps: float = 0.3
    slam_stall_timeout_s: float = 3.0
    # A back-off goes to where the scan is clearest (reactive.backoff_step; False: along sidestep_body, as
    # before), and a stop in its way ends it; the follower faces the path's direction over its next
    # face_lookahead_m (0: the tangent of the segment it is on, which may be millimetres long).
    backoff_clearest: bool = True
    face_lookahead_m: float = 0.2

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_bool(n, "failsafe", self.failsafe)
        check_number(n, "failsafe_laser_timeout_s", self.failsafe_laser_timeout_s, 0.0, 60.0, lo_open=True)
        check_int(n, "failsafe_min_returns", self.failsafe_min_returns, 1, 100_000)
        check_number(n, "failsafe_hold_s", self.failsafe_hold_s, 0.0, 600.0)
        check_number(n, "failsafe_descent_mps", self.failsafe_descent_mps, 0.05, 1.0)
        check_number(n, "slam_stall_timeout_s", self.slam_stall_timeout_s, 0.0, 600.0, lo_open=True)
        if self.map_source not in ("estimate", "slam"):
            raise ConfigError(f"MissionConfig.map_source = {self.map_source!r}: must be 'estimate' or 'slam'")
        if not isinstance(self.map_every_scans, int) or self.map_every_scans < 1:
            raise ConfigError(f"MissionConfig.map_every_scans = {self.map_every_scans!r}: must be an integer >= 1")
        for name in (
            "planning_rate_hz",
            "height_m",
            "cruise_speed_mps",
            "goal_radius_m",
            "waypoint_radius_m",
            "lateral_accel_max_mps2",
            "lost_std_m",
            "slow_clearance_m",
            "slow_speed_mps",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ConfigError(f"MissionConfig.{name} = {v!r}: must be a positive number")
        if not isinstance(self.goal_skip_failures, int) or self.goal_skip_failures < 1:
            raise ConfigError(
                f"MissionConfig.goal_skip_failures = {self.goal_skip_failures!r}: must be an integer >= 1"
            )
        if not (math.isfinite(self.goal_snap_m) and self.goal_snap_m >= 0.0):
            raise ConfigError(f"MissionConfig.goal_snap_m = {self.goal_snap_m!r}: must be a number >= 0")
        if not (math.isfinite(self.look_around_m) and self.look_around_m >= 0.0):
            raise ConfigError(f"MissionConfig.look_around_m = {self.look_around_m!r}: must be a number >= 0 (0: off)")
        if self.reactive_check not in ("motion", "radius"):
            raise ConfigError(f"MissionConfig.reactive_check = {self.reactive_check!r}: must be 'motion' or 'radius'")
        for name in ("reference_lead_m", "yaw_rate_max_radps", "turn_first_rad", "brake_mps2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0.0):
                raise ConfigError(f"MissionConfig.{name} = {v!r}: must be a positive number (.inf: off)")
        if not (isinstance(self.face_lookahead_m, (int, float)) and math.isfinite(self.face_lookahead_m)) or (
            self.face_lookahead_m < 0.0
        ):
            raise ConfigError(
                f"MissionConfig.face_lookahead_m = {self.face_lookahead_m!r}: must be a number >= 0 (0: off)"
            )
        if not isinstance(self.backoff_clearest, bool):
            raise ConfigError(f"MissionConfig.backoff_clearest = {self.backoff_clearest!r}: must be true or false")
        if not (math.isfinite(self.reactive_backoff_m) and self.reactive_backoff_m >= 0.0):
            raise ConfigError(f"MissionConfig.reactive_backoff_m = {self.reactive_backoff_m!r}: must be a number >= 0")
        if not isinstance(self.lost_failed_scans, int) or self.lost_failed_scans < 1:
            raise ConfigError(f"MissionConfig.lost_failed_scans = {self.lost_failed_scans!r}: must be an integer >= 1")


def _rest_of_path(xy: FloatArray, here: FloatArray, within_m: float = 1.0) -> FloatArray:
    """The path (K, 2) from its point nearest ``here`` on, when ``here`` is within ``within_m`` of it (a kept
    plan taken up again after a stop: flying it from its start would turn the vehicle back), else all of it."""
    if xy.shape[0] < 2:
        return xy
    a, b = xy[:-1], xy[1:]
    ab = b - a
    u = np.clip(np.sum((here - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0.0, 1.0)
    near = a + u[:, None] * ab
    d = np.hypot(near[:, 0] - here[0], near[:, 1] - here[1])
    k = int(np.argmin(d))
    if d[k] > within_m:
        return xy
    return np.vstack([near[k], xy[k + 1 :]])


class MapBuilder:
    """The planner's occupancy grid from the SLAM-processed scans at their SLAM poses."""

    def __init__(self, cfg: GridConfig, origin_xy_m: tuple[float, float], rebuild_shift_m: float) -> None:
        self.cfg = cfg
        self.origin = origin_xy_m
        self.rebuild_shift_m = rebuild_shift_m
        self.grid = OccupancyGrid(cfg, origin_xy_m)
        self._poses: list[FloatArray] = []
        self.rebuilds = 0
        self.version = 0

    def update(self, scans: ScanRows, poses_xyt: FloatArray) -> None:
        """Bring the grid up to date with ``scans[:len(poses)]`` at ``poses_xyt`` (K, 3)."""
        k_old = len(self._poses)
        k = poses_xyt.shape[0]
        if k_old:
            shift = np.hypot(*(poses_xyt[:k_old, :2] - np.asarray(self._poses)[:, :2]).T)
            if float(shift.max()) > self.rebuild_shift_m:
                self.grid = OccupancyGrid(self.cfg, self.origin)
                self._poses = []
                k_old = 0
                self.rebuilds += 1
        for i in range(k_old, k):
            scan, roll, pitch = scans[i]
            self.grid.insert_laser_scan(poses_xyt[i], scan, roll, pitch)
            self._poses.append(poses_xyt[i].copy())
        if k > k_old or k_old == 0:
            self.version += 1


@dataclass
class MissionLog:
    """What the high level did, for plots and metrics."""

    goals_xyt: list[FloatArray] = field(default_factory=list)
    goal_t_s: list[float] = field(default_factory=list)
    plans: list[Plan] = field(default_factory=list)
    plan_t_s: list[float] = field(default_factory=list)
    corrections: list[CorrectionResult] = field(default_factory=list)
    correction_t_s: list[float] = field(default_factory=list)
    planning_compute_s: list[float] = field(default_factory=list)
    corrections_skipped: int = 0
    corrections_refused: int = 0  # implausible: more than the odometry can have drifted (SlamConfig.refuse_*)
    slam_disagreement_m: list[float] = field(default_factory=list)
    # Each SLAM result: (stamp s, best particle pose (3,), graph pose (3,) or None, odometry-alone pose or None).
    slam_results: list[tuple[float, FloatArray, FloatArray | None, FloatArray | None]] = field(default_factory=list)
    loops_closed: int = 0
    reactive_stops: int = 0
    reactive_backoffs: int = 0
    reactive_backoffs_ended: int = 0  # back-offs ended early by a stop in their way
    look_arounds: int = 0
    decisions: int = 0
    skipped_goals: list[tuple[int, str]] = field(default_factory=list)  # (operator goal index, why)
    last_reason: str = ""
    last_goals: tuple[Any, ...] = ()


class Mission:
    """The onboard stack plus the high level; the simulator drives it (the ``Onboard`` protocol).

    ``goals_xy`` (K, 2): fly to these operator goals in turn (paper §6.1) instead of exploring;
    ``route_xyz`` (K, 3): fly this fixed route (no planning; SLAM and the map still run) and end
    when its last waypoint is reached.  ``faults``: the injected faults of the flight; the mission
    applies the ``slam_*`` kinds (:class:`~hoverfly.runtime.slam.SlamFaults`), the simulator the others.
    """

    def __init__(
        self,
        cfg: HoverflyConfig,
        model: LinearModel,
        start_xyz_yaw: tuple[float, float, float, float],
        goals_xy: FloatArray | None = None,
        seed: int = 0,
        max_duration_s: float = 600.0,
        route_xyz: FloatArray | None = None,
        faults: tuple[FaultSpec, ...] = (),
    ) -> None:
        self.cfg = cfg
        self.mcfg = cfg.mission
        m = self.mcfg
        sx, sy, _, syaw = start_xyz_yaw
        self._ref_cfg = PathReferenceConfig(
            cruise_speed_mps=m.cruise_speed_mps,
            waypoint_radius_m=m.waypoint_radius_m,
            lateral_accel_max_mps2=m.lateral_accel_max_mps2,
            max_lead_m=m.reference_lead_m,
            yaw_rate_max_radps=m.yaw_rate_max_radps,
            turn_first_rad=m.turn_first_rad,
            brake_mps2=m.brake_mps2,
            face_lookahead_m=m.face_lookahead_m,
        )
        hold = np.array([[sx, sy, m.height_m]])
        self.stack = OnboardStack(cfg, model, PathReference(hold, self._ref_cfg, syaw), start_xyz_yaw, 0.0)
        self.slam_cfg = dataclasses.replace(cfg.slam, rbpf=dataclasses.replace(cfg.slam.rbpf, seed=seed))
        sc = self.slam_cfg
        laser0 = self.stack.estimator.ekf.laser_pose_xyt()
        self.slam: SlamModule | SlamWorker | None = (
            make_slam(sc, laser0, SlamFaults.from_specs(faults)) if sc.enabled else None
        )
        self.map = MapBuilder(sc.grid, (float(laser0[0]), float(laser0[1])), sc.rebuild_shift_m)
        self.route = None if route_xyz is None else np.asarray(route_xyz, dtype=np.float64).reshape(-1, 3)
        if self.route is not None:
            self.stack.set_reference(PathReference(self.route, self._ref_cfg, syaw))
        self.explorer = Explorer(cfg.exploration, seed) if goals_xy is None and self.route is None else None
        self.goals_xy = None if goals_xy is None else np.asarray(goals_xy, dtype=np.float64).reshape(-1, 2)
        self._goal_i = 0
        self._goal_failures = 0
        self._disagreements: list[FloatArray] = []
        self._odometry_at: FloatArray | None = None  # the last SLAM result's odometry pose
        self._travel_since_correction_m = 0.0
        self._path_goal: tuple[float, float] | None = None
        self._costmap: Costmap | None = None
        self._plans: DelayedQueue[tuple[float, ExplorationDecision | Plan | str | None]] = DelayedQueue(
            self.mcfg.planning_latency
        )
        self._next_plan_s = 1.0  # let the first scans build a map
        self._hold_until_s = -1.0
        self._backing_off = False  # the hold is a back-off (moving), ended by a stop in its way
        self._backoff_dir = np.zeros(2)  # its direction (world, unit)
        self._hold_tried = False  # a back-off was tried during the present hold
        self._failed_run = 0
        self._scans_seen = 0
        self._looked_around: list[FloatArray] = []
        self.max_duration_s = max_duration_s
        self._seed = seed
        self.inbox: collections.deque[tuple[str, tuple[float, float] | None]] = collections.deque()
        self.operated = False  # set by the first operator command
        self.exploring = True
        self.held = False
        self._command_t_s = -math.inf  # plans made before the last operator command are stale
        self.ended: str = ""
        self.reason: str = ""
        self.t_s = 0.0
        self.log = MissionLog()
        # The failsafes (module docstring).
        self.failsafe = ""  # "" (none), "hold" or "land"
        self.failsafe_reason = ""
        self._failsafe_since_s = 0.0
        self._failsafe_resume: PathReference | None = None
        self._last_valid_scan_s = 0.0
        self._land_timeout_s = math.inf
        self.slam_state = "ok"  # "ok", "stalled", "late" or "lost" (see the module docstring)
        self.slam_results_stale = 0
        self._last_stale_t = -math.inf
        self.events: list[tuple[float, str, str]] = []
        self._events_new = 0  # events not yet drained to the flight log

    @property
    def landing(self) -> bool:
        """True while the failsafe lands the vehicle: a floor contact now is its touchdown, not a crash."""
        return self.failsafe == "land" and not self.ended

    def event(self, t: float, kind: str, reason: str) -> None:
        """Record a failsafe event (:data:`FAILSAFE_EVENTS`)."""
        self.events.append((t, kind, reason))

    def drain_events(self) -> list[tuple[float, str, str]]:
        """The events recorded since the last call (for the simulator's flight log)."""
        out = self.events[self._events_new :]
        self._events_new = len(self.events)
        return out

    @property
    def _map_from_estimate(self) -> bool:
        return self.slam is None or self.slam_state == "lost" or self.mcfg.map_source == "estimate"

    @property
    def queued_goals_xy(self) -> FloatArray:
        """The operator goals not visited yet (K, 2) m, the current one first."""
        return np.zeros((0, 2)) if self.goals_xy is None else self.goals_xy[self._goal_i :]

    @property
    def path_goal_xy(self) -> tuple[float, float] | None:
        """Where the path being flown leads (m), or None (hovering)."""
        return self._path_goal

    # --- sensors -------------------------------------------------------------------
    def on_imu(self, s: ImuSample) -> None:
        self.stack.on_imu(s)

    def on_attitude(self, a: AttitudeSample) -> None:
        self.stack.on_attitude(a)

    def on_scan(self, scan: LaserScan) -> None:
        st = self.stack
        st.on_scan(scan)
        self._scans_seen += 1
        ok = st.scan_log.ok[-1]
        self._failed_run = 0 if ok else self._failed_run + 1
        m = self.mcfg
        if np.count_nonzero(np.isfinite(scan.ranges_m)) >= m.failsafe_min_returns:
            self._last_valid_scan_s = scan.stamp_s
        roll, pitch = st.attitude_smoother.at(scan.stamp_s)
        if self.slam is not None and ok and self.slam_state != "lost":
            try:
                self.slam.offer(scan, st.scan_log.pose_xyt[-1], roll, pitch)
            except SlamWorkerError as e:
                self._slam_lost(scan.stamp_s, e)
        if ok and self._map_from_estimate and self._scans_seen % m.map_every_scans == 0:
            # The map at the onboard estimate's laser pose of the scan (corrected by SLAM when it disagrees).
            pose = st.estimator.laser_pose_at(scan.stamp_s)
            if pose is not None:
                self.map.grid.insert_laser_scan(pose, scan, roll, pitch)
                self.map.version += 1
        est = st.estimator.estimate()
        if m.reactive_check == "motion":
            c, s = math.cos(est.yaw_rad), math.sin(est.yaw_rad)
            vx, vy = float(est.velocity_mps[0]), float(est.velocity_mps[1])
            rc = m.reactive
            reach = math.hypot(vx, vy) * rc.stop_time_s + rc.stop_margin_m
            d = st.reference.ahead(est.position_m, reach)[:, :2] - est.position_m[:2]
            path = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
            ax, ay = float(est.acceleration_mps2[0]), float(est.acceleration_mps2[1])
            acc = np.array([c * ax + s * ay, -s * ax + c * ay])
            r = check_motion(scan, np.array([c * vx + s * vy, -s * vx + c * vy]), rc, path, acc)
        else:
            r = check_scan(scan, m.reactive)
        act = r.stop or r.too_close
        if act and (self.route is not None or self.failsafe):  # a failsafe holds or lands: no reactive moves
            self.log.reactive_stops += 1
        elif (
            r.stop
            and self._backing_off
            and scan.stamp_s <= self._hold_until_s
            and float(np.asarray(est.velocity_mps[:2]) @ self._backoff_dir) > 0.0
        ):
            # A back-off that runs into something in its way ends where it is: the hold's stops are not acted
            # on otherwise (office-5 seed 2, docs/planning.md).  Only while the vehicle moves the back-off's
            # way: the threats of what it backs away from (it may still drift towards it) are what it leaves.
            self._backing_off = False
            self.log.reactive_backoffs_ended += 1
            self._set_path(np.array([est.position_m[:2]]), est.yaw_rad, keep_speed=False)
        elif act and (
            scan.stamp_s > self._hold_until_s or (r.too_close and not self._backing_off and not self._hold_tried)
        ):
            in_hold = scan.stamp_s <= self._hold_until_s
            sb = np.zeros(2)
            if r.too_close:
                # Back away from what is too close, to reactive_backoff_m beyond the safety radius, to where the
                # scan is clearest (not along sidestep_body: that sees only the returns inside the radius).
                # Also once during a hold that is not a back-off: a vehicle held near a wall still drifts in.
                self._hold_tried = in_hold
                length = max(0.0, m.reactive.safety_radius_m + m.reactive_backoff_m - r.min_range_m)
                sb = backoff_step(scan, length) if m.backoff_clearest else r.sidestep_body * length
            if in_hold and not np.any(sb):
                # A hold stays where it was set (re-anchoring it where the vehicle got to crept into walls).
                return
            if not in_hold:
                self.log.reactive_stops += 1
                self._hold_tried = False
            self._hold_until_s = scan.stamp_s + m.reactive_hold_s
            hold = np.array(est.position_m[:2], dtype=np.float64)
            self._backing_off = bool(np.any(sb))
            if self._backing_off:
                c, s = math.cos(est.yaw_rad), math.sin(est.yaw_rad)
                step = np.array([c * sb[0] - s * sb[1], s * sb[0] + c * sb[1]])
                hold = hold + step
                self._backoff_dir = step / float(np.hypot(step[0], step[1]))
                self.log.reactive_backoffs += 1
            self._set_path(np.array([hold]), est.yaw_rad, keep_speed=False, face=not self._backing_off)
            self._path_goal = None
            self._next_plan_s = min(self._next_plan_s, scan.stamp_s)
            if in_hold:
                return
            if self.explorer is not None and r.stop:
                self.log.last_reason = self.explorer.report_blocked()
            if ok and self._map_from_estimate:
                # The planner must know what stopped the vehicle: this scan goes into its map now, as often
                # as it takes one return to mark a cell occupied that the map had as free as it can be.
                # Only its returns near the vehicle: the far ones may be the floor of a tilted scan plane.
                pose = st.estimator.laser_pose_at(scan.stamp_s)
                if pose is not None:
                    g = self.map.grid.cfg
                    lo = g.l_min if math.isfinite(g.l_min) else -10.0
                    near_m = r.min_range_m + m.reactive.safety_radius_m + 0.5
                    near = dataclasses.replace(scan, ranges_m=np.where(scan.ranges_m <= near_m, scan.ranges_m, np.nan))
                    for _ in range(max(1, math.ceil((logit(g.occ_threshold) - lo) / g.l_occ))):
                        self.map.grid.insert_laser_scan(pose, near, roll, pitch)
                    self.map.version += 1

    # --- control and the high level -------------------------------------------------
    def send(self, kind: str, xy_m: tuple[float, float] | None = None) -> None:
        """Queue an operator command (thread-safe; applied on the next control tick): "goal" (fly to
        ``xy_m`` after the goals queued, before exploring), "clear" (drop the queued goals), "explore" /
        "no-explore", "hold" (stop where it is) / "resume", "land" (end the mission).  Once sent one, the
        mission is operated: it no longer ends when its goals or frontiers run out, it hovers."""
        if kind not in OPERATOR_COMMANDS or (kind == "goal") != (xy_m is not None):
            raise ValueError(f"Mission.send({kind!r}, {xy_m!r}): kind one of {OPERATOR_COMMANDS}, xy_m only for goal")
        self.inbox.append((kind, xy_m))

    def _take_commands(self, t: float) -> None:
        while self.inbox:
            kind, xy = self.inbox.popleft()
            self.operated, self._command_t_s = True, t
            if kind == "land":
                self._end("landed", "landed by the operator")
            elif kind == "goal":
                g = np.array([xy], dtype=np.float64)
                self.goals_xy = g if self.goals_xy is None else np.vstack([self.goals_xy, g])
            elif kind == "clear" and self.goals_xy is not None:
                self.goals_xy, self._goal_failures = self.goals_xy[: self._goal_i], 0
            elif kind in ("explore", "no-explore"):
                self.exploring = kind == "explore"
                if self.exploring and self.explorer is None and self.route is None:
                    self.explorer = Explorer(self.cfg.exploration, self._seed)
            elif kind in ("hold", "resume"):
                self.held = kind == "hold"
            if kind in ("clear", "no-explore", "hold") and not self.ended:
                est = self.stack.estimator.estimate()
                self._set_path(np.array([est.position_m[:2]]), est.yaw_rad, keep_speed=False)
                self._path_goal = None
            self._next_plan_s = min(self._next_plan_s, t)

    def command(self, t: float) -> Command:
        self.t_s = t
        if self.inbox:
            self._take_commands(t)
        if self.slam is not None and self.slam_state != "lost":
            self._take_slam(t)
        for p in self._plans.pop_ready(t):
            self._apply_plan(p)
        if self.failsafe:
            pass  # no planning, and the route is not done: the failsafe flies the vehicle
        elif self.route is not None:
            if self.stack.reference.done and not self.ended:
                self._end("complete", "the last waypoint of the route was reached")
        elif t >= self._next_plan_s:
            self._next_plan_s = t + 1.0 / self.mcfg.planning_rate_hz
            self._plan(t)
        self._check_lost(t)
        return self.stack.command(t)

    # --- SLAM, and flying on without it ---------------------------------------------
    def _take_slam(self, t: float) -> None:
        """Apply the SLAM results released by ``t``; note when SLAM goes silent, late, back, or dies."""
        assert self.slam is not None
        m, delay = self.mcfg, self.slam_cfg.latency.delay_s
        try:
            for r in self.slam.ready(t):
                if t - r.stamp_s > delay + m.slam_stall_timeout_s:
                    # Stale: where the vehicle was that long ago; the onboard estimate knows better by now.
                    self.slam_results_stale += 1
                    self.log.corrections_skipped += 1
                    self._last_stale_t = t
                    if self.slam_state == "ok":
                        self.slam_state = "late"
                        self.event(t, "slam_late", f"a SLAM result came {t - r.stamp_s:.1f} s after its scan")
                    continue
                # Back to "ok" with a result on time, once no stale one came for the stall timeout (late and
                # timely results interleave while a latency spike's results come out).
                if self.slam_state != "ok" and t - self._last_stale_t >= m.slam_stall_timeout_s:
                    self.event(t, "slam_resumed", f"SLAM results on time again ({t - r.stamp_s:.1f} s after the scan)")
                    self.slam_state = "ok"
                self._apply_slam(r, t)
        except SlamWorkerError as e:
            self._slam_lost(t, e)
            return
        oldest = self.slam.oldest_unanswered_s()
        silent = oldest is not None and t - oldest > delay + m.slam_stall_timeout_s
        if silent and self.slam_state in ("ok", "late"):
            self.slam_state = "stalled"
            self.event(t, "slam_stalled", f"SLAM has not answered a scan of {t - (oldest or t):.1f} s ago")
        elif not silent and self.slam_state == "stalled":
            self.slam_state = "late"  # answering again: "ok" with the first result on time

    def _slam_lost(self, t: float, e: SlamWorkerError) -> None:
        """SLAM died: fly on the onboard estimate (no more corrections), the map from the estimate."""
        self.slam_state = "lost"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        self.event(t, "slam_lost", f"{first}; flying on the onboard estimate")
        assert self.slam is not None
        self.slam.close()

    def _apply_slam(self, r: SlamResult, t: float) -> None:
        assert self.slam is not None
        c = self.slam_cfg
        self.log.slam_results.append((r.stamp_s, r.pose_xyt, r.graph_pose_xyt, r.odometry_pose_xyt))
        self.log.loops_closed += int(r.loop_closed)
        if r.odometry_pose_xyt is not None:
            if self._odometry_at is not None:
                self._travel_since_correction_m += math.hypot(*(r.odometry_pose_xyt[:2] - self._odometry_at[:2]))
            self._odometry_at = r.odometry_pose_xyt
        if not c.apply_corrections:
            self.log.corrections_skipped += 1
        elif c.correction_source == "graph":
            self._apply_graph(r, t)
        else:
            self._apply_particle(r, t)
        if self.mcfg.map_source == "slam":
            self.map.update(self.slam.scans, self.slam.best_trajectory()[: r.index + 1])

    def _apply_graph(self, r: SlamResult, t: float) -> None:
        """The pose graph's pose of the scan as a correction, when a loop was closed lately (``r.graph``) and
        it matters (beyond ``apply_sigmas`` of its std and ``apply_min_*``) and is plausible (within
        ``refuse_margin_m`` + ``refuse_drift_per_m`` x the odometry's travel since the last correction:
        a larger jump is a wrong loop, refused).  Unlike a particle's, it is not weighed against the filter's
        covariance: the filter's drift model is calibrated in the ideal simulator, and under the realistic one
        it claims 1-3 cm while it is 0.2 m off (docs/slam.md, "The pose graph in flight")."""
        c = self.slam_cfg
        g = r.graph
        ekf_pose = self.stack.estimator.laser_pose_at(r.stamp_s)
        if g is None or ekf_pose is None:
            self.log.corrections_skipped += 1
            return
        d = g.pose_xyt - ekf_pose
        d[2] = wrap_angle(d[2])
        dist = math.hypot(float(d[0]), float(d[1]))
        self.log.slam_disagreement_m.append(dist)
        sxy = math.sqrt(max(float(g.cov[0, 0]), float(g.cov[1, 1])))
        sth = math.sqrt(float(g.cov[2, 2]))
        matters = dist > max(c.apply_sigmas * sxy, c.apply_min_xy_m) or abs(float(d[2])) > max(
            c.apply_sigmas * sth, c.apply_min_theta_rad
        )
        if not matters:
            self.log.corrections_skipped += 1
            return
        bound = c.refuse_margin_m + c.refuse_drift_per_m * self._travel_since_correction_m
        if dist > bound or abs(float(d[2])) > c.refuse_margin_theta_rad + c.refuse_drift_theta_per_m * (
            self._travel_since_correction_m
        ):
            self.log.corrections_refused += 1
            return
        pose, cov = g.pose_xyt, g.cov
        if not c.correct_heading:  # the position only: the filter keeps its own heading at the stamp
            pose = np.array([pose[0], pose[1], ekf_pose[2]])
            cov = cov.copy()
            cov[2, :] = cov[:, 2] = 0.0
            cov[2, 2] = max(float(self.stack.estimator.estimate().covariance[3, 3]), 1e-8)  # (x, y, z, yaw, ...)
        res = self.stack.correction(r.stamp_s, pose, cov)
        self.log.corrections.append(res)
        self.log.correction_t_s.append(t)
        if res.accepted:
            self._travel_since_correction_m = 0.0

    def _apply_particle(self, r: SlamResult, t: float) -> None:
        """The best particle's pose as a correction (``correction_source: particle``), the rule of
        :class:`~hoverfly.runtime.slam.SlamConfig`."""
        c = self.slam_cfg
        ekf_pose = self.stack.estimator.laser_pose_at(r.stamp_s)
        apply = ekf_pose is None
        if ekf_pose is not None:
            d = r.pose_xyt - ekf_pose
            d[2] = wrap_angle(d[2])
            sxy = math.sqrt(max(float(r.cov[0, 0]), float(r.cov[1, 1])))
            sth = math.sqrt(float(r.cov[2, 2]))
            self.log.slam_disagreement_m.append(math.hypot(float(d[0]), float(d[1])))
            disagree = math.hypot(float(d[0]), float(d[1])) > max(c.apply_sigmas * sxy, c.apply_min_xy_m) or abs(
                float(d[2])
            ) > max(c.apply_sigmas * sth, c.apply_min_theta_rad)
            # Drift is persistent and smooth; a wrong particle or a wrong loop closure jumps.  Apply only
            # after apply_persistence disagreeing results in a row that agree with each other.
            # And only when SLAM is the more certain of the two: the correction replaces the filter's pose.
            est_cov = self.stack.estimator.estimate().covariance
            more_certain = float(r.cov[0, 0] + r.cov[1, 1]) < float(est_cov[0, 0] + est_cov[1, 1])
            disagree = disagree and more_certain
            self._disagreements = [*self._disagreements, d] if disagree else []
            recent = np.array(self._disagreements[-c.apply_persistence :])
            apply = len(recent) >= c.apply_persistence and bool(
                np.all(np.hypot(*(recent[:, :2] - recent[:, :2].mean(axis=0)).T) < c.apply_consistency_m)
            )
            if apply:
                self._disagreements = []
        if apply:
            res = self.stack.correction(r.stamp_s, r.pose_xyt, r.cov)
            self.log.corrections.append(res)
            self.log.correction_t_s.append(t)
        else:
            self.log.corrections_skipped += 1

    def _pose_cov(self) -> tuple[FloatArray, FloatArray]:
        est = self.stack.estimator.estimate()
        pose = np.array([est.position_m[0], est.position_m[1], est.yaw_rad])
        idx = np.array([0, 1, 3])
        return pose, np.asarray(est.covariance[np.ix_(idx, idx)], dtype=np.float64)

    def _plan(self, t: float) -> None:
        if self.ended or self.held or self.failsafe or self.map.grid.shape[0] == 0:
            return
        pose, cov = self._pose_cov()
        w = time.perf_counter()
        decision: ExplorationDecision | Plan | str | None = None
        goals_left = self.goals_xy is not None and self._goal_i < len(self.goals_xy)
        if self.explorer is not None and self.exploring and not goals_left:
            # The current path is tested on the decision's cost map (_apply_plan): a windowed one must cover it.
            keep = self.stack.reference.waypoints_m[:, :2]
            decision = self.explorer.update(self.map.grid, pose, cov, t, keep_xy_m=keep)
        elif self.goals_xy is not None:
            decision = self._goal_plan(pose)
        compute = time.perf_counter() - w
        self.log.planning_compute_s.append(compute)
        self.log.decisions += 1
        self._plans.push(t, (t, decision), compute)

    def _goal_plan(self, pose: FloatArray) -> Plan | str | None:
        """A plan to the current operator goal.  A goal in a lethal cell of the map (a wall drawn there, or
        a phantom cell the vehicle has not yet flown close enough to clear) is moved to the nearest cell
        within ``goal_snap_m`` that the vehicle can reach; reaching that counts as visiting it.  A goal
        that stays unplannable for ``goal_skip_failures`` updates is skipped (noted in the log), so one
        bad goal does not stop the tour."""
        assert self.goals_xy is not None
        m = self.mcfg
        cm = build_costmap(as_view(self.map.grid), self.cfg.exploration.costmap)
        self._costmap = cm
        esc = self.cfg.exploration.planner.escape_radius_m
        target = None
        while self._goal_i < len(self.goals_xy):
            goal = self.goals_xy[self._goal_i]
            target = nearest_reachable(cm, pose[:2], goal, m.goal_snap_m, esc)
            near = math.dist(pose[:2], goal) < m.goal_radius_m
            if not near and target is not None:
                near = math.dist(pose[:2], target) < m.goal_radius_m
            if not near:
                break
            self._goal_i += 1
            self._goal_failures = 0
        if self._goal_i >= len(self.goals_xy):
            return None if self.operated else "every goal was visited"
        goal = self.goals_xy[self._goal_i]
        p, why = try_plan(cm, pose[:2], goal if target is None else target, self.cfg.exploration.planner)
        if p is None:
            self._goal_failures += 1
            if self._goal_failures >= m.goal_skip_failures:
                self.log.skipped_goals.append((self._goal_i, str(why)))
                self._goal_i += 1
                self._goal_failures = 0
        else:
            self._goal_failures = 0
        return p

    def _apply_plan(self, item: tuple[float, ExplorationDecision | Plan | str | None]) -> None:
        t_made, d = item
        if self.ended or self.failsafe or t_made < self._command_t_s:
            return
        if isinstance(d, str):
            self._end("complete", d)
            return
        costmap = self._costmap
        if isinstance(d, ExplorationDecision):
            self.log.last_reason = d.reason
            self.log.last_goals = d.goals
            if d.done:
                if self.operated:  # hover for the operator's next command
                    self.exploring = False
                    return
                if self._look_around():
                    return
                self._end("complete", d.reason)
                return
            goal = d.goal_xyt
            p = d.plan
            costmap = d.costmap
            if costmap is not None:
                self._costmap = costmap
        else:
            p = d
            goal = None if p is None else np.array([*p.goal_xy, math.nan])
        if p is None or self.held or self.t_s < self._hold_until_s:
            return
        # Keep flying the current path while it leads to the same goal and stays clear on the new cost
        # map: replacing it every second would restart the reference from rest each time.
        if (
            goal is not None
            and self._path_goal is not None
            and math.dist(goal[:2], self._path_goal) < self.mcfg.goal_radius_m
            and not self.stack.reference.done
            and costmap is not None
            and np.all(np.isfinite(costmap.cost_at(self.stack.reference.waypoints_m[:, :2])))
        ):
            return
        self._path_goal = None if goal is None else (float(goal[0]), float(goal[1]))
        if goal is not None and (not self.log.goals_xyt or not np.allclose(goal[:2], self.log.goals_xyt[-1][:2])):
            self.log.goals_xyt.append(np.asarray(goal, dtype=np.float64))
            self.log.goal_t_s.append(t_made)
        self.log.plans.append(p)
        self.log.plan_t_s.append(t_made)
        yaw = float(goal[2]) if goal is not None and math.isfinite(goal[2]) else None
        self._set_path(_rest_of_path(p.waypoints_xy, self.stack.estimator.estimate().position_m[:2]), yaw)

    def _look_around(self) -> bool:
        """Before an exploration ends, turn once in place (unless done within ``look_around_m`` of here): a
        door that a phantom cell closed behind the vehicle clears once the laser sees through it again.
        Returns whether it started the turn (the explorer then confirms the end anew)."""
        m = self.mcfg
        est = self.stack.estimator.estimate()
        here = np.asarray(est.position_m[:2], dtype=np.float64)
        if self.explorer is None or m.look_around_m <= 0.0:
            return False
        if any(math.dist(here, p) < m.look_around_m for p in self._looked_around):
            return False
        self._looked_around.append(here.copy())
        self.log.look_arounds += 1
        wp = np.array([[here[0], here[1], m.height_m]])
        self.stack.set_reference(PathReference(wp, self._ref_cfg, est.yaw_rad, 0.0, None, 2.0 * math.pi))
        self._path_goal = None
        self.explorer.reopen()
        return True

    def _set_path(self, xy: FloatArray, yaw_rad: float | None, keep_speed: bool = True, face: bool = True) -> None:
        """Fly ``xy`` (K, 2) from where the vehicle is; ``face``: facing the path (turning first), else keeping
        the heading (a back-off: it stays inside the laser's span, and turning first to face it let the
        vehicle drift into what it was backing off from, ``lab-1`` seed 2, docs/planning.md)."""
        est = self.stack.estimator.estimate()
        wp = np.column_stack([xy, np.full(len(xy), self.mcfg.height_m)])
        # Start from where the vehicle is, so the reference does not jump back along the old path.
        wp = np.vstack([[est.position_m[0], est.position_m[1], self.mcfg.height_m], wp])
        # Only the part of the current velocity along the new path's first leg carries over (a goal
        # switch near a door would otherwise carry the vehicle sideways into the jamb).
        leg = wp[1, :2] - wp[0, :2] if len(wp) > 1 else np.zeros(2)
        n = float(np.hypot(leg[0], leg[1]))
        v_along = float(est.velocity_mps[:2] @ leg) / n if n > 1e-9 else 0.0
        v0 = min(max(v_along, 0.0), self.mcfg.cruise_speed_mps)
        caps = self._clearance_caps(wp[:, :2])
        cfg = self._ref_cfg if face else dataclasses.replace(self._ref_cfg, face_motion=False)
        self.stack.set_reference(PathReference(wp, cfg, est.yaw_rad, v0 if keep_speed else 0.0, caps))

    def _clearance_caps(self, xy: FloatArray) -> FloatArray | None:
        """Speed caps (K,) at path points from the cost map's obstacle distance: cruise speed from
        ``slow_clearance_m`` of free space beyond the vehicle's radius, down to ``slow_speed_mps`` at none
        (a 0.9 m door leaves 0.17 m: about 0.2 m/s)."""
        cm = self._costmap
        if cm is None:
            return None
        m = self.mcfg
        rc = np.atleast_2d(cm.world_to_cell(xy))
        ok = cm.in_bounds(rc)
        d = np.full(len(xy), np.inf)
        d[ok] = cm.distance_m[rc[ok, 0], rc[ok, 1]]
        free = np.clip((d - self.cfg.sim.vehicle.radius_m) / m.slow_clearance_m, 0.0, 1.0)
        return np.asarray(np.maximum(m.cruise_speed_mps * free, m.slow_speed_mps), dtype=np.float64)

    def _lost_reason(self, t: float) -> str:
        """Why the estimate is lost or the laser gone now ("" if neither)."""
        m = self.mcfg
        if m.failsafe and t - self._last_valid_scan_s > m.failsafe_laser_timeout_s:
            return f"laser gone: no scan with {m.failsafe_min_returns} returns for {t - self._last_valid_scan_s:.1f} s"
        if self._failed_run >= m.lost_failed_scans:
            return f"estimate lost: {self._failed_run} consecutive scans failed to match"
        est = self.stack.estimator.estimate()
        std = math.sqrt(max(float(est.covariance[0, 0]), float(est.covariance[1, 1])))
        if std > m.lost_std_m:
            return f"estimate lost: the onboard position std reached {std:.2f} m > lost_std_m {m.lost_std_m}"
        return ""

    def _check_lost(self, t: float) -> None:
        if self.ended:
            return
        m = self.mcfg
        why = self._lost_reason(t)
        if not m.failsafe:
            if why:
                self._end("lost", why.partition(": ")[2])
        elif not self.failsafe:
            if why:
                self._failsafe_hold(t, why)
        elif self.failsafe == "hold":
            if not why:
                self._failsafe_clear(t)
            elif t - self._failsafe_since_s >= m.failsafe_hold_s:
                self._failsafe_land(t, why)
        elif t - self._failsafe_since_s > self._land_timeout_s:
            self._end("landed_failsafe", f"{self.failsafe_reason}; no touchdown within {self._land_timeout_s:.0f} s")
        if not self.ended and t >= self.max_duration_s:
            self._end("timeout", f"the mission reached its maximum duration of {self.max_duration_s:.0f} s")

    def _failsafe_hold(self, t: float, why: str) -> None:
        """Hold where the estimate says the vehicle is; keep what it was flying, to resume it."""
        self.failsafe, self.failsafe_reason, self._failsafe_since_s = "hold", why, t
        self._failsafe_resume = self.stack.reference
        est = self.stack.estimator.estimate()
        self._set_path(np.array([est.position_m[:2]]), est.yaw_rad, keep_speed=False)
        self.event(t, "failsafe_hold", why)

    def _failsafe_clear(self, t: float) -> None:
        """Every condition cleared during the hold: fly on from where the vehicle is, from rest."""
        self.event(t, "failsafe_resume", f"cleared after {t - self._failsafe_since_s:.1f} s ({self.failsafe_reason})")
        self.failsafe = ""
        ref = self._failsafe_resume
        self._failsafe_resume = None
        if ref is not None:
            ref.restart_from_rest()
            self.stack.set_reference(ref)
        self._next_plan_s = min(self._next_plan_s, t)

    def _failsafe_land(self, t: float, why: str) -> None:
        """Descend where the vehicle is, at failsafe_descent_mps, until the floor (the simulator's contact)."""
        m = self.mcfg
        self.failsafe, self._failsafe_since_s = "land", t
        self._failsafe_resume = None
        est = self.stack.estimator.estimate()
        x, y, z = (float(v) for v in est.position_m)
        wp = np.array([[x, y, z], [x, y, -LAND_BELOW_M]])
        cfg = dataclasses.replace(self._ref_cfg, cruise_speed_mps=m.failsafe_descent_mps)
        self.stack.set_reference(PathReference(wp, cfg, est.yaw_rad))
        self._path_goal = None
        self._land_timeout_s = (max(z, 0.0) + LAND_BELOW_M) / m.failsafe_descent_mps + 5.0
        self.event(t, "failsafe_land", f"not cleared within failsafe_hold_s {m.failsafe_hold_s:g} s: {why}")

    def touchdown(self, t: float, speed_mps: float) -> None:
        """The floor contact of a failsafe landing (the harness tells): the mission ends ``landed_failsafe``."""
        self.event(t, "touchdown", f"touched the floor at {speed_mps:.2f} m/s")
        if not self.ended:
            self.ended, self.reason = "landed_failsafe", f"landed by the failsafe: {self.failsafe_reason}"

    def _end(self, how: str, reason: str) -> None:
        if not self.ended:
            self.ended, self.reason = how, reason
            est = self.stack.estimator.estimate()
            self._set_path(np.array([est.position_m[:2]]), est.yaw_rad, keep_speed=False)

    def stop(self) -> bool:
        """For the simulator's ``stop_when``: the mission has ended."""
        return bool(self.ended)
