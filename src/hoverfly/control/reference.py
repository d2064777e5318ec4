"""A moving reference along a polyline of waypoints: the setpoint a position controller tracks.

The reference point advances along the path at the cruise speed, accelerating and
braking within ``accel_max_mps2`` (it stops at the last waypoint), and waits when the
vehicle falls more than ``max_lag_m`` behind it.  It gives position, velocity and
heading (along the path) of the reference.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hoverfly.messages import Setpoint
from hoverfly.transform import wrap_angle

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PathReferenceConfig:
    """Speed limits of the path reference.

    ``lateral_accel_max_mps2`` (default inf: off) slows the reference before bends: at waypoint i,
    where the path turns by theta_i over the mean length l_i of its two segments (curvature
    theta_i / l_i), the speed is at most sqrt(lateral_accel_max_mps2 / curvature), not below
    ``corner_speed_min_mps``, and the reference brakes for it at ``accel_max_mps2``.
    """

    cruise_speed_mps: float = 0.6
    accel_max_mps2: float = 1.0
    max_lag_m: float = 1.0
    waypoint_radius_m: float = 0.3
    face_motion: bool = True
    lateral_accel_max_mps2: float = math.inf
    corner_speed_min_mps: float = 0.1

    def __post_init__(self) -> None:
        for name in (
            "cruise_speed_mps",
            "accel_max_mps2",
            "max_lag_m",
            "waypoint_radius_m",
            "lateral_accel_max_mps2",
            "corner_speed_min_mps",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and (math.isfinite(v) or name == "lateral_accel_max_mps2")):
                raise ValueError(f"PathReferenceConfig.{name} = {v!r}: must be a positive number")


class PathReference:
    """Setpoints along waypoints (K, 3) in metres; ``update`` is called at the control rate."""

    def __init__(
        self,
        waypoints_m: FloatArray,
        cfg: PathReferenceConfig | None = None,
        yaw0_rad: float = 0.0,
        v0_mps: float = 0.0,
        speed_caps_mps: FloatArray | None = None,
    ) -> None:
        w = np.asarray(waypoints_m, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 1 or not np.all(np.isfinite(w)):
            raise ValueError(f"waypoints_m: expected finite values of shape (K, 3), got {w.shape}")
        self.cfg = cfg or PathReferenceConfig()
        self.waypoints_m = w
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.length_m = float(self._cum[-1])
        self._wp: list[list[float]] = w.tolist()
        self._cum_list: list[float] = self._cum.tolist()
        # Corner speed limits (K,) at the waypoints (inf where the path is straight or the option off).
        self._v_corner = np.full(len(w), np.inf)
        self._caps_only = False
        c = self.cfg
        if math.isfinite(c.lateral_accel_max_mps2) and len(w) >= 3:
            d = np.diff(w[:, :2], axis=0)
            h = np.arctan2(d[:, 1], d[:, 0])
            turn = np.abs(wrap_angle(np.diff(h)))
            lengths = np.hypot(d[:, 0], d[:, 1])
            mean_len = np.maximum(0.5 * (lengths[:-1] + lengths[1:]), 1e-6)
            with np.errstate(divide="ignore"):
                v = np.sqrt(c.lateral_accel_max_mps2 * mean_len / np.maximum(turn, 1e-12))
            self._v_corner[1:-1] = np.maximum(v, c.corner_speed_min_mps)
        if speed_caps_mps is not None:
            # Caps (K,) at the waypoints from outside (e.g. slower where obstacles are near), braked for alike.
            caps = np.asarray(speed_caps_mps, dtype=np.float64)
            if caps.shape != (len(w),) or np.any(~(caps > 0.0)):
                raise ValueError(f"speed_caps_mps: expected {len(w)} positive speeds, got shape {caps.shape}")
            self._v_corner = np.minimum(self._v_corner, caps)
            if not math.isfinite(c.lateral_accel_max_mps2):
                self._caps_only = True
        self._s = 0.0
        # The reference's speed at the start (a new path taken over in flight), at most the cruise speed.
        self._v = min(max(float(v0_mps), 0.0), self.cfg.cruise_speed_mps)
        self._t_last: float | None = None
        self._yaw = yaw0_rad
        self.reached = 0

    def _point(self, s: float) -> tuple[list[float], list[float]]:
        """The path point at arc length s and its unit tangent, as plain floats (this runs at the control rate)."""
        wp = self._wp
        if self.length_m <= 0:
            return list(wp[0]), [0.0, 0.0, 0.0]
        s = min(max(s, 0.0), self.length_m)
        cum = self._cum_list
        i = min(bisect.bisect_right(cum, s) - 1, len(cum) - 2)
        a, b = wp[i], wp[i + 1]
        L = cum[i + 1] - cum[i]
        if L <= 0:
            return list(a), [0.0, 0.0, 0.0]
        f = (s - cum[i]) / L
        return [a[k] + f * (b[k] - a[k]) for k in range(3)], [(b[k] - a[k]) / L for k in range(3)]

    @property
    def done(self) -> bool:
        return self.reached >= len(self.waypoints_m)

    def update(self, t: float, position_m: FloatArray) -> Setpoint:
        c = self.cfg
        dt = 0.0 if self._t_last is None else max(0.0, t - self._t_last)
        self._t_last = t
        px, py, pz = (float(v) for v in position_m)
        remaining = self.length_m - self._s
        v_target = min(c.cruise_speed_mps, math.sqrt(max(0.0, c.accel_max_mps2 * remaining)))
        if math.isfinite(c.lateral_accel_max_mps2) or self._caps_only:
            # Brake for the bends (and caps) ahead: v^2 <= v_corner^2 + 2 a (s_corner - s).
            i0 = bisect.bisect_right(self._cum_list, self._s)
            ahead = self._cum[i0:] - self._s
            if ahead.size:
                allow = np.sqrt(self._v_corner[i0:] ** 2 + 2.0 * c.accel_max_mps2 * ahead)
                v_target = min(v_target, float(allow.min()))
        p_ref, _ = self._point(self._s)
        if math.dist(p_ref, (px, py, pz)) > c.max_lag_m:
            v_target = 0.0
        dv = c.accel_max_mps2 * dt
        self._v += min(max(v_target - self._v, -dv), dv)
        self._s = min(self.length_m, self._s + self._v * dt)
        p_ref, tangent = self._point(self._s)
        wp = self._wp
        while (
            self.reached < len(wp)
            and math.dist(wp[self.reached], (px, py, pz)) < c.waypoint_radius_m
            and self._cum_list[self.reached] <= self._s + c.waypoint_radius_m
        ):
            self.reached += 1
        if c.face_motion and self._v > 0.2 and math.hypot(tangent[0], tangent[1]) > 0.5:
            self._yaw = math.atan2(tangent[1], tangent[0])
        return Setpoint(t, np.array(p_ref), self._yaw, np.array(tangent) * self._v, None)
