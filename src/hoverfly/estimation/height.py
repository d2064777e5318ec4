"""Height above the floor from the laser's mirror-deflected beams.

Bachrach, He, Roy, "Autonomous Flight in Unknown Indoor Environments", §4: some of the
laser's beams are deflected downwards to estimate the height above the ground plane.

Geometry (as :class:`hoverfly.sim.sensors.Laser` models it, :class:`LaserConfig`): deflected
beam i leaves the laser (at ``offset_body_m``) along its planar direction u_i, meets the
mirror ``mirror_distance_m`` (md) out and continues along body -z; its range is md + d_i,
d_i the distance from the mirror point m_i = offset + md u_i (body) to the floor.  With
R_world_body = Rz Ry Rx and only roll and pitch mattering, the body origin's height is

    h_i = d_i cos(roll) cos(pitch) - R[2, :] . m_i,   R[2, :] = (-sin p, cos p sin r, cos p cos r).

Robust rule: the beams' heights h_i (valid, finite, longer than the mirror leg) are
reduced to their median; beams farther than ``outlier_threshold_m`` from it are dropped
(a desk or chair under part of the footprint) and the rest averaged.  If a desk covers
most of the footprint the rule returns the height above the desk: the EKF's gate rejects
such a jump (:meth:`hoverfly.estimation.ekf.Ekf.update_height`).  The measurement is
stamped with the scan's stamp (the deflected beams are its first, within a fraction of a
millisecond of it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hoverfly.messages import LaserScan
from hoverfly.sim.config import LaserConfig
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HeightConfig:
    """How deflected beams become one height.

    ``range_noise_std_m``: one beam's range noise; ``attitude_std_rad``: the roll/pitch
    error (noise and bias) the tilt correction inherits; ``outlier_threshold_m``: beams
    farther than this from the median height are dropped; at least ``min_beams`` must remain.
    """

    range_noise_std_m: float = 0.01
    attitude_std_rad: float = 0.006
    outlier_threshold_m: float = 0.05
    min_beams: int = 3

    def __post_init__(self) -> None:
        n = type(self).__name__
        for name, lo, hi in (
            ("range_noise_std_m", 0.0, 1.0),
            ("attitude_std_rad", 0.0, 0.5),
            ("outlier_threshold_m", 0.0, 10.0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ConfigError(f"{n}.{name} = {v!r}: must be a number in [{lo}, {hi}]")
        if self.outlier_threshold_m <= 0.0:
            raise ConfigError(f"{n}.outlier_threshold_m = {self.outlier_threshold_m}: must be > 0")
        if isinstance(self.min_beams, bool) or not isinstance(self.min_beams, int) or self.min_beams < 1:
            raise ConfigError(f"{n}.min_beams = {self.min_beams!r}: must be an integer >= 1")


@dataclass(frozen=True)
class HeightMeasurement:
    """Height (m) of the body origin above the surface under the deflected beams, with its variance (m^2)."""

    stamp_s: float
    height_m: float
    var_m2: float
    n_used: int
    n_rejected: int


def _check_tilt(roll_rad: float, pitch_rad: float) -> None:
    for name, v in (("roll_rad", roll_rad), ("pitch_rad", pitch_rad)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
            raise ValueError(f"height: {name} must be a finite angle, got {v!r}")
        if abs(v) >= 1.2:
            raise ValueError(f"height: {name} = {v}: must be in (-1.2, 1.2) rad")


def beam_heights_m(
    scan: LaserScan, roll_rad: float, pitch_rad: float, laser_cfg: LaserConfig
) -> tuple[FloatArray, FloatArray]:
    """Per-beam heights (K,) m of the valid deflected beams, and their floor distances d_i (K,) m.

    Valid: deflected, finite, within [range_min_m, range_max_m] and longer than the mirror leg.
    """
    if not isinstance(scan, LaserScan):
        raise ValueError(f"height: expected a LaserScan, got {type(scan).__name__}")
    _check_tilt(roll_rad, pitch_rad)
    r = np.asarray(scan.ranges_m, dtype=np.float64)
    mask = np.asarray(scan.deflected_mask, dtype=np.bool_)
    if r.ndim != 1 or mask.shape != r.shape:
        raise ValueError(f"height: ranges_m {r.shape} and deflected_mask {mask.shape} must be equal 1-D shapes")
    md = laser_cfg.mirror_distance_m
    # Only the few deflected beams are tested (this runs for every scan).
    idx = np.flatnonzero(mask)
    rd = r[idx]
    with np.errstate(invalid="ignore"):
        idx = idx[np.isfinite(rd) & (rd >= scan.range_min_m) & (rd <= scan.range_max_m) & (rd > md)]
    ang = scan.angle_min_rad + scan.angle_increment_rad * idx
    off = np.asarray(laser_cfg.offset_body_m, dtype=np.float64)
    m = np.column_stack([off[0] + md * np.cos(ang), off[1] + md * np.sin(ang), np.full(idx.size, off[2])])
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    row = np.array([-sp, cp * sr, cp * cr])
    d = r[idx] - md
    return d * (cr * cp) - m @ row, d


def height_from_scan(
    scan: LaserScan,
    roll_rad: float,
    pitch_rad: float,
    laser_cfg: LaserConfig,
    cfg: HeightConfig | None = None,
) -> HeightMeasurement | None:
    """The body's height above the floor from ``scan``'s deflected beams at roll/pitch (rad).

    None if fewer than ``cfg.min_beams`` valid beams agree with their median.
    """
    cfg = cfg or HeightConfig()
    h, d = beam_heights_m(scan, roll_rad, pitch_rad, laser_cfg)
    if h.size == 0:
        return None
    med = float(np.median(h))
    keep = np.abs(h - med) <= cfg.outlier_threshold_m
    n = int(np.count_nonzero(keep))
    if n < cfg.min_beams:
        return None
    hk = h[keep]
    c = math.cos(roll_rad) * math.cos(pitch_rad)
    s_tilt = math.sqrt(max(0.0, 1.0 - c * c))
    d_mean = float(np.mean(d[keep]))
    lever = float(np.linalg.norm(laser_cfg.offset_body_m)) + laser_cfg.mirror_distance_m
    var = (cfg.range_noise_std_m * c) ** 2 / n + ((d_mean * s_tilt) ** 2 + lever**2) * cfg.attitude_std_rad**2
    return HeightMeasurement(
        stamp_s=float(scan.stamp_s),
        height_m=float(np.mean(hk)),
        var_m2=float(var),
        n_used=n,
        n_rejected=int(h.size - n),
    )
