"""Truth dynamics of an attitude-stabilized quadrotor (AscTec Hummingbird class).

The vehicle takes the paper's input u = [pitch, roll, thrust, yaw rate] (Bachrach, He,
Roy, "Autonomous Flight in Unknown Indoor Environments", §4, eq. 1; here
:class:`hoverfly.messages.Command`).  The onboard attitude stabilization is modelled,
not flown: the truth is

* a transport delay of ``attitude_delay_s`` (rounded to whole steps) on every input;
* pitch and roll: each follows its command (clipped to +-``max_tilt_rad``, per axis)
  through a critically damped second-order lag, a double pole at -1/``attitude_time_constant_s``.
  With the default tau = 0.07 s the step response is 1 - (1 + t/tau) exp(-t/tau) after
  the delay: 63 % at 2.15 tau + delay = 0.170 s, 80 % at 0.229 s, 95 % at 0.352 s
  (tests/test_vehicle.py checks them);
* yaw rate (the Euler yaw rate, i.e. the world heading rate): a first-order lag with
  ``yaw_rate_time_constant_s``, command clipped to +-``max_yaw_rate_radps``;
* thrust: a first-order lag with ``thrust_time_constant_s`` on the normalized command
  clipped to [0, 1], times ``max_thrust_n``;
* translation: m a = R_world_body [0, 0, T] - m g e_z - m drag v + m d(t), with d an
  Ornstein-Uhlenbeck air disturbance (std ``disturbance_accel_std_mps2`` in x and y,
  ``_Z_DISTURBANCE_RATIO`` times that in z, correlation time ``disturbance_correlation_s``),
  drawn at its stationary distribution at the start;
* gusts (``gust_rate_per_s`` > 0, off by default): horizontal "1 - cos" pulses added to d,
  drawn from their own generator (``gust_rng``) so the other draws stay as they were; and
  whatever the simulator's faults push (:meth:`Vehicle.set_faults`: an extra world
  acceleration, a fraction of the thrust lost).

R_world_body = Rz(yaw) Ry(pitch) Rx(roll) (FLU body), so the thrust axis is
[cos(yaw) sin(pitch) cos(roll) + sin(yaw) sin(roll), sin(yaw) sin(pitch) cos(roll) - cos(yaw) sin(roll),
cos(pitch) cos(roll)] T / m.

Small-angle gains of this truth, which the paper's linear model (eq. 1) approximates:

* x_b'' ~= g * pitch (with thrust holding altitude, exactly g tan(pitch) on x_b'');
* y_b'' ~= -g * roll;
* z'' ~= (max_thrust_n / m) * u_t - g;
* yaw'' ~= (u_yaw - yaw') / yaw_rate_time_constant_s;

plus a small damping -drag_per_s * v (paper eq. 2 found k_2 ~= 0; the default drag is
0.05 /s) and the lags above, which eq. 1 ignores.

Integration: the attitude, yaw-rate and thrust lags are linear and time-invariant, so each
step uses their exact zero-order-hold discretization; yaw integrates the exact lag
solution; the translation uses the end-of-step acceleration held over the step
(p += v dt + a dt^2 / 2, v += a dt).  Everything is plain floats and the ``math`` module
(no numpy per step); the disturbance noise is drawn from the generator in blocks, so a
seed gives an identical trajectory.  The floor and the world geometry are not modelled
here: collisions are the simulation loop's business (``world.raycast.collides``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hoverfly.messages import Command
from hoverfly.sim.config import VehicleConfig
from hoverfly.transform import rot_from_rpy, wrap_angle

FloatArray = NDArray[np.float64]

_Z_DISTURBANCE_RATIO = 0.3
"""Vertical air disturbance std relative to the horizontal one (downwash is mostly horizontal gusting)."""

_NOISE_BLOCK = 4096
"""Disturbance normals drawn per generator call (steps per refill)."""


def euler_rates_to_body_rates(
    roll_rad: float, pitch_rad: float, roll_rate: float, pitch_rate: float, yaw_rate: float
) -> tuple[float, float, float]:
    """Body angular velocity (p, q, r) rad/s from roll/pitch/yaw derivatives (ZYX Euler angles)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    return (
        roll_rate - yaw_rate * sp,
        pitch_rate * cr + yaw_rate * sr * cp,
        -pitch_rate * sr + yaw_rate * cr * cp,
    )


