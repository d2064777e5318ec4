"""The real-time EKF that fuses the IMU with scan-matcher poses and the laser height.

Bachrach, He, Roy, "Autonomous Flight in Unknown Indoor Environments", §5.2: an EKF fuses
the scan matcher's (x, y, theta) with the IMU to estimate position, velocity and
acceleration with the IMU biases; the velocity lets the controller damp the vehicle (§3.2).
Deviation: the IMU is the control input of an error-free strapdown mechanisation instead of
a measurement of acceleration states, so the prediction needs no made-up jerk model; the
reported acceleration is the bias-corrected world acceleration of the latest sample.

State x (19,), index constants ``I_*``: p_world (3) m, v_world (3) m/s, yaw rad, the
accelerometer bias b_a (3, body) m/s^2, the gyro z bias b_gz rad/s, the scan matcher's
odometry frame T_world_odom (3: x m, y m, theta rad), its bias b_odom (3, world) and the
attitude sensor's bias (roll, pitch) rad as the laser height sees it.  Roll and pitch are
inputs (the onboard attitude estimate, carried between samples by the gyro), not states.

Inputs are frozen records checked when built (:class:`ImuInput`, :class:`AttitudeInput`,
:class:`PoseInput`, :class:`HeightInput`, :class:`CorrectionInput`), all taken by
:meth:`Ekf.apply`, which predicts to the input's stamp and returns an :class:`Outcome`:

* an IMU sample predicts over the interval that ends at its stamp (specific force held,
  body rates averaged with the previous sample's, attitude at the interval's midpoint);
* a scan-matcher pose of the laser in the odometry frame, z = T_world_odom^-1 (+) (laser
  pose + b_odom), the laser at ``laser_offset_body_m`` from the body origin;
* a laser height, p_z - floor_z_m plus the attitude bias's share of the tilt correction;
* a late SLAM correction of the laser pose in the world (paper §5.3), which replaces the
  pose and re-anchors the odometry frame (:mod:`hoverfly.estimation.history`).

Poses and heights are gated by their Mahalanobis distance against the chi-square quantile
``gate_probability`` and applied in the Joseph form.  The odometry frame drifts: the anchor
is a random walk stepped at every new keyframe, b_odom a Gauss-Markov process in the
distance the matcher moves; the first pose sets the anchor unless :meth:`Ekf.set_odom_anchor`
did.  The prediction and the update are numba kernels
(:mod:`hoverfly.estimation._kernels`) with plain-numpy references
(:func:`propagate_reference`, :func:`joseph_update_reference`).

Time: the filter's clock is the stamp of its last input; an input before it raises
``ValueError`` (late inputs are the business of :class:`hoverfly.estimation.history.Estimator`).
The noise model, its derivation and calibration and the measured accuracy:
docs/estimation.md.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from hoverfly.estimation import _kernels
from hoverfly.messages import AttitudeSample, ImuSample, ScanMatchEstimate, StateEstimate
from hoverfly.sim.config import ImuConfig
from hoverfly.transform import rot_from_rpy, se2_compose, se2_inverse, wrap_angle
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]

N_STATE = 19
I_P = slice(0, 3)
I_V = slice(3, 6)
I_YAW = 6
I_BA = slice(7, 10)
I_BGZ = 10
I_ANCHOR = slice(11, 14)
I_ODOM_BIAS = slice(14, 17)
I_ATT_BIAS = slice(17, 19)
# The vehicle's own states (not the odometry frame's, nor the attitude bias): what a gated run's recovery widens.
_KINEMATIC = np.r_[0:11]
_POSE_IDX = np.array([0, 1, I_YAW])
_EST_SEL = np.array([0, 1, 2, I_YAW, 3, 4, 5])
_EST_ROWS, _EST_COLS = _EST_SEL[:, None], _EST_SEL[None, :]
STAMP_TOLERANCE_S = 1e-9
"""Inputs this much before the filter's clock count as simultaneous with it (float round-off of stamps)."""
VARIANCE_FLOOR = 1e-12
"""Variance (m^2, rad^2) kept on states that are known exactly (an unset anchor, the odometry bias at its
origin), so that P stays positive definite: 1 micrometre, 1 microradian."""


def _check_number(cls: str, name: str, v: float, lo: float, hi: float, lo_open: bool = False) -> None:
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise ConfigError(f"{cls}.{name}: expected a finite number, got {v!r}")
    if v < lo or (lo_open and v == lo) or v > hi:
        raise ConfigError(f"{cls}.{name} = {v}: must be in {'(' if lo_open else '['}{lo}, {hi}]")


