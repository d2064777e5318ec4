"""Typed, time-stamped messages that cross module boundaries.

All fields are SI units with the unit in the name; arrays are numpy.  Frames: world
frame z up; body frame x forward, y left, z up (FLU); angles are right-handed about
the body axes, so positive pitch tips the nose down and accelerates the vehicle
forward, and positive roll lifts the left side and accelerates it to the right (-y).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class LaserScan:
    """One planar laser scan in the sensor frame.

    ``ranges_m`` (N,) holds measured ranges; a beam with no return inside
    [range_min_m, range_max_m] holds +inf (REP 117).  Beam i points at
    ``angle_min_rad + i * angle_increment_rad`` in the laser's x-y plane, except the
    beams in ``deflected_mask`` which the mirror sends down to the floor.
    ``stamp_s`` is the time of the first beam; beams are ``time_increment_s`` apart.
    """

    stamp_s: float
    angle_min_rad: float
    angle_increment_rad: float
    range_min_m: float
    range_max_m: float
    ranges_m: FloatArray
    deflected_mask: BoolArray
    time_increment_s: float = 0.0

    @property
    def n_beams(self) -> int:
        return int(self.ranges_m.shape[0])

    def angles_rad(self) -> FloatArray:
        return np.asarray(self.angle_min_rad + self.angle_increment_rad * np.arange(self.n_beams), dtype=np.float64)

    def valid_mask(self) -> BoolArray:
        """Planar beams with a finite return."""
        r = self.ranges_m
        return np.isfinite(r) & (r >= self.range_min_m) & (r <= self.range_max_m) & ~self.deflected_mask


@dataclass(frozen=True)
class ScanReference:
    """One stored scan in its sensor frame, as SLAM keeps it: reference points (M, 2) m, their contour chain
    starts (M,) bool, and the query points (Q, 2) m it is matched with."""

    points: FloatArray
    starts: BoolArray
    query: FloatArray


@dataclass(frozen=True)
class ImuSample:
    """Accelerometer specific force (m/s^2) and gyro rate (rad/s), body frame, biased and noisy."""

    stamp_s: float
    accel_mps2: FloatArray
    gyro_radps: FloatArray


@dataclass(frozen=True)
class AttitudeSample:
    """The vehicle's onboard estimate of its roll and pitch (rad)."""

    stamp_s: float
    roll_rad: float
    pitch_rad: float


@dataclass(frozen=True)
class MocapSample:
    """Motion-capture truth: position (m) and roll, pitch, yaw (rad) of the body in the world."""

    stamp_s: float
    position_m: FloatArray
    rpy_rad: FloatArray


@dataclass(frozen=True)
class Command:
    """Paper eq. 1 input u = [pitch, roll, thrust, yaw rate]; thrust normalized to [0, 1]."""

    stamp_s: float
    pitch_rad: float
    roll_rad: float
    thrust: float
    yaw_rate_radps: float


@dataclass(frozen=True)
class CollisionEvent:
    """The vehicle touched world geometry (or the floor or ceiling) and the flight ended."""

    stamp_s: float
    position_m: FloatArray
    what: str


class MatchFailure(enum.Enum):
    """Why a scan match failed; the value is the text that logs and metrics show."""

    NONE = ""
    TOO_FEW_POINTS = "too few points"
    TOO_FEW_REFERENCE_POINTS = "too few reference points"
    LOW_SCORE = "low score"
    DEGENERATE = "degenerate covariance"

    def text(self, detail: str = "") -> str:
        """This failure as one line: the kind, then ": detail" if there is one ("" for NONE)."""
        return f"{self.value}: {detail}" if detail and self is not MatchFailure.NONE else self.value


@dataclass(frozen=True)
class ScanMatchEstimate:
    """What the scan matcher reports for one scan (paper §5.1): laser odometry.

    ``pose_xyt`` (3,) is the laser's pose (x m, y m, theta rad) in the matcher's
    odometry frame (the pose of its first scan is the origin); ``delta_xyt`` (3,) is
    the motion since the previous scan, in the previous scan's frame; ``covariance``
    (3, 3) is the uncertainty of the match (m^2, m rad, rad^2).  ``ok`` is False when
    the match failed (``failure`` says why, ``failure_detail`` with the numbers); then the
    poses hold the prediction.
    """

    stamp_s: float
    pose_xyt: FloatArray
    delta_xyt: FloatArray
    covariance: FloatArray
    score: float
    ok: bool
    failure: MatchFailure = MatchFailure.NONE
    failure_detail: str = ""

    @property
    def failure_text(self) -> str:
        """The failure as one line, "kind: detail" ("" when ``ok``)."""
        return self.failure.text(self.failure_detail)


@dataclass(frozen=True)
class StateEstimate:
    """The real-time state estimate the controller flies on (world frame, z up).

    ``covariance`` (8, 8) is over (x, y, z, yaw, vx, vy, vz, yaw_rate) in SI units.
    """

    stamp_s: float
    position_m: FloatArray
    velocity_mps: FloatArray
    acceleration_mps2: FloatArray
    yaw_rad: float
    yaw_rate_radps: float
    covariance: FloatArray


@dataclass(frozen=True)
class Setpoint:
    """Where the position controller should hold the vehicle: position (m), yaw (rad), and an
    optional feed-forward velocity (m/s) and acceleration (m/s^2) along a trajectory."""

    stamp_s: float
    position_m: FloatArray
    yaw_rad: float
    velocity_mps: FloatArray | None = None
    acceleration_mps2: FloatArray | None = None
