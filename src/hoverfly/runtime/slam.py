"""SLAM in a mission: the RBPF fed with the scan matcher's motion, off the real-time path (paper §5.3).

The scans the scan matcher has placed are offered to the RBPF (:mod:`hoverfly.mapping.rbpf`) with
the matcher's relative motion as the motion model (no wheel odometry).  When a scan is processed,
its result -- the best particle's pose of that scan and the particles' spread -- is released
``latency`` later in simulated time (a fixed delay, by default 1 s as the paper's 1-2 s, or the
compute time measured).

Where it runs (``SlamConfig.run_in``):

* ``"worker"`` (default with a fixed latency): in a separate process, as the paper's SLAM ran on a
  ground station.  The flight loop sends each scan and goes on; it waits for the worker only when
  simulated time reaches a result's release time and the worker has not answered yet (at the
  default 1 s latency it never has to).  The results, and so the flight, are identical to
  ``"inline"``'s: the RBPF sees the same scans in the same order and is deterministic for its seed.
* ``"inline"``: in the flight loop's process (required by the "measured" latency, whose delay is
  the compute time of each call in this process).

Injected faults (:class:`SlamFaults`, from the ``slam_*`` kinds of ``SimConfig.faults``; identical in
both modes):

* ``slam_stall``: from ``start_s`` for ``duration_s`` SLAM answers nothing: no result is released,
  and the scans offered meanwhile wait unanswered (the worker gets them when the stall ends and
  catches up; their results are released then at the earliest);
* ``slam_crash``: at ``start_s`` the worker process is killed (SIGKILL; inline, the module stops);
  every later call raises :class:`SlamWorkerError`, as a worker that died on its own does;
* ``slam_latency_spike``: results of the scans stamped in the window are released ``latency_s``
  later than the configured latency.

A worker that dies on its own is noticed at the next :meth:`SlamWorker.ready`; one that does not
answer a due result within ``SlamConfig.worker_timeout_s`` of wall time is killed and reported the
same way, so the flight loop never waits on a hung worker.  What the mission does then is in
:mod:`hoverfly.runtime.mission` (it flies on the onboard estimate).
"""

from __future__ import annotations

import collections
import contextlib
import math
import multiprocessing
import os
import signal
import socket
import time
import traceback
from collections.abc import Iterable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.mapping.grid import GridConfig
from hoverfly.mapping.localization import LocalizationConfig
from hoverfly.mapping.online_graph import GraphCorrection, OnlineGraphConfig, OnlinePoseGraph
from hoverfly.mapping.posegraph import PoseGraphConfig
from hoverfly.mapping.rbpf import Rbpf, RbpfConfig
from hoverfly.messages import LaserScan
from hoverfly.runtime.columns import ScanStore
from hoverfly.runtime.scheduler import DelayedQueue, LatencyConfig
from hoverfly.sim.config import FaultKind, FaultSpec
from hoverfly.transform import se2_relative, wrap_angle
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]

BATCH_SCANS = 16  # scans per message to the worker (see SlamWorker)
HELD_SCANS_MAX = 4000  # scans a stalled SLAM keeps for later (100 s at 40 Hz); older ones are dropped