@dataclass(frozen=True)
class EkfConfig:
    """Noise model and options of :class:`Ekf` (the IMU's own noise comes from its ImuConfig).

    ``attitude_*``: the onboard roll/pitch estimate's white noise std, constant bias std
    and sample rate.  ``accel_unmodelled_density_mps2_per_sqrt_hz`` (horizontal),
    ``accel_unmodelled_vertical_density_mps2_per_sqrt_hz`` and
    ``yaw_unmodelled_density_radps_per_sqrt_hz`` add white process noise for what the
    model leaves out (sampling of a changing acceleration, the unestimated gyro x/y
    biases).  ``laser_offset_body_m`` is the laser's mount in the body frame (FLU);
    ``floor_z_m`` the world height of the floor the height beams see.  A measurement
    whose squared Mahalanobis distance exceeds the chi-square quantile
    ``gate_probability`` (for its degrees of freedom) is rejected; 1.0 disables gating.  After
    ``gate_recover_after`` scan-matcher poses in a row were rejected (0: never), the next one is
    taken with its noise inflated just enough to pass the gate, and so is every one after it until
    one passes as it is: a filter that claimed too much walks back to the matcher instead of
    dead-reckoning on the IMU for good.  With ``gate_recover`` "state" the filter's own uncertainty is
    inflated instead: the vehicle's position, velocity, yaw and IMU biases (not the odometry frame's
    states), by the smallest power-of-4 factor from the gate's ratio on with which the match passes with
    its own noise.  Gated run after run means the filter is wrong, not the matches (an accelerometer bias
    jump: the matches stayed within 2 cm while the measurement-inflating recovery let the estimate go
    4 m off in 17 s; docs/failsafes.md); and inflated noise moves the filter only a little each time,
    spread over every state the match correlates with, the odometry frame's included.
    ``match_excess_cap_m`` caps the match's standard deviation that the two excess terms see (before
    ``pose_covariance_scale``): they were calibrated when the search window capped every match's covariance
    at about 3 cm, and a match free along a corridor (0.2-0.6 m) would otherwise let the odometry frame
    random-walk by a metre over the keyframes such matches take (issue 23).

    The scan-matcher odometry's drift (module docstring): ``odom_keyframe_std_m`` /
    ``_rad`` per new keyframe (anchor random walk), ``odom_bias_std_m`` / ``_rad`` the
    stationary std of the odometry bias, ``odom_bias_length_m`` (x, y) and
    ``odom_bias_yaw_length_m`` (theta) its correlation lengths in metres moved
    (``odom_bias_turn_m_per_rad`` metres per radian turned); a std of 0 turns that part
    off.  ``pose_covariance_scale`` multiplies the matcher's covariance.  ``odom_keyframe_match_excess``
    scales what the (scaled) covariance of the match at a new keyframe has beyond its best direction,
    added to the keyframe's step in x, y: a keyframe placed along a corridor, where the match hardly
    constrains the along-corridor position, moves the frame more along it (0 = off).
    ``odom_bias_match_excess`` does the same for the odometry bias's stationary variance, with each match's
    covariance, for what its largest variance has beyond ``odom_bias_match_min_ratio`` times its smallest:
    matched along a corridor against a far keyframe, the odometry wanders along it (a room's matches, whose
    variances differ by less, are left as calibrated).  The defaults
    are an odometry that does not drift, with the matcher's covariance as it is; the
    values calibrated for hoverfly's matcher in flight are
    the ``flight`` preset's ``onboard.ekf`` (hoverfly/presets/flight.yaml; docs/estimation.md).
    """

    gravity_mps2: float = 9.81
    initial_position_std_m: float = 0.01
    initial_velocity_std_mps: float = 0.02
    initial_yaw_std_rad: float = 0.005
    attitude_noise_std_rad: float = 0.003
    attitude_bias_std_rad: float = 0.005
    attitude_rate_hz: float = 100.0
    accel_unmodelled_density_mps2_per_sqrt_hz: float = 0.002
    accel_unmodelled_vertical_density_mps2_per_sqrt_hz: float = 0.002
    yaw_unmodelled_density_radps_per_sqrt_hz: float = 1.0e-4
    laser_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.08)
    floor_z_m: float = 0.0
    gate_probability: float = 0.999
    odom_keyframe_std_m: float = 0.0
    odom_keyframe_std_rad: float = 0.0
    odom_bias_std_m: float = 0.0
    odom_bias_std_rad: float = 0.0
    odom_bias_length_m: float = 2.5
    odom_bias_yaw_length_m: float = 0.8
    odom_bias_turn_m_per_rad: float = 0.0
    pose_covariance_scale: float = 1.0
    odom_keyframe_match_excess: float = 0.0
    odom_bias_match_excess: float = 0.0
    odom_bias_match_min_ratio: float = 5.0
    gate_recover_after: int = 10
    gate_recover: str = "measurement"
    match_excess_cap_m: float = math.inf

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
            n,
            "accel_unmodelled_vertical_density_mps2_per_sqrt_hz",
            self.accel_unmodelled_vertical_density_mps2_per_sqrt_hz,
            0.0,
            10.0,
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
        if not isinstance(self.gate_recover_after, int) or isinstance(self.gate_recover_after, bool):
            raise ConfigError(f"{n}.gate_recover_after = {self.gate_recover_after!r}: must be an integer >= 0")
        if self.gate_recover_after < 0:
            raise ConfigError(f"{n}.gate_recover_after = {self.gate_recover_after}: must be an integer >= 0")
        if not (isinstance(self.match_excess_cap_m, (int, float)) and self.match_excess_cap_m > 0.0):
            raise ConfigError(f"{n}.match_excess_cap_m = {self.match_excess_cap_m!r}: must be > 0 (inf: no cap)")
        if self.gate_recover not in ("measurement", "state"):
            raise ConfigError(f"{n}.gate_recover = {self.gate_recover!r}: must be 'measurement' or 'state'")
        _check_number(n, "odom_keyframe_std_m", self.odom_keyframe_std_m, 0.0, 10.0)
        _check_number(n, "odom_keyframe_std_rad", self.odom_keyframe_std_rad, 0.0, 1.0)
        _check_number(n, "odom_bias_std_m", self.odom_bias_std_m, 0.0, 10.0)
        _check_number(n, "odom_bias_std_rad", self.odom_bias_std_rad, 0.0, 1.0)
        _check_number(n, "odom_bias_length_m", self.odom_bias_length_m, 0.0, 1000.0, lo_open=True)
        _check_number(n, "odom_bias_yaw_length_m", self.odom_bias_yaw_length_m, 0.0, 1000.0, lo_open=True)
        _check_number(n, "odom_bias_turn_m_per_rad", self.odom_bias_turn_m_per_rad, 0.0, 100.0)
        _check_number(n, "pose_covariance_scale", self.pose_covariance_scale, 0.0, 1000.0, lo_open=True)
        _check_number(n, "odom_keyframe_match_excess", self.odom_keyframe_match_excess, 0.0, 1000.0)
        _check_number(n, "odom_bias_match_excess", self.odom_bias_match_excess, 0.0, 1000.0)
        _check_number(n, "odom_bias_match_min_ratio", self.odom_bias_match_min_ratio, 1.0, 1000.0)


@dataclass(slots=True)
class EkfCounters:
    """What the filter did with its inputs since it started (each snapshot keeps a copy).

    ``poses_accepted`` includes the pose that anchored the odometry frame and the poses taken with
    inflated noise, which ``poses_recovered`` counts again; ``poses_not_ok`` counts failed matches.
    """

    imu_samples: int = 0
    attitude_samples: int = 0
    poses_accepted: int = 0
    poses_rejected: int = 0
    poses_not_ok: int = 0
    heights_accepted: int = 0
    heights_rejected: int = 0
    pose_replacements: int = 0
    keyframes: int = 0
    poses_recovered: int = 0

    def copy(self) -> EkfCounters:
        return EkfCounters(*_COUNTER_VALUES(self))


_COUNTER_VALUES = operator.attrgetter(*EkfCounters.__slots__)


@dataclass(frozen=True)
class EkfSnapshot:
    """Everything :class:`Ekf` needs to resume from a past moment (arrays are private copies).

    ``gated_run``: scan-matcher poses gated in a row (the recovery of ``EkfConfig.gate_recover_after``).
    """

    stamp_s: float
    x: FloatArray
    P: FloatArray
    roll_rad: float
    pitch_rad: float
    imu_accel_mps2: FloatArray | None
    imu_gyro_radps: FloatArray | None
    anchored: bool
    last_odom_xyt: FloatArray | None
    gated_run: int
    counters: EkfCounters


