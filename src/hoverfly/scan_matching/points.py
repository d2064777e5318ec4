"""Laser beams to planar points in the sensor frame, and along-scan thinning.

Any scan geometry works: the UTM-30LX's 1081 beams over 270°, the 180- and 361-beam
SICK scans of the CARMEN logs, the 681-beam Hokuyo of the ROS bag.  A beam is kept when
its range is finite, positive, at least ``range_min_m``, below ``max_range_fraction *
range_max_m`` (readings at the sensor's maximum mean "no return": CARMEN writes 81.9 or
80-odd m for them), at most the matcher's own clip ``clip_range_max_m``, and the beam is
not one that a mirror deflects out of the scan plane.  Points keep the beam order, which
the contour extraction of :mod:`hoverfly.scan_matching.likelihood` relies on.

Thinning (:func:`thin_points`) walks the points in scan order and keeps a point only
when it is at least ``min_spacing_m`` from the last kept point.  On a wall seen at
0.25° spacing that leaves one point per ``min_spacing_m``; isolated returns (chair legs,
plants) survive.  It bounds the search cost (proportional to the number of points) with
little loss: the default 7.5 cm spacing keeps every wall, and the points that remain are still many
times more than the three pose parameters need.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.messages import LaserScan
from hoverfly.scan_matching import _kernels

FloatArray = NDArray[np.float64]


def beam_points(
    ranges_m: ArrayLike,
    angle_min_rad: float,
    angle_increment_rad: float,
    range_min_m: float,
    range_max_m: float,
    deflected_mask: ArrayLike | None = None,
    clip_range_max_m: float = math.inf,
    max_range_fraction: float = 0.99,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    time_increment_s: float = 0.0,
    twist_xyt_per_s: ArrayLike | None = None,
) -> FloatArray:
    """Points (N, 2) m of the valid planar beams, in beam order, in the sensor frame levelled by roll and pitch.

    Beam i points at ``angle_min_rad + i * angle_increment_rad`` (counter-clockwise, x
    forward); ``deflected_mask`` (beams,) marks beams to drop.  See the module docstring
    for which ranges are valid.  With the sensor's roll and pitch (rad; R = Ry(pitch)
    Rx(roll), the body convention) each hit is projected onto the horizontal plane
    through the sensor: exact for vertical surfaces, so a tilted scan of a wall is not
    stretched by 1 / cos(tilt) (paper §3.3).

    De-skewing: beam i is measured ``i * time_increment_s`` after the first; with the
    sensor's planar velocity ``twist_xyt_per_s`` (vx m/s, vy m/s, omega rad/s, in its own
    frame) each point is moved into the frame of the first beam, to first order in the
    motion during the sweep (a UTM-30LX sweep lasts 18.75 ms: 1.9 cm at 1 m/s).
    """
    r, mask, tw = _beam_args(
        ranges_m,
        angle_min_rad,
        angle_increment_rad,
        range_min_m,
        range_max_m,
        deflected_mask,
        clip_range_max_m,
        max_range_fraction,
        roll_rad,
        pitch_rad,
        twist_xyt_per_s,
    )
    return _kernels.beam_points(
        r,
        mask,
        float(angle_min_rad),
        float(angle_increment_rad),
        float(range_min_m),
        float(max_range_fraction * range_max_m),
        float(clip_range_max_m),
        float(roll_rad),
        float(pitch_rad),
        float(time_increment_s) if tw is not None else 0.0,
        tw if tw is not None else np.zeros(3),
    )


def _beam_args(
    ranges_m: ArrayLike,
    angle_min_rad: float,
    angle_increment_rad: float,
    range_min_m: float,
    range_max_m: float,
    deflected_mask: ArrayLike | None,
    clip_range_max_m: float,
    max_range_fraction: float,
    roll_rad: float,
    pitch_rad: float,
    twist_xyt_per_s: ArrayLike | None,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray | None]:
    """Validated (ranges (beams,), deflected mask (beams,) (all False if none), twist (3,) or None)."""
    r = np.ascontiguousarray(ranges_m, dtype=np.float64)
    if r.ndim != 1:
        raise ValueError(f"beam_points: ranges_m must be 1-D (beams,), got shape {r.shape}")
    for name, value in (
        ("angle_min_rad", angle_min_rad),
        ("angle_increment_rad", angle_increment_rad),
        ("range_min_m", range_min_m),
        ("roll_rad", roll_rad),
        ("pitch_rad", pitch_rad),
    ):
        if not math.isfinite(value):
            raise ValueError(f"beam_points: {name} = {value}: must be finite")
    if not range_max_m > 0.0:
        raise ValueError(f"beam_points: range_max_m = {range_max_m}: must be > 0")
    if not 0.0 < max_range_fraction <= 1.0:
        raise ValueError(f"beam_points: max_range_fraction = {max_range_fraction}: must be in (0, 1]")
    if not clip_range_max_m > 0.0:
        raise ValueError(f"beam_points: clip_range_max_m = {clip_range_max_m}: must be > 0")
    if deflected_mask is not None:
        mask = np.ascontiguousarray(deflected_mask, dtype=np.bool_)
        if mask.shape != r.shape:
            raise ValueError(f"beam_points: deflected_mask has shape {mask.shape}, ranges_m has {r.shape}")
    else:
        mask = np.zeros(r.shape, dtype=np.bool_)
    tw = None
    if twist_xyt_per_s is not None:
        tw = np.ascontiguousarray(twist_xyt_per_s, dtype=np.float64)
        if tw.shape != (3,) or not np.all(np.isfinite(tw)):
            raise ValueError(f"beam_points: twist_xyt_per_s must be 3 finite numbers, got {twist_xyt_per_s!r}")
    return r, mask, tw


def beam_points_reference(
    ranges_m: ArrayLike,
    angle_min_rad: float,
    angle_increment_rad: float,
    range_min_m: float,
    range_max_m: float,
    deflected_mask: ArrayLike | None = None,
    clip_range_max_m: float = math.inf,
    max_range_fraction: float = 0.99,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    time_increment_s: float = 0.0,
    twist_xyt_per_s: ArrayLike | None = None,
) -> FloatArray:
    """Plain-numpy reference of :func:`beam_points` (the tests compare the two)."""
    r, mask, tw = _beam_args(
        ranges_m,
        angle_min_rad,
        angle_increment_rad,
        range_min_m,
        range_max_m,
        deflected_mask,
        clip_range_max_m,
        max_range_fraction,
        roll_rad,
        pitch_rad,
        twist_xyt_per_s,
    )
    with np.errstate(invalid="ignore"):
        keep = (
            np.isfinite(r)
            & (r > 0.0)
            & (r >= range_min_m)
            & (r < max_range_fraction * range_max_m)
            & (r <= clip_range_max_m)
            & ~mask
        )
    idx = np.flatnonzero(keep)
    a = angle_min_rad + angle_increment_rad * idx.astype(np.float64)
    rk = r[idx]
    x = rk * np.cos(a)
    y = rk * np.sin(a)
    if roll_rad or pitch_rad:
        # The horizontal components of Ry(pitch) Rx(roll) (x, y, 0).
        cr, sr = math.cos(roll_rad), math.sin(roll_rad)
        cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
        x, y = x * cp + y * (sr * sp), y * cr
    if tw is not None and time_increment_s:
        tau = time_increment_s * idx.astype(np.float64)
        wt = tw[2] * tau
        c, s = np.cos(wt), np.sin(wt)
        x, y = c * x - s * y + tw[0] * tau, s * x + c * y + tw[1] * tau
    return np.column_stack([x, y])


def scan_points(
    scan: LaserScan,
    clip_range_max_m: float = math.inf,
    max_range_fraction: float = 0.99,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    twist_xyt_per_s: ArrayLike | None = None,
) -> FloatArray:
    """Sensor-frame points (N, 2) m of a :class:`LaserScan`'s valid planar beams (see :func:`beam_points`);
    with ``twist_xyt_per_s``, de-skewed with the scan's ``time_increment_s``."""
    return beam_points(
        scan.ranges_m,
        scan.angle_min_rad,
        scan.angle_increment_rad,
        scan.range_min_m,
        scan.range_max_m,
        scan.deflected_mask,
        clip_range_max_m,
        max_range_fraction,
        roll_rad,
        pitch_rad,
        scan.time_increment_s,
        twist_xyt_per_s,
    )