@dataclass(frozen=True)
class SlamConfig:
    """SLAM in the mission (see the module docstring).

    ``motion_std_xy_m`` / ``motion_std_theta_rad``: the motion model's std per processed step, plus
    ``motion_std_per_m`` times the distance moved (the matcher's drift); ``correction_floor_*`` floors
    the covariance of a correction (a particle spread of zero would claim an exact pose);
    ``rebuild_shift_m`` how far the best trajectory may move before the map is rebuilt; ``run_in``
    "worker" (a separate process) or "inline" (see the module docstring).

    Corrections come from the in-flight pose graph (``correction_source: graph``, default:
    :class:`hoverfly.mapping.online_graph.OnlinePoseGraph`, the rule in
    :meth:`hoverfly.runtime.mission.Mission._apply_graph`: it matters, it is no larger than the odometry
    can have drifted -- ``refuse_margin_m`` + ``refuse_drift_per_m`` x the travel since the last correction,
    and the same for the heading, else refused as a wrong loop)
    or from the best particle (``particle``, the rule below).  ``apply_corrections`` is off by default: SLAM
    runs, its error is measured, and no correction reaches the EKF.  Measured, the graph's corrections made
    the estimate worse in exploration (``hallways``, the ideal simulator, 10 flights: 10.6 cm mean position
    error with them, where the onboard laser odometry alone was 3.5 cm off; the realistic simulator: no
    better on the mean, worse on the maximum) and better only on a long route where the odometry drifts
    (docs/results.md, "SLAM in flight").

    ``localization`` is used by ``replay --localize-on`` only (localization on a saved map,
    :mod:`hoverfly.mapping.localization`).

    A particle correction replaces the EKF's pose (§5.3) and carries SLAM's own noise, so it is applied only
    when it matters: the SLAM pose and the filter's differ by more than ``apply_sigmas`` of the
    correction's std and at least ``apply_min_xy_m`` or ``apply_min_theta_rad``; ``apply_persistence``
    results in a row agree within ``apply_consistency_m`` (drift is persistent, a wrong particle
    jumps); and SLAM's horizontal variance is below the filter's own.  Otherwise it is skipped
    (the evidence: docs/experiments.md, "Missions").

    ``worker_timeout_s``: wall seconds the flight loop waits for a due answer of the worker before it
    kills the worker as hung (:class:`SlamWorkerError`).
    """

    enabled: bool = True
    rbpf: RbpfConfig = field(default_factory=RbpfConfig)
    latency: LatencyConfig = field(default_factory=lambda: LatencyConfig("fixed", 1.0))
    grid: GridConfig = field(default_factory=GridConfig)
    pose_graph: PoseGraphConfig = field(default_factory=PoseGraphConfig)
    online_graph: OnlineGraphConfig = field(default_factory=OnlineGraphConfig)
    localization: LocalizationConfig = field(default_factory=LocalizationConfig)
    run_in: str = "worker"
    motion_std_xy_m: float = 0.003
    motion_std_theta_rad: float = math.radians(0.2)
    motion_std_per_m: float = 0.01
    correction_floor_xy_m: float = 0.05
    correction_floor_theta_rad: float = math.radians(1.0)
    rebuild_shift_m: float = 0.05
    apply_min_xy_m: float = 0.05
    apply_min_theta_rad: float = math.radians(1.0)
    apply_sigmas: float = 3.0
    apply_persistence: int = 5
    apply_consistency_m: float = 0.05
    apply_corrections: bool = False
    correct_heading: bool = True
    correction_source: str = "graph"
    refuse_margin_m: float = 0.3
    refuse_drift_per_m: float = 0.1
    refuse_margin_theta_rad: float = math.radians(10.0)
    refuse_drift_theta_per_m: float = math.radians(1.0)
    worker_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        for name in (
            "motion_std_xy_m",
            "motion_std_theta_rad",
            "motion_std_per_m",
            "correction_floor_xy_m",
            "correction_floor_theta_rad",
            "rebuild_shift_m",
            "apply_min_xy_m",
            "apply_min_theta_rad",
            "apply_sigmas",
            "apply_consistency_m",
            "refuse_margin_m",
            "refuse_drift_per_m",
            "refuse_margin_theta_rad",
            "refuse_drift_theta_per_m",
            "worker_timeout_s",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ConfigError(f"SlamConfig.{name} = {v!r}: must be a positive number")
        if not isinstance(self.apply_persistence, int) or self.apply_persistence < 1:
            raise ConfigError(f"SlamConfig.apply_persistence = {self.apply_persistence!r}: must be an integer >= 1")
        if not isinstance(self.correct_heading, bool):
            raise ConfigError(f"SlamConfig.correct_heading = {self.correct_heading!r}: must be true or false")
        if not isinstance(self.apply_corrections, bool):
            raise ConfigError(f"SlamConfig.apply_corrections = {self.apply_corrections!r}: must be true or false")
        if self.correction_source not in ("graph", "particle"):
            raise ConfigError(
                f"SlamConfig.correction_source = {self.correction_source!r}: must be 'graph' or 'particle'"
            )
        if self.correction_source == "graph" and not self.online_graph.enabled:
            raise ConfigError("SlamConfig.correction_source = 'graph' needs online_graph.enabled")
        if self.run_in not in ("worker", "inline"):
            raise ConfigError(f"SlamConfig.run_in = {self.run_in!r}: must be 'worker' or 'inline'")
        if self.run_in == "worker" and self.latency.mode == "measured":
            raise ConfigError(
                "SlamConfig.run_in = 'worker' with latency mode 'measured': the measured delay is the compute "
                "time in the flight's own process; use run_in='inline'"
            )


@dataclass(frozen=True)
class SlamResult:
    """One processed scan's SLAM output: the best particle's laser pose (3,) world at ``stamp_s`` and the
    particles' covariance (3, 3); ``graph`` the in-flight pose graph's pose of the scan when a loop edge
    was confirmed lately (:meth:`hoverfly.mapping.online_graph.OnlinePoseGraph.correction`), else None;
    ``loop_closed`` whether this scan confirmed one; ``graph_pose_xyt`` the graph's pose of the scan in any
    case and ``odometry_pose_xyt`` the onboard odometry's alone (its steps from the initial pose), both
    world frame (None without the graph)."""

    index: int
    stamp_s: float
    pose_xyt: FloatArray
    cov: FloatArray
    compute_s: float
    graph: GraphCorrection | None = None
    loop_closed: bool = False
    graph_pose_xyt: FloatArray | None = None
    odometry_pose_xyt: FloatArray | None = None


class SlamCore:
    """The RBPF and its motion model: :meth:`offer` a placed scan, get its result when it was processed."""

    def __init__(self, cfg: SlamConfig, initial_laser_pose_xyt: FloatArray) -> None:
        self.cfg = cfg
        self.rbpf = Rbpf(cfg.rbpf, initial_laser_pose_xyt)
        self.graph = (
            OnlinePoseGraph(cfg.online_graph, cfg.pose_graph, initial_laser_pose_xyt)
            if cfg.online_graph.enabled
            else None
        )
        self._last_odom: FloatArray | None = None
        self.n_processed = 0

    def offer(self, scan: LaserScan, odom_pose_xyt: FloatArray, roll_rad: float, pitch_rad: float) -> SlamResult | None:
        """A scan placed by the scan matcher at ``odom_pose_xyt`` (odometry frame); its result if processed."""
        if self._last_odom is None:
            d = np.zeros(3)
        else:
            d = se2_relative(self._last_odom, odom_pose_xyt)
        self._last_odom = np.asarray(odom_pose_xyt, dtype=np.float64).copy()
        c = self.cfg
        dist = math.hypot(float(d[0]), float(d[1]))
        sxy = c.motion_std_xy_m + c.motion_std_per_m * dist
        sth = c.motion_std_theta_rad + c.motion_std_per_m * abs(float(d[2]))
        # Per offered scan; the RBPF sums them until it processes one (0.4 m at 40 Hz: ~30 scans).
        n_per = max(1.0, 0.5 * c.rbpf.linear_update_m / max(dist, 1e-3))
        cov = np.diag([sxy**2 / n_per, sxy**2 / n_per, sth**2 / n_per])
        t0 = time.perf_counter()
        processed = self.rbpf.process(scan, d, cov, roll_rad, pitch_rad)
        if not processed:
            return None
        poses = self.rbpf.particle_poses()
        w = np.asarray(self.rbpf.weights, dtype=np.float64)
        best = np.asarray(self.rbpf.best_pose(), dtype=np.float64)
        dp = poses - best
        dp[:, 2] = wrap_angle(dp[:, 2])
        cov_p = (dp * w[:, None]).T @ dp / max(float(w.sum()), 1e-300)
        cov_p += np.diag([c.correction_floor_xy_m**2, c.correction_floor_xy_m**2, c.correction_floor_theta_rad**2])
        if self.graph is None:
            compute = time.perf_counter() - t0
            k = self.n_processed
            self.n_processed += 1
            return SlamResult(k, scan.stamp_s, best, cov_p, compute)
        closed = self.graph.add(self.rbpf.reference_scan(-1), odom_pose_xyt)
        graph = self.graph.correction()
        compute = time.perf_counter() - t0
        k = self.n_processed
        self.n_processed += 1
        return SlamResult(
            k,
            scan.stamp_s,
            best,
            cov_p,
            compute,
            graph,
            closed,
            self.graph.poses[-1].copy(),
            self.graph.odometry_pose(),
        )


class SlamWorkerError(RuntimeError):
    """The SLAM worker failed: it died, hung, raised (its traceback is in the message), or was crashed."""


@dataclass(frozen=True)
class SlamFaults:
    """The injected SLAM faults of a flight (see the module docstring); times are flight time (s), as the
    mission's clock (it starts at 0)."""

    stalls_s: tuple[tuple[float, float], ...] = ()  # (start, end)
    crash_s: float = math.inf
    spikes_s: tuple[tuple[float, float, float], ...] = ()  # (start, end, extra latency)

    @classmethod
    def from_specs(cls, faults: Iterable[FaultSpec]) -> SlamFaults:
        """The ``slam_*`` faults of ``faults`` (the others are the simulator's)."""
        fs = list(faults)
        return cls(
            tuple((f.start_s, f.end_s) for f in fs if f.kind is FaultKind.SLAM_STALL),
            min((f.start_s for f in fs if f.kind is FaultKind.SLAM_CRASH), default=math.inf),
            tuple((f.start_s, f.end_s, f.latency_s) for f in fs if f.kind is FaultKind.SLAM_LATENCY_SPIKE),
        )

    def __bool__(self) -> bool:
        return bool(self.stalls_s or self.spikes_s or math.isfinite(self.crash_s))

    def stall_end(self, t_s: float) -> float | None:
        """The end of the stall that lasts at ``t_s`` (the latest end of overlapping ones), else None."""
        ends = [b for a, b in self.stalls_s if a <= t_s < b]
        return max(ends) if ends else None

    def extra_latency_s(self, stamp_s: float) -> float:
        """The latency added to the result of a scan stamped ``stamp_s``."""
        return sum(x for a, b, x in self.spikes_s if a <= stamp_s < b)


class _SlamResults:
    """What both SLAM modules keep of the processed scans: the scans with their roll and pitch, compute
    times, and the results queued for release after the configured latency; and the injected faults."""

    def __init__(self, cfg: SlamConfig, faults: SlamFaults | None = None) -> None:
        self.cfg = cfg
        self.faults = faults or SlamFaults()
        self._queue: DelayedQueue[SlamResult] = DelayedQueue(cfg.latency)
        self.scans = ScanStore()  # processed scans with their roll, pitch (on disk past its last chunk)
        self.compute_s: list[float] = []
        self.wait_s = 0.0  # wall time the flight loop spent waiting for SLAM (never, inline)
        # Scans offered during a stall, with the stall's end: offered for real when it is over.
        self._held: collections.deque[tuple[LaserScan, FloatArray, float, float, float]] = collections.deque()
        self.scans_dropped = 0  # held scans dropped beyond HELD_SCANS_MAX
        self.crashed = False

    def _record(
        self, scan: LaserScan, roll_rad: float, pitch_rad: float, r: SlamResult | None, floor_s: float = -math.inf
    ) -> None:
        if r is not None:
            self.scans.append((scan, roll_rad, pitch_rad))
            self.compute_s.append(r.compute_s)
            extra = self.faults.extra_latency_s(scan.stamp_s)
            # A scan held by a stall is answered when the stall ends at the earliest.
            extra = max(extra, floor_s - scan.stamp_s - self._queue.delay_s(r.compute_s))
            self._queue.push(scan.stamp_s, r, r.compute_s, extra)

    def _hold(self, scan: LaserScan, odom_pose_xyt: FloatArray, roll_rad: float, pitch_rad: float) -> bool:
        """Keep a scan offered during a stall (True), or release the held ones first when none lasts (False)."""
        end = self.faults.stall_end(scan.stamp_s) if self.faults.stalls_s else None
        if end is not None:
            self._held.append((scan, np.asarray(odom_pose_xyt, dtype=np.float64).copy(), roll_rad, pitch_rad, end))
            if len(self._held) > HELD_SCANS_MAX:
                self._held.popleft()
                self.scans_dropped += 1
            return True
        self._release_held()
        return False

    def _release_held(self) -> None:
        """Offer the scans a stall held, in order (once no stall lasts)."""
        while self._held:
            self._offer(*self._held.popleft())

    def _offer(
        self, scan: LaserScan, odom_pose_xyt: FloatArray, roll_rad: float, pitch_rad: float, floor_s: float
    ) -> None:
        raise NotImplementedError

    def _stalled(self, now_s: float) -> bool:
        return bool(self.faults.stalls_s) and self.faults.stall_end(now_s) is not None

    def _check_crash(self, now_s: float) -> None:
        if not self.crashed and now_s >= self.faults.crash_s:
            self.crashed = True
            self._kill()
        if self.crashed:
            raise SlamWorkerError(f"the SLAM worker was crashed at t = {self.faults.crash_s:g} s (an injected fault)")

    def _kill(self) -> None:
        """Stop SLAM dead (the injected crash)."""

    def offer(self, scan: LaserScan, odom_pose_xyt: FloatArray, roll_rad: float, pitch_rad: float) -> None:
        """A scan placed by the scan matcher at ``odom_pose_xyt`` (odometry frame)."""
        if self.faults:
            self._check_crash(scan.stamp_s)
            if self._hold(scan, odom_pose_xyt, roll_rad, pitch_rad):
                return
        self._offer(scan, odom_pose_xyt, roll_rad, pitch_rad, -math.inf)

    def oldest_unanswered_s(self) -> float | None:
        """The stamp of the oldest scan SLAM left unanswered past its due time (None: none), the same in
        both modes: the scans a stall holds.  (The worker's answers not yet due are normal, and a worker
        that does not give a due answer at all is killed after ``worker_timeout_s``.)"""
        return self._held[0][0].stamp_s if self._held else None

    @property
    def latency_s(self) -> list[float]:
        """The delay (s) of each processed scan's result."""
        return self._queue.latencies_s


class SlamModule(_SlamResults):
    """SLAM in the flight loop's process ("inline"): results released after the configured latency.

    :class:`SlamWorker` has the same interface and runs the RBPF in another process."""

    def __init__(self, cfg: SlamConfig, initial_laser_pose_xyt: FloatArray, faults: SlamFaults | None = None) -> None:
        super().__init__(cfg, faults)
        self.core = SlamCore(cfg, initial_laser_pose_xyt)

    def _offer(
        self, scan: LaserScan, odom_pose_xyt: FloatArray, roll_rad: float, pitch_rad: float, floor_s: float
    ) -> None:
        self._record(scan, roll_rad, pitch_rad, self.core.offer(scan, odom_pose_xyt, roll_rad, pitch_rad), floor_s)

    def ready(self, now_s: float) -> list[SlamResult]:
        """The results released by ``now_s`` (simulated time), oldest first."""
        if self.faults:
            self._check_crash(now_s)
            if self._stalled(now_s):
                return []
            self._release_held()
        return self._queue.pop_ready(now_s)

    def best_trajectory(self) -> FloatArray:
        """(K, 3) the best particle's poses of the K processed scans."""
        _, poses = self.core.rbpf.best_trajectory()
        return np.asarray(poses, dtype=np.float64).reshape(-1, 3)

    def close(self) -> None:
        """Nothing to release (the worker's counterpart stops its process)."""


# ------------------------------------------------------------------------------------ the worker


def _worker_main(conn: Connection, cfg: SlamConfig, initial_laser_pose_xyt: FloatArray) -> None:
    """The worker process: answer each batch of offered scans with ("acks", [result or None per scan])."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the flight's to handle; it stops us
    _grow_buffers(conn)
    try:
        core = SlamCore(cfg, initial_laser_pose_xyt)
        while True:
            msg = conn.recv()
            if msg[0] == "scans":
                conn.send(("acks", [core.offer(*item) for item in msg[1]]))
            elif msg[0] == "trajectory":
                _, poses = core.rbpf.best_trajectory()
                conn.send(("trajectory", np.asarray(poses, dtype=np.float64).reshape(-1, 3)))
            else:
                break
    except EOFError:
        pass
    except BaseException:
        try:
            conn.send(("error", traceback.format_exc()))
        except (BrokenPipeError, OSError):
            pass
    finally:
        conn.close()


def _grow_buffers(conn: Connection, size: int = 4 << 20) -> None:
    """Ask for larger socket buffers on a Pipe end (best effort; the kernel caps them at its maximum), so a
    batch of scans does not wait for the worker to read the one before."""
    try:
        sock = socket.socket(fileno=os.dup(conn.fileno()))
    except OSError:
        return
    with sock:
        for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, opt, size)


class SlamWorker(_SlamResults):
    """SLAM in a separate process ("worker"), with :class:`SlamModule`'s interface and results.

    Offered scans are sent to the worker in batches of ``BATCH_SCANS``; :meth:`ready` collects the
    answers, and blocks only for a scan whose result would already be due in simulated time."""

    def __init__(self, cfg: SlamConfig, initial_laser_pose_xyt: FloatArray, faults: SlamFaults | None = None) -> None:
        if cfg.latency.mode != "fixed":
            raise ConfigError("SlamWorker: needs a fixed latency (SlamConfig.run_in='inline' for 'measured')")
        super().__init__(cfg, faults)
        # fork: the child starts at once with the parent's compiled kernels (spawn re-imports everything).
        ctx: Any = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_worker_main,
            args=(child, cfg, np.asarray(initial_laser_pose_xyt, dtype=np.float64)),
            name="hoverfly-slam",
            daemon=True,
        )
        self._proc.start()
        child.close()
        _grow_buffers(self._conn)
        # Scans go in batches: one message per scan cost ~0.14 ms of the flight loop's time (waking the worker
        # each time), one per 16 scans ~0.014 ms per scan.  A batch is sent early when a result is due.
        self._batch: list[tuple[Any, ...]] = []
        self._pending: collections.deque[tuple[LaserScan, float, float, float]] = collections.deque()
        self._trajectory: FloatArray | None = None
        self._closed = False

    # --- messages
    def _died(self) -> SlamWorkerError:
        """The error of a worker that ended: its own traceback if it sent one, else its exit code."""
        self._proc.join(timeout=1.0)
        with contextlib.suppress(EOFError, OSError):
            while self._conn.poll():
                msg = self._conn.recv()
                if msg[0] == "error":
                    return SlamWorkerError(f"the SLAM worker failed:\n{msg[1]}")
        return SlamWorkerError(f"the SLAM worker process ended unexpectedly (exit code {self._proc.exitcode})")

    def _flush(self) -> None:
        if self._batch:
            try:
                self._conn.send(("scans", self._batch))
            except (BrokenPipeError, ConnectionResetError):
                raise self._died() from None
            self._batch = []

    def _recv(self) -> tuple[Any, ...]:
        # A worker that does not answer within worker_timeout_s is hung: kill it rather than wait for ever.
        if not self._conn.poll(self.cfg.worker_timeout_s):
            self._kill()
            raise SlamWorkerError(
                f"the SLAM worker did not answer for {self.cfg.worker_timeout_s:g} s of wall time (killed as hung)"
            )
        try:
            msg: tuple[Any, ...] = self._conn.recv()
        except (EOFError, ConnectionResetError):
            raise self._died() from None
        if msg[0] == "error":
            raise SlamWorkerError(f"the SLAM worker failed:\n{msg[1]}")
        return msg

    def _kill(self) -> None:
        if self._proc.is_alive():
            with contextlib.suppress(ProcessLookupError):
                os.kill(self._proc.pid, signal.SIGKILL)
        self._proc.join(timeout=5.0)

    def _take(self, msg: tuple[Any, ...]) -> None:
        results: list[SlamResult | None] = msg[1]
        for r in results:
            scan, roll, pitch, floor_s = self._pending.popleft()
            self._record(scan, roll, pitch, r, floor_s)

    def _drain(self) -> None:
        while self._pending and self._conn.poll():
            self._take(self._recv())

    # --- the SlamModule interface
    def _offer(
        self, scan: LaserScan, odom_pose_xyt: FloatArray, roll_rad: float, pitch_rad: float, floor_s: float
    ) -> None:
        """Send a scan placed by the scan matcher at ``odom_pose_xyt`` (odometry frame) to the worker."""
        self._pending.append((scan, roll_rad, pitch_rad, floor_s))
        self._batch.append((scan, np.asarray(odom_pose_xyt, dtype=np.float64).copy(), roll_rad, pitch_rad))
        if len(self._batch) >= BATCH_SCANS:
            self._drain()
            self._flush()

    def ready(self, now_s: float) -> list[SlamResult]:
        """The results released by ``now_s`` (simulated time), oldest first; waits for the worker only
        for a scan whose result would be due by now.  (Answers not yet due are collected by :meth:`offer`:
        polling the pipe at every control step cost more than the rest of this.)"""
        if self.faults:
            self._check_crash(now_s)
            if self._stalled(now_s):
                return []
            self._release_held()
        if not self._proc.is_alive():  # died on its own: say so now, not at the next due answer
            raise self._died()
        due = now_s - self.cfg.latency.delay_s + 1e-12
        if self._pending and self._pending[0][0].stamp_s <= due:
            self._flush()
            w = time.perf_counter()
            while self._pending and self._pending[0][0].stamp_s <= due:
                self._take(self._recv())
            self.wait_s += time.perf_counter() - w
        return self._queue.pop_ready(now_s)

    def best_trajectory(self) -> FloatArray:
        """(K, 3) the best particle's poses of the K scans processed so far (the last ones, once closed)."""
        if self._closed:
            assert self._trajectory is not None
            return self._trajectory
        self._flush()
        while self._pending:
            self._take(self._recv())
        self._conn.send(("trajectory",))
        msg = self._recv()
        while msg[0] != "trajectory":
            self._take(msg)
            msg = self._recv()
        return np.asarray(msg[1], dtype=np.float64)

    def close(self) -> None:
        """Collect the worker's last answers and final trajectory, then stop it (idempotent)."""
        if self._closed:
            return
        try:
            if self._proc.is_alive():
                self._trajectory = self.best_trajectory()
                self._conn.send(("stop",))
        except (SlamWorkerError, BrokenPipeError, OSError):
            self._trajectory = np.zeros((0, 3))
        finally:
            self._closed = True
            if self._trajectory is None:
                self._trajectory = np.zeros((0, 3))
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=5.0)
            self._conn.close()


def make_slam(
    cfg: SlamConfig, initial_laser_pose_xyt: FloatArray, faults: SlamFaults | None = None
) -> SlamModule | SlamWorker:
    """The SLAM module ``cfg.run_in`` asks for; inline in a daemonic process (a ``multiprocessing.Pool``
    worker may not start processes of its own), which flies the same (the results are identical)."""
    if cfg.run_in == "worker" and not multiprocessing.current_process().daemon:
        return SlamWorker(cfg, initial_laser_pose_xyt, faults)
    return SlamModule(cfg, initial_laser_pose_xyt, faults)
