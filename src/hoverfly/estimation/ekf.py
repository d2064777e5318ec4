"""The real-time EKF that fuses the IMU with scan-matcher poses and the laser height.

Bachrach, He, Roy, "Autonomous Flight in Unknown Indoor Environments", §5.2: a standard EKF
fuses the scan matcher's (x, y, theta) with the IMU's accelerations to estimate position,
velocity and acceleration, together with the IMU biases; the velocity is what lets the
controller damp the vehicle (§3.2).

Formulation (an error-free strapdown mechanization with the IMU as the control input, a
deviation from the paper's "accelerations as states", chosen because the truth needs no
dynamics model then: the accelerometer measures every acceleration the vehicle sees, air
disturbance included, while an acceleration state needs a made-up jerk model):

* state x (11,): p_world (3) m, v_world (3) m/s, yaw rad, accelerometer bias b_a (3,
  body) m/s^2, gyro z bias b_gz rad/s.  Index constants ``I_P``, ``I_V``, ``I_YAW``,
  ``I_BA``, ``I_BGZ``.
* roll and pitch are inputs, not states: the last :class:`AttitudeSample` (the onboard
  attitude estimate), carried forward between samples with the gyro's Euler rates.
* predict with one IMU sample held over the interval that ends at its stamp (its
  readings describe the motion just before it): with the roll, pitch and yaw at the
  interval's midpoint, a_world = R_world_body (f - b_a) - g e_z, p += v dt + a dt^2 / 2,
  v += a dt; the yaw rate comes from the bias-corrected body rates through the ZYX
  Euler-rate map, yaw' = (q sin(roll) + (r - b_gz) cos(roll)) / cos(pitch).  The
  "acceleration" of the estimate is this a_world of the latest sample.
* process noise: the IMU's white noise (Kalibr densities, held over the step, so the
  velocity variance grows by density^2 dt), the attitude samples' white noise (each tilt
  error of sigma tips the measured specific force by g sigma for one attitude period),
  an unmodelled-acceleration density, and the biases' random walks.  The attitude's
  constant bias is indistinguishable from an accelerometer bias in x and y of
  g (pitch bias, -roll bias) and is absorbed into b_a; its prior std covers it.
* updates: the scan-matcher pose of the laser (x, y, yaw) with its covariance, through
  the laser's mount offset (the laser sits ``laser_offset_body_m`` from the body origin;
  with tilt a vertical offset moves the laser sideways by up to offset_z sin(tilt)); the
  laser height (p_z - floor_z_m); each gated by its Mahalanobis distance against the
  chi-square quantile ``gate_probability``, applied with the Joseph form.

The scan matcher reports poses in its own odometry frame (origin = its first scan).  The
EKF keeps ``T_world_odom`` (an SE(2) anchor, not a state): a pose measurement is mapped
to the world as T_world_odom (+) pose_odom, its covariance rotated with it.  Unless set
with :meth:`Ekf.set_odom_anchor`, the first pose measurement sets the anchor so that it
agrees with the filter's prediction (with the filter started at the true start pose and
the matcher's first scan there, that is the start pose) and is not also used as an update.
A late SLAM correction (:meth:`Ekf.replace_pose`) replaces the pose and shifts the anchor by
the same rigid motion, so the later odometry poses agree with the correction instead of
pulling the estimate back (paper §5.3; see :mod:`hoverfly.estimation.history`).

Time: the filter's clock is the stamp of the last input.  Every input must be at or after
it (a ``ValueError`` otherwise); a measurement between IMU samples is reached by holding the
last IMU sample.  Late inputs are the business of :class:`hoverfly.estimation.history.Estimator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from hoverfly.config import ConfigError, ImuConfig
from hoverfly.messages import AttitudeSample, ImuSample, ScanMatchEstimate, StateEstimate

FloatArray = NDArray[np.float64]

N_STATE = 11
I_P = slice(0, 3)
I_V = slice(3, 6)
I_YAW = 6
I_BA = slice(7, 10)
I_BGZ = 10
_POSE_IDX = np.array([0, 1, I_YAW])
STAMP_TOLERANCE_S = 1e-9
"""Inputs this much before the filter's clock count as simultaneous with it (float round-off of stamps)."""

