"""Reactive safety check on the latest raw laser scan (paper §3: a MAV cannot stop and think).

The planner works on the SLAM map, which arrives seconds late; this check works on the
newest scan only.  Every valid planar return (``LaserScan.valid_mask``: finite, within
[range_min_m, range_max_m], not mirror-deflected) closer than ``safety_radius_m`` is a
threat.  With any threat the decision is ``stop``; the sidestep direction is the unit
vector, in the body (FLU) x-y plane, of

    -sum_i w_i u_i,   w_i = (safety_radius_m - r_i) / safety_radius_m

over the threatening beams (u_i their unit directions): away from the nearest and most
numerous threats.  When those cancel out (threats on opposite sides, the vector shorter
than ``min_sidestep_norm`` times the total weight) there is no safe side and the
sidestep is zero: stop and hover.

The check a mission flies with is :func:`check_motion`: the same returns, but tested against
the vehicle's motion (issue 23).  A stop takes time and distance: the mission holds the vehicle
where it is, and the position controller brakes it to rest ``stop_time_s`` x speed beyond that
point (0.38 s measured from 0.15, 0.3 and 0.5 m/s in ``room``), so a check that only fires
inside the vehicle's radius plus 2 cm fires too late at any speed.  Instead, with the velocity
v (body frame) and speed |v|, a return is a *threat* when it lies ahead (its component along v
is positive) and the disc of radius ``safety_radius_m`` swept along v would touch it within

    L = |v| stop_time_s + stop_margin_m

of travel (a vehicle that is speeding up is taken at its speed ``accel_lead_s`` ahead: the
attitude loop keeps accelerating it that long after the stop).  A return closer than
``safety_radius_m`` that the vehicle is not moving away from makes it *too close*: the mission
then backs away along ``sidestep_body``.  When the vehicle follows a path (``path_body_m``,
within ``path_tolerance_m`` of it) that bends away from what the straight line would hit (a
turn through a door), the threat is tested along that path instead: the disc swept along the
next L of the path, grown by the vehicle's distance from the path, must touch no return.
Returns beside the vehicle or behind its motion are not threats, so flying along a wall or
through a door whose jambs are farther than ``safety_radius_m`` from the path does not stop it,
and a vehicle that drifted too close may leave.  The obstacles are the scan's alone: the map
never enters the check, and the path only where the vehicle is on it and it clears every return.

Frames: the scan's angles are in the laser frame, taken as the body frame (the laser is
mounted level and forward on the body).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.messages import LaserScan
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ReactiveConfig:
    """``safety_radius_m``: returns closer than this are threats (:func:`check_motion`: the radius of the
    swept disc); ``min_sidestep_norm`` in [0, 1]; :func:`check_motion` also uses ``stop_time_s`` (stopping
    distance per unit speed, s), ``stop_margin_m`` (travel kept in reserve, m), ``min_speed_mps`` (below
    it the vehicle is taken as still), ``path_tolerance_m`` (how near its path the vehicle must be for the
    path to be tested instead of the straight line) and ``accel_lead_s`` (a vehicle speeding up keeps doing
    so for the attitude loop's lag: its speed is taken that much ahead)."""

    safety_radius_m: float = 0.45
    min_sidestep_norm: float = 0.2
    stop_time_s: float = 0.5
    stop_margin_m: float = 0.05
    min_speed_mps: float = 0.03
    path_tolerance_m: float = 0.1
    accel_lead_s: float = 0.2

    def __post_init__(self) -> None:
        n = type(self).__name__
        for name, value, hi in (
            ("safety_radius_m", self.safety_radius_m, 10.0),
            ("min_sidestep_norm", self.min_sidestep_norm, 1.0),
            ("stop_time_s", self.stop_time_s, 10.0),
            ("stop_margin_m", self.stop_margin_m, 10.0),
            ("min_speed_mps", self.min_speed_mps, 10.0),
            ("path_tolerance_m", self.path_tolerance_m, 10.0),
            ("accel_lead_s", self.accel_lead_s, 10.0),
        ):
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ConfigError(f"{n}.{name}: expected a finite number, got {value!r}")
            if not 0.0 <= value <= hi or (name == "safety_radius_m" and value == 0.0):
                raise ConfigError(
                    f"{n}.{name} = {value}: must be in {'(0' if name == 'safety_radius_m' else '[0'}, {hi}]"
                )


@dataclass(frozen=True)
class ReactiveDecision:
    """``stop``: something is inside the safety radius (:func:`check_motion`: in the vehicle's way within its
    stopping distance); ``sidestep_body`` (2,) unit vector (body x, y) away from it, or zeros when there is
    none or no safe side; ``min_range_m`` the nearest valid return (+inf when none) at ``min_angle_rad``
    (body frame); ``n_threats`` beams inside the radius (in the way); ``too_close``: a return inside the
    safety radius that the vehicle is not moving away from; ``contact_m``: travel along the velocity to the
    first contact of the swept disc (+inf when none ahead)."""

    stop: bool
    sidestep_body: FloatArray
    min_range_m: float
    min_angle_rad: float
    n_threats: int
    too_close: bool = False
    contact_m: float = math.inf


def check_ranges(
    ranges_m: ArrayLike, angles_rad: ArrayLike, cfg: ReactiveConfig | None = None, valid: ArrayLike | None = None
) -> ReactiveDecision:
    """The check on ranges (N,) m at body angles (N,) rad; ``valid`` (N,) bool masks usable beams
    (default: finite, > 0)."""
    cfg = cfg or ReactiveConfig()
    r = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
    a = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    if r.shape != a.shape:
        raise ValueError(f"check_ranges: ranges_m has {r.shape[0]} beams but angles_rad has {a.shape[0]}")
    ok = np.isfinite(r) & (r > 0.0) if valid is None else np.asarray(valid, dtype=bool).reshape(-1) & np.isfinite(r)
    if ok.shape != r.shape:
        raise ValueError(f"check_ranges: valid has {ok.shape[0]} entries but ranges_m has {r.shape[0]}")
    if not ok.any():
        return ReactiveDecision(False, np.zeros(2), math.inf, math.nan, 0)
    idx = np.flatnonzero(ok)
    j = idx[int(np.argmin(r[idx]))]
    threat = ok & (r < cfg.safety_radius_m)
    n = int(threat.sum())
    if n == 0:
        return ReactiveDecision(False, np.zeros(2), float(r[j]), float(a[j]), 0)
    side = _sidestep(r[threat], a[threat], cfg.safety_radius_m, cfg.min_sidestep_norm)
    return ReactiveDecision(True, side, float(r[j]), float(a[j]), n)


def _sidestep(r: FloatArray, a: FloatArray, radius_m: float, min_norm: float) -> FloatArray:
    w = (radius_m - r) / radius_m
    push = -np.array([np.sum(w * np.cos(a)), np.sum(w * np.sin(a))])
    norm = float(np.hypot(push[0], push[1]))
    return push / norm if norm > min_norm * float(w.sum()) and norm > 0.0 else np.zeros(2)


def check_motion_ranges(
    ranges_m: ArrayLike,
    angles_rad: ArrayLike,
    velocity_body_mps: ArrayLike,
    cfg: ReactiveConfig | None = None,
    valid: ArrayLike | None = None,
    path_body_m: ArrayLike | None = None,
    accel_body_mps2: ArrayLike | None = None,
) -> ReactiveDecision:
    """The motion check (module docstring) on ranges (N,) m at body angles (N,) rad, with the vehicle's
    velocity (2,) m/s in the body frame; ``valid`` (N,) as for :func:`check_ranges`; ``path_body_m`` (K, 2)
    the path the vehicle follows, from its nearest point on, in the body frame (or None); ``accel_body_mps2``
    (2,) its acceleration in the body frame (or None)."""
    cfg = cfg or ReactiveConfig()
    r = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
    a = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    v = np.asarray(velocity_body_mps, dtype=np.float64).reshape(-1)[:2]
    if r.shape != a.shape:
        raise ValueError(f"check_motion_ranges: ranges_m has {r.shape[0]} beams but angles_rad has {a.shape[0]}")
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise ValueError(f"check_motion_ranges: velocity_body_mps must be 2 finite numbers, got {velocity_body_mps!r}")
    ok = np.isfinite(r) & (r > 0.0) if valid is None else np.asarray(valid, dtype=bool).reshape(-1) & np.isfinite(r)
    if ok.shape != r.shape:
        raise ValueError(f"check_motion_ranges: valid has {ok.shape[0]} entries but ranges_m has {r.shape[0]}")
    if not ok.any():
        return ReactiveDecision(False, np.zeros(2), math.inf, math.nan, 0)
    r, a = r[ok], a[ok]
    j = int(np.argmin(r))
    R = cfg.safety_radius_m
    x, y = r * np.cos(a), r * np.sin(a)
    if accel_body_mps2 is not None:
        acc = np.asarray(accel_body_mps2, dtype=np.float64).reshape(-1)[:2]
        if np.all(np.isfinite(acc)) and float(acc @ v) > 0.0:
            v = v + cfg.accel_lead_s * acc
    speed = float(np.hypot(v[0], v[1]))
    moving = speed >= cfg.min_speed_mps
    close = r < R
    side = _sidestep(r[close], a[close], R, cfg.min_sidestep_norm) if close.any() else np.zeros(2)
    if not moving:
        return ReactiveDecision(False, side, float(r[j]), float(a[j]), 0, bool(close.any()))
    u = v / speed
    along = x * u[0] + y * u[1]
    across = -x * u[1] + y * u[0]
    ahead = (along > 0.0) & (np.abs(across) < R)
    contact = np.full(r.shape, math.inf)
    contact[ahead] = along[ahead] - np.sqrt(R * R - across[ahead] ** 2)
    reach = speed * cfg.stop_time_s + cfg.stop_margin_m
    threat = ahead & (contact < reach)
    if threat.any() and path_body_m is not None:
        path = np.asarray(path_body_m, dtype=np.float64).reshape(-1, 2)
        off = float(_distance_to_polyline(np.zeros((1, 2)), path)[0]) if path.shape[0] >= 2 else math.inf
        if off <= cfg.path_tolerance_m:
            # Along the path instead: clear when no return lies within R of its next `reach` of length, R grown
            # by the vehicle's distance from the path (it may be anywhere between the two).
            near = r < reach + R + off + float(np.hypot(*path[0]))
            d = _distance_to_polyline(np.column_stack([x[near], y[near]]), _truncate(path, reach))
            if not np.any(d < R + off):
                threat = np.zeros_like(threat)
    # Too close: inside the radius, and the motion does not take the vehicle away from it.
    too_close = bool(np.any(close & (along > 0.0)))
    n = int(threat.sum())
    first = float(np.min(contact)) if ahead.any() else math.inf
    return ReactiveDecision(n > 0, side, float(r[j]), float(a[j]), n, too_close, max(first, 0.0))


def _truncate(path: FloatArray, length_m: float) -> FloatArray:
    """The first ``length_m`` of a polyline (K, 2)."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] <= length_m:
        return path
    k = int(np.searchsorted(cum, length_m))
    f = (length_m - cum[k - 1]) / max(seg[k - 1], 1e-12)
    return np.vstack([path[:k], path[k - 1] + f * (path[k] - path[k - 1])])


def _distance_to_polyline(pts: FloatArray, path: FloatArray) -> FloatArray:
    """(M,) distance of points (M, 2) to a polyline (K, 2), K >= 1."""
    if pts.shape[0] == 0:
        return np.zeros(0)
    if path.shape[0] == 1:
        return np.asarray(np.hypot(pts[:, 0] - path[0, 0], pts[:, 1] - path[0, 1]), dtype=np.float64)
    a, b = path[:-1], path[1:]
    ab = b - a
    ap = pts[:, None, :] - a[None, :, :]
    u = np.clip(np.sum(ap * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0.0, 1.0)
    q = a[None, :, :] + u[:, :, None] * ab[None, :, :]
    return np.asarray(np.min(np.hypot(pts[:, None, 0] - q[..., 0], pts[:, None, 1] - q[..., 1]), axis=1))


def backoff_step_ranges(
    ranges_m: ArrayLike,
    angles_rad: ArrayLike,
    length_m: float,
    valid: ArrayLike | None = None,
    directions: int = 72,
    fov_margin_rad: float = 0.35,
) -> FloatArray:
    """Where a vehicle too close to something backs off to: the step (2,) body frame m of ``length_m`` whose
    end is farthest from every valid return, among ``directions`` headings the scan covers (its angle span
    shrunk by ``fov_margin_rad`` on both sides: behind the laser nothing is known), and along which the
    vehicle comes no closer to any return than it is now (1 cm spared).  Zeros when no step gains clearance.

    Not ``sidestep_body`` x length: that direction weighs only the returns inside the safety radius, so in a
    0.74 m door the jamb at 0.29 m pushes the vehicle straight at the other at 0.41 m (``office-5`` seed 2,
    docs/planning.md)."""
    r = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
    a = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    ok = np.isfinite(r) & (r > 0.0) if valid is None else np.asarray(valid, dtype=bool).reshape(-1) & np.isfinite(r)
    if not ok.any() or not (length_m > 0.0) or a.size == 0:
        return np.zeros(2)
    lo, hi = float(np.min(a)) + fov_margin_rad, float(np.max(a)) - fov_margin_rad
    if hi < lo:
        return np.zeros(2)
    r, a = r[ok], a[ok]
    pts = np.column_stack([r * np.cos(a), r * np.sin(a)])
    now = float(np.min(r))
    th = np.linspace(lo, hi, directions)
    best, step = now, np.zeros(2)
    for t in th:
        end = length_m * np.array([math.cos(t), math.sin(t)])
        seg = _distance_to_polyline(pts, np.vstack([np.zeros(2), end]))
        if float(seg.min()) < now - 0.01:
            continue
        clear = float(np.min(np.hypot(pts[:, 0] - end[0], pts[:, 1] - end[1])))
        if clear > best + 1e-3:
            best, step = clear, end
    return step


def backoff_step(scan: LaserScan, length_m: float) -> FloatArray:
    """:func:`backoff_step_ranges` on one :class:`~hoverfly.messages.LaserScan` (its valid planar beams)."""
    return backoff_step_ranges(scan.ranges_m, scan.angles_rad(), length_m, scan.valid_mask())


def check_motion(
    scan: LaserScan,
    velocity_body_mps: ArrayLike,
    cfg: ReactiveConfig | None = None,
    path_body_m: ArrayLike | None = None,
    accel_body_mps2: ArrayLike | None = None,
) -> ReactiveDecision:
    """:func:`check_motion_ranges` on one :class:`~hoverfly.messages.LaserScan` (its valid planar beams)."""
    return check_motion_ranges(
        scan.ranges_m, scan.angles_rad(), velocity_body_mps, cfg, scan.valid_mask(), path_body_m, accel_body_mps2
    )


def check_scan(scan: LaserScan, cfg: ReactiveConfig | None = None) -> ReactiveDecision:
    """The check (module docstring) on one :class:`~hoverfly.messages.LaserScan`."""
    return check_ranges(scan.ranges_m, scan.angles_rad(), cfg, valid=scan.valid_mask())
