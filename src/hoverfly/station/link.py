"""The simulated vehicle's side of the station protocol: a mission flying in its own thread.

:class:`SimVehicle` flies :func:`hoverfly.harness.run_mission` in a thread.  The simulator drives a
:class:`_Tap` instead of the mission: it passes every sensor message and command request on, paces
the flight to ``speed`` simulated seconds per wall second, and at most ``telemetry_rate_hz`` times a
wall second turns the mission's state into protocol messages (:mod:`hoverfly.station.protocol`) that
it puts in a bounded queue without waiting: a full queue (a dead or slow station) drops them, and the
flight goes on.  A dropped map update or trail is not lost: its tiles and points stay unsent and go
with the next one.  Operator commands go the other way through :meth:`Mission.send`, whose inbox the
mission empties on its next control tick.
"""

from __future__ import annotations

import collections
import math
import queue
import threading
import time
import traceback
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.config import HoverflyConfig
from hoverfly.control.model import LinearModel
from hoverfly.harness import run_mission
from hoverfly.mapping.grid import OccupancyGrid
from hoverfly.messages import LaserScan
from hoverfly.runtime.mission import Mission
from hoverfly.runtime.slam import SlamWorker
from hoverfly.station import protocol as P
from hoverfly.validation import ConfigError, check_number
from hoverfly.world.model import World

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LinkConfig:
    """The vehicle link: ``speed`` simulated seconds per wall second (0: as fast as the computer flies
    it); telemetry at most ``telemetry_rate_hz`` and map updates at most ``map_rate_hz`` per wall
    second; every ``scan_stride``-th beam of the scan is sent; trail points ``trail_spacing_m`` apart;
    at most ``queue_size`` messages wait for the station."""

    speed: float = 1.0
    telemetry_rate_hz: float = 10.0
    map_rate_hz: float = 2.0
    scan_stride: int = 2
    trail_spacing_m: float = 0.05
    queue_size: int = 256

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_number(n, "speed", self.speed, 0.0, 1000.0)
        check_number(n, "telemetry_rate_hz", self.telemetry_rate_hz, 0.0, 1000.0, lo_open=True)
        check_number(n, "map_rate_hz", self.map_rate_hz, 0.0, 1000.0, lo_open=True)
        check_number(n, "trail_spacing_m", self.trail_spacing_m, 0.0, 10.0, lo_open=True)
        for name in ("scan_stride", "queue_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"{n}.{name} = {v!r}: must be an integer >= 1")


def scan_points_world(
    scan: LaserScan, laser_xyt: FloatArray, z_m: float, roll_rad: float, pitch_rad: float, stride: int
) -> FloatArray:
    """World points (N, 3) m of every ``stride``-th valid planar beam of ``scan`` taken from the laser
    pose ``laser_xyt`` (3,) at height ``z_m``, its plane tilted by roll and pitch (body = laser axes)."""
    r = np.asarray(scan.ranges_m[::stride], dtype=np.float64)
    a = scan.angle_min_rad + scan.angle_increment_rad * np.arange(0, scan.ranges_m.shape[0], stride)
    ok = np.isfinite(r) & (r > scan.range_min_m) & (r < 0.99 * scan.range_max_m) & ~scan.deflected_mask[::stride]
    r, a = r[ok], a[ok]
    p = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)])
    cr, sr, cp, sp = math.cos(roll_rad), math.sin(roll_rad), math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(float(laser_xyt[2])), math.sin(float(laser_xyt[2]))
    # R = Rz(yaw) Ry(pitch) Rx(roll), the body's attitude.
    rot = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    out = (rot @ p).T
    out += np.array([float(laser_xyt[0]), float(laser_xyt[1]), z_m])
    return np.asarray(out, dtype=np.float64)


def _xy(a: Any) -> tuple[float, float]:
    return (round(float(a[0]), 3), round(float(a[1]), 3))


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


