"""CARMEN log lines: ROBOTLASER1 (written and read) and FLASER (read).

Formats as documented by the CARMEN toolkit's logger::

    FLASER n r1 .. rn x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp
    ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
        remission_mode n r1 .. rn n_remissions rem1 .. laser_x laser_y laser_theta
        robot_x robot_y robot_theta tv rv forward_safety_dist side_safety_dist turn_axis
        ipc_timestamp hostname logger_timestamp

CARMEN has no "no return" value: a reading at or beyond ``maximum_range`` means no
return.  hoverfly keeps +inf internally and writes ``maximum_range`` to the file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hoverfly.io import _kernels

FloatArray = NDArray[np.float64]


class CarmenFormatError(ValueError):
    """A CARMEN line that cannot be parsed."""


@dataclass(frozen=True)
class CarmenLaser:
    """One laser line: ranges (N,) with +inf for no return, its geometry, both poses and the stamp."""

    stamp_s: float
    angle_min_rad: float
    fov_rad: float
    range_max_m: float
    ranges_m: FloatArray
    laser_pose: FloatArray
    robot_pose: FloatArray

    @property
    def angle_increment_rad(self) -> float:
        n = self.ranges_m.shape[0]
        return self.fov_rad / (n - 1) if n > 1 else 0.0


def format_robotlaser1(
    ranges_m: FloatArray,
    angle_min_rad: float,
    fov_rad: float,
    range_max_m: float,
    accuracy_m: float,
    laser_pose: tuple[float, float, float],
    robot_pose: tuple[float, float, float],
    stamp_s: float,
    hostname: str,
) -> str:
    """One ROBOTLASER1 line (no trailing newline); ranges in mm precision, +inf written as range_max_m."""
    n = int(ranges_m.shape[0])
    r = np.where(np.isfinite(ranges_m), np.minimum(ranges_m, range_max_m), range_max_m)
    res = fov_rad / (n - 1) if n > 1 else 0.0
    head = f"ROBOTLASER1 0 {angle_min_rad:.6f} {fov_rad:.6f} {res:.8f} {range_max_m:.3f} {accuracy_m:.3f} 0 {n} "
    # To the millimetre, by a numba kernel (formatting 1081 floats per scan in Python was a tenth of a
    # simulated flight's time); the test compares it with "%.3f" of the same millimetres.
    mm = np.rint(r * 1000.0)
    if n and float(mm.min()) >= 0.0 and float(mm.max()) < 1e15:
        buf = np.empty(22 * n, dtype=np.uint8)
        body = buf[: _kernels.format_mm(mm.astype(np.int64), buf)].tobytes().decode("ascii")
    else:
        body = ("%.3f " * n) % tuple((mm / 1000.0).tolist())
    lp = laser_pose
    rp = robot_pose
    tail = (
        f"0 {lp[0]:.4f} {lp[1]:.4f} {lp[2]:.6f} {rp[0]:.4f} {rp[1]:.4f} {rp[2]:.6f} 0 0 0 0 0 "
        f"{stamp_s:.6f} {hostname} {stamp_s:.6f}"
    )
    return head + body + tail


def _floats(parts: list[str], where: str) -> list[float]:
    try:
        return [float(v) for v in parts]
    except ValueError:
        bad = next(v for v in parts if not _is_float(v))
        raise CarmenFormatError(f"{where}: non-numeric value {bad!r}") from None


def _is_float(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def parse_robotlaser1(parts: list[str], where: str) -> CarmenLaser:
    """Parse the whitespace-split tokens of a ROBOTLASER1 line; ``where`` is 'file:line' for errors."""
    if len(parts) < 9 or parts[0] != "ROBOTLASER1":
        raise CarmenFormatError(f"{where}: not a ROBOTLASER1 line")
    try:
        n = int(parts[8])
    except ValueError:
        raise CarmenFormatError(f"{where}: num_readings {parts[8]!r} is not an integer") from None
    if n < 0 or len(parts) < 9 + n + 1:
        raise CarmenFormatError(f"{where}: line ends inside its {n} range readings")
    head = _floats(parts[2:6], where)
    ranges = np.array(_floats(parts[9 : 9 + n], where))
    i = 9 + n
    try:
        n_rem = int(parts[i])
    except ValueError:
        raise CarmenFormatError(f"{where}: num_remissions {parts[i]!r} is not an integer") from None
    i += 1 + n_rem
    rest = parts[i:]
    if len(rest) < 11 + 3:
        raise CarmenFormatError(f"{where}: expected poses, velocities and timestamps after the readings")
    vals = _floats(rest[:11], where)
    stamp = _floats([rest[11]], where)[0]
    range_max = head[3]
    ranges = np.where((ranges >= range_max) | (ranges <= 0.0), np.inf, ranges)
    return CarmenLaser(
        stamp_s=stamp,
        angle_min_rad=head[0],
        fov_rad=head[1],
        range_max_m=range_max,
        ranges_m=ranges,
        laser_pose=np.array(vals[0:3]),
        robot_pose=np.array(vals[3:6]),
    )


def parse_flaser(parts: list[str], where: str, fov_rad: float = np.pi, range_max_m: float = 81.9) -> CarmenLaser:
    """Parse an old-style FLASER line (beams evenly over ``fov_rad``, right to left)."""
    if len(parts) < 2 or parts[0] != "FLASER":
        raise CarmenFormatError(f"{where}: not a FLASER line")
    try:
        n = int(parts[1])
    except ValueError:
        raise CarmenFormatError(f"{where}: beam count {parts[1]!r} is not an integer") from None
    if n < 1 or len(parts) < 2 + n + 6:
        raise CarmenFormatError(f"{where}: expected {n} ranges and two poses, line has {len(parts) - 2} values")
    ranges = np.array(_floats(parts[2 : 2 + n], where))
    poses = _floats(parts[2 + n : 8 + n], where)
    stamp = _floats([parts[8 + n]], where)[0] if len(parts) > 8 + n else float("nan")
    ranges = np.where((ranges >= range_max_m) | (ranges <= 0.0), np.inf, ranges)
    return CarmenLaser(
        stamp_s=stamp,
        angle_min_rad=-fov_rad / 2.0,
        fov_rad=fov_rad,
        range_max_m=range_max_m,
        ranges_m=ranges,
        laser_pose=np.array(poses[0:3]),
        robot_pose=np.array(poses[3:6]),
    )
