"""Scripted flight inputs: command sequences, and a truth-state waypoint autopilot.

The autopilot flies from motion-capture truth, like a vehicle in a Vicon room; it
exists for scripted flights and system-identification runs before (and apart from)
the onboard estimation and LQR control of hoverfly's real-time level.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hoverfly.control.reference import PathReference, PathReferenceConfig
from hoverfly.messages import Command
from hoverfly.transform import wrap_angle

FloatArray = NDArray[np.float64]


class ScriptError(ValueError):
    """A command script that cannot be read; names the file, line and column."""


@dataclass(frozen=True)
class CommandScript:
    """Piecewise-constant commands: row i holds from ``t_s[i]`` until ``t_s[i+1]``.

    ``u`` (K, 4) is [pitch rad, roll rad, thrust 0-1, yaw rate rad/s] per row.
    """

    t_s: FloatArray
    u: FloatArray

    def command_at(self, t: float) -> Command:
        i = int(np.searchsorted(self.t_s, t, side="right")) - 1
        i = max(i, 0)
        p, r, th, yr = self.u[i]
        return Command(t, float(p), float(r), float(th), float(yr))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])


COMMAND_COLUMNS = ("t_s", "pitch_rad", "roll_rad", "thrust", "yaw_rate_radps")


def read_command_script(path: str | Path) -> CommandScript:
    """Read a CSV with header ``t_s,pitch_rad,roll_rad,thrust,yaw_rate_radps``; times increasing."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ScriptError(f"{p}: no such command script") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or tuple(c.strip() for c in rows[0]) != COMMAND_COLUMNS:
        raise ScriptError(f"{p}:1: header must be {','.join(COMMAND_COLUMNS)}")
    t: list[float] = []
    u: list[list[float]] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 5:
            raise ScriptError(f"{p}:{lineno}: expected 5 columns, got {len(row)}")
        vals: list[float] = []
        for name, cell in zip(COMMAND_COLUMNS, row, strict=True):
            try:
                vals.append(float(cell))
            except ValueError:
                raise ScriptError(f"{p}:{lineno}: column {name}: {cell.strip()!r} is not a number") from None
        if t and vals[0] <= t[-1]:
            raise ScriptError(f"{p}:{lineno}: column t_s: times must increase ({vals[0]} after {t[-1]})")
        if not 0.0 <= vals[3] <= 1.0:
            raise ScriptError(f"{p}:{lineno}: column thrust: {vals[3]} is outside [0, 1]")
        t.append(vals[0])
        u.append(vals[1:])
    if not t:
        raise ScriptError(f"{p}: no command rows")
    return CommandScript(np.array(t), np.array(u))


@dataclass(frozen=True)
class AutopilotConfig:
    """Gains and limits of the truth-state waypoint autopilot."""

    cruise_speed_mps: float = 0.6
    accel_max_mps2: float = 1.0
    kp_per_s2: float = 4.0
    kd_per_s: float = 3.2
    kz_per_s2: float = 4.0
    kdz_per_s: float = 3.0
    yaw_gain_per_s: float = 1.5
    waypoint_radius_m: float = 0.3
    face_motion: bool = True


class WaypointAutopilot:
    """Flies a polyline of 3D waypoints from truth: a :class:`PathReference` moves along the
    path; PD on position and velocity gives the desired acceleration, which is mapped to
    pitch, roll and thrust through the inverse of eq. 1 with the true small-angle gains.
    """

    def __init__(
        self,
        waypoints_m: FloatArray,
        hover_thrust: float,
        gravity_mps2: float,
        max_tilt_rad: float,
        cfg: AutopilotConfig | None = None,
    ) -> None:
        self.cfg = cfg or AutopilotConfig()
        c = self.cfg
        self.reference = PathReference(
            waypoints_m,
            PathReferenceConfig(c.cruise_speed_mps, c.accel_max_mps2, 1.0, c.waypoint_radius_m, c.face_motion),
        )
        self.waypoints_m = self.reference.waypoints_m
        self.length_m = self.reference.length_m
        self._hover = hover_thrust
        self._g = gravity_mps2
        self._tilt = max_tilt_rad

    @property
    def done(self) -> bool:
        return self.reference.done

    @property
    def reached(self) -> int:
        return self.reference.reached

    def command(self, t: float, position_m: FloatArray, velocity_mps: FloatArray, yaw_rad: float) -> Command:
        c = self.cfg
        sp = self.reference.update(t, position_m)
        v_ref = sp.velocity_mps if sp.velocity_mps is not None else np.zeros(3)
        e = sp.position_m - position_m
        ev = v_ref - velocity_mps
        a_xy = c.kp_per_s2 * e[:2] + c.kd_per_s * ev[:2]
        n = float(np.hypot(a_xy[0], a_xy[1]))
        amax = self._g * math.tan(self._tilt) * 0.9
        if n > amax:
            a_xy *= amax / n
        az = c.kz_per_s2 * e[2] + c.kdz_per_s * ev[2]
        cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
        ax_b = cy * a_xy[0] + sy * a_xy[1]
        ay_b = -sy * a_xy[0] + cy * a_xy[1]
        pitch = math.atan2(ax_b, self._g)
        roll = -math.atan2(ay_b, self._g)
        thrust = self._hover * (1.0 + az / self._g) / max(0.5, math.cos(pitch) * math.cos(roll))
        err = wrap_angle(float(sp.yaw_rad - yaw_rad))
        yaw_rate = c.yaw_gain_per_s * err
        return Command(t, pitch, roll, float(np.clip(thrust, 0.0, 1.0)), yaw_rate)
