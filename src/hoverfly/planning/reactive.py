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
    """``safety_radius_m``: returns closer than this are threats; ``min_sidestep_norm`` in [0, 1]."""

    safety_radius_m: float = 0.45
    min_sidestep_norm: float = 0.2

    def __post_init__(self) -> None:
        n = type(self).__name__
        for name, value, hi in (
            ("safety_radius_m", self.safety_radius_m, 10.0),
            ("min_sidestep_norm", self.min_sidestep_norm, 1.0),
        ):
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ConfigError(f"{n}.{name}: expected a finite number, got {value!r}")
            if not 0.0 <= value <= hi or (name == "safety_radius_m" and value == 0.0):
                raise ConfigError(
                    f"{n}.{name} = {value}: must be in {'(0' if name == 'safety_radius_m' else '[0'}, {hi}]"
                )


@dataclass(frozen=True)
class ReactiveDecision:
    """``stop``: something is inside the safety radius; ``sidestep_body`` (2,) unit vector (body x, y) away
    from it, or zeros when there is none or no safe side; ``min_range_m`` the nearest valid return
    (+inf when none) at ``min_angle_rad`` (body frame); ``n_threats`` beams inside the radius."""

    stop: bool
    sidestep_body: FloatArray
    min_range_m: float
    min_angle_rad: float
    n_threats: int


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
    w = (cfg.safety_radius_m - r[threat]) / cfg.safety_radius_m
    push = -np.array([np.sum(w * np.cos(a[threat])), np.sum(w * np.sin(a[threat]))])
    norm = float(np.hypot(push[0], push[1]))
    side = push / norm if norm > cfg.min_sidestep_norm * float(w.sum()) and norm > 0.0 else np.zeros(2)
    return ReactiveDecision(True, side, float(r[j]), float(a[j]), n)


def check_scan(scan: LaserScan, cfg: ReactiveConfig | None = None) -> ReactiveDecision:
    """The check (module docstring) on one :class:`~hoverfly.messages.LaserScan`."""
    return check_ranges(scan.ranges_m, scan.angles_rad(), cfg, valid=scan.valid_mask())
