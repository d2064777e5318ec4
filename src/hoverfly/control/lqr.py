"""LQR gains for the paper's linear model (Bachrach, He, Roy §4: "Using the Matlab LQR
toolbox, we then find feedback controller gains for the dynamics model in Equation 1").

Each axis of :class:`~hoverfly.control.model.LinearModel` is s'' = k u + k2 s' + b.  With
b cancelled by feed-forward, the error state x = [s - s_ref, s' - s_ref'] obeys

    x' = A x + B u,   A = [[0, 1], [0, k2]],   B = [[0], [k]],

and the continuous-time LQR u = -K x minimises the integral of x^T Q x + R u^2 with
Q = diag(q_position, q_velocity) and R = r (scipy.linalg.solve_continuous_are).  The
controller runs at 100 Hz, far above the closed-loop bandwidth (~1.5 rad/s), so the
continuous design is used as is.  For a double integrator (k2 = 0) the solution is closed
form: K = [sqrt(q_p / r), sqrt(q_v / r + 2 sqrt(q_p / r) / k)] (tests compare).

``lag_augmented``: the model ignores the ~0.16 s by which the onboard attitude loop and its
delay make the acceleration lag the command.  The design can add that lag as a
first-order state a (x = [e, e', a], a' = (k u - a) / tau, tau = delay + order * lag of
the axis model) so the gains account for it; the controller then needs a, which it
predicts from its own commands.  Whether that helps is measured in docs/control.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_continuous_are

from hoverfly.control.model import AxisModel, LinearModel
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def _check(n: str, name: str, value: float, lo: float, hi: float, lo_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{n}.{name}: expected a finite number, got {value!r}")
    if value < lo or (lo_open and value == lo) or value > hi:
        raise ConfigError(f"{n}.{name} = {value}: must be in {'(' if lo_open else '['}{lo}, {hi}]")


@dataclass(frozen=True)
class LqrConfig:
    """LQR weights and command limits of the position controller.

    Weights are per axis, Bryson-style: q = 1 / (acceptable error)^2, r = 1 / (acceptable
    command)^2.  Horizontal (x, y): position error in m, velocity error in m/s, tilt command
    in rad.  Height: the same, thrust command normalized.  Yaw: angle error in rad, rate
    error in rad/s, yaw-rate command in rad/s.  Defaults: 0.5 m / 1 m/s / 0.1 rad, which
    gives a ~1.4 rad/s, well-damped horizontal loop that keeps ~35 deg of phase margin with
    0.1 s of sensor delay on top of the vehicle's own ~0.16 s.  Limits: ``max_tilt_rad``
    bounds the tilt command magnitude sqrt(pitch^2 + roll^2), thrust is clipped to
    [``thrust_min``, ``thrust_max``], the yaw rate to +-``max_yaw_rate_radps``.
    """

    xy_q_position_per_m2: float = 4.0
    xy_q_velocity_s2_per_m2: float = 1.0
    xy_r_per_rad2: float = 100.0
    z_q_position_per_m2: float = 4.0
    z_q_velocity_s2_per_m2: float = 1.0
    z_r: float = 400.0
    yaw_q_angle_per_rad2: float = 1.0
    yaw_q_rate_s2_per_rad2: float = 0.0
    yaw_r_s2_per_rad2: float = 1.0
    max_tilt_rad: float = 0.3
    max_yaw_rate_radps: float = 1.0
    thrust_min: float = 0.0
    thrust_max: float = 1.0
    lag_augmented: bool = False

    def __post_init__(self) -> None:
        n = type(self).__name__
        for name in (
            "xy_q_position_per_m2",
            "z_q_position_per_m2",
            "yaw_q_angle_per_rad2",
            "xy_r_per_rad2",
            "z_r",
            "yaw_r_s2_per_rad2",
        ):
            _check(n, name, getattr(self, name), 0.0, 1e8, lo_open=True)
        for name in ("xy_q_velocity_s2_per_m2", "z_q_velocity_s2_per_m2", "yaw_q_rate_s2_per_rad2"):
            _check(n, name, getattr(self, name), 0.0, 1e8)
        _check(n, "max_tilt_rad", self.max_tilt_rad, 0.0, 1.0, lo_open=True)
        _check(n, "max_yaw_rate_radps", self.max_yaw_rate_radps, 0.0, 10.0, lo_open=True)
        _check(n, "thrust_min", self.thrust_min, 0.0, 1.0)
        _check(n, "thrust_max", self.thrust_max, 0.0, 1.0)
        if not self.thrust_max > self.thrust_min:
            raise ConfigError(f"{n}.thrust_max = {self.thrust_max}: must be > thrust_min ({self.thrust_min})")
        if not isinstance(self.lag_augmented, bool):
            raise ConfigError(f"{n}.lag_augmented = {self.lag_augmented!r}: must be true or false")


def lqr(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Continuous-time LQR: K (m, n) and the Riccati solution P (n, n) for x' = A x + B u,
    cost integral of x^T Q x + u^T R u, control u = -K x."""
    A = np.atleast_2d(np.asarray(A, dtype=np.float64))
    B = np.atleast_2d(np.asarray(B, dtype=np.float64))
    Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
    R = np.atleast_2d(np.asarray(R, dtype=np.float64))
    n = A.shape[0]
    if A.shape != (n, n) or B.shape[0] != n or Q.shape != (n, n) or R.shape != (B.shape[1], B.shape[1]):
        raise ValueError(f"lqr: shapes do not fit: A {A.shape}, B {B.shape}, Q {Q.shape}, R {R.shape}")
    try:
        P = solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise ValueError(f"lqr: no stabilizing solution (is the axis controllable, Q >= 0, R > 0?): {e}") from None
    K = np.linalg.solve(R, B.T @ P)
    return np.asarray(K, dtype=np.float64), np.asarray(P, dtype=np.float64)