def body_rates_to_euler_rates(
    roll_rad: float, pitch_rad: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """(roll', pitch', yaw') rad/s from body angular velocity (p, q, r); singular at pitch = +-90 deg."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp = math.cos(pitch_rad)
    tp = math.tan(pitch_rad)
    return (
        p + (q * sr + r * cr) * tp,
        q * cr - r * sr,
        (q * sr + r * cr) / cp,
    )


@dataclass(frozen=True)
class VehicleState:
    """Truth state of the vehicle at ``stamp_s``.

    position_m (3,) world; velocity_mps (3,) world; rpy_rad (3,) roll, pitch, yaw of
    R_world_body; omega_body_radps (3,) body angular velocity (p, q, r);
    accel_world_mps2 (3,) the true acceleration over the last step (world, gravity not
    included: zero when hovering); thrust_n the current total thrust.
    """

    position_m: FloatArray
    velocity_mps: FloatArray
    rpy_rad: FloatArray
    omega_body_radps: FloatArray
    accel_world_mps2: FloatArray
    thrust_n: float
    stamp_s: float

    def __post_init__(self) -> None:
        for name in ("position_m", "velocity_mps", "rpy_rad", "omega_body_radps", "accel_world_mps2"):
            v = np.array(getattr(self, name), dtype=np.float64)
            if v.shape != (3,):
                raise ValueError(f"VehicleState.{name}: expected shape (3,), got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"VehicleState.{name}: must be finite, got {v}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if not (math.isfinite(self.thrust_n) and self.thrust_n >= 0.0):
            raise ValueError(f"VehicleState.thrust_n = {self.thrust_n}: must be finite and >= 0")
        if not math.isfinite(self.stamp_s):
            raise ValueError(f"VehicleState.stamp_s = {self.stamp_s}: must be finite")
        object.__setattr__(self, "thrust_n", float(self.thrust_n))
        object.__setattr__(self, "stamp_s", float(self.stamp_s))

    @staticmethod
    def hovering(
        cfg: VehicleConfig, position_m: FloatArray, yaw_rad: float = 0.0, stamp_s: float = 0.0
    ) -> VehicleState:
        """Level, still, with the thrust that balances gravity, at position_m (3,) world and yaw_rad."""
        z = np.zeros(3)
        return VehicleState(
            position_m=np.asarray(position_m, dtype=np.float64),
            velocity_mps=z,
            rpy_rad=np.array([0.0, 0.0, yaw_rad]),
            omega_body_radps=z,
            accel_world_mps2=z,
            thrust_n=cfg.mass_kg * cfg.gravity_mps2,
            stamp_s=stamp_s,
        )

    def rotation_world_body(self) -> FloatArray:
        """R_world_body (3, 3) of this state."""
        return rot_from_rpy(float(self.rpy_rad[0]), float(self.rpy_rad[1]), float(self.rpy_rad[2]))


def _check_command(c: Command) -> tuple[float, float, float, float]:
    vals = (c.pitch_rad, c.roll_rad, c.thrust, c.yaw_rate_radps)
    for name, v in zip(("pitch_rad", "roll_rad", "thrust", "yaw_rate_radps"), vals, strict=True):
        if not math.isfinite(v):
            raise ValueError(f"Command.{name} = {v}: must be finite")
    return (float(vals[0]), float(vals[1]), float(vals[2]), float(vals[3]))


class Vehicle:
    """Attitude-stabilized quadrotor truth, stepped at a fixed 1 / cfg.rate_hz.

    ``initial`` is the starting state (default: hovering level at the origin); the delay
    line starts full of the command that holds it (its attitude, thrust and yaw rate).
    ``rng`` draws the air disturbance, ``gust_rng`` the gusts (if cfg has any).
    """

    def __init__(
        self,
        cfg: VehicleConfig,
        initial: VehicleState | None = None,
        rng: np.random.Generator | None = None,
        gust_rng: np.random.Generator | None = None,
    ) -> None:
        self.cfg = cfg
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._gust_rng = gust_rng if gust_rng is not None else np.random.default_rng(0)
        # Gusts: the next one's start (s after the start), the current one's peak (x, y) and start.
        self._gusts = cfg.gust_rate_per_s > 0.0 and cfg.gust_peak_accel_mps2 > 0.0
        self._gust_next_s = self._gust_rng.exponential(1.0 / cfg.gust_rate_per_s) if self._gusts else math.inf
        self._gust_peak = (0.0, 0.0)
        self._gust_start_s = -math.inf
        self._gust_x = 0.0
        self._gust_y = 0.0
        # Faults (set_faults): extra world acceleration and the fraction of thrust produced.
        self._fault = False
        self._fault_accel = (0.0, 0.0, 0.0)
        self._thrust_fraction = 1.0
        s = initial if initial is not None else VehicleState.hovering(cfg, np.zeros(3))
        dt = 1.0 / cfg.rate_hz
        self.dt_s = dt
        self._stamp0 = s.stamp_s
        self._k = 0

        # Exact ZOH discretization of the critically damped attitude loop (double pole at -w).
        w = 1.0 / cfg.attitude_time_constant_s
        e = math.exp(-w * dt)
        self._a11 = e * (1.0 + w * dt)
        self._a12 = e * dt
        self._a21 = -e * w * w * dt
        self._a22 = e * (1.0 - w * dt)
        self._a_yaw = math.exp(-dt / cfg.yaw_rate_time_constant_s)
        self._a_thr = math.exp(-dt / cfg.thrust_time_constant_s)

        # Ornstein-Uhlenbeck disturbance, exact discretization.
        self._a_ou = math.exp(-dt / cfg.disturbance_correlation_s)
        sig = cfg.disturbance_accel_std_mps2
        kick = math.sqrt(1.0 - self._a_ou * self._a_ou)
        self._kick_xy = sig * kick
        self._kick_z = _Z_DISTURBANCE_RATIO * sig * kick
        d0 = self._rng.standard_normal(3)
        self._dx = sig * float(d0[0])
        self._dy = sig * float(d0[1])
        self._dz = _Z_DISTURBANCE_RATIO * sig * float(d0[2])
        self._noise: list[list[float]] = []
        self._noise_i = 0

        p, v, rpy, om = s.position_m, s.velocity_mps, s.rpy_rad, s.omega_body_radps
        self._px, self._py, self._pz = float(p[0]), float(p[1]), float(p[2])
        self._vx, self._vy, self._vz = float(v[0]), float(v[1]), float(v[2])
        self._roll, self._pitch, self._yaw = float(rpy[0]), float(rpy[1]), wrap_angle(float(rpy[2]))
        self._roll_rate, self._pitch_rate, self._yaw_rate = body_rates_to_euler_rates(
            self._roll, self._pitch, float(om[0]), float(om[1]), float(om[2])
        )
        a = s.accel_world_mps2
        self._ax, self._ay, self._az = float(a[0]), float(a[1]), float(a[2])
        self._thrust_n = min(max(s.thrust_n, 0.0), cfg.max_thrust_n)

        self._n_delay = round(cfg.attitude_delay_s * cfg.rate_hz)
        hold = (self._pitch, self._roll, self._thrust_n / cfg.max_thrust_n, self._yaw_rate)
        self._buf: list[tuple[float, float, float, float]] = [hold] * self._n_delay
        self._buf_i = 0
        self._state: VehicleState | None = s

    def set_faults(self, accel_world_mps2: tuple[float, float, float], thrust_fraction: float) -> None:
        """From the next step on: add ``accel_world_mps2`` (world, m/s^2), produce ``thrust_fraction`` of the thrust."""
        self._fault_accel = (float(accel_world_mps2[0]), float(accel_world_mps2[1]), float(accel_world_mps2[2]))
        self._thrust_fraction = float(thrust_fraction)
        self._fault = any(a != 0.0 for a in self._fault_accel) or self._thrust_fraction != 1.0

    def _gust_step(self, t: float) -> None:
        """The gust acceleration at time t (s after the start): start the next one when it is due."""
        cfg = self.cfg
        T = cfg.gust_duration_s
        if t >= self._gust_next_s:
            a = self._gust_rng.uniform(0.0, 2.0 * math.pi)
            peak = cfg.gust_peak_accel_mps2 * self._gust_rng.uniform(0.5, 1.0)
            self._gust_peak = (peak * math.cos(a), peak * math.sin(a))
            self._gust_start_s = self._gust_next_s
            self._gust_next_s += T + self._gust_rng.exponential(1.0 / cfg.gust_rate_per_s)
        tau = t - self._gust_start_s
        if 0.0 <= tau < T:
            w = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / T))
            self._gust_x = w * self._gust_peak[0]
            self._gust_y = w * self._gust_peak[1]
        else:
            self._gust_x = self._gust_y = 0.0

    @property
    def gust_accel_mps2(self) -> tuple[float, float]:
        """The current gust acceleration (x, y), world m/s^2 (0 between gusts)."""
        return (self._gust_x, self._gust_y)

    @property
    def effective_delay_s(self) -> float:
        """The transport delay actually applied: attitude_delay_s rounded to whole steps."""
        return self._n_delay * self.dt_s

    @property
    def stamp_s(self) -> float:
        return self._stamp0 + self._k * self.dt_s

    def hover_command(self) -> Command:
        """Level attitude, zero yaw rate, and the normalized thrust that balances gravity; stamped now."""
        return Command(self.stamp_s, 0.0, 0.0, self.cfg.hover_thrust, 0.0)

    def _next_noise(self) -> list[float]:
        if self._noise_i >= len(self._noise):
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, 3)).tolist()
            self._noise_i = 0
        n = self._noise[self._noise_i]
        self._noise_i += 1
        return n

    def step(self, command: Command) -> None:
        """Advance exactly one step of 1 / cfg.rate_hz with ``command`` entering the delay line (held over the step)."""
        cmd = _check_command(command)
        if self._n_delay:
            applied = self._buf[self._buf_i]
            self._buf[self._buf_i] = cmd
            self._buf_i = (self._buf_i + 1) % self._n_delay
        else:
            applied = cmd
        cfg = self.cfg
        dt = self.dt_s
        lim = cfg.max_tilt_rad
        u_pitch = min(max(applied[0], -lim), lim)
        u_roll = min(max(applied[1], -lim), lim)
        u_thr = min(max(applied[2], 0.0), 1.0) * cfg.max_thrust_n
        ylim = cfg.max_yaw_rate_radps
        u_yaw = min(max(applied[3], -ylim), ylim)

        # Attitude loop: x' - u = Phi (x - u).
        a11, a12, a21, a22 = self._a11, self._a12, self._a21, self._a22
        e = self._pitch - u_pitch
        self._pitch, self._pitch_rate = u_pitch + a11 * e + a12 * self._pitch_rate, a21 * e + a22 * self._pitch_rate
        e = self._roll - u_roll
        self._roll, self._roll_rate = u_roll + a11 * e + a12 * self._roll_rate, a21 * e + a22 * self._roll_rate
        # A critically damped loop overshoots when it starts with a large rate; the tilt limit still holds.
        if self._pitch > lim or self._pitch < -lim:
            self._pitch = lim if self._pitch > 0 else -lim
            self._pitch_rate = 0.0
        if self._roll > lim or self._roll < -lim:
            self._roll = lim if self._roll > 0 else -lim
            self._roll_rate = 0.0

        # Yaw rate lag, and its exact integral for the yaw angle.
        ay = self._a_yaw
        e = self._yaw_rate - u_yaw
        self._yaw = wrap_angle(self._yaw + u_yaw * dt + e * cfg.yaw_rate_time_constant_s * (1.0 - ay))
        self._yaw_rate = u_yaw + ay * e

        self._thrust_n = u_thr + self._a_thr * (self._thrust_n - u_thr)

        n = self._next_noise()
        a_ou = self._a_ou
        self._dx = a_ou * self._dx + self._kick_xy * n[0]
        self._dy = a_ou * self._dy + self._kick_xy * n[1]
        self._dz = a_ou * self._dz + self._kick_z * n[2]

        cr, sr = math.cos(self._roll), math.sin(self._roll)
        cp, sp = math.cos(self._pitch), math.sin(self._pitch)
        cy, sy = math.cos(self._yaw), math.sin(self._yaw)
        t_m = self._thrust_n / cfg.mass_kg
        drag = cfg.drag_per_s
        if self._fault:
            t_m *= self._thrust_fraction
        ax = t_m * (cy * sp * cr + sy * sr) - drag * self._vx + self._dx
        ay_ = t_m * (sy * sp * cr - cy * sr) - drag * self._vy + self._dy
        az = t_m * (cp * cr) - cfg.gravity_mps2 - drag * self._vz + self._dz
        if self._gusts:
            self._gust_step(self._k * dt)
            ax += self._gust_x
            ay_ += self._gust_y
        if self._fault:
            ax += self._fault_accel[0]
            ay_ += self._fault_accel[1]
            az += self._fault_accel[2]
        h = 0.5 * dt * dt
        self._px += self._vx * dt + ax * h
        self._py += self._vy * dt + ay_ * h
        self._pz += self._vz * dt + az * h
        self._vx += ax * dt
        self._vy += ay_ * dt
        self._vz += az * dt
        self._ax, self._ay, self._az = ax, ay_, az
        self._k += 1
        self._state = None

    @property
    def disturbance_accel_mps2(self) -> FloatArray:
        """The current air disturbance acceleration d (3,) world, m/s^2."""
        return np.array([self._dx, self._dy, self._dz])

    @property
    def state(self) -> VehicleState:
        """The truth state after the last step (built on demand, cached until the next step)."""
        if self._state is None:
            p, q, r = euler_rates_to_body_rates(
                self._roll, self._pitch, self._roll_rate, self._pitch_rate, self._yaw_rate
            )
            # The fields are finite floats by construction: skip __post_init__'s checks and copies.
            st = object.__new__(VehicleState)
            for name, vals in (
                ("position_m", [self._px, self._py, self._pz]),
                ("velocity_mps", [self._vx, self._vy, self._vz]),
                ("rpy_rad", [self._roll, self._pitch, self._yaw]),
                ("omega_body_radps", [p, q, r]),
                ("accel_world_mps2", [self._ax, self._ay, self._az]),
            ):
                arr = np.array(vals)
                arr.flags.writeable = False
                object.__setattr__(st, name, arr)
            object.__setattr__(st, "thrust_n", self._thrust_n)
            object.__setattr__(st, "stamp_s", self.stamp_s)
            self._state = st
        return self._state
