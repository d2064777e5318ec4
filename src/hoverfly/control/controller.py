"""Position controllers on the paper's linear model (Bachrach, He, Roy §3.2 and §4).

:class:`PositionController` is the paper's controller: LQR feedback on position *and
velocity* per axis (:mod:`hoverfly.control.lqr`), computed in the world frame; the desired
horizontal acceleration is rotated into the yaw frame and divided by the model gains into
pitch and roll (eq. 1 inverted), the height loop gives thrust through k_thrust and the
hover bias b_thrust, and the yaw loop gives a yaw-rate command.  Commands are saturated:
tilt magnitude, thrust range, yaw rate.

:class:`ProportionalController` is the strawman of §3.2: the same position gains with no
velocity feedback.  On an undamped second-order plant that is marginally stable at best,
and any delay makes it oscillate with growing amplitude; docs/control.md measures it.

Both are cheap (plain floats, no allocation beyond the returned Command) and never block:
``command`` only reads its arguments and a few floats of state.

Beyond eq. 1 (documented deviations): the thrust is divided by cos(pitch) cos(roll) of the
commanded tilt so tilting does not lose height; ``Setpoint`` feed-forward velocity and
acceleration are used when given.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from hoverfly.control.lqr import AxisGains, LqrConfig, LqrGains, design_lqr
from hoverfly.control.model import LinearModel
from hoverfly.messages import Command, Setpoint, StateEstimate
from hoverfly.transform import wrap_angle

FloatArray = NDArray[np.float64]


class Controller(Protocol):
    """Anything that turns a state estimate and a setpoint into a command."""

    def command(self, estimate: StateEstimate, setpoint: Setpoint) -> Command: ...


class PositionController:
    """LQR position controller for a :class:`LinearModel` (see the module docstring).

    ``gains`` holds the design (:class:`~hoverfly.control.lqr.LqrGains`).  With
    ``cfg.lag_augmented`` the controller keeps a prediction of the lagging acceleration
    (world x, y, z), a first-order filter of its own saturated commands, for the lag state.
    """

    def __init__(self, model: LinearModel, cfg: LqrConfig | None = None, gains: LqrGains | None = None) -> None:
        self.model = model
        self.cfg = cfg or LqrConfig()
        self.gains = gains or design_lqr(model, self.cfg)
        m = model
        self._kp_pitch, self._b_pitch = m.pitch.k, m.pitch.b
        self._kp_roll, self._b_roll = m.roll.k, m.roll.b
        self._k_t, self._b_t = m.thrust.k, m.thrust.b
        self._k_y, self._b_y = m.yaw.k, m.yaw.b
        h, z, y = self.gains.horizontal, self.gains.height, self.gains.yaw
        self._h = (h.kp, h.kd, h.k_lag, h.lag_tau_s)
        self._z = (z.kp, z.kd, z.k_lag, z.lag_tau_s)
        self._y = (y.kp, y.kd)
        c = self.cfg
        self._tilt = c.max_tilt_rad
        self._thr = (c.thrust_min, c.thrust_max)
        self._yr = c.max_yaw_rate_radps
        self.reset()

    def reset(self) -> None:
        """Forget the lag-state prediction (start of a flight)."""
        self._ax = self._ay = self._az = 0.0
        self._t_last: float | None = None

    def command(self, estimate: StateEstimate, setpoint: Setpoint) -> Command:
        """The command for ``estimate`` (world frame) to reach ``setpoint``; stamped at the later of the two."""
        p, v = estimate.position_m, estimate.velocity_mps
        sp = setpoint.position_m
        ex, ey, ez = float(sp[0] - p[0]), float(sp[1] - p[1]), float(sp[2] - p[2])
        vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
        fx = fy = fz = 0.0
        if setpoint.velocity_mps is not None:
            sv = setpoint.velocity_mps
            vx, vy, vz = vx - float(sv[0]), vy - float(sv[1]), vz - float(sv[2])
        if setpoint.acceleration_mps2 is not None:
            sa = setpoint.acceleration_mps2
            fx, fy, fz = float(sa[0]), float(sa[1]), float(sa[2])
        t = max(estimate.stamp_s, setpoint.stamp_s)

        hkp, hkd, hkl, htau = self._h
        ax = hkp * ex - hkd * vx + fx - hkl * self._ax
        ay = hkp * ey - hkd * vy + fy - hkl * self._ay
        zkp, zkd, zkl, ztau = self._z
        az = zkp * ez - zkd * vz + fz - zkl * self._az

        # World -> yaw frame, then eq. 1 inverted per body axis.
        yaw = estimate.yaw_rad
        cy, sy = math.cos(yaw), math.sin(yaw)
        axb = cy * ax + sy * ay
        ayb = -sy * ax + cy * ay
        pitch = (axb - self._b_pitch) / self._kp_pitch
        roll = (ayb - self._b_roll) / self._kp_roll
        tilt = math.hypot(pitch, roll)
        if tilt > self._tilt:
            s = self._tilt / tilt
            pitch *= s
            roll *= s
        cos_tilt = max(math.cos(pitch) * math.cos(roll), 0.5)
        thrust = (az - self._b_t) / (self._k_t * cos_tilt)
        thrust = min(max(thrust, self._thr[0]), self._thr[1])

        ykp, ykd = self._y
        yaw_rate = ykp * wrap_angle(setpoint.yaw_rad - yaw) - ykd * estimate.yaw_rate_radps - self._b_y / self._k_y
        yaw_rate = min(max(yaw_rate, -self._yr), self._yr)

        if htau > 0 or ztau > 0:
            self._predict_lag(t, pitch, roll, thrust, cos_tilt, cy, sy, htau, ztau)
        return Command(t, pitch, roll, thrust, yaw_rate)

    def _predict_lag(
        self, t: float, pitch: float, roll: float, thrust: float, cos_tilt: float, cy: float, sy: float,
        htau: float, ztau: float,
    ) -> None:  # fmt: skip
        """Advance the predicted lagging acceleration toward what the saturated command will produce."""
        dt = 0.0 if self._t_last is None else min(max(t - self._t_last, 0.0), 0.1)
        self._t_last = t
        axb = self._kp_pitch * pitch + self._b_pitch
        ayb = self._kp_roll * roll + self._b_roll
        ax_cmd = cy * axb - sy * ayb
        ay_cmd = sy * axb + cy * ayb
        az_cmd = self._k_t * thrust * cos_tilt + self._b_t
        if htau > 0:
            a = 1.0 - math.exp(-dt / htau)
            self._ax += a * (ax_cmd - self._ax)
            self._ay += a * (ay_cmd - self._ay)
        if ztau > 0:
            a = 1.0 - math.exp(-dt / ztau)
            self._az += a * (az_cmd - self._az)


class ProportionalController(PositionController):
    """The §3.2 strawman: the LQR's position gains, no velocity (or lag) feedback on x, y, z;
    yaw keeps its proportional term only."""

    def __init__(self, model: LinearModel, cfg: LqrConfig | None = None) -> None:
        c = cfg or LqrConfig()
        if c.lag_augmented:
            c = dataclasses.replace(c, lag_augmented=False)
        g = design_lqr(model, c)

        def p_only(a: AxisGains) -> AxisGains:
            return AxisGains(a.kp, 0.0, 0.0, 0.0, a.eigenvalues)

        super().__init__(model, c, LqrGains(p_only(g.horizontal), p_only(g.height), p_only(g.yaw)))


# ---------------------------------------------------------------- flying on (delayed) truth


class TruthState(Protocol):
    """What :class:`DelayedTruthPilot` reads (structurally a :class:`hoverfly.sim.vehicle.VehicleState`)."""

    @property
    def stamp_s(self) -> float: ...

    @property
    def position_m(self) -> FloatArray: ...

    @property
    def velocity_mps(self) -> FloatArray: ...

    @property
    def rpy_rad(self) -> FloatArray: ...

    @property
    def omega_body_radps(self) -> FloatArray: ...

    @property
    def accel_world_mps2(self) -> FloatArray: ...


def estimate_from_truth(state: TruthState) -> StateEstimate:
    """A perfect :class:`StateEstimate` from a truth state (yaw rate from the body rates, ZYX Euler)."""
    r, p, y = (float(v) for v in state.rpy_rad)
    om = state.omega_body_radps
    yaw_rate = (float(om[1]) * math.sin(r) + float(om[2]) * math.cos(r)) / max(math.cos(p), 1e-6)
    return StateEstimate(
        stamp_s=float(state.stamp_s),
        position_m=state.position_m,
        velocity_mps=state.velocity_mps,
        acceleration_mps2=state.accel_world_mps2,
        yaw_rad=y,
        yaw_rate_radps=yaw_rate,
        covariance=_ZERO_COV,
    )


_ZERO_COV = np.zeros((8, 8))
_ZERO_COV.setflags(write=False)


class DelayedTruthPilot:
    """Flies ``controller`` on the truth as an estimator would deliver it: ``delay_s`` late.

    Called with (t, truth state) at the pilot rate (a ``simulate_flight`` pilot); keeps the
    estimates of the last ``delay_s`` and hands the controller the newest one that is at
    least ``delay_s`` old (the oldest available at the start).  ``setpoint`` is fixed or a
    function of time.
    """

    def __init__(
        self, controller: Controller, setpoint: Setpoint | Callable[[float], Setpoint], delay_s: float
    ) -> None:
        if not (delay_s >= 0 and math.isfinite(delay_s)):
            raise ValueError(f"DelayedTruthPilot: delay_s = {delay_s}: must be >= 0 s")
        self.controller = controller
        self.setpoint = setpoint
        self.delay_s = float(delay_s)
        self._queue: deque[StateEstimate] = deque()

    def __call__(self, t: float, state: TruthState) -> Command:
        self._queue.append(estimate_from_truth(state))
        cutoff = t - self.delay_s + 1e-9
        while len(self._queue) > 1 and self._queue[1].stamp_s <= cutoff:
            self._queue.popleft()
        sp = self.setpoint(t) if callable(self.setpoint) else self.setpoint
        sp = Setpoint(t, sp.position_m, sp.yaw_rad, sp.velocity_mps, sp.acceleration_mps2)
        cmd = self.controller.command(self._queue[0], sp)
        cmd = Command(t, cmd.pitch_rad, cmd.roll_rad, cmd.thrust, cmd.yaw_rate_radps)
        return cmd