@dataclass(frozen=True)
class AxisGains:
    """Feedback of one axis in *acceleration* units: a_cmd = kp e + kd e' - k_lag a_lag.

    kp (1/s^2), kd (1/s), k_lag (-) multiply the position error, the velocity error and
    (lag-augmented design only, else 0) the predicted lagging acceleration; the command is
    u = (a_cmd - b) / k.  ``lag_tau_s`` is the lag time constant of the design (0: none);
    ``eigenvalues`` the closed-loop poles of the design model (1/s).
    """

    kp: float
    kd: float
    k_lag: float
    lag_tau_s: float
    eigenvalues: tuple[complex, ...]

    @property
    def stable(self) -> bool:
        return all(e.real < 0 for e in self.eigenvalues)


def lag_time_constant_s(axis: AxisModel) -> float:
    """First-order stand-in for the axis's input delay and lag: delay + order * lag (its mean delay)."""
    return axis.delay_s + axis.lag_order * axis.lag_s


def axis_gains(
    axis: AxisModel, q_position: float, q_velocity: float, r: float, lag_augmented: bool = False
) -> AxisGains:
    """LQR gains of one axis of the model (see the module docstring), as acceleration gains."""
    k, k2 = axis.k, axis.k2
    tau = lag_time_constant_s(axis) if lag_augmented else 0.0
    if tau > 0:
        A = np.array([[0.0, 1.0, 0.0], [0.0, k2, 1.0], [0.0, 0.0, -1.0 / tau]])
        B = np.array([[0.0], [0.0], [k / tau]])
        Q = np.diag([q_position, q_velocity, 0.0])
    else:
        A = np.array([[0.0, 1.0], [0.0, k2]])
        B = np.array([[0.0], [k]])
        Q = np.diag([q_position, q_velocity])
    K, _ = lqr(A, B, Q, np.array([[r]]))
    eig = np.linalg.eigvals(A - B @ K)
    Kf = K[0]
    return AxisGains(
        kp=float(k * Kf[0]),
        kd=float(k * Kf[1]),
        k_lag=float(k * Kf[2]) if tau > 0 else 0.0,
        lag_tau_s=tau,
        eigenvalues=tuple(complex(e) for e in eig),
    )


@dataclass(frozen=True)
class LqrGains:
    """Gains of the position controller: horizontal (world x and y share them), height, yaw.

    ``horizontal`` and ``height`` are acceleration gains (see :class:`AxisGains`); ``yaw`` is
    in yaw-rate-command units: u_yaw = kp e_yaw + kd e_yaw' (rad/s per rad, per rad/s).
    """

    horizontal: AxisGains
    height: AxisGains
    yaw: AxisGains


def horizontal_axis(model: LinearModel) -> AxisModel:
    """The world-x/y design axis: the mean of the pitch and roll gain magnitudes, damping and lags.

    The LQR runs in the world frame where x and y each mix pitch and roll as the vehicle yaws,
    so one design serves both; each body axis then divides by its own gain.
    """
    p, r = model.pitch, model.roll
    return AxisModel(
        k=0.5 * (abs(p.k) + abs(r.k)),
        k2=0.5 * (p.k2 + r.k2),
        delay_s=0.5 * (p.delay_s + r.delay_s),
        lag_s=0.5 * (p.lag_s + r.lag_s),
        lag_order=max(p.lag_order, r.lag_order),
    )


def design_lqr(model: LinearModel, cfg: LqrConfig) -> LqrGains:
    """LQR gains for every axis of ``model`` with the weights of ``cfg``."""
    h = axis_gains(
        horizontal_axis(model), cfg.xy_q_position_per_m2, cfg.xy_q_velocity_s2_per_m2, cfg.xy_r_per_rad2,
        cfg.lag_augmented,
    )  # fmt: skip
    z = axis_gains(model.thrust, cfg.z_q_position_per_m2, cfg.z_q_velocity_s2_per_m2, cfg.z_r, cfg.lag_augmented)
    # Yaw: the model is eq. 2 with the rate lag in k2; its command is already a rate, so the
    # yaw gains stay in command units (divide the acceleration-unit gains by k).
    y = axis_gains(model.yaw, cfg.yaw_q_angle_per_rad2, cfg.yaw_q_rate_s2_per_rad2, cfg.yaw_r_s2_per_rad2)
    k = model.yaw.k
    y = AxisGains(y.kp / k, y.kd / k, 0.0, 0.0, y.eigenvalues)
    return LqrGains(h, z, y)


def closed_loop_eigenvalues(axis: AxisModel, kp: float, kd: float) -> ComplexArray:
    """Poles (1/s) of s'' = k2 s' + a_cmd with a_cmd = -kp s - kd s' (acceleration gains)."""
    A = np.array([[0.0, 1.0], [-kp, axis.k2 - kd]])
    return np.asarray(np.linalg.eigvals(A), dtype=np.complex128)