class _Tap:
    """What the simulator drives: the mission, watched and paced (module docstring)."""

    def __init__(self, link: SimVehicle, mission: Mission) -> None:
        self.link = link
        self.m = mission
        self.cfg = link.link_cfg
        self.on_imu: Any = mission.on_imu
        self.on_attitude: Any = mission.on_attitude
        self._wall0: float | None = None
        self._t0 = 0.0
        self._next_telemetry = 0.0
        self._next_map = 0.0
        self._scan: LaserScan | None = None
        self._scan_wall_s = 0.0
        self._grid: OccupancyGrid | None = None
        self._sent_tiles: dict[tuple[int, int], Any] = {}
        self._map_seq = 0
        self._trail_i = 0  # next estimate-log row to look at
        self._trail_n = 0  # trail points sent
        self._trail_last: tuple[float, float] | None = None
        self._rtf: collections.deque[tuple[float, float]] = collections.deque(maxlen=64)
        self._last_plan: P.PlanView | None = None

    @property
    def landing(self) -> bool:
        """The mission's: a failsafe landing's floor contact is a touchdown (hoverfly.sim.simulate)."""
        return self.m.landing

    def drain_events(self) -> list[tuple[float, str, str]]:
        return self.m.drain_events()

    def on_scan(self, scan: LaserScan) -> None:
        wall = time.time()  # the scan-to-screen latency starts here, before the stack works on it
        self.m.on_scan(scan)
        self._scan, self._scan_wall_s = scan, wall

    def command(self, t: float) -> Any:
        cmd = self.m.command(t)
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0, self._t0 = now, t
        speed = self.cfg.speed
        if speed > 0.0:
            ahead = self._wall0 + (t - self._t0) / speed - now
            if ahead > 0.002:
                time.sleep(ahead)
                now = time.perf_counter()
        if now >= self._next_telemetry or self.link.stop_requested:
            self._next_telemetry = now + 1.0 / self.cfg.telemetry_rate_hz
            self._rtf.append((now, t))
            c0 = time.thread_time()
            self.publish(t, now >= self._next_map)
            if now >= self._next_map:
                self._next_map = now + 1.0 / self.cfg.map_rate_hz
            self.link.publish_s += time.thread_time() - c0
        if self.link.stop_requested and not self.m.ended:
            self.m.send("land")
        return cmd

    # --- telemetry ----------------------------------------------------------------------------------
    def publish(self, t: float, with_map: bool) -> None:
        mid = self.link.mission_id
        m = self.m
        if with_map:
            self._publish_map(t)
        self._publish_trail()
        est = m.stack.estimator.estimate()
        c = est.covariance
        put = self.link.put
        put(
            P.VehicleState(
                mid,
                round(t, 3),
                (
                    round(float(est.position_m[0]), 3),
                    round(float(est.position_m[1]), 3),
                    round(float(est.position_m[2]), 3),
                ),
                round(float(est.yaw_rad), 4),
                tuple(round(float(v), 3) for v in est.velocity_mps),  # type: ignore[arg-type]
                (float(c[0, 0]), float(c[0, 1]), float(c[1, 1])),
                math.sqrt(max(float(c[3, 3]), 0.0)),
            )
        )
        if self._scan is not None:
            self._publish_scan(mid)
        plan = self._plan_view(mid, t)
        same = replace(plan, t_s=0.0)
        if same != self._last_plan and put(plan):  # the plan only when it changed
            self._last_plan = same
        put(self._status(mid, t))

    def _publish_scan(self, mid: int) -> None:
        scan = self._scan
        assert scan is not None
        self._scan = None  # each scan once
        st = self.m.stack
        pose = st.estimator.laser_pose_at(scan.stamp_s)
        if pose is None:
            return
        roll, pitch = st.attitude_smoother.at(scan.stamp_s)
        z = float(st.estimator.estimate().position_m[2]) + st.cfg.sim.laser.offset_body_m[2]
        pts = scan_points_world(scan, pose, z, roll, pitch, self.cfg.scan_stride)
        ok = bool(st.scan_log.ok[-1]) if st.scan_log.ok else False
        self.link.put(
            P.ScanView(
                mid,
                round(scan.stamp_s, 3),
                self._scan_wall_s,
                ok,
                (round(float(pose[0]), 3), round(float(pose[1]), 3), round(float(pose[2]), 4)),
                P.encode_points(pts, (float(pose[0]), float(pose[1]))),
            )
        )

    def _publish_map(self, t: float) -> None:
        grid = self.m.map.grid
        reset = grid is not self._grid
        if reset:
            self._grid, self._sent_tiles = grid, {}
        if grid.shape == (0, 0):
            return
        tiles = grid.tiles()
        changed = [(k, a) for k, a in tiles.items() if self._sent_tiles.get(k) is not a]
        if not changed and not reset:
            return
        msg = P.MapUpdate(
            self.link.mission_id,
            self._map_seq,
            round(t, 3),
            tuple(round(v, 3) for v in grid.extent_xy_m()),  # type: ignore[arg-type]
            tuple(P.encode_tile(k[0], k[1], a) for k, a in changed),
            reset,
        )
        if self.link.put(msg):
            self._map_seq += 1
            self._sent_tiles.update(changed)
        elif reset:
            self._grid = None  # send the reset again

    def _publish_trail(self) -> None:
        log = self.m.stack.log
        n = len(log.position_m)
        new: list[tuple[float, float]] = []
        last = self._trail_last
        sp = self.cfg.trail_spacing_m
        for i in range(self._trail_i, n):
            p = log.position_m[i]
            if last is None or math.hypot(p[0] - last[0], p[1] - last[1]) >= sp:
                last = _xy(p)
                new.append(last)
        if not new:
            self._trail_i = n
        elif self.link.put(P.Trail(self.link.mission_id, self._trail_n, tuple(new))):
            self._trail_i, self._trail_n, self._trail_last = n, self._trail_n + len(new), last

    def _plan_view(self, mid: int, t: float) -> P.PlanView:
        m = self.m
        wp = m.stack.reference.waypoints_m
        goal = m.path_goal_xy
        frontiers = tuple(
            P.Frontier(
                _xy(g.region_centroid_xy),
                int(g.region_size_cells),
                (*_xy(g.pose_xyt), round(float(g.pose_xyt[2]), 4)),
                round(float(g.score), 4),
            )
            for g in m.log.last_goals
            if hasattr(g, "region_centroid_xy")
        )
        return P.PlanView(
            mid,
            round(t, 3),
            tuple(_xy(p) for p in wp[:, :2]),
            None if goal is None else _xy(goal),
            tuple(_xy(g) for g in m.queued_goals_xy),
            frontiers,
        )

    def _status(self, mid: int, t: float) -> P.Status:
        m = self.m
        st = m.stack
        queued = len(m.queued_goals_xy)
        if m.ended:
            mode = "ended"
        elif m.held:
            mode = "holding"
        elif queued:
            n = 0 if m.goals_xy is None else len(m.goals_xy)
            mode = f"goal {n - queued + 1} of {n}"
        elif m.explorer is not None and m.exploring:
            mode = "exploring"
        else:
            mode = "hovering"
        slam = m.slam
        where = "off" if slam is None else ("worker" if isinstance(slam, SlamWorker) else "inline")
        lat = slam.latency_s if slam is not None else []
        ok_log = st.scan_log.ok
        run = 0
        for ok in reversed(ok_log):
            if ok:
                break
            run += 1
            if run >= 1000:
                break
        faults = [f"operator goal {i + 1} skipped: {why}" for i, why in m.log.skipped_goals]
        if m.ended in ("collision", "lost", "landed_failsafe"):
            faults.append(f"{m.ended}: {m.reason}")
        if self.link.dropped:
            faults.append(f"{self.link.dropped} telemetry messages dropped (station queue full)")
        rtf = None
        if len(self._rtf) >= 2:
            (w0, t0), (w1, t1) = self._rtf[0], self._rtf[-1]
            rtf = round((t1 - t0) / (w1 - w0), 3) if w1 > w0 else None
        dis = m.log.slam_disagreement_m
        return P.Status(
            mid,
            round(t, 3),
            mode,
            m.ended,
            m.reason,
            m.exploring and m.explorer is not None,
            m.held,
            where,
            0 if slam is None else len(slam.scans),
            round(lat[-1], 3) if lat else None,
            len(m.log.corrections),
            m.log.corrections_skipped,
            round(dis[-1], 4) if dis else None,
            st.counters.matches_ok,
            st.counters.matches_failed,
            run,
            m.log.reactive_stops,
            m.log.last_reason,
            tuple(faults),
            rtf,
            self.link.dropped,
        )