def propagate_reference(
    x: FloatArray,
    P: FloatArray,
    roll: float,
    pitch: float,
    dt: float,
    f_meas: FloatArray | None,
    w_meas: FloatArray | None,
    gravity_mps2: float,
    q: FloatArray,
) -> tuple[FloatArray, FloatArray, float, float]:
    """Plain-numpy reference of the prediction kernel: the state (N,) and covariance (N, N) (N >= 11, the
    first 11 entries p, v, yaw, b_a, b_gz) after dt with the IMU sample (f, w) held over it (None: no
    sample yet, hold still), and the new roll and pitch.  ``q`` (7,) as :func:`_kernels.propagate` takes
    it.  Returns new arrays; the inputs are not changed."""
    x = x.copy()
    n = x.shape[0]
    yaw = float(x[I_YAW])
    cr, sr = math.cos(roll), math.sin(roll)
    cp = math.cos(pitch)
    h2 = 0.5 * dt * dt
    if f_meas is None or w_meas is None:
        dyaw = 0.0
        a = np.zeros(3)
        B = np.zeros((3, 5))
        B[:, 1:4] = -rot_from_rpy(roll, pitch, yaw)
        f_yaw_bg = 0.0
    else:
        wp, wq, wr = float(w_meas[0]), float(w_meas[1]), float(w_meas[2]) - float(x[I_BGZ])
        qs_rc = wq * sr + wr * cr
        droll = (wp + qs_rc * math.tan(pitch)) * dt
        dpitch = (wq * cr - wr * sr) * dt
        dyaw = qs_rc / cp * dt
        R = rot_from_rpy(roll + 0.5 * droll, pitch + 0.5 * dpitch, yaw + 0.5 * dyaw)
        Rf = R @ (f_meas - x[I_BA])
        a = Rf - (0.0, 0.0, gravity_mps2)
        # Columns yaw, b_a (3), b_gz of d a / d x: d a / d yaw = e_z x (R f); the midpoint yaw moves with b_gz.
        dady0, dady1 = -float(Rf[1]), float(Rf[0])
        dym_db = -0.5 * cr / cp * dt
        B = np.empty((3, 5))
        B[:, 0] = (dady0, dady1, 0.0)
        B[:, 1:4] = -R
        B[:, 4] = (dady0 * dym_db, dady1 * dym_db, 0.0)
        f_yaw_bg = -cr / cp * dt
        roll, pitch = roll + droll, pitch + dpitch
    F = np.eye(n)
    F[0, 3] = F[1, 4] = F[2, 5] = dt
    F[0:3, 6:11] = B * h2
    F[3:6, 6:11] = B * dt
    F[I_YAW, I_BGZ] = f_yaw_bg
    x[I_P] += x[I_V] * dt + a * h2
    x[I_V] += a * dt
    x[I_YAW] = wrap_angle(yaw + dyaw)
    Q = np.zeros((n, n))
    for i in range(3):
        Q[i, i] = q[i] * h2 * h2 / dt
        Q[i, 3 + i] = Q[3 + i, i] = q[i] * h2
        Q[3 + i, 3 + i] = q[i] * dt
    # The gyro's share of the yaw noise grows as 1 / cos(pitch)^2 (the Euler-rate map).
    Q[I_YAW, I_YAW] = (q[3] + q[4]) * dt + q[3] * (1.0 / (cp * cp) - 1.0) * dt
    Q[7, 7] = Q[8, 8] = Q[9, 9] = q[5] * dt
    Q[I_BGZ, I_BGZ] = q[6] * dt
    Pn = F @ P @ F.T + Q
    return x, 0.5 * (Pn + Pn.T), roll, pitch


def joseph_update_reference(
    x: FloatArray, P: FloatArray, y: FloatArray, H: FloatArray, Rm: FloatArray, gate: float
) -> tuple[bool, float, FloatArray, FloatArray]:
    """Plain-numpy reference of the update kernel: (applied, squared Mahalanobis distance, new x (N,),
    new P (N, N)) of the gated Joseph-form update with innovation y (M,), Jacobian H (M, N), noise Rm (M, M)."""
    PHt = P @ H.T
    S = H @ PHt + Rm
    try:
        Sinv = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return False, math.inf, x.copy(), P.copy()
    d2 = float(y @ Sinv @ y)
    if not d2 <= gate:
        return False, d2, x.copy(), P.copy()
    K = PHt @ Sinv
    A = np.eye(x.shape[0]) - K @ H
    Pn = A @ P @ A.T + K @ Rm @ K.T
    return True, d2, x + K @ y, 0.5 * (Pn + Pn.T)


# ------------------------------------------------------------------ input checks


