"""A moving reference along a polyline of waypoints: the setpoint a position controller tracks.

The reference point advances along the path at the cruise speed, accelerating and
braking within ``accel_max_mps2`` (it stops at the last waypoint), and waits when the
vehicle falls more than ``max_lag_m`` behind it.  It gives position, velocity and
heading (along the path) of the reference.

Options for tight places (all off by default; missions turn them on, docs/planning.md):

* ``max_lead_m``: the reference never runs more than this far along the path ahead of the
  vehicle's own projection on it; it brakes (at ``accel_max_mps2``) to wait.  A position
  controller chasing a point far ahead cuts the corner between them: in a turn into a door
  the vehicle then heads for the jamb.
* ``yaw_rate_max_radps`` and ``face_speed_min_mps``: the heading turns towards the path's
  direction at no more than that rate, from that speed up; ``turn_first_rad``: while the
  heading is more than that off the path's direction the reference does not move on (it
  turns first), so the vehicle flies where its laser looks (the laser is blind behind);
* ``brake_mps2``: the deceleration planned for bends and speed caps (default: ``accel_max_mps2``).
  A gentle one slows the vehicle well before a door instead of at its jamb.
* ``face_lookahead_m``: the direction faced (and turned to first) is that of the path over its next
  ``face_lookahead_m``, not the tangent of the segment the reference is on.  A path taken up from the
  vehicle's position starts with a leg from there to its nearest point on the path, often millimetres
  long and pointing anywhere: with a new plan every second, the heading chased a new such direction
  each time and never turned to the path (``office-5`` seed 2, docs/planning.md).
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
    max_lead_m: float = math.inf
    yaw_rate_max_radps: float = math.inf
    face_speed_min_mps: float = 0.2
    turn_first_rad: float = math.inf
    brake_mps2: float | None = None
    face_lookahead_m: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "cruise_speed_mps",
            "accel_max_mps2",
            "max_lag_m",
            "waypoint_radius_m",
            "lateral_accel_max_mps2",
            "corner_speed_min_mps",
            "max_lead_m",
            "yaw_rate_max_radps",
            "turn_first_rad",
        ):
            v = getattr(self, name)
            may_be_inf = name in ("lateral_accel_max_mps2", "max_lead_m", "yaw_rate_max_radps", "turn_first_rad")
            if not (isinstance(v, (int, float)) and v > 0 and (math.isfinite(v) or may_be_inf)):
                raise ValueError(f"PathReferenceConfig.{name} = {v!r}: must be a positive number")
        b = self.brake_mps2
        if b is not None and not (isinstance(b, (int, float)) and math.isfinite(b) and b > 0):
            raise ValueError(f"PathReferenceConfig.brake_mps2 = {b!r}: must be a positive number or None")
        for name in ("face_speed_min_mps", "face_lookahead_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"PathReferenceConfig.{name} = {v!r}: must be a number >= 0")


class PathReference:
    """Setpoints along waypoints (K, 3) in metres; ``update`` is called at the control rate."""

    def __init__(
        self,
        waypoints_m: FloatArray,
        cfg: PathReferenceConfig | None = None,
        yaw0_rad: float = 0.0,
        v0_mps: float = 0.0,
        speed_caps_mps: FloatArray | None = None,
        spin_rad: float = 0.0,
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
        self._s_vehicle = 0.0  # the vehicle's projection on the path (arc length, m), never decreasing
        self.reached = 0
        # A turn in place at the end of the path (a look around), at yaw_rate_max_radps (1 rad/s if unbounded).
        if not (math.isfinite(spin_rad) and abs(spin_rad) <= 4.0 * math.pi):
            raise ValueError(f"spin_rad = {spin_rad!r}: must be a finite angle within +-4 pi")
        self._spin_left = float(spin_rad)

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

    def restart_from_rest(self) -> None:
        """Go on from where the reference stopped, from rest (after a pause in which it was not updated:
        the next update must not advance it by the pause's length)."""
        self._v = 0.0
        self._t_last = None

    def _facing(self, s: float, tangent: list[float]) -> tuple[float, float]:
        """The direction (x, y) to face at arc length s: the chord over the next ``face_lookahead_m``
        (``tangent`` when that is 0 or the chord has no length)."""
        la = self.cfg.face_lookahead_m
        if la > 0.0 and self.length_m > 0.0:
            q, _ = self._point(min(self.length_m, s + la))
            p, _ = self._point(s)
            dx, dy = q[0] - p[0], q[1] - p[1]
            n = math.hypot(dx, dy)
            if n > 1e-6:
                return dx / n, dy / n
        return tangent[0], tangent[1]

    @property
    def done(self) -> bool:
        return self.reached >= len(self.waypoints_m) and self._spin_left == 0.0

    def _project(self, p: tuple[float, float, float], s_max: float) -> float:
        """Arc length of the point of the path nearest ``p`` with arc length in [self._s_vehicle, s_max]."""
        cum, wp = self._cum_list, self._wp
        i0 = max(bisect.bisect_right(cum, self._s_vehicle) - 1, 0)
        i1 = min(bisect.bisect_right(cum, s_max), len(cum) - 1)
        best_d, best_s = math.inf, self._s_vehicle
        for i in range(i0, max(i1, i0 + 1)):
            if i + 1 >= len(wp):
                break
            a, b = wp[i], wp[i + 1]
            L = cum[i + 1] - cum[i]
            if L <= 0:
                continue
            f = sum((p[k] - a[k]) * (b[k] - a[k]) for k in range(3)) / (L * L)
            lo = (self._s_vehicle - cum[i]) / L
            hi = (s_max - cum[i]) / L
            f = min(max(f, lo, 0.0), hi, 1.0)
            d = math.dist(p, [a[k] + f * (b[k] - a[k]) for k in range(3)])
            if d < best_d:
                best_d, best_s = d, cum[i] + f * L
        return max(best_s, self._s_vehicle)

    def ahead(self, position_m: FloatArray, length_m: float) -> FloatArray:
        """The path (K, 3) from the point nearest ``position_m`` (searched up to the reference's own point)
        over the next ``length_m`` of arc length; the last point alone when the path has no length."""
        if self.length_m <= 0.0 or length_m <= 0.0:
            return np.array([self._wp[-1]], dtype=np.float64)
        p = tuple(float(v) for v in position_m)
        s0 = self._project((p[0], p[1], p[2]), max(self._s, self._s_vehicle) + 0.5)
        s1 = min(self.length_m, s0 + length_m)
        inner = [self._wp[i] for i in range(len(self._wp)) if s0 < self._cum_list[i] < s1]
        return np.array([self._point(s0)[0], *inner, self._point(s1)[0]], dtype=np.float64)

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
                brake = c.accel_max_mps2 if c.brake_mps2 is None else c.brake_mps2
                allow = np.sqrt(self._v_corner[i0:] ** 2 + 2.0 * brake * ahead)
                v_target = min(v_target, float(allow.min()))
        p_ref, tangent = self._point(self._s)
        if math.dist(p_ref, (px, py, pz)) > c.max_lag_m:
            v_target = 0.0
        if math.isfinite(c.max_lead_m):
            # Brake to wait once the reference leads the vehicle's projection on the path by max_lead_m.
            self._s_vehicle = self._project((px, py, pz), self._s)
            room = max(0.0, self._s_vehicle + c.max_lead_m - self._s)
            v_target = min(v_target, math.sqrt(2.0 * c.accel_max_mps2 * room))
        face = c.face_motion and math.hypot(tangent[0], tangent[1]) > 0.5 and remaining > 1e-6
        if face and math.isfinite(c.turn_first_rad):
            fx, fy = self._facing(self._s, tangent)
            if abs(wrap_angle(math.atan2(fy, fx) - self._yaw)) > c.turn_first_rad:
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
        if c.face_motion and math.hypot(tangent[0], tangent[1]) > 0.5:
            # Turning in place before moving on (turn_first_rad) faces the path from rest; otherwise from
            # face_speed_min_mps up.
            turning = math.isfinite(c.turn_first_rad) and self.length_m - self._s > 1e-6
            if self._v > c.face_speed_min_mps or turning:
                fx, fy = self._facing(self._s, tangent)
                want = math.atan2(fy, fx)
                step = c.yaw_rate_max_radps * dt
                self._yaw = wrap_angle(self._yaw + min(max(wrap_angle(want - self._yaw), -step), step))
        if self._spin_left != 0.0 and self.length_m - self._s <= 1e-6:
            rate = c.yaw_rate_max_radps if math.isfinite(c.yaw_rate_max_radps) else 1.0
            step = min(abs(self._spin_left), rate * dt)
            step = math.copysign(step, self._spin_left)
            self._yaw = wrap_angle(self._yaw + step)
            self._spin_left = 0.0 if abs(self._spin_left - step) < 1e-9 else self._spin_left - step
        return Setpoint(t, np.array(p_ref), self._yaw, np.array(tangent) * self._v, None)