class SimVehicle:
    """A mission in ``world`` flying in its own thread, speaking the station protocol.

    ``outbox`` holds the telemetry (bounded; :meth:`put` never waits); :meth:`command` passes an
    operator command to the mission; :meth:`stop` lands it and waits for the thread."""

    def __init__(
        self,
        world: World,
        world_name: str,
        cfg: HoverflyConfig,
        model: LinearModel,
        start_xyz_yaw: tuple[float, float, float, float],
        mission_id: int = 0,
        link_cfg: LinkConfig | None = None,
        explore: bool = True,
        max_duration_s: float = 3600.0,
    ) -> None:
        self.world = world
        self.world_name = world_name
        self.cfg = cfg
        self.model = model
        self.start_xyz_yaw = start_xyz_yaw
        self.mission_id = mission_id
        self.link_cfg = link_cfg or LinkConfig()
        self.explore = explore
        self.max_duration_s = max_duration_s
        self.outbox: queue.Queue[P.Telemetry] = queue.Queue(self.link_cfg.queue_size)
        self.dropped = 0
        self.stop_requested = False
        self.mission: Mission | None = None
        self.error = ""
        # Once the thread has ended: its wall time, its own CPU time, and the simulated time flown.
        self.wall_s = self.cpu_s = self.sim_s = math.nan
        self.publish_s = 0.0  # the flight thread's CPU time spent making telemetry
        self._pending: collections.deque[tuple[str, tuple[float, float] | None]] = collections.deque()
        self._thread = threading.Thread(target=self._run, name=f"mission-{mission_id}", daemon=True)

    def info(self, anchor_xy_m: tuple[float, float]) -> P.MissionInfo:
        """The :class:`~hoverfly.station.protocol.MissionInfo` of this mission, whose map grid is anchored at
        ``anchor_xy_m``."""
        c = self.cfg
        sx, sy, _, syaw = self.start_xyz_yaw
        return P.MissionInfo(
            self.mission_id,
            self.world_name,
            c.run.seed,
            (sx, sy, syaw),
            c.slam.grid.resolution_m,
            c.slam.grid.chunk_cells,
            (float(anchor_xy_m[0]), float(anchor_xy_m[1])),
            c.slam.grid.occ_threshold,
            c.slam.grid.free_threshold,
            c.exploration.costmap.lethal_m,
            c.mission.goal_snap_m,
            self.link_cfg.speed,
        )

    def put(self, msg: P.Telemetry) -> bool:
        """Queue ``msg`` for the station, or drop it if the queue is full (never waits)."""
        try:
            self.outbox.put_nowait(msg)
        except queue.Full:
            self.dropped += 1
            return False
        return True

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def start(self) -> None:
        self._thread.start()

    def command(self, cmd: P.Command) -> None:
        """An operator command (already checked by the station) for the mission's next control tick."""
        if isinstance(cmd, P.GoalCommand):
            item: tuple[str, tuple[float, float] | None] = ("goal", (cmd.x_m, cmd.y_m))
        elif isinstance(cmd, P.ClearGoals):
            item = ("clear", None)
        elif isinstance(cmd, P.SetExploring):
            item = ("explore" if cmd.on else "no-explore", None)
        elif isinstance(cmd, P.Hold):
            item = ("hold" if cmd.on else "resume", None)
        elif isinstance(cmd, P.Land):
            item = ("land", None)
        else:
            raise ValueError(f"{type(cmd).__name__}: not a command for the vehicle")
        m = self.mission
        if m is None:
            self._pending.append(item)
        else:
            m.send(*item)

    def stop(self, timeout_s: float = 30.0) -> None:
        """Land the mission and wait (at most ``timeout_s``) for its thread to end."""
        self.stop_requested = True
        self.join(timeout_s)

    def join(self, timeout_s: float | None = None) -> None:
        """Wait (at most ``timeout_s``) for the mission's thread to end."""
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def _tap(self, m: Mission) -> _Tap:
        self.mission = m
        self.put(self.info(m.map.origin))  # first: the station needs it to draw the rest
        m.send("explore" if self.explore else "no-explore")  # an operated mission: it waits for the operator
        while self._pending:
            m.send(*self._pending.popleft())
        return _Tap(self, m)

    def _run(self) -> None:
        taps: list[_Tap] = []

        def tap(m: Mission) -> _Tap:
            taps.append(self._tap(m))
            return taps[-1]

        w0, c0 = time.perf_counter(), time.thread_time()
        try:
            m, _ = run_mission(
                self.world,
                self.cfg,
                self.model,
                self.start_xyz_yaw,
                self.cfg.run.seed,
                self.max_duration_s,
                tap=tap,
            )
        except Exception:
            self.error = traceback.format_exc()
            m = self.mission  # type: ignore[assignment]
            if m is not None and not m.ended:
                m.ended, m.reason = "crashed", self.error.strip().splitlines()[-1]
        self.wall_s, self.cpu_s = time.perf_counter() - w0, time.thread_time() - c0
        self.sim_s = m.t_s if m is not None else 0.0
        if taps and m is not None:
            # The final state: the station's queue may be full, so wait a little for room this time.
            t = taps[-1]
            t.publish(m.t_s, True)
            status = t._status(self.mission_id, m.t_s)
            try:
                self.outbox.put(replace(status, mode="ended"), timeout=2.0)
            except queue.Full:
                self.dropped += 1