_COUNTERS = (
    "imu_samples",
    "attitude_samples",
    "poses_accepted",
    "poses_rejected",
    "poses_not_ok",
    "heights_accepted",
    "heights_rejected",
    "pose_replacements",
)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _rotation(roll: float, pitch: float, yaw: float) -> FloatArray:
    """R_world_body = Rz(yaw) Ry(pitch) Rx(roll) (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _se2_compose(a: FloatArray, b: FloatArray) -> FloatArray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], _wrap(a[2] + b[2])])


def _se2_inverse(a: FloatArray) -> FloatArray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], _wrap(-a[2])])


def _check_number(cls: str, name: str, v: float, lo: float, hi: float, lo_open: bool = False) -> None:
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise ConfigError(f"{cls}.{name}: expected a finite number, got {v!r}")
    if v < lo or (lo_open and v == lo) or v > hi:
        raise ConfigError(f"{cls}.{name} = {v}: must be in {'(' if lo_open else '['}{lo}, {hi}]")


@dataclass(frozen=True)
class EkfConfig:
    """Noise model and options of :class:`Ekf` (the IMU's own noise comes from its ImuConfig).

    ``attitude_*``: the onboard roll/pitch estimate's white noise std, constant bias std
    and sample rate.  ``accel_unmodelled_density_mps2_per_sqrt_hz`` and
    ``yaw_unmodelled_density_radps_per_sqrt_hz`` add white process noise for what the
    model leaves out (sampling of a changing acceleration, the unestimated gyro x/y
    biases).  ``laser_offset_body_m`` is the laser's mount in the body frame (FLU);
    ``floor_z_m`` the world height of the floor the height beams see.  A measurement
    whose squared Mahalanobis distance exceeds the chi-square quantile
    ``gate_probability`` (for its degrees of freedom) is rejected; 1.0 disables gating.
    """

    gravity_mps2: float = 9.81
    initial_position_std_m: float = 0.01
    initial_velocity_std_mps: float = 0.02
    initial_yaw_std_rad: float = 0.005
    attitude_noise_std_rad: float = 0.003
    attitude_bias_std_rad: float = 0.005
    attitude_rate_hz: float = 100.0
    accel_unmodelled_density_mps2_per_sqrt_hz: float = 0.002
    yaw_unmodelled_density_radps_per_sqrt_hz: float = 1.0e-4
    laser_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.08)
    floor_z_m: float = 0.0
    gate_probability: float = 0.999

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check_number(n, "gravity_mps2", self.gravity_mps2, 0.0, 20.0, lo_open=True)
        _check_number(n, "initial_position_std_m", self.initial_position_std_m, 0.0, 100.0, lo_open=True)
        _check_number(n, "initial_velocity_std_mps", self.initial_velocity_std_mps, 0.0, 100.0, lo_open=True)
        _check_number(n, "initial_yaw_std_rad", self.initial_yaw_std_rad, 0.0, 10.0, lo_open=True)
        _check_number(n, "attitude_noise_std_rad", self.attitude_noise_std_rad, 0.0, 0.5)
        _check_number(n, "attitude_bias_std_rad", self.attitude_bias_std_rad, 0.0, 0.5)
        _check_number(n, "attitude_rate_hz", self.attitude_rate_hz, 1.0, 2000.0)
        _check_number(
            n, "accel_unmodelled_density_mps2_per_sqrt_hz", self.accel_unmodelled_density_mps2_per_sqrt_hz, 0.0, 10.0
        )
        _check_number(
            n, "yaw_unmodelled_density_radps_per_sqrt_hz", self.yaw_unmodelled_density_radps_per_sqrt_hz, 0.0, 10.0
        )
        if len(self.laser_offset_body_m) != 3:
            raise ConfigError(
                f"{n}.laser_offset_body_m: expected 3 values (x, y, z) m, got {self.laser_offset_body_m!r}"
            )
        for i, v in enumerate(self.laser_offset_body_m):
            _check_number(n, f"laser_offset_body_m[{i}]", v, -2.0, 2.0)
        object.__setattr__(self, "laser_offset_body_m", tuple(float(v) for v in self.laser_offset_body_m))
        _check_number(n, "floor_z_m", self.floor_z_m, -1000.0, 1000.0)
        _check_number(n, "gate_probability", self.gate_probability, 0.5, 1.0)


@dataclass(frozen=True)
class EkfStats:
    """Counts of what the filter did with its inputs."""

    imu_samples: int
    attitude_samples: int
    poses_accepted: int
    poses_rejected: int
    poses_not_ok: int
    heights_accepted: int
    heights_rejected: int
    pose_replacements: int


@dataclass(frozen=True)
class EkfSnapshot:
    """Everything :class:`Ekf` needs to resume from a past moment (arrays are private copies)."""

    stamp_s: float
    x: FloatArray
    P: FloatArray
    roll_rad: float
    pitch_rad: float
    imu_accel_mps2: FloatArray | None
    imu_gyro_radps: FloatArray | None
    anchor_world_odom_xyt: FloatArray | None
    counters: tuple[int, ...]


# ------------------------------------------------------------------ input checks


def _vec(v: ArrayLike, shape: tuple[int, ...], what: str) -> FloatArray:
    try:
        a = np.array(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a numeric array of shape {shape}, got {v!r}") from None
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what}: must be finite, got {a.tolist()}")
    return a


def _stamp(t: float, what: str) -> float:
    if isinstance(t, bool) or not isinstance(t, (int, float, np.floating)) or not math.isfinite(t):
        raise ValueError(f"{what}: expected a finite time in seconds, got {t!r}")
    return float(t)


def check_covariance(cov: ArrayLike, n: int, what: str) -> FloatArray:
    """A finite, symmetric, positive semi-definite (n, n) covariance (symmetrized copy), else ValueError."""
    c = _vec(cov, (n, n), what)
    scale = float(np.max(np.abs(c))) if c.size else 0.0
    if not np.allclose(c, c.T, rtol=0.0, atol=1e-9 * scale + 1e-15):
        raise ValueError(f"{what}: must be symmetric, got {c.tolist()}")
    c = 0.5 * (c + c.T)
    w = np.linalg.eigvalsh(c)
    if w[0] < -1e-9 * max(scale, 1e-300):
        raise ValueError(f"{what}: must be positive semi-definite, smallest eigenvalue {w[0]:.3g}")
    return c


def check_imu(s: ImuSample) -> tuple[float, FloatArray, FloatArray]:
    """(stamp_s, accel (3,), gyro (3,)) of a valid ImuSample, else ValueError."""
    if not isinstance(s, ImuSample):
        raise ValueError(f"predict_imu: expected an ImuSample, got {type(s).__name__}")
    return (
        _stamp(s.stamp_s, "ImuSample.stamp_s"),
        _vec(s.accel_mps2, (3,), "ImuSample.accel_mps2"),
        _vec(s.gyro_radps, (3,), "ImuSample.gyro_radps"),
    )


def check_attitude(a: AttitudeSample) -> tuple[float, float, float]:
    """(stamp_s, roll, pitch) of a valid AttitudeSample (|angles| < 1.2 rad), else ValueError."""
    if not isinstance(a, AttitudeSample):
        raise ValueError(f"set_attitude: expected an AttitudeSample, got {type(a).__name__}")
    t = _stamp(a.stamp_s, "AttitudeSample.stamp_s")
    for name in ("roll_rad", "pitch_rad"):
        v = getattr(a, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
            raise ValueError(f"AttitudeSample.{name}: expected a finite angle, got {v!r}")
        if abs(float(v)) >= 1.2:
            raise ValueError(f"AttitudeSample.{name} = {v}: must be in (-1.2, 1.2) rad")
    return t, float(a.roll_rad), float(a.pitch_rad)


PoseInput = ScanMatchEstimate | tuple[float, ArrayLike, ArrayLike]


def check_pose(m: PoseInput) -> tuple[float, FloatArray, FloatArray, bool]:
    """(stamp_s, xyt (3,), cov (3, 3), ok) of a ScanMatchEstimate or (stamp_s, xyt, cov), else ValueError."""
    if isinstance(m, ScanMatchEstimate):
        t = _stamp(m.stamp_s, "ScanMatchEstimate.stamp_s")
        if not m.ok:
            return t, np.zeros(3), np.zeros((3, 3)), False
        return (
            t,
            _vec(m.pose_xyt, (3,), "ScanMatchEstimate.pose_xyt"),
            check_covariance(m.covariance, 3, "ScanMatchEstimate.covariance"),
            True,
        )
    if not isinstance(m, tuple) or len(m) != 3:
        raise ValueError(f"update_pose: expected a ScanMatchEstimate or (stamp_s, xyt, cov), got {m!r}")
    return (
        _stamp(m[0], "pose stamp_s"),
        _vec(m[1], (3,), "pose xyt"),
        check_covariance(m[2], 3, "pose covariance"),
        True,
    )


def check_correction(stamp_s: float, pose_xyt: ArrayLike, cov: ArrayLike) -> tuple[float, FloatArray, FloatArray]:
    """(stamp_s, pose_xyt (3,), cov (3, 3)) of a valid correction, else ValueError."""
    return (
        _stamp(stamp_s, "correction stamp_s"),
        _vec(pose_xyt, (3,), "correction pose_xyt"),
        check_covariance(cov, 3, "correction covariance"),
    )


def check_height(stamp_s: float, height_m: float, var_m2: float) -> tuple[float, float, float]:
    """(stamp_s, height_m, var_m2) of a valid height measurement, else ValueError."""
    t = _stamp(stamp_s, "height stamp_s")
    if isinstance(height_m, bool) or not isinstance(height_m, (int, float, np.floating)) or not math.isfinite(height_m):
        raise ValueError(f"height_m: expected a finite height in metres, got {height_m!r}")
    if (
        isinstance(var_m2, bool)
        or not isinstance(var_m2, (int, float, np.floating))
        or not (math.isfinite(var_m2) and var_m2 >= 0.0)
    ):
        raise ValueError(f"var_m2: expected a finite variance >= 0 m^2, got {var_m2!r}")
    return t, float(height_m), float(var_m2)


# ------------------------------------------------------------------ the filter


class Ekf:
    """EKF over p, v, yaw and the IMU biases (see the module docstring), started at rest.

    ``initial_position_m`` (3,) world and ``initial_yaw_rad`` are the start pose (the
    matcher's odometry frame is anchored there unless :meth:`set_odom_anchor` says
    otherwise); ``stamp_s`` starts the clock.  The bias priors come from ``imu_cfg``.
    """

    def __init__(
        self, cfg: EkfConfig, imu_cfg: ImuConfig, initial_position_m: ArrayLike, initial_yaw_rad: float, stamp_s: float
    ) -> None:
        if not isinstance(cfg, EkfConfig):
            raise ValueError(f"Ekf: cfg must be an EkfConfig, got {type(cfg).__name__}")
        if not isinstance(imu_cfg, ImuConfig):
            raise ValueError(f"Ekf: imu_cfg must be an ImuConfig, got {type(imu_cfg).__name__}")
        p0 = _vec(initial_position_m, (3,), "Ekf initial_position_m")
        yaw0 = _stamp(initial_yaw_rad, "Ekf initial_yaw_rad")
        self.cfg = cfg
        self.imu_cfg = imu_cfg
        self._g = cfg.gravity_mps2
        self._offset = np.array(cfg.laser_offset_body_m)
        self._x = np.zeros(N_STATE)
        self._x[I_P] = p0
        self._x[I_YAW] = _wrap(yaw0)
        ba_xy = math.hypot(imu_cfg.accel_bias_initial_std_mps2, self._g * cfg.attitude_bias_std_rad)
        var = np.array(
            [cfg.initial_position_std_m**2] * 3
            + [cfg.initial_velocity_std_mps**2] * 3
            + [cfg.initial_yaw_std_rad**2]
            + [ba_xy**2, ba_xy**2, imu_cfg.accel_bias_initial_std_mps2**2]
            + [imu_cfg.gyro_bias_initial_std_radps**2]
        )
        # A zero prior (a config with zero bias std) would make P singular: keep a floor.
        self._P = np.diag(np.maximum(var, 1e-18))
        self._stamp = _stamp(stamp_s, "Ekf stamp_s")
        self._roll = 0.0
        self._pitch = 0.0
        self._imu_f: FloatArray | None = None
        self._imu_w: FloatArray | None = None
        self._anchor: FloatArray | None = None
        self._counts = [0] * len(_COUNTERS)
        # Process-noise densities (variance per second) of the acceleration in x, y (with the tilt noise) and z.
        q_acc = imu_cfg.accel_noise_density_mps2_per_sqrt_hz**2 + cfg.accel_unmodelled_density_mps2_per_sqrt_hz**2
        q_tilt = (self._g * cfg.attitude_noise_std_rad) ** 2 / cfg.attitude_rate_hz
        self._q_acc = np.array([q_acc + q_tilt, q_acc + q_tilt, q_acc])
        self._q_gyro = imu_cfg.gyro_noise_density_radps_per_sqrt_hz**2
        self._q_yaw_extra = cfg.yaw_unmodelled_density_radps_per_sqrt_hz**2
        self._q_ba = imu_cfg.accel_random_walk_mps3_per_sqrt_hz**2
        self._q_bg = imu_cfg.gyro_random_walk_radps2_per_sqrt_hz**2
        p = cfg.gate_probability
        self._gate3 = math.inf if p >= 1.0 else float(chi2.ppf(p, 3))
        self._gate1 = math.inf if p >= 1.0 else float(chi2.ppf(p, 1))
        self._F = np.eye(N_STATE)
        self._F_dt = math.nan
        self._Q = np.zeros((N_STATE, N_STATE))
        self._eye = np.eye(N_STATE)
        self._H_height = np.zeros((1, N_STATE))
        self._H_height[0, 2] = 1.0
        self.last_pose_mahalanobis2 = math.nan
        self.last_height_mahalanobis2 = math.nan

    # -------------------------------------------------------------- accessors

    @property
    def stamp_s(self) -> float:
        """The filter's clock: the stamp of its last input (s)."""
        return self._stamp

    @property
    def x(self) -> FloatArray:
        """State mean (11,) (a copy); layout in the module docstring."""
        return self._x.copy()

    @property
    def P(self) -> FloatArray:
        """State covariance (11, 11) (a copy)."""
        return self._P.copy()

    @property
    def accel_bias_mps2(self) -> FloatArray:
        """Estimated accelerometer bias (3,) body, m/s^2 (x, y include the attitude sensor's bias, see above)."""
        return self._x[I_BA].copy()

    @property
    def gyro_bias_z_radps(self) -> float:
        """Estimated gyro z bias, rad/s."""
        return float(self._x[I_BGZ])

    @property
    def roll_pitch_rad(self) -> tuple[float, float]:
        """The roll and pitch (rad) the filter rotates with now (the last attitude sample, carried by the gyro)."""
        return self._roll, self._pitch

    @property
    def odom_anchor_xyt(self) -> FloatArray | None:
        """T_world_odom (x m, y m, theta rad), or None until the first pose measurement."""
        return None if self._anchor is None else self._anchor.copy()

    @property
    def stats(self) -> EkfStats:
        return EkfStats(**dict(zip(_COUNTERS, self._counts, strict=True)))

    def set_odom_anchor(self, T_world_odom_xyt: ArrayLike) -> None:
        """Set T_world_odom, the scan matcher's odometry frame (its first scan) in the world."""
        a = _vec(T_world_odom_xyt, (3,), "T_world_odom_xyt")
        a[2] = _wrap(float(a[2]))
        self._anchor = a

    def get_state(self) -> EkfSnapshot:
        return EkfSnapshot(
            stamp_s=self._stamp,
            x=self._x.copy(),
            P=self._P.copy(),
            roll_rad=self._roll,
            pitch_rad=self._pitch,
            imu_accel_mps2=self._imu_f,
            imu_gyro_radps=self._imu_w,
            anchor_world_odom_xyt=None if self._anchor is None else self._anchor.copy(),
            counters=tuple(self._counts),
        )

    def set_state(self, s: EkfSnapshot) -> None:
        """Resume from a snapshot taken by :meth:`get_state` (of a filter with the same configs)."""
        if not isinstance(s, EkfSnapshot):
            raise ValueError(f"set_state: expected an EkfSnapshot, got {type(s).__name__}")
        if s.x.shape != (N_STATE,) or s.P.shape != (N_STATE, N_STATE):
            raise ValueError(f"set_state: snapshot has x {s.x.shape}, P {s.P.shape}; expected (11,), (11, 11)")
        self._stamp = s.stamp_s
        self._x = s.x.copy()
        self._P = s.P.copy()
        self._roll, self._pitch = s.roll_rad, s.pitch_rad
        # The IMU arrays are never written in place, so sharing them with the snapshot is safe.
        self._imu_f, self._imu_w = s.imu_accel_mps2, s.imu_gyro_radps
        self._anchor = None if s.anchor_world_odom_xyt is None else s.anchor_world_odom_xyt.copy()
        self._counts = list(s.counters)

    # -------------------------------------------------------------- prediction

    def _advance_to(self, t: float, what: str) -> None:
        """Predict to time t with the last IMU sample held (nothing to do if t is the current time)."""
        if t < self._stamp - STAMP_TOLERANCE_S:
            raise ValueError(
                f"{what} = {t:.9f} s is before the filter time {self._stamp:.9f} s: time must not go backwards "
                "(late measurements go through estimation.history.Estimator)"
            )
        dt = t - self._stamp
        if dt > 0.0:
            self._propagate(dt, self._imu_f, self._imu_w)
            self._stamp = t

    def predict_imu(self, s: ImuSample) -> None:
        """Propagate to ``s.stamp_s`` with ``s`` held over the interval since the filter time (backward hold)."""
        self.predict_imu_checked(*check_imu(s))

    def predict_imu_checked(self, t: float, f: FloatArray, w: FloatArray) -> None:
        """:meth:`predict_imu` with the sample already checked by :func:`check_imu` (stamp, accel, gyro)."""
        if t < self._stamp - STAMP_TOLERANCE_S:
            raise ValueError(
                f"ImuSample.stamp_s = {t:.9f} s is before the filter time {self._stamp:.9f} s: "
                "time must not go backwards"
            )
        dt = t - self._stamp
        if dt > 0.0:
            self._propagate(dt, f, w)
            self._stamp = t
        self._imu_f, self._imu_w = f, w
        self._counts[0] += 1

    def _propagate(self, dt: float, f_meas: FloatArray | None, w_meas: FloatArray | None) -> None:
        x, F = self._x, self._F
        roll, pitch, yaw = self._roll, self._pitch, float(x[I_YAW])
        cr, sr = math.cos(roll), math.sin(roll)
        cp = math.cos(pitch)
        h2 = 0.5 * dt * dt
        if f_meas is None or w_meas is None:
            # No IMU yet: hold still (the vehicle starts at rest).
            dyaw = 0.0
            a = np.zeros(3)
            B = np.zeros((3, 5))
            B[:, 1:4] = -_rotation(roll, pitch, yaw)
            f_yaw_bg = 0.0
        else:
            wp, wq, wr = float(w_meas[0]), float(w_meas[1]), float(w_meas[2]) - float(x[I_BGZ])
            qs_rc = wq * sr + wr * cr
            droll = (wp + qs_rc * math.tan(pitch)) * dt
            dpitch = (wq * cr - wr * sr) * dt
            dyaw = qs_rc / cp * dt
            R = _rotation(roll + 0.5 * droll, pitch + 0.5 * dpitch, yaw + 0.5 * dyaw)
            Rf = R @ (f_meas - x[I_BA])
            a = Rf - (0.0, 0.0, self._g)
            # Columns yaw, b_a (3), b_gz of d a / d x: d a / d yaw = e_z x (R f); the midpoint yaw moves with b_gz.
            dady0, dady1 = -float(Rf[1]), float(Rf[0])
            dym_db = -0.5 * cr / cp * dt
            B = np.empty((3, 5))
            B[:, 0] = (dady0, dady1, 0.0)
            B[:, 1:4] = -R
            B[:, 4] = (dady0 * dym_db, dady1 * dym_db, 0.0)
            f_yaw_bg = -cr / cp * dt
            self._roll = roll + droll
            self._pitch = pitch + dpitch
        if dt != self._F_dt:
            F[0, 3] = F[1, 4] = F[2, 5] = dt
            self._F_dt = dt
            self._Q = self._process_noise(dt)
        F[0:3, 6:11] = B * h2
        F[3:6, 6:11] = B * dt
        F[I_YAW, I_BGZ] = f_yaw_bg
        # Mean.
        x[I_P] += x[I_V] * dt + a * h2
        x[I_V] += a * dt
        x[I_YAW] = _wrap(yaw + dyaw)
        P = F @ self._P @ F.T
        P += self._Q
        # The gyro's share of the yaw noise grows as 1 / cos(pitch)^2 (the Euler-rate map).
        P[I_YAW, I_YAW] += self._q_gyro * (1.0 / (cp * cp) - 1.0) * dt
        self._P = 0.5 * (P + P.T)

    def _process_noise(self, dt: float) -> FloatArray:
        """Discrete process noise (11, 11) of a step of dt at zero tilt."""
        Q = np.zeros((N_STATE, N_STATE))
        h2 = 0.5 * dt * dt
        qa = self._q_acc
        for i in range(3):
            # Acceleration noise held over the step maps through [dt^2/2, dt].
            Q[i, i] = qa[i] * h2 * h2 / dt
            Q[i, 3 + i] = Q[3 + i, i] = qa[i] * h2
            Q[3 + i, 3 + i] = qa[i] * dt
        Q[I_YAW, I_YAW] = (self._q_gyro + self._q_yaw_extra) * dt
        Q[7, 7] = Q[8, 8] = Q[9, 9] = self._q_ba * dt
        Q[I_BGZ, I_BGZ] = self._q_bg * dt
        return Q

    # -------------------------------------------------------------- inputs and updates

    def set_attitude(self, a: AttitudeSample) -> None:
        """Take the onboard roll and pitch at ``a.stamp_s`` (predicting there first)."""
        self.set_attitude_checked(*check_attitude(a))

    def set_attitude_checked(self, t: float, roll: float, pitch: float) -> None:
        """:meth:`set_attitude` with the sample already checked by :func:`check_attitude`."""
        self._advance_to(t, "AttitudeSample.stamp_s")
        self._roll, self._pitch = roll, pitch
        self._counts[1] += 1

    def _laser_pose(self) -> tuple[FloatArray, FloatArray]:
        """Predicted laser pose (3,) world and its Jacobian (3, 11)."""
        x = self._x
        R = _rotation(self._roll, self._pitch, float(x[I_YAW]))
        o = R @ self._offset
        h = np.array([x[0] + o[0], x[1] + o[1], x[I_YAW]])
        H = np.zeros((3, N_STATE))
        H[0, 0] = H[1, 1] = H[2, I_YAW] = 1.0
        H[0, I_YAW] = -o[1]
        H[1, I_YAW] = o[0]
        return h, H

    def _update(self, y: FloatArray, H: FloatArray, Rm: FloatArray, gate: float) -> tuple[bool, float]:
        """Gated Joseph-form update with innovation y (m,), Jacobian H (m, 11), noise Rm (m, m)."""
        P = self._P
        PHt = P @ H.T
        S = H @ PHt + Rm
        try:
            Sinv = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            return False, math.inf
        d2 = float(y @ Sinv @ y)
        if not d2 <= gate:
            return False, d2
        K = PHt @ Sinv
        self._x += K @ y
        self._x[I_YAW] = _wrap(float(self._x[I_YAW]))
        A = self._eye - K @ H
        P = A @ P @ A.T + K @ Rm @ K.T
        self._P = 0.5 * (P + P.T)
        return True, d2

    def update_pose(self, m: PoseInput) -> bool:
        """Fuse a scan-matcher pose of the laser in the odometry frame; True if accepted.

        ``m`` is a :class:`ScanMatchEstimate` (``ok`` False: ignored, counted) or
        (stamp_s, pose_xyt (3,) odom, covariance (3, 3)).  The first pose sets the odometry
        anchor if none is set (returns True without an update).
        """
        return self.update_pose_checked(*check_pose(m))

    def update_pose_checked(self, t: float, z_odom: FloatArray, C_odom: FloatArray, ok: bool) -> bool:
        """:meth:`update_pose` with the measurement already checked by :func:`check_pose`."""
        self._advance_to(t, "pose stamp_s")
        if not ok:
            self._counts[4] += 1
            return False
        h, H = self._laser_pose()
        if self._anchor is None:
            self._anchor = _se2_compose(h, _se2_inverse(z_odom))
            self._counts[2] += 1
            return True
        z = _se2_compose(self._anchor, z_odom)
        c, s = math.cos(self._anchor[2]), math.sin(self._anchor[2])
        J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        C = J @ C_odom @ J.T
        y = z - h
        y[2] = _wrap(float(y[2]))
        ok_, d2 = self._update(y, H, C, self._gate3)
        self.last_pose_mahalanobis2 = d2
        self._counts[2 if ok_ else 3] += 1
        return ok_

    def update_height(self, stamp_s: float, height_m: float, var_m2: float) -> bool:
        """Fuse a height of the body origin above the floor (m, variance m^2); True if accepted."""
        return self.update_height_checked(*check_height(stamp_s, height_m, var_m2))

    def update_height_checked(self, t: float, height_m: float, var_m2: float) -> bool:
        """:meth:`update_height` with the arguments already checked by :func:`check_height`."""
        self._advance_to(t, "height stamp_s")
        y = np.array([height_m - (float(self._x[2]) - self.cfg.floor_z_m)])
        ok, d2 = self._update(y, self._H_height, np.array([[var_m2]]), self._gate1)
        self.last_height_mahalanobis2 = d2
        self._counts[5 if ok else 6] += 1
        return ok

    def replace_pose(self, stamp_s: float, pose_xyt: ArrayLike, cov: ArrayLike) -> FloatArray:
        """Replace the (x, y, yaw) estimate at ``stamp_s`` by a correction of the laser pose in the world.

        Predicts to ``stamp_s``, sets the body x, y, yaw so the laser sits at ``pose_xyt``
        (3,) world and their covariance block to ``cov`` (3, 3) (carried to the body, no
        cross-covariance with the other states), rotates the velocity with the yaw change,
        and moves the odometry anchor by the same rigid motion.  Returns that motion
        delta_xyt (3,) (the correction composed with the inverse of the old laser pose).
        """
        return self.replace_pose_checked(*check_correction(stamp_s, pose_xyt, cov))

    def replace_pose_checked(self, t: float, z: FloatArray, C: FloatArray) -> FloatArray:
        """:meth:`replace_pose` with the arguments already checked by :func:`check_correction`."""
        self._advance_to(t, "correction stamp_s")
        h_old, _ = self._laser_pose()
        delta = _se2_compose(z, _se2_inverse(h_old))
        o = _rotation(self._roll, self._pitch, float(z[2])) @ self._offset
        x = self._x
        x[0], x[1], x[I_YAW] = z[0] - o[0], z[1] - o[1], _wrap(float(z[2]))
        c, s = math.cos(delta[2]), math.sin(delta[2])
        T = np.eye(N_STATE)
        T[3:5, 3:5] = [[c, -s], [s, c]]
        x[3:5] = T[3:5, 3:5] @ x[3:5]
        P = T @ self._P @ T.T
        J = np.array([[1.0, 0.0, o[1]], [0.0, 1.0, -o[0]], [0.0, 0.0, 1.0]])  # laser pose -> body pose
        P[_POSE_IDX, :] = 0.0
        P[:, _POSE_IDX] = 0.0
        P[np.ix_(_POSE_IDX, _POSE_IDX)] = J @ C @ J.T
        self._P = 0.5 * (P + P.T)
        if self._anchor is not None:
            self._anchor = _se2_compose(delta, self._anchor)
        self._counts[7] += 1
        return delta

    # -------------------------------------------------------------- output

    def laser_pose_xyt(self) -> FloatArray:
        """The laser's planar pose (x m, y m, yaw rad) in the world now: the body pose moved by the mount offset."""
        return self._laser_pose()[0]

    def acceleration_world_mps2(self) -> FloatArray:
        """Bias-corrected world acceleration (3,) m/s^2 of the last IMU sample (zero before any)."""
        if self._imu_f is None:
            return np.zeros(3)
        R = _rotation(self._roll, self._pitch, float(self._x[I_YAW]))
        a = R @ (self._imu_f - self._x[I_BA])
        a[2] -= self._g
        return np.asarray(a)

    def estimate(self) -> StateEstimate:
        """The state now, with its covariance over (x, y, z, yaw, vx, vy, vz, yaw_rate)."""
        x = self._x
        cr, sr = math.cos(self._roll), math.sin(self._roll)
        cp = math.cos(self._pitch)
        J = np.zeros((8, N_STATE))
        J[0, 0] = J[1, 1] = J[2, 2] = J[3, I_YAW] = J[4, 3] = J[5, 4] = J[6, 5] = 1.0
        J[7, I_BGZ] = -cr / cp
        cov = J @ self._P @ J.T
        if self._imu_w is None:
            yaw_rate = 0.0
        else:
            w = self._imu_w
            yaw_rate = (float(w[1]) * sr + (float(w[2]) - float(x[I_BGZ])) * cr) / cp
            cov[7, 7] += self._q_gyro * self.imu_cfg.rate_hz / (cp * cp)
        return StateEstimate(
            stamp_s=self._stamp,
            position_m=x[I_P].copy(),
            velocity_mps=x[I_V].copy(),
            acceleration_mps2=self.acceleration_world_mps2(),
            yaw_rad=float(x[I_YAW]),
            yaw_rate_radps=yaw_rate,
            covariance=cov,
        )