def _vec(v: ArrayLike, shape: tuple[int, ...], what: str) -> FloatArray:
    try:
        a = np.array(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a numeric array of shape {shape}, got {v!r}") from None
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {a.shape}")
    # Every IMU sample is checked: for 3-vectors plain floats are several times faster than np.isfinite.
    finite = all(math.isfinite(u) for u in a.tolist()) if a.size <= 3 else bool(np.all(np.isfinite(a)))
    if not finite:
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
    if float(np.max(np.abs(c - c.T))) > 1e-9 * scale + 1e-15:
        raise ValueError(f"{what}: must be symmetric, got {c.tolist()}")
    c = 0.5 * (c + c.T)
    tol = 1e-9 * max(scale, 1e-300)
    if n == 3 and _ldl_positive(c.tolist(), tol):
        return c  # every scan's covariance: a 3 x 3 LDL in floats is several times cheaper than eigvalsh
    w = np.linalg.eigvalsh(c)
    if w[0] < -tol:
        raise ValueError(f"{what}: must be positive semi-definite, smallest eigenvalue {w[0]:.3g}")
    return c


def _ldl_positive(c: list[list[float]], tol: float) -> bool:
    """Whether the symmetric 3 x 3 ``c`` + tol I is positive definite (then c's eigenvalues exceed -tol)."""
    (a, b, d), (_, e, f), (_, _, g) = c
    d1 = a + tol
    if not d1 > 0.0:
        return False
    l21, l31 = b / d1, d / d1
    d2 = e + tol - l21 * b
    if not d2 > 0.0:
        return False
    l32 = (f - l31 * b) / d2
    return bool(g + tol - l31 * d - l32 * l32 * d2 > 0.0)


# ------------------------------------------------------------------ the filter's inputs
#
# Each input is a frozen record checked when it is built (a ValueError names the field), so the filter and the
# history's re-runs take it as it is.


def _set(record: object, name: str, value: object) -> None:
    object.__setattr__(record, name, value)


def _angle(v: float, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
        raise ValueError(f"{what}: expected a finite angle, got {v!r}")
    if abs(float(v)) >= 1.2:
        raise ValueError(f"{what} = {v}: must be in (-1.2, 1.2) rad")
    return float(v)


@dataclass(frozen=True, slots=True)
class ImuInput:
    """An IMU sample: specific force ``accel_mps2`` (3,) m/s^2 and rates ``gyro_radps`` (3,) rad/s, body frame
    (FLU), at ``stamp_s`` s.  The filter predicts to its stamp holding it over the interval before it."""

    stamp_s: float
    accel_mps2: FloatArray
    gyro_radps: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_s", _stamp(self.stamp_s, "ImuInput.stamp_s"))
        _set(self, "accel_mps2", _vec(self.accel_mps2, (3,), "ImuInput.accel_mps2"))
        _set(self, "gyro_radps", _vec(self.gyro_radps, (3,), "ImuInput.gyro_radps"))

    @classmethod
    def from_sample(cls, s: ImuSample) -> ImuInput:
        if not isinstance(s, ImuSample):
            raise ValueError(f"ImuInput.from_sample: expected an ImuSample, got {type(s).__name__}")
        return cls(s.stamp_s, s.accel_mps2, s.gyro_radps)


@dataclass(frozen=True, slots=True)
class AttitudeInput:
    """The onboard attitude estimate's roll and pitch (rad, |angle| < 1.2) at ``stamp_s`` s."""

    stamp_s: float
    roll_rad: float
    pitch_rad: float

    def __post_init__(self) -> None:
        _set(self, "stamp_s", _stamp(self.stamp_s, "AttitudeInput.stamp_s"))
        _set(self, "roll_rad", _angle(self.roll_rad, "AttitudeInput.roll_rad"))
        _set(self, "pitch_rad", _angle(self.pitch_rad, "AttitudeInput.pitch_rad"))

    @classmethod
    def from_sample(cls, a: AttitudeSample) -> AttitudeInput:
        if not isinstance(a, AttitudeSample):
            raise ValueError(f"AttitudeInput.from_sample: expected an AttitudeSample, got {type(a).__name__}")
        return cls(a.stamp_s, a.roll_rad, a.pitch_rad)


PoseLike = ScanMatchEstimate | tuple[float, ArrayLike, ArrayLike]
"""A scan-matcher pose as the runtime has it: a :class:`ScanMatchEstimate` or (stamp_s, pose_xyt, covariance)."""


@dataclass(frozen=True, slots=True)
class PoseInput:
    """A scan-matcher pose of the laser, ``pose_xyt_odom`` (3,) (x m, y m, yaw rad) in the matcher's odometry
    frame, with its ``covariance`` (3, 3), at ``stamp_s`` s.

    ``ok`` False: a failed match, counted and otherwise ignored (pose and covariance are then zeros).
    ``new_keyframe``: the matcher took a keyframe since its previous pose (the anchor's random walk steps).
    """

    stamp_s: float
    pose_xyt_odom: FloatArray
    covariance: FloatArray
    ok: bool = True
    new_keyframe: bool = False

    def __post_init__(self) -> None:
        _set(self, "stamp_s", _stamp(self.stamp_s, "PoseInput.stamp_s"))
        _set(self, "ok", bool(self.ok))
        _set(self, "new_keyframe", bool(self.new_keyframe))
        if not self.ok:
            _set(self, "pose_xyt_odom", np.zeros(3))
            _set(self, "covariance", np.zeros((3, 3)))
            return
        _set(self, "pose_xyt_odom", _vec(self.pose_xyt_odom, (3,), "PoseInput.pose_xyt_odom"))
        _set(self, "covariance", check_covariance(self.covariance, 3, "PoseInput.covariance"))

    @classmethod
    def from_match(cls, m: PoseLike, new_keyframe: bool = False) -> PoseInput:
        if isinstance(m, ScanMatchEstimate):
            return cls(m.stamp_s, m.pose_xyt, m.covariance, m.ok, new_keyframe)
        if not isinstance(m, tuple) or len(m) != 3:
            raise ValueError(f"PoseInput.from_match: expected a ScanMatchEstimate or (stamp_s, xyt, cov), got {m!r}")
        xyt = _vec(m[1], (3,), "PoseInput.pose_xyt_odom")
        return cls(m[0], xyt, check_covariance(m[2], 3, "PoseInput.covariance"), True, new_keyframe)


@dataclass(frozen=True, slots=True)
class HeightInput:
    """The body origin's height above the floor, ``height_m`` m with variance ``var_m2`` m^2, at ``stamp_s`` s
    (:func:`hoverfly.estimation.height.height_from_scan`)."""

    stamp_s: float
    height_m: float
    var_m2: float

    def __post_init__(self) -> None:
        _set(self, "stamp_s", _stamp(self.stamp_s, "HeightInput.stamp_s"))
        h, v = self.height_m, self.var_m2
        if isinstance(h, bool) or not isinstance(h, (int, float, np.floating)) or not math.isfinite(h):
            raise ValueError(f"HeightInput.height_m: expected a finite height in metres, got {h!r}")
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"HeightInput.var_m2: expected a finite variance >= 0 m^2, got {v!r}")
        _set(self, "height_m", float(h))
        _set(self, "var_m2", float(v))


@dataclass(frozen=True, slots=True)
class CorrectionInput:
    """A late global correction (SLAM) of the laser pose, ``pose_xyt_world`` (3,) (x m, y m, yaw rad) with its
    ``covariance`` (3, 3), for the moment ``stamp_s`` s (paper §5.3; :meth:`Ekf.apply` replaces the pose)."""

    stamp_s: float
    pose_xyt_world: FloatArray
    covariance: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_s", _stamp(self.stamp_s, "CorrectionInput.stamp_s"))
        _set(self, "pose_xyt_world", _vec(self.pose_xyt_world, (3,), "CorrectionInput.pose_xyt_world"))
        _set(self, "covariance", check_covariance(self.covariance, 3, "CorrectionInput.covariance"))


EkfInput = ImuInput | AttitudeInput | PoseInput | HeightInput | CorrectionInput


@dataclass(frozen=True, slots=True)
class Outcome:
    """What :meth:`Ekf.apply` did with one input.

    ``accepted``: a pose or height passed its gate (or a first pose anchored the odometry frame); always True
    for IMU and attitude samples and corrections.  ``mahalanobis2``: the squared Mahalanobis distance of a
    pose's or height's innovation (nan otherwise).  ``delta_xyt`` (3,): a correction's rigid world motion, the
    correction composed with the inverse of the laser pose it replaced (None otherwise).
    """

    accepted: bool
    mahalanobis2: float = math.nan
    delta_xyt: FloatArray | None = None


_TAKEN = Outcome(True)
_SKIPPED = Outcome(False)


# ------------------------------------------------------------------ the filter


_INPUT_TYPES = (ImuInput, AttitudeInput, PoseInput, HeightInput, CorrectionInput)


class Ekf:
    """EKF over p, v, yaw, the IMU biases and the odometry's drift (see the module docstring), started at rest.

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
        self._offset_t = tuple(float(v) for v in cfg.laser_offset_body_m)
        self._x = np.zeros(N_STATE)
        self._x[I_P] = p0
        self._x[I_YAW] = wrap_angle(yaw0)
        ba_xy = math.hypot(imu_cfg.accel_bias_initial_std_mps2, self._g * cfg.attitude_bias_std_rad)
        var = np.array(
            [cfg.initial_position_std_m**2] * 3
            + [cfg.initial_velocity_std_mps**2] * 3
            + [cfg.initial_yaw_std_rad**2]
            + [ba_xy**2, ba_xy**2, imu_cfg.accel_bias_initial_std_mps2**2]
            + [imu_cfg.gyro_bias_initial_std_radps**2]
        )
        # A zero prior (a config with zero bias std) would make P singular: keep a floor.  The odometry
        # states are known until the first pose: the anchor is set then, the bias is zero at the origin.
        odom = np.full(6, VARIANCE_FLOOR)
        att = np.full(2, max(cfg.attitude_bias_std_rad**2, VARIANCE_FLOOR))
        self._P = np.diag(np.concatenate([np.maximum(var, 1e-18), odom, att]))
        self._stamp = _stamp(stamp_s, "Ekf stamp_s")
        self._roll = 0.0
        self._pitch = 0.0
        self._imu_f: FloatArray | None = None
        self._imu_w: FloatArray | None = None
        self._anchored = False
        self._last_odom: FloatArray | None = None
        self._gated_run = 0
        self._counters = EkfCounters()
        # Process-noise densities (variance per second) of the acceleration in x, y (with the tilt noise) and z.
        q_imu = imu_cfg.accel_noise_density_mps2_per_sqrt_hz**2
        q_acc = q_imu + cfg.accel_unmodelled_density_mps2_per_sqrt_hz**2
        q_acc_z = q_imu + cfg.accel_unmodelled_vertical_density_mps2_per_sqrt_hz**2
        q_tilt = (self._g * cfg.attitude_noise_std_rad) ** 2 / cfg.attitude_rate_hz
        self._q_gyro = imu_cfg.gyro_noise_density_radps_per_sqrt_hz**2
        self._q = np.array(
            [
                q_acc + q_tilt,
                q_acc + q_tilt,
                q_acc_z,
                self._q_gyro,
                cfg.yaw_unmodelled_density_radps_per_sqrt_hz**2,
                imu_cfg.accel_random_walk_mps3_per_sqrt_hz**2,
                imu_cfg.gyro_random_walk_radps2_per_sqrt_hz**2,
            ]
        )
        self._zero3 = np.zeros(3)
        p = cfg.gate_probability
        self._gate3 = math.inf if p >= 1.0 else float(chi2.ppf(p, 3))
        self._gate1 = math.inf if p >= 1.0 else float(chi2.ppf(p, 1))
        self._H_height = np.zeros((1, N_STATE))
        self._H_height[0, 2] = 1.0

    # -------------------------------------------------------------- accessors

    @property
    def stamp_s(self) -> float:
        """The filter's clock: the stamp of its last input (s)."""
        return self._stamp

    @property
    def x(self) -> FloatArray:
        """State mean (19,) (a copy); layout in the module docstring."""
        return self._x.copy()

    @property
    def P(self) -> FloatArray:
        """State covariance (19, 19) (a copy)."""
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
        return self._x[I_ANCHOR].copy() if self._anchored else None

    @property
    def attitude_bias_rad(self) -> FloatArray:
        """The attitude sensor's bias (roll, pitch) rad as the laser height sees it."""
        return self._x[I_ATT_BIAS].copy()

    @property
    def counters(self) -> EkfCounters:
        """What the filter did with its inputs so far (a copy)."""
        return self._counters.copy()

    def set_odom_anchor(self, T_world_odom_xyt: ArrayLike, cov: ArrayLike | None = None) -> None:
        """Set T_world_odom, the scan matcher's odometry frame (its first scan) in the world, with its
        covariance (3, 3) (default: known exactly) and no correlation with the rest of the state."""
        a = _vec(T_world_odom_xyt, (3,), "T_world_odom_xyt")
        C = np.zeros((3, 3)) if cov is None else check_covariance(cov, 3, "odom anchor covariance")
        a[2] = wrap_angle(float(a[2]))
        self._x[I_ANCHOR] = a
        P = self._P
        P[I_ANCHOR, :] = 0.0
        P[:, I_ANCHOR] = 0.0
        P[I_ANCHOR, I_ANCHOR] = C + VARIANCE_FLOOR * np.eye(3)
        self._anchored = True

    def get_state(self) -> EkfSnapshot:
        return EkfSnapshot(
            stamp_s=self._stamp,
            x=self._x.copy(),
            P=self._P.copy(),
            roll_rad=self._roll,
            pitch_rad=self._pitch,
            imu_accel_mps2=self._imu_f,
            imu_gyro_radps=self._imu_w,
            anchored=self._anchored,
            last_odom_xyt=self._last_odom,
            gated_run=self._gated_run,
            counters=self._counters.copy(),
        )

    def set_state(self, s: EkfSnapshot) -> None:
        """Resume from a snapshot taken by :meth:`get_state` (of a filter with the same configs)."""
        if not isinstance(s, EkfSnapshot):
            raise ValueError(f"set_state: expected an EkfSnapshot, got {type(s).__name__}")
        if s.x.shape != (N_STATE,) or s.P.shape != (N_STATE, N_STATE):
            raise ValueError(
                f"set_state: snapshot has x {s.x.shape}, P {s.P.shape}; expected ({N_STATE},), ({N_STATE}, {N_STATE})"
            )
        self._stamp = s.stamp_s
        self._x = s.x.copy()
        self._P = s.P.copy()
        self._roll, self._pitch = s.roll_rad, s.pitch_rad
        # The IMU and odometry arrays are never written in place, so sharing them with the snapshot is safe.
        self._imu_f, self._imu_w = s.imu_accel_mps2, s.imu_gyro_radps
        self._anchored = s.anchored
        self._last_odom = s.last_odom_xyt
        self._gated_run = s.gated_run
        self._counters = s.counters.copy()

    # -------------------------------------------------------------- the one input path

    def apply(self, m: EkfInput) -> Outcome:
        """Take one input at its stamp, which must not be before the filter's clock (a ``ValueError``
        otherwise; late inputs go through :class:`hoverfly.estimation.history.Estimator`).

        An IMU sample predicts to its stamp with it held over the interval; every other input first
        predicts there with the last IMU sample held.  Poses and heights go through the one gated
        Joseph-form update (:meth:`_fuse`); every input is counted here (:attr:`counters`).
        """
        if not isinstance(m, _INPUT_TYPES):
            raise ValueError(
                f"Ekf.apply: expected an ImuInput, AttitudeInput, PoseInput, HeightInput or "
                f"CorrectionInput, got {type(m).__name__}"
            )
        t = m.stamp_s
        if t < self._stamp - STAMP_TOLERANCE_S:
            hint = "" if isinstance(m, ImuInput) else " (late measurements go through estimation.history.Estimator)"
            raise ValueError(
                f"{type(m).__name__}.stamp_s = {t:.9f} s is before the filter time {self._stamp:.9f} s: "
                f"time must not go backwards{hint}"
            )
        c = self._counters
        if isinstance(m, ImuInput):
            self._predict_imu(m)
            c.imu_samples += 1
            return _TAKEN
        self._advance_to(t)
        if isinstance(m, AttitudeInput):
            self._roll, self._pitch = m.roll_rad, m.pitch_rad
            c.attitude_samples += 1
            return _TAKEN
        if isinstance(m, PoseInput):
            if not m.ok:
                c.poses_not_ok += 1
                return _SKIPPED
            out = self._update_pose(m)
            if out.accepted:
                c.poses_accepted += 1
            else:
                c.poses_rejected += 1
            return out
        if isinstance(m, HeightInput):
            out = self._update_height(m)
            if out.accepted:
                c.heights_accepted += 1
            else:
                c.heights_rejected += 1
            return out
        delta = self._replace_pose(m)
        c.pose_replacements += 1
        return Outcome(True, delta_xyt=delta)

    # Conveniences for callers that hold messages rather than input records: each builds the record (which
    # checks it) and applies it.

    def predict_imu(self, s: ImuSample) -> None:
        """Propagate to ``s.stamp_s`` with ``s`` held over the interval since the filter time (backward hold)."""
        self.apply(ImuInput.from_sample(s))

    def set_attitude(self, a: AttitudeSample) -> None:
        """Take the onboard roll and pitch at ``a.stamp_s`` (predicting there first)."""
        self.apply(AttitudeInput.from_sample(a))

    def update_pose(self, m: PoseLike, new_keyframe: bool = False) -> bool:
        """Fuse a scan-matcher pose of the laser in the odometry frame (:class:`PoseInput`); True if accepted.
        The first pose sets the odometry anchor if none is set (True, without an update)."""
        return self.apply(PoseInput.from_match(m, new_keyframe)).accepted

    def update_height(self, stamp_s: float, height_m: float, var_m2: float) -> bool:
        """Fuse a height of the body origin above the floor (m, variance m^2); True if accepted."""
        return self.apply(HeightInput(stamp_s, height_m, var_m2)).accepted

    def replace_pose(self, stamp_s: float, pose_xyt: ArrayLike, cov: ArrayLike) -> FloatArray:
        """Replace the pose at ``stamp_s`` by a correction of the laser pose (3,) world with covariance (3, 3)
        (:class:`CorrectionInput`, :meth:`_replace_pose`); returns its delta_xyt (3,) (:class:`Outcome`)."""
        delta = self.apply(CorrectionInput(stamp_s, np.asarray(pose_xyt), np.asarray(cov))).delta_xyt
        assert delta is not None
        return delta

    # -------------------------------------------------------------- prediction

    def _advance_to(self, t: float) -> None:
        """Predict to time t (not before the clock) with the last IMU sample held."""
        dt = t - self._stamp
        if dt > 0.0:
            self._propagate(dt, self._imu_f, self._imu_w)
            self._stamp = t

    def _predict_imu(self, m: ImuInput) -> None:
        t, f, w = m.stamp_s, m.accel_mps2, m.gyro_radps
        dt = t - self._stamp
        if dt > 0.0:
            # The gyro samples the rate at its stamp: integrate the mean of this and the last sample (a
            # backward hold would put the yaw ahead by (change of rate) dt / 2 across every turn).
            w_mid = w if self._imu_w is None else 0.5 * (self._imu_w + w)
            self._propagate(dt, f, w_mid)
            self._stamp = t
        self._imu_f, self._imu_w = f, w

    def _propagate(self, dt: float, f_meas: FloatArray | None, w_meas: FloatArray | None) -> None:
        has = f_meas is not None and w_meas is not None
        f = f_meas if f_meas is not None else self._zero3
        w = w_meas if w_meas is not None else self._zero3
        self._roll, self._pitch = _kernels.propagate(
            self._x, self._P, self._roll, self._pitch, dt, f, w, has, self._g, self._q
        )

    # -------------------------------------------------------------- measurement models and updates

    def _laser_pose(self) -> tuple[FloatArray, FloatArray]:
        """Predicted laser pose (3,) world and its Jacobian (3, 19)."""
        x = self._x
        o0, o1 = self._laser_offset_xy(float(x[I_YAW]))
        h = np.array([x[0] + o0, x[1] + o1, x[I_YAW]])
        H = np.zeros((3, N_STATE))
        H[0, 0] = H[1, 1] = H[2, I_YAW] = 1.0
        H[0, I_YAW] = -o1
        H[1, I_YAW] = o0
        return h, H

    def _laser_offset_xy(self, yaw: float) -> tuple[float, float]:
        """The horizontal part (m, world) of the laser's mount offset rotated by R_world_body."""
        ox, oy, oz = self._offset_t
        cr, sr = math.cos(self._roll), math.sin(self._roll)
        cp, sp = math.cos(self._pitch), math.sin(self._pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        # First two rows of Rz(yaw) Ry(pitch) Rx(roll) times the offset.
        bx = cp * ox + sp * sr * oy + sp * cr * oz
        by = cr * oy - sr * oz
        return cy * bx - sy * by, sy * bx + cy * by

    def _fuse(self, y: FloatArray, H: FloatArray, Rm: FloatArray, gate: float) -> tuple[bool, float]:
        """The gated Joseph-form update every measurement goes through, with innovation y (m,), Jacobian
        H (m, 19), noise Rm (m, m): (applied, squared Mahalanobis distance).  The kernel is
        :func:`_kernels.joseph_update`; :func:`joseph_update_reference` is its reference."""
        ok, d2 = _kernels.joseph_update(self._x, self._P, y, H, Rm, gate)
        if ok:
            x = self._x
            x[I_YAW] = wrap_angle(float(x[I_YAW]))
            x[I_ANCHOR.start + 2] = wrap_angle(float(x[I_ANCHOR.start + 2]))
        return ok, float(d2)

    def _anchor_from(self, M: FloatArray, anchor: FloatArray) -> None:
        """Set the anchor to ``anchor`` (3,) as a function of the other states with Jacobian M (3, 19)
        (zero in the anchor's columns): its covariance and cross-covariances follow from M."""
        P = self._P
        MP = M @ P
        P[I_ANCHOR, :] = MP
        P[:, I_ANCHOR] = MP.T
        P[I_ANCHOR, I_ANCHOR] = MP @ M.T + VARIANCE_FLOOR * np.eye(3)
        self._P = 0.5 * (P + P.T)
        anchor[2] = wrap_angle(float(anchor[2]))
        self._x[I_ANCHOR] = anchor
        self._anchored = True

    @staticmethod
    def _compose_jacobian(w: FloatArray, u: FloatArray) -> FloatArray:
        """d (w (+) u) / d w (3, 3) for planar poses w, u (3,)."""
        c, s = math.cos(w[2]), math.sin(w[2])
        rux, ruy = c * u[0] - s * u[1], s * u[0] + c * u[1]
        return np.array([[1.0, 0.0, -ruy], [0.0, 1.0, rux], [0.0, 0.0, 1.0]])

    def _odometry_moved(self, z: FloatArray, R: FloatArray | None = None) -> None:
        """The Gauss-Markov step of the odometry bias for the matcher's motion since its last pose; ``R`` (3, 3)
        the (scaled) covariance of the match (its excess grows the bias's x, y variance, see EkfConfig)."""
        cfg = self.cfg
        last = self._last_odom
        if last is None or (cfg.odom_bias_std_m == 0.0 and cfg.odom_bias_std_rad == 0.0):
            return
        s = math.hypot(z[0] - last[0], z[1] - last[1]) + cfg.odom_bias_turn_m_per_rad * abs(
            wrap_angle(float(z[2] - last[2]))
        )
        if not s > 0.0:
            return
        phi_xy = math.exp(-s / cfg.odom_bias_length_m) if cfg.odom_bias_std_m > 0.0 else 1.0
        phi_t = math.exp(-s / cfg.odom_bias_yaw_length_m) if cfg.odom_bias_std_rad > 0.0 else 1.0
        x, P = self._x, self._P
        for i, f, var in (
            (14, phi_xy, cfg.odom_bias_std_m**2),
            (15, phi_xy, cfg.odom_bias_std_m**2),
            (16, phi_t, cfg.odom_bias_std_rad**2),
        ):
            if f == 1.0:
                continue
            x[i] *= f
            P[i, :] *= f
            P[:, i] *= f
            P[i, i] += (1.0 - f * f) * var
        if R is not None and cfg.odom_bias_match_excess > 0.0 and phi_xy < 1.0:
            excess = self._excess_world(R, cfg.odom_bias_match_min_ratio)
            P[14:16, 14:16] += (1.0 - phi_xy * phi_xy) * cfg.odom_bias_match_excess * excess

    def _excess_world(self, R: FloatArray, ratio: float = 1.0) -> FloatArray:
        """(2, 2) what the x, y block of ``R`` (odometry frame) has beyond ``ratio`` times its smallest
        eigenvalue (the part of Rxy - ratio lambda_min I that is positive), in the world frame."""
        Rxy = 0.5 * (R[:2, :2] + R[:2, :2].T)
        w, v = np.linalg.eigh(Rxy)
        cap = self.cfg.match_excess_cap_m
        if math.isfinite(cap):
            # The drift model was calibrated on matches whose covariance the search window capped (issue 23).
            w = np.minimum(w, self.cfg.pose_covariance_scale * cap * cap)
        excess = (v * np.maximum(w - ratio * float(w[0]), 0.0)) @ v.T
        a = float(self._x[I_ANCHOR][2])
        c, s = math.cos(a), math.sin(a)
        rot = np.array([[c, -s], [s, c]])
        return np.asarray(rot @ excess @ rot.T, dtype=np.float64)

    def _keyframe_added(self, h: FloatArray, R: FloatArray | None = None) -> None:
        """The anchor's random-walk step of a new keyframe at the laser pose h (3,) world: an error of the
        keyframe's placement in its own frame moves the odometry frame about the keyframe.  ``R`` (3, 3) is
        the (scaled) covariance of the match at the keyframe, in the odometry frame: its x, y excess over
        its smallest eigenvalue, times ``odom_keyframe_match_excess``, is added (in the world frame)."""
        cfg = self.cfg
        a = self._x[I_ANCHOR]
        g = np.array([h[1] - a[1], a[0] - h[0], 1.0])
        Q = cfg.odom_keyframe_std_m**2 * np.diag([1.0, 1.0, 0.0]) + cfg.odom_keyframe_std_rad**2 * np.outer(g, g)
        if R is not None and cfg.odom_keyframe_match_excess > 0.0:
            Q[:2, :2] += cfg.odom_keyframe_match_excess * self._excess_world(R)
        self._P[I_ANCHOR, I_ANCHOR] += Q
        self._counters.keyframes += 1

    def _odom_measurement(self, laser: tuple[FloatArray, FloatArray] | None = None) -> tuple[FloatArray, FloatArray]:
        """The predicted scan-matcher pose z_hat (3,) in the odometry frame and its Jacobian (3, 19), from
        the laser pose and its Jacobian (:meth:`_laser_pose`, computed if not given)."""
        h, Hh = laser if laser is not None else self._laser_pose()
        x = self._x
        a0, a1, a2 = float(x[11]), float(x[12]), float(x[13])
        b = x[I_ODOM_BIAS]
        w0, w1, w2 = float(h[0] + b[0]), float(h[1] + b[1]), float(h[2] + b[2])
        ca, sa = math.cos(a2), math.sin(a2)
        dx, dy = w0 - a0, w1 - a1
        zhat = np.array([ca * dx + sa * dy, -sa * dx + ca * dy, w2 - a2])
        # D = d z_hat / d w = blockdiag(R(-a_theta), 1); the laser pose depends on x, y and yaw only.
        H = np.zeros((3, N_STATE))
        l0, l1 = float(Hh[0, I_YAW]), float(Hh[1, I_YAW])
        H[0, 0], H[0, 1], H[0, I_YAW] = ca, sa, ca * l0 + sa * l1
        H[1, 0], H[1, 1], H[1, I_YAW] = -sa, ca, -sa * l0 + ca * l1
        H[2, I_YAW] = 1.0
        H[0, 14], H[0, 15] = ca, sa
        H[1, 14], H[1, 15] = -sa, ca
        H[2, 16] = 1.0
        H[0, 11], H[0, 12], H[0, 13] = -ca, -sa, -sa * dx + ca * dy
        H[1, 11], H[1, 12], H[1, 13] = sa, -ca, -ca * dx - sa * dy
        H[2, 13] = -1.0
        return zhat, H

    def predicted_odom_pose(self) -> tuple[FloatArray, FloatArray] | None:
        """The scan-matcher pose (3,) the filter predicts now, in the odometry frame (what a match would
        report, its bias included), and that prediction's covariance (3, 3); None before the anchor is set."""
        if not self._anchored:
            return None
        zhat, H = self._odom_measurement()
        zhat[2] = wrap_angle(float(zhat[2]))
        return zhat, H @ self._P @ H.T

    def _update_pose(self, m: PoseInput) -> Outcome:
        """A matched pose (``m.ok``): the anchor if none is set yet, else the gated update, with the recovery
        of ``EkfConfig.gate_recover_after``."""
        z_odom = m.pose_xyt_odom
        h, Hh = self._laser_pose()
        if not self._anchored:
            u = se2_inverse(z_odom)
            self._anchor_from(self._compose_jacobian(h, u) @ Hh, se2_compose(h, u))
            self._last_odom = z_odom
            return _TAKEN
        R = m.covariance * self.cfg.pose_covariance_scale
        self._odometry_moved(z_odom, R)
        if m.new_keyframe:
            self._keyframe_added(h, R)
        self._last_odom = z_odom
        zhat, H = self._odom_measurement((h, Hh))
        y = z_odom - zhat
        y[2] = wrap_angle(float(y[2]))
        ok, d2 = self._fuse(y, H, R, self._gate3)
        n = self.cfg.gate_recover_after
        state = self.cfg.gate_recover == "state"
        recovered = False
        if not ok and n and self._gated_run + 1 >= n and math.isfinite(d2):
            # n gated in a row: the filter, not every match, is likely wrong (EkfConfig.gate_recover).
            recovered = ok = self._recover(y, H, R, d2, state)
        if recovered and state:
            self._gated_run = 0  # the filter was widened: the poses after it pass as they are
        else:
            self._gated_run = self._gated_run + 1 if (recovered or not ok) else 0
        return Outcome(ok, d2)

    def _recover(self, y: FloatArray, H: FloatArray, R: FloatArray, d2: float, state: bool) -> bool:
        """Fuse a gated pose after a run of them: with ``state`` (``gate_recover`` "state") the vehicle states'
        rows and columns of P (position, velocity, yaw, accelerometer and gyro biases) scaled by sqrt(s), the
        pose at its own noise ``R``; else the pose's noise scaled by s.  s from 1.05 d2 / gate up by 4x
        (8 tries), until the pose passes its gate; True when it did (and was fused), P as it was otherwise."""
        P0 = self._P.copy() if state else None
        scale = 1.05 * d2 / self._gate3
        if state:
            scale = max(scale, 1.0)
        d = np.ones(N_STATE)
        for _ in range(8):
            if P0 is not None:
                d[_KINEMATIC] = math.sqrt(scale)
                self._P[:] = P0 * np.outer(d, d)
            ok, _ = self._fuse(y, H, R if state else R * scale, self._gate3)
            if ok:
                self._counters.poses_recovered += 1
                return True
            scale *= 4.0
        if P0 is not None:
            self._P[:] = P0
        return False

    def _update_height(self, m: HeightInput) -> Outcome:
        x = self._x
        cr, sr = math.cos(self._roll), math.sin(self._roll)
        cp, sp = math.cos(self._pitch), math.sin(self._pitch)
        d = max(m.height_m, 0.0) / max(cr * cp, 0.1)  # the beams' floor distance
        H = self._H_height
        H[0, I_ATT_BIAS] = (-d * sr * cp, -d * cr * sp)
        pred = float(x[2]) - self.cfg.floor_z_m + float(H[0, I_ATT_BIAS] @ x[I_ATT_BIAS])
        y = np.array([m.height_m - pred])
        ok, d2 = self._fuse(y, H, np.array([[m.var_m2]]), self._gate1)
        return Outcome(ok, d2)

    def _replace_pose(self, m: CorrectionInput) -> FloatArray:
        """Replace the (x, y, yaw) estimate by a correction of the laser pose in the world.

        Sets the body x, y, yaw so the laser sits at ``m.pose_xyt_world`` and their covariance
        block to ``m.covariance`` (carried to the body, no cross-covariance with the other
        states), rotates the velocity with the yaw change, and re-anchors the odometry frame at
        the corrected pose: the anchor becomes the one under which the odometry pose the filter
        predicted now lands on the correction (a rigid motion of the old anchor, about delta
        below), with the covariance that follows from the corrected pose.  Returns delta_xyt
        (3,): the correction composed with the inverse of the old laser pose.
        """
        z, C = m.pose_xyt_world, m.covariance
        h_old, _ = self._laser_pose()
        delta = se2_compose(z, se2_inverse(h_old))
        x = self._x
        b = x[I_ODOM_BIAS].copy()
        zhat_inv = None
        if self._anchored:
            # The odometry pose the filter predicts now: it stays where the re-anchored frame puts it.
            zhat_inv = se2_inverse(se2_compose(se2_inverse(x[I_ANCHOR]), h_old + b))
        o = rot_from_rpy(self._roll, self._pitch, float(z[2])) @ self._offset
        x[0], x[1], x[I_YAW] = z[0] - o[0], z[1] - o[1], wrap_angle(float(z[2]))
        c, s = math.cos(delta[2]), math.sin(delta[2])
        T = np.eye(N_STATE)
        T[3:5, 3:5] = [[c, -s], [s, c]]
        x[3:5] = T[3:5, 3:5] @ x[3:5]
        P = T @ self._P @ T.T
        J = np.array([[1.0, 0.0, o[1]], [0.0, 1.0, -o[0]], [0.0, 0.0, 1.0]])  # laser pose -> body pose
        P[_POSE_IDX, :] = 0.0
        P[:, _POSE_IDX] = 0.0
        Cb = J @ C @ J.T
        P[np.ix_(_POSE_IDX, _POSE_IDX)] = Cb
        # The horizontal velocity turned with the yaw, so it is as uncertain in direction as the new yaw:
        # v = R(yaw - yaw_old) v_old, d v / d yaw = (-v_y, v_x).  (Without this the filter would take the
        # velocity's direction as known and use it to pull the yaw.)
        u = np.array([-x[4], x[3]])
        P[3:5, _POSE_IDX] = np.outer(u, Cb[2])
        P[_POSE_IDX, 3:5] = P[3:5, _POSE_IDX].T
        P[3:5, 3:5] += np.outer(u, u) * Cb[2, 2]
        self._P = 0.5 * (P + P.T)
        if zhat_inv is not None:
            h_new, H_new = self._laser_pose()
            w = h_new + b
            Jw = self._compose_jacobian(w, zhat_inv)
            M = Jw @ H_new
            M[:, I_ODOM_BIAS] = Jw
            self._anchor_from(M, se2_compose(w, zhat_inv))
        return delta

    # -------------------------------------------------------------- output

    def laser_pose_xyt(self) -> FloatArray:
        """The laser's planar pose (x m, y m, yaw rad) in the world now: the body pose moved by the mount offset."""
        return self._laser_pose()[0]

    def acceleration_world_mps2(self) -> FloatArray:
        """Bias-corrected world acceleration (3,) m/s^2 of the last IMU sample (zero before any)."""
        if self._imu_f is None:
            return np.zeros(3)
        R = rot_from_rpy(self._roll, self._pitch, float(self._x[I_YAW]))
        a = R @ (self._imu_f - self._x[I_BA])
        a[2] -= self._g
        return np.asarray(a)

    def estimate(self) -> StateEstimate:
        """The state now, with its covariance over (x, y, z, yaw, vx, vy, vz, yaw_rate)."""
        x = self._x
        P = self._P
        cr, sr = math.cos(self._roll), math.sin(self._roll)
        cp = math.cos(self._pitch)
        # (x, y, z, yaw, vx, vy, vz) are states; the yaw rate's uncertainty is -cos(roll) / cos(pitch) b_gz's.
        k = -cr / cp
        cov = np.empty((8, 8))
        cov[:7, :7] = P[_EST_ROWS, _EST_COLS]
        cov[7, :7] = cov[:7, 7] = k * P[I_BGZ, _EST_SEL]
        cov[7, 7] = k * k * P[I_BGZ, I_BGZ]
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
