"""The onboard real-time stack (paper Figure 3, yellow): scan matcher -> EKF -> LQR.

It sees only sensor messages, never the simulator's truth.  IMU samples drive the
EKF's prediction; each laser scan goes to the scan matcher (levelled with the attitude
the EKF has for the scan's time, predicted with the EKF's own motion since the last
scan) and its result reaches the EKF after the matcher's latency, inserted at the
scan's time through the estimator's history; the deflected beams give the height.
The controller runs at the control rate on the latest estimate and never waits for
anything: results that are not ready yet simply are not used yet.  SLAM corrections
(later issues) enter through :meth:`OnboardStack.correction`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hoverfly.config import HoverflyConfig
from hoverfly.control.controller import PositionController, ProportionalController
from hoverfly.control.lqr import LqrConfig
from hoverfly.control.model import LinearModel
from hoverfly.control.reference import PathReference
from hoverfly.estimation.ekf import Ekf, EkfConfig
from hoverfly.estimation.height import HeightConfig, height_from_scan
from hoverfly.estimation.history import CorrectionResult, Estimator, HistoryConfig
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan, ScanMatchEstimate, StateEstimate
from hoverfly.runtime.scheduler import DelayedQueue, LatencyConfig
from hoverfly.scan_matching.matcher import ScanMatcher
from hoverfly.transform import se2_relative

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class OnboardConfig:
    """How the onboard stack is wired: which controller, the matcher's latency, the height beams."""

    controller: str = "lqr"
    scan_match_latency: LatencyConfig = field(default_factory=lambda: LatencyConfig("fixed", 0.005))
    use_height_beams: bool = True
    use_ekf_prediction: bool = True

    def __post_init__(self) -> None:
        if self.controller not in ("lqr", "proportional"):
            raise ValueError(f"OnboardConfig.controller = {self.controller!r}: must be 'lqr' or 'proportional'")


@dataclass
class EstimateLog:
    """Estimates as the controller used them, one row per control tick."""

    t_s: list[float] = field(default_factory=list)
    position_m: list[FloatArray] = field(default_factory=list)
    velocity_mps: list[FloatArray] = field(default_factory=list)
    yaw_rad: list[float] = field(default_factory=list)
    cov_posvel: list[FloatArray] = field(default_factory=list)

    def add(self, e: StateEstimate) -> None:
        self.t_s.append(e.stamp_s)
        self.position_m.append(e.position_m)
        self.velocity_mps.append(e.velocity_mps)
        self.yaw_rad.append(e.yaw_rad)
        c = e.covariance
        idx = [0, 1, 2, 4, 5, 6]
        self.cov_posvel.append(c[np.ix_(idx, idx)])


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
        ekf_cfg: EkfConfig | None = None,
        history_cfg: HistoryConfig | None = None,
        lqr_cfg: LqrConfig | None = None,
        height_cfg: HeightConfig | None = None,
    ) -> None:
        self.cfg = cfg
        self.onboard = onboard or OnboardConfig()
        sim = cfg.sim
        ekf_cfg = ekf_cfg or EkfConfig(
            gravity_mps2=sim.vehicle.gravity_mps2,
            laser_offset_body_m=sim.laser.offset_body_m,
            attitude_rate_hz=sim.attitude.rate_hz,
        )
        ekf = Ekf(ekf_cfg, sim.imu, np.array(start_xyz_yaw[:3], dtype=np.float64), start_xyz_yaw[3], stamp_s)
        self.estimator = Estimator(ekf, history_cfg or HistoryConfig())
        self.matcher = ScanMatcher(cfg.scan_matcher)
        self.reference = reference
        lqr = lqr_cfg or LqrConfig()
        self.controller: PositionController | ProportionalController = (
            PositionController(model, lqr) if self.onboard.controller == "lqr" else ProportionalController(model, lqr)
        )
        self.height_cfg = height_cfg or HeightConfig()
        self._matches: DelayedQueue[ScanMatchEstimate] = DelayedQueue(self.onboard.scan_match_latency)
        self._now = stamp_s
        self._last_scan_laser_pose: FloatArray | None = None
        self.log = EstimateLog()
        self.matches_ok = 0
        self.matches_failed = 0
        self.poses_rejected = 0
        self.heights_used = 0
        self.commands = 0

    # --- sensor inputs -------------------------------------------------------------
    def on_imu(self, s: ImuSample) -> None:
        self._now = max(self._now, s.stamp_s)
        self.estimator.imu(s)
        self._deliver()

    def on_attitude(self, a: AttitudeSample) -> None:
        self._now = max(self._now, a.stamp_s)
        self.estimator.attitude(a)

    def on_scan(self, scan: LaserScan) -> None:
        roll, pitch = self.estimator.roll_pitch_at(scan.stamp_s)
        laser_now = self.estimator.ekf.laser_pose_xyt()
        prediction = None
        if self.onboard.use_ekf_prediction and self._last_scan_laser_pose is not None:
            prediction = se2_relative(self._last_scan_laser_pose, laser_now)
        self._last_scan_laser_pose = laser_now
        self._matches.run(self._now, lambda: self.matcher.process(scan, prediction, (roll, pitch)))
        if self.onboard.use_height_beams:
            h = height_from_scan(scan, roll, pitch, self.cfg.sim.laser, self.height_cfg)
            if h is not None and self.estimator.height(h.stamp_s, h.height_m, h.var_m2):
                self.heights_used += 1

    def _deliver(self) -> None:
        for m in self._matches.pop_ready(self._now):
            if m.ok:
                self.matches_ok += 1
                if not self.estimator.pose(m):
                    self.poses_rejected += 1
            else:
                self.matches_failed += 1

    def correction(self, stamp_s: float, pose_xyt: FloatArray, cov: FloatArray) -> CorrectionResult:
        """A late global pose (SLAM) for time ``stamp_s``: re-propagated through the history."""
        return self.estimator.correction(stamp_s, pose_xyt, cov)

    # --- control ---------------------------------------------------------------------
    def command(self, t: float) -> Command:
        self._now = max(self._now, t)
        self._deliver()
        est = self.estimator.estimate()
        sp = self.reference.update(t, est.position_m)
        cmd = self.controller.command(est, sp)
        self.log.add(est)
        self.commands += 1
        if not all(math.isfinite(v) for v in (cmd.pitch_rad, cmd.roll_rad, cmd.thrust, cmd.yaw_rate_radps)):
            raise FloatingPointError(f"controller produced a non-finite command at t = {t:.3f} s: {cmd}")
        return cmd
