"""The onboard real-time stack (paper Figure 3, yellow): scan matcher -> EKF -> LQR.

It sees only sensor messages, never the simulator's truth.  IMU samples drive the
EKF's prediction; each laser scan goes to the scan matcher (levelled with the attitude
the EKF has for the scan's time, its search centred on the EKF's own motion since the
last scan) and its result reaches the EKF after the matcher's latency, inserted at the
scan's time through the estimator's history together with the scan's laser height (one
re-run for both); a new keyframe of the matcher steps the EKF's odometry-drift model.
The controller runs at the control rate on the latest estimate and never waits for
anything: results that are not ready yet simply are not used yet.  SLAM corrections
(later issues) enter through :meth:`OnboardStack.correction`.

In flight the matcher runs with the ``flight`` preset's settings (hoverfly/presets/flight.yaml):
a narrow window around the EKF's prediction and keyframes taken for overlap only.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from hoverfly.control.controller import PositionController, ProportionalController
from hoverfly.control.lqr import LqrConfig
from hoverfly.control.model import LinearModel
from hoverfly.control.reference import PathReference
from hoverfly.estimation.ekf import Ekf, EkfConfig
from hoverfly.estimation.height import HeightConfig, height_from_scan
from hoverfly.estimation.history import CorrectionResult, Estimator, HistoryConfig
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan, ScanMatchEstimate, StateEstimate
from hoverfly.runtime.columns import Column
from hoverfly.runtime.scheduler import DelayedQueue, LatencyConfig
from hoverfly.scan_matching.config import MatchConfig, OdometryConfig
from hoverfly.scan_matching.matcher import ScanMatcher
from hoverfly.transform import se2_relative, wrap_angle
from hoverfly.validation import check_bool, check_literals, check_number

if TYPE_CHECKING:
    from hoverfly.config import HoverflyConfig

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class OnboardConfig:
    """The real-time level: the scan matcher (``match``, laser ``odometry``), the ``ekf`` and its
    ``history``, the laser ``height``, the ``controller`` ("lqr" or "proportional", with ``lqr``
    gains) and how they are wired.

    ``scan_match_latency`` when a match's result is usable; ``use_height_beams``;
    ``use_ekf_prediction`` centres the matcher's search on the EKF's motion;
    ``attitude_smoothing_s`` the time constant of the :class:`AttitudeSmoother` whose roll and
    pitch level the scans (0: the raw samples); ``fuse_keyframes`` places a new keyframe where
    the filter and its match together put the scan (R (R + P)^-1 toward the prediction), so one
    match's white noise does not stay in the map.  The flight values are in the ``flight`` preset.
    """

    controller: Literal["lqr", "proportional"] = "lqr"
    scan_match_latency: LatencyConfig = field(default_factory=lambda: LatencyConfig("fixed", 0.005))
    use_height_beams: bool = True
    use_ekf_prediction: bool = True
    attitude_smoothing_s: float = 0.1
    fuse_keyframes: bool = True
    match: MatchConfig = field(default_factory=MatchConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    ekf: EkfConfig = field(default_factory=EkfConfig)
    history: HistoryConfig = field(default_factory=HistoryConfig)
    height: HeightConfig = field(default_factory=HeightConfig)
    lqr: LqrConfig = field(default_factory=LqrConfig)

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_literals(self)
        check_bool(n, "use_height_beams", self.use_height_beams)
        check_bool(n, "use_ekf_prediction", self.use_ekf_prediction)
        check_bool(n, "fuse_keyframes", self.fuse_keyframes)
        check_number(n, "attitude_smoothing_s", self.attitude_smoothing_s, 0.0, 10.0)


@dataclass
class OnboardCounters:
    """What the onboard stack did: matches delivered to the EKF (ok or failed), matched poses the EKF gated
    out, laser heights it used, and commands sent."""

    matches_ok: int = 0
    matches_failed: int = 0
    poses_gated: int = 0
    heights_used: int = 0
    commands: int = 0


class AttitudeSmoother:
    """Roll and pitch for levelling the scans: the onboard attitude samples blended with the gyro
    (a complementary filter of time constant ``time_constant_s``).

    Each attitude sample carries white noise (0.003 rad in the simulator): levelling a scan
    tilted by 0.15 rad with a roll or pitch off by 0.003 rad moves a wall 4 m away by
    4 sin(0.15) 0.003 = 1.8 mm, so matches made while manoeuvring were off by up to a
    centimetre.  Between samples roll and pitch follow the gyro's Euler rates (as the EKF
    carries them); each sample pulls them by dt / tau toward itself, which averages its
    noise down by about sqrt(2 tau rate) (4.5x at 0.1 s and 100 Hz) at the cost of a lag
    error of the unestimated gyro x/y bias times tau (0.5 mrad for a 5 mrad/s bias).  The
    sensor's constant bias stays: nothing onboard observes it.
    """

    def __init__(self, time_constant_s: float = 0.1, keep: int = 64) -> None:
        if not (math.isfinite(time_constant_s) and time_constant_s >= 0.0):
            raise ValueError(f"AttitudeSmoother: time_constant_s = {time_constant_s}: must be >= 0")
        self.time_constant_s = time_constant_s
        self._t: float | None = None
        self._w: list[float] | None = None
        self._t_att: float | None = None
        self._roll = 0.0
        self._pitch = 0.0
        self._have = False
        self._stamps: deque[float] = deque(maxlen=keep)
        self._values: deque[tuple[float, float]] = deque(maxlen=keep)

    def imu(self, s: ImuSample) -> None:
        """Carry roll and pitch to ``s.stamp_s`` with its gyro rates (held over the interval before it)."""
        t = s.stamp_s
        w = s.gyro_radps.tolist()
        if self._t is not None and self._have and t > self._t:
            dt = t - self._t
            # The mean of this and the last sample's rates (the gyro samples the rate at its stamp).
            p, q, r = w if self._w is None else (0.5 * (u + v) for u, v in zip(self._w, w, strict=True))
            cr, sr = math.cos(self._roll), math.sin(self._roll)
            self._roll += (p + (q * sr + r * cr) * math.tan(self._pitch)) * dt
            self._pitch += (q * cr - r * sr) * dt
        self._t = t if self._t is None else max(self._t, t)
        self._w = w
        self._remember()

    def attitude(self, a: AttitudeSample) -> None:
        """Blend in an attitude sample (the first one is taken as it is)."""
        if not self._have or self._t_att is None or self.time_constant_s == 0.0:
            self._roll, self._pitch = a.roll_rad, a.pitch_rad
            self._have = True
        else:
            k = min(1.0, max(a.stamp_s - self._t_att, 0.0) / self.time_constant_s)
            self._roll += k * (a.roll_rad - self._roll)
            self._pitch += k * (a.pitch_rad - self._pitch)
        self._t_att = a.stamp_s
        self._t = a.stamp_s if self._t is None else max(self._t, a.stamp_s)
        self._remember()

    def _remember(self) -> None:
        assert self._t is not None
        if self._stamps and self._stamps[-1] == self._t:
            self._values[-1] = (self._roll, self._pitch)
        else:
            self._stamps.append(self._t)
            self._values.append((self._roll, self._pitch))

    def at(self, stamp_s: float) -> tuple[float, float]:
        """(roll, pitch) rad at the last update at or before ``stamp_s`` (the oldest kept if none is)."""
        if not self._stamps:
            return 0.0, 0.0
        i = bisect.bisect_right(self._stamps, stamp_s) - 1
        return self._values[max(i, 0)]


@dataclass
class EstimateLog:
    """Estimates as the controller used them, one row per control tick; ``roll_rad`` and ``pitch_rad`` the
    onboard attitude (:class:`AttitudeSmoother`) at the tick, which the EKF does not estimate.  Each field is
    a :class:`~hoverfly.runtime.columns.Column` (it reads like a list; full chunks go to disk)."""

    t_s: Column = field(default_factory=Column)
    position_m: Column = field(default_factory=lambda: Column((3,)))
    velocity_mps: Column = field(default_factory=lambda: Column((3,)))
    yaw_rad: Column = field(default_factory=Column)
    cov_posvel: Column = field(default_factory=lambda: Column((6, 6)))
    roll_rad: Column = field(default_factory=Column)
    pitch_rad: Column = field(default_factory=Column)

    # (x, y, z, vx, vy, vz) of the estimate's (x, y, z, yaw, vx, vy, vz, yaw_rate) covariance.
    _ROWS = np.array([0, 1, 2, 4, 5, 6])[:, None]
    _COLS = np.array([0, 1, 2, 4, 5, 6])[None, :]

    def add(self, e: StateEstimate, roll_pitch_rad: tuple[float, float] = (0.0, 0.0)) -> None:
        self.roll_rad.append(roll_pitch_rad[0])
        self.pitch_rad.append(roll_pitch_rad[1])
        self.t_s.append(e.stamp_s)
        self.position_m.append(e.position_m)
        self.velocity_mps.append(e.velocity_mps)
        self.yaw_rad.append(e.yaw_rad)
        self.cov_posvel.append(e.covariance[self._ROWS, self._COLS])


@dataclass
class ScanLog:
    """What the scan matcher reported, one row per scan: stamp (s), pose (3,) odometry frame,
    covariance (3, 3), ok, and whether it had taken a keyframe since the previous scan (columns, as in
    :class:`EstimateLog`)."""

    t_s: Column = field(default_factory=Column)
    pose_xyt: Column = field(default_factory=lambda: Column((3,)))
    covariance: Column = field(default_factory=lambda: Column((3, 3)))
    ok: Column = field(default_factory=lambda: Column((), np.bool_))
    new_keyframe: Column = field(default_factory=lambda: Column((), np.bool_))


@dataclass(frozen=True)
class _ScanResult:
    match: ScanMatchEstimate
    height: tuple[float, float, float] | None
    new_keyframe: bool


class OnboardStack:
    """Everything that flies the vehicle from its own sensors.

    ``start_xyz_yaw`` is where the vehicle is told it starts (the map origin of the
    flight); ``reference`` gives the setpoints to fly.
    """

    def __init__(
        self,
        cfg: HoverflyConfig,
        model: LinearModel,
        reference: PathReference,
        start_xyz_yaw: tuple[float, float, float, float],
        stamp_s: float = 0.0,
        onboard: OnboardConfig | None = None,
    ) -> None:
        self.cfg = cfg
        self.onboard = onboard or cfg.onboard
        sim = cfg.sim
        ekf = Ekf(self.onboard.ekf, sim.imu, np.array(start_xyz_yaw[:3], dtype=np.float64), start_xyz_yaw[3], stamp_s)
        self.estimator = Estimator(ekf, self.onboard.history)
        self.matcher = ScanMatcher(self.onboard.match, self.onboard.odometry)
        self.reference = reference
        lqr = self.onboard.lqr
        self.controller: PositionController | ProportionalController = (
            PositionController(model, lqr) if self.onboard.controller == "lqr" else ProportionalController(model, lqr)
        )
        self.height_cfg = self.onboard.height
        self._results: DelayedQueue[_ScanResult] = DelayedQueue(self.onboard.scan_match_latency)
        self.attitude_smoother = AttitudeSmoother(self.onboard.attitude_smoothing_s)
        self._now = stamp_s
        self._last_scan_laser_pose: FloatArray | None = None
        self._keyframes_seen = 0
        self.log = EstimateLog()
        self.scan_log = ScanLog()
        self.counters = OnboardCounters()

    # --- sensor inputs -------------------------------------------------------------
    def on_imu(self, s: ImuSample) -> None:
        self._now = max(self._now, s.stamp_s)
        self.estimator.imu(s)
        self.attitude_smoother.imu(s)
        self._deliver()

    def on_attitude(self, a: AttitudeSample) -> None:
        self._now = max(self._now, a.stamp_s)
        self.estimator.attitude(a)
        self.attitude_smoother.attitude(a)

    def on_scan(self, scan: LaserScan) -> None:
        roll, pitch = self.attitude_smoother.at(scan.stamp_s)
        laser_now = self.estimator.ekf.laser_pose_xyt()
        prediction = None
        if self.onboard.use_ekf_prediction and self._last_scan_laser_pose is not None:
            prediction = se2_relative(self._last_scan_laser_pose, laser_now)
        self._last_scan_laser_pose = laser_now

        def keyframe_pose(pose: FloatArray, cov: FloatArray) -> FloatArray:
            # A new keyframe goes where the filter and this match together put the scan (the filter has
            # every earlier match and the IMU): one match's white noise would stay in the map.
            pred = self.estimator.odom_pose_at(scan.stamp_s)
            if pred is None:
                return pose
            z_pred, P_pred = pred
            R = cov * self.estimator.ekf.cfg.pose_covariance_scale
            d = z_pred - pose
            d[2] = wrap_angle(d[2])
            out = pose + R @ np.linalg.solve(R + P_pred, d)
            out[2] = wrap_angle(out[2])
            return np.asarray(out)

        def work() -> _ScanResult:
            # A keyframe taken after matching an earlier scan moves the odometry frame for this one
            # (the first keyframe starts the frame: not a move).
            before = self.matcher.keyframes_added
            m = self.matcher.process(
                scan, prediction, (roll, pitch), keyframe_pose if self.onboard.fuse_keyframes else None
            )
            new_kf = self._keyframes_seen > 0 and before > self._keyframes_seen
            self._keyframes_seen = before if self._keyframes_seen > 0 else self.matcher.keyframes_added
            h = None
            if self.onboard.use_height_beams:
                hm = height_from_scan(scan, roll, pitch, self.cfg.sim.laser, self.height_cfg)
                if hm is not None:
                    h = (hm.stamp_s, hm.height_m, hm.var_m2)
            return _ScanResult(m, h, new_kf)

        r = self._results.run(self._now, work)
        log = self.scan_log
        log.t_s.append(scan.stamp_s)
        log.pose_xyt.append(r.match.pose_xyt)
        log.covariance.append(r.match.covariance)
        log.ok.append(r.match.ok)
        log.new_keyframe.append(r.new_keyframe)

    def _deliver(self) -> None:
        for r in self._results.pop_ready(self._now):
            m = r.match
            if m.ok:
                self.counters.matches_ok += 1
            else:
                self.counters.matches_failed += 1
            pose_ok, height_ok = self.estimator.scan(m if m.ok else None, r.height, r.new_keyframe)
            if m.ok and not pose_ok:
                self.counters.poses_gated += 1
            if height_ok:
                self.counters.heights_used += 1

    def correction(self, stamp_s: float, pose_xyt: FloatArray, cov: FloatArray) -> CorrectionResult:
        """A late global pose (SLAM) for time ``stamp_s``: re-propagated through the history."""
        return self.estimator.correction(stamp_s, pose_xyt, cov)

    # --- control ---------------------------------------------------------------------
    def set_reference(self, reference: PathReference) -> None:
        """Fly ``reference`` from now on (a new plan from the high level)."""
        self.reference = reference

    def command(self, t: float) -> Command:
        self._now = max(self._now, t)
        self._deliver()
        est = self.estimator.estimate()
        sp = self.reference.update(t, est.position_m)
        cmd = self.controller.command(est, sp)
        self.log.add(est, self.attitude_smoother.at(t))
        self.counters.commands += 1
        if not all(math.isfinite(v) for v in (cmd.pitch_rad, cmd.roll_rad, cmd.thrust, cmd.yaw_rate_radps)):
            raise FloatingPointError(f"controller produced a non-finite command at t = {t:.3f} s: {cmd}")
        return cmd