def _as_points(points: ArrayLike, where: str) -> FloatArray:
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{where}: points must have shape (N, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{where}: points contain NaN or inf")
    return p


def thin_points(points: ArrayLike, min_spacing_m: float) -> FloatArray:
    """The points (M, 2) kept by along-scan thinning (see the module docstring); 0 keeps all."""
    p = _as_points(points, "thin_points")
    if not (min_spacing_m >= 0.0 and math.isfinite(min_spacing_m)):
        raise ValueError(f"thin_points: min_spacing_m = {min_spacing_m}: must be a finite number >= 0")
    if min_spacing_m == 0.0 or p.shape[0] == 0:
        return p.copy()
    return p[_kernels.thin_mask(p, float(min_spacing_m))]


def thin_points_reference(points: ArrayLike, min_spacing_m: float) -> FloatArray:
    """Plain-Python reference of :func:`thin_points` (the tests compare the two)."""
    p = _as_points(points, "thin_points_reference")
    if min_spacing_m == 0.0 or p.shape[0] == 0:
        return p.copy()
    keep = [0]
    for i in range(1, p.shape[0]):
        d = p[i] - p[keep[-1]]
        if d[0] * d[0] + d[1] * d[1] >= min_spacing_m * min_spacing_m:
            keep.append(i)
    return p[keep]
