"""System identification of the paper's linear model from motion-capture flights.

Bachrach, He, Roy, "Autonomous Flight in Unknown Indoor Environments", §4: fly inside a
motion-capture system, then fit eq. 1 (x_b'' = k u + b per axis) and eq. 2 (with a damping
term k2 s') by least squares.  This module is the math and the excitation; the flight
itself is wired by :mod:`hoverfly.pipelines.sysid`.

Method (what hoverfly adds to the paper, and why):

* **Excitation.**  A truth-state hover hold (PD on mocap, :class:`ExcitationPilot`) keeps
  the vehicle in the room while a multi-sine (or PRBS) is added to every command channel.
  The multi-sines use disjoint, interleaved harmonic lines per channel so the four inputs
  are uncorrelated, and Schroeder phases for a low crest factor.
* **Accelerations.**  Mocap positions and yaw are differentiated with a Savitzky-Golay
  filter (Savitzky and Golay 1964; :func:`scipy.signal.savgol_filter`); the horizontal
  ones are rotated into the yaw frame.  The regressors go through the same smoothing
  filter so the filter's own attenuation does not bias the gains.
* **Delay and lag.**  Eq. 1 ignores the onboard loop's transport delay and attitude lag.
  Regressing the acceleration on the raw command is biased (the response lags the
  command by ~0.16 s, so at 1 Hz the in-phase part of the response is ~20 % smaller).
  hoverfly therefore fits on a *lag-compensated regressor*: u passed through a transport
  delay and ``lag_order`` equal real poles, with the delay and the time constant picked
  by a grid search for the smallest residual (the lag *structure* is the onboard loop's:
  second order for pitch and roll, first order for thrust, none for yaw rate; the
  *values* are fitted).  Both fits are reported; the compensated one is the model.
* **Uncertainty.**  Standard errors from the residual variance and (X^T X)^-1, taken over
  the Jacobian of the whole fit (the delay and lag are fitted too, and the gain trades off
  against the lag), with a Newey-West window because the residuals are coloured (the
  smoothing filter; the air disturbance with 2 s correlation).  docs/control.md compares
  them with the spread over seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter, lfilter_zi, savgol_coeffs, ss2tf

from hoverfly.control.model import AXES, AxisModel, LinearModel
from hoverfly.messages import Command
from hoverfly.sim.config import VehicleConfig
from hoverfly.transform import wrap_angle
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]

EXCITATIONS = ("multisine", "prbs")

_GRID_ROUNDS = 4
"""Delay/lag search: one coarse grid and three refinements (5x finer each)."""


def _check(n: str, name: str, value: float, lo: float, hi: float, lo_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{n}.{name}: expected a finite number, got {value!r}")
    if value < lo or (lo_open and value == lo) or value > hi:
        raise ConfigError(f"{n}.{name} = {value}: must be in {'(' if lo_open else '['}{lo}, {hi}]")


@dataclass(frozen=True)
class SysIdConfig:
    """Excitation flight and fit settings.

    Amplitudes are the peak of the excitation added on top of the hover hold; the
    multi-sine lines are harmonics of ``freq_min_hz`` up to ``freq_max_hz``, dealt to the
    four channels in turn.  ``hold_*`` are the gains of the truth-state hover hold.
    ``savgol_window_s`` / ``savgol_polyorder`` set the differentiating filter;
    ``delay_max_s`` / ``lag_max_s`` / ``lag_step_s`` the grid of the delay/lag search;
    ``trim_s`` is cut from both ends of the record (filter edge effects, take-off);
    ``stderr_correlation_s`` is the Newey-West window for the standard errors (0: assume
    white residuals); ``iv_rate_time_constant_s`` the leaky integrator that makes the rate
    instrument of the instrumental-variable eq. 2 fit.
    """

    world: str = "room"
    hover_height_m: float = 1.3
    excitation: str = "multisine"
    pitch_amplitude_rad: float = 0.08
    roll_amplitude_rad: float = 0.08
    thrust_amplitude: float = 0.04
    yaw_rate_amplitude_radps: float = 0.8
    freq_min_hz: float = 0.05
    freq_max_hz: float = 1.6
    prbs_hold_s: float = 0.25
    hold_kp_per_s2: float = 1.0
    hold_kd_per_s: float = 1.6
    hold_kz_per_s2: float = 2.0
    hold_kdz_per_s: float = 2.4
    hold_yaw_gain_per_s: float = 0.5
    savgol_window_s: float = 0.31
    savgol_polyorder: int = 4
    delay_max_s: float = 0.1
    lag_max_s: float = 0.2
    lag_step_s: float = 0.005
    attitude_lag_order: int = 2
    thrust_lag_order: int = 1
    trim_s: float = 1.0
    stderr_correlation_s: float = 1.0
    iv_rate_time_constant_s: float = 1.0

    def __post_init__(self) -> None:
        n = type(self).__name__
        if not isinstance(self.world, str) or not self.world:
            raise ConfigError(f"{n}.world = {self.world!r}: must be a world name or file")
        if self.excitation not in EXCITATIONS:
            raise ConfigError(f"{n}.excitation = {self.excitation!r}: must be one of {list(EXCITATIONS)}")
        _check(n, "hover_height_m", self.hover_height_m, 0.3, 20.0)
        _check(n, "pitch_amplitude_rad", self.pitch_amplitude_rad, 0.0, 0.3, lo_open=True)
        _check(n, "roll_amplitude_rad", self.roll_amplitude_rad, 0.0, 0.3, lo_open=True)
        _check(n, "thrust_amplitude", self.thrust_amplitude, 0.0, 0.3, lo_open=True)
        _check(n, "yaw_rate_amplitude_radps", self.yaw_rate_amplitude_radps, 0.0, 3.0, lo_open=True)
        _check(n, "freq_min_hz", self.freq_min_hz, 0.0, 5.0, lo_open=True)
        _check(n, "freq_max_hz", self.freq_max_hz, 4.0 * self.freq_min_hz, 10.0)
        _check(n, "prbs_hold_s", self.prbs_hold_s, 0.01, 5.0)
        _check(n, "hold_kp_per_s2", self.hold_kp_per_s2, 0.0, 20.0)
        _check(n, "hold_kd_per_s", self.hold_kd_per_s, 0.0, 20.0)
        _check(n, "hold_kz_per_s2", self.hold_kz_per_s2, 0.0, 20.0)
        _check(n, "hold_kdz_per_s", self.hold_kdz_per_s, 0.0, 20.0)
        _check(n, "hold_yaw_gain_per_s", self.hold_yaw_gain_per_s, 0.0, 10.0)
        _check(n, "savgol_window_s", self.savgol_window_s, 0.02, 2.0)
        if isinstance(self.savgol_polyorder, bool) or not isinstance(self.savgol_polyorder, int):
            raise ConfigError(f"{n}.savgol_polyorder = {self.savgol_polyorder!r}: must be an integer in [2, 6]")
        if not 2 <= self.savgol_polyorder <= 6:
            raise ConfigError(f"{n}.savgol_polyorder = {self.savgol_polyorder}: must be an integer in [2, 6]")
        _check(n, "delay_max_s", self.delay_max_s, 0.0, 0.5)
        _check(n, "lag_max_s", self.lag_max_s, 0.0, 1.0)
        _check(n, "lag_step_s", self.lag_step_s, 0.0, 0.2, lo_open=True)
        for name in ("attitude_lag_order", "thrust_lag_order"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 4:
                raise ConfigError(f"{n}.{name} = {v!r}: must be an integer in [0, 4]")
        _check(n, "trim_s", self.trim_s, 0.0, 60.0)
        _check(n, "stderr_correlation_s", self.stderr_correlation_s, 0.0, 10.0)
        _check(n, "iv_rate_time_constant_s", self.iv_rate_time_constant_s, 0.01, 100.0)


# ---------------------------------------------------------------- excitation


class Excitation:
    """Zero-mean excitation added to the four command channels, u_exc(t) (4,) in Command order.

    ``multisine``: channel c carries harmonics h * freq_min_hz with h = c + 1 + 4 j (j >= 0)
    up to freq_max_hz, equal amplitudes, Schroeder phases, scaled to the channel's peak
    amplitude.  ``prbs``: independent random +-amplitude levels held ``prbs_hold_s``,
    drawn from ``seed``.
    """

    def __init__(self, cfg: SysIdConfig, duration_s: float, seed: int = 0) -> None:
        self.cfg = cfg
        self.amplitude = np.array(
            [cfg.pitch_amplitude_rad, cfg.roll_amplitude_rad, cfg.thrust_amplitude, cfg.yaw_rate_amplitude_radps]
        )
        self._freqs: list[FloatArray] = []
        self._phases: list[FloatArray] = []
        self._scale = np.ones(4)
        if cfg.excitation == "multisine":
            n_lines = math.floor(cfg.freq_max_hz / cfg.freq_min_hz + 1e-9)
            for c in range(4):
                h = np.arange(c + 1, n_lines + 1, 4, dtype=np.float64)
                k = np.arange(1, len(h) + 1, dtype=np.float64)
                self._freqs.append(h * cfg.freq_min_hz)
                self._phases.append(-math.pi * k * (k - 1) / len(h))
            # Scale every channel to its peak over one full period of the lowest line.
            t = np.arange(0.0, 1.0 / cfg.freq_min_hz, 0.005)
            raw = self._raw(t)
            self._scale = self.amplitude / np.max(np.abs(raw), axis=0)
        else:
            n = math.ceil(duration_s / cfg.prbs_hold_s) + 2
            rng = np.random.default_rng(np.random.SeedSequence([seed, 4711]))
            self._levels = np.where(rng.random((n, 4)) < 0.5, -1.0, 1.0) * self.amplitude

    def _raw(self, t: FloatArray) -> FloatArray:
        out = np.zeros((len(t), 4))
        for c in range(4):
            out[:, c] = np.sum(np.sin(2.0 * math.pi * np.outer(t, self._freqs[c]) + self._phases[c]), axis=1)
        return out

    def at(self, t_s: float) -> FloatArray:
        """u_exc (4,) at time t_s (s since the start of the excitation)."""
        if self.cfg.excitation == "multisine":
            return np.asarray(self._raw(np.array([t_s]))[0] * self._scale, dtype=np.float64)
        i = min(max(int(t_s / self.cfg.prbs_hold_s), 0), len(self._levels) - 1)
        return np.asarray(self._levels[i], dtype=np.float64)


class TruthLike(Protocol):
    """What a truth-state pilot reads (structurally a :class:`hoverfly.sim.vehicle.VehicleState`)."""

    @property
    def position_m(self) -> FloatArray: ...

    @property
    def velocity_mps(self) -> FloatArray: ...

    @property
    def rpy_rad(self) -> FloatArray: ...


class ExcitationPilot:
    """Hover hold on truth (motion capture) plus the excitation; records every command it gives.

    Horizontal PD in the world frame -> yaw-frame accelerations -> pitch = a_x/g, roll = -a_y/g
    (nominal gains: the hold only has to keep the vehicle in the room); PD on height around
    the nominal hover thrust; P on yaw.  ``t_s`` / ``u`` hold the commands given so far.
    """

    def __init__(self, cfg: SysIdConfig, vehicle: VehicleConfig, hold_xyz_m: FloatArray, hold_yaw_rad: float,
                 excitation: Excitation) -> None:  # fmt: skip
        self.cfg = cfg
        self.vehicle = vehicle
        self.hold_xyz_m = np.asarray(hold_xyz_m, dtype=np.float64)
        self.hold_yaw_rad = float(hold_yaw_rad)
        self.excitation = excitation
        self._t: list[float] = []
        self._u: list[FloatArray] = []
        self._exc: list[FloatArray] = []
        self._t0: float | None = None

    def __call__(self, t: float, state: TruthLike) -> Command:
        c = self.cfg
        if self._t0 is None:
            self._t0 = t
        g = self.vehicle.gravity_mps2
        e = self.hold_xyz_m - state.position_m
        v = state.velocity_mps
        ax = c.hold_kp_per_s2 * e[0] - c.hold_kd_per_s * v[0]
        ay = c.hold_kp_per_s2 * e[1] - c.hold_kd_per_s * v[1]
        az = c.hold_kz_per_s2 * e[2] - c.hold_kdz_per_s * v[2]
        yaw = float(state.rpy_rad[2])
        cy, sy = math.cos(yaw), math.sin(yaw)
        exc = self.excitation.at(t - self._t0)
        pitch = (cy * ax + sy * ay) / g + exc[0]
        roll = -(-sy * ax + cy * ay) / g + exc[1]
        thrust = self.vehicle.hover_thrust * (1.0 + az / g) + exc[2]
        yaw_err = wrap_angle(float(self.hold_yaw_rad - yaw))
        yaw_rate = c.hold_yaw_gain_per_s * yaw_err + exc[3]
        u = np.array([pitch, roll, min(max(thrust, 0.0), 1.0), yaw_rate])
        self._t.append(t)
        self._u.append(u)
        self._exc.append(exc)
        return Command(t, float(u[0]), float(u[1]), float(u[2]), float(u[3]))

    @property
    def t_s(self) -> FloatArray:
        return np.array(self._t)

    @property
    def u(self) -> FloatArray:
        """(N, 4) commands [pitch rad, roll rad, thrust, yaw rate rad/s], one per call."""
        return np.array(self._u).reshape(-1, 4)

    @property
    def excitation_u(self) -> FloatArray:
        """(N, 4) the excitation part of every command (independent of the flight: an instrument)."""
        return np.array(self._exc).reshape(-1, 4)


# ---------------------------------------------------------------- measurements


@dataclass(frozen=True)
class SysIdData:
    """Uniformly sampled identification data (N samples, ``dt_s`` apart).

    ``u`` (N, 4) commands in Command order, u[i] given at t_s[i] and held until t_s[i+1];
    ``accel`` (N, 4) the measured s'' per axis: x_b'', y_b'' (yaw frame, m/s^2), z'' (m/s^2),
    yaw'' (rad/s^2); ``rate`` (N, 4) s' likewise (m/s, rad/s).  ``excitation`` (N, 4), if
    known, is the part of ``u`` that was injected independently of the flight (the rest came
    from the stabilizing feedback); it serves as an instrumental variable.
    """

    t_s: FloatArray
    u: FloatArray
    accel: FloatArray
    rate: FloatArray
    excitation: FloatArray | None = None

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name in ("u", "accel", "rate", "excitation"):
            a = getattr(self, name)
            if a is None:
                continue
            if a.shape != (n, 4):
                raise ValueError(f"SysIdData.{name}: expected shape ({n}, 4), got {a.shape}")
        if n < 20:
            raise ValueError(f"SysIdData: {n} samples is too few to fit (need >= 20)")
        d = np.diff(self.t_s)
        if np.max(np.abs(d - d.mean())) > 1e-6 + 1e-3 * d.mean():
            raise ValueError("SysIdData.t_s: samples must be uniformly spaced")

    @property
    def dt_s(self) -> float:
        return float((self.t_s[-1] - self.t_s[0]) / (len(self.t_s) - 1))


def savgol_window_samples(window_s: float, dt_s: float, polyorder: int) -> int:
    """The odd Savitzky-Golay window (samples) nearest ``window_s``, at least polyorder + 3."""
    w = round(window_s / dt_s)
    w = max(w, polyorder + 3)
    return w if w % 2 == 1 else w + 1


def smoothing_kernel(cfg: SysIdConfig, dt_s: float) -> FloatArray:
    """The smoothing kernel g (odd length, sums to 1) inside the Savitzky-Golay second derivative.

    The SG second-derivative filter c2 annihilates constants and lines, so c2 = D2 * g with
    D2 = [1, -2, 1] / dt^2: the SG acceleration is g applied to the second differences.
    hoverfly applies the same g to every regressor, so measurement and regressors go through
    one identical linear filter (the SG zeroth-derivative filter is close to g, not equal).
    """
    w = savgol_window_samples(cfg.savgol_window_s, dt_s, cfg.savgol_polyorder)
    c2 = savgol_coeffs(w, cfg.savgol_polyorder, deriv=2, delta=1.0, use="conv")
    g, _ = np.polydiv(c2, np.array([1.0, -2.0, 1.0]))
    return np.asarray(g / np.sum(g), dtype=np.float64)


def apply_kernel(g: FloatArray, x: FloatArray) -> FloatArray:
    """g (odd length) applied to x (N,) or (N, m) along axis 0, centred, edges padded by the end values."""
    h = len(g) // 2
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        xp = np.concatenate([np.full(h, x[0]), x, np.full(h, x[-1])])
        return np.asarray(np.convolve(xp, g, mode="valid"), dtype=np.float64)
    return np.column_stack([apply_kernel(g, x[:, j]) for j in range(x.shape[1])])


def mocap_derivatives(
    t_s: FloatArray,
    p_world_m: FloatArray,
    rpy_rad: FloatArray,
    u: FloatArray,
    cfg: SysIdConfig,
    excitation: FloatArray | None = None,
) -> SysIdData:
    """Differentiate mocap poses into per-axis rates and accelerations (Savitzky-Golay).

    t_s (N,) uniform; p_world_m (N, 3); rpy_rad (N, 3); u (N, 4).  Accelerations are the
    SG second derivative, written as :func:`smoothing_kernel` g applied to second
    differences; rates are g applied to central differences.  Horizontal rates and
    accelerations are rotated from the world into the yaw frame by the smoothed heading.
    The first and last window/2 samples are unreliable (trim them).
    """
    n = len(t_s)
    if n < 3:
        raise ValueError(f"mocap_derivatives: need at least 3 samples, got {n}")
    dt = float((t_s[-1] - t_s[0]) / (n - 1))
    g = smoothing_kernel(cfg, dt)
    if len(g) + 2 > n:
        raise ValueError(f"mocap_derivatives: {n} samples is shorter than the filter window ({len(g) + 2})")
    yaw = np.unwrap(rpy_rad[:, 2])
    q = np.column_stack([p_world_m, yaw])
    qp = np.vstack([2 * q[:1] - q[1:2], q, 2 * q[-1:] - q[-2:-1]])
    d2 = (qp[2:] - 2 * qp[1:-1] + qp[:-2]) / dt**2
    d1 = (qp[2:] - qp[:-2]) / (2 * dt)
    a = apply_kernel(g, d2)
    v = apply_kernel(g, d1)
    yaw_s = apply_kernel(g, yaw)
    c, s = np.cos(yaw_s), np.sin(yaw_s)
    rate = np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2], v[:, 3]])
    accel = np.column_stack([c * a[:, 0] + s * a[:, 1], -s * a[:, 0] + c * a[:, 1], a[:, 2], a[:, 3]])
    exc = None if excitation is None else np.asarray(excitation, dtype=np.float64)
    return SysIdData(np.asarray(t_s, dtype=np.float64), np.asarray(u, dtype=np.float64), accel, rate, exc)


# ---------------------------------------------------------------- least squares


@dataclass(frozen=True)
class LeastSquaresFit:
    """theta (p,) minimising |y - X theta|, its standard errors stderr (p,), residual (N,)."""

    theta: FloatArray
    stderr: FloatArray
    residual: FloatArray

    @property
    def residual_std(self) -> float:
        return float(np.sqrt(np.sum(self.residual**2) / max(len(self.residual) - len(self.theta), 1)))


def parameter_covariance(
    J: FloatArray, residual: FloatArray, hac_lags: int = 0, Z: FloatArray | None = None
) -> FloatArray:
    """Covariance (p, p) of least-squares parameters with Jacobian J (N, p) and residual (N,).

    ``hac_lags`` = 0: the textbook sigma^2 (J^T J)^-1, sigma^2 = |r|^2 / (N - p), which
    assumes white residuals.  ``hac_lags`` > 0: the Newey-West (1987) heteroskedasticity-
    and autocorrelation-consistent sandwich (J^T J)^-1 S (J^T J)^-1 with Bartlett weights
    1 - l / (hac_lags + 1) up to lag ``hac_lags``, for coloured residuals.  With instruments
    Z (N, p) (an instrumental-variable fit) J^T J becomes Z^T J and S is built from Z.
    """
    n, p = J.shape
    W = J if Z is None else Z
    A_inv = np.linalg.inv(W.T @ J)
    if hac_lags <= 0:
        s2 = float(residual @ residual) / max(n - p, 1)
        return np.asarray(A_inv @ (W.T @ W) @ A_inv.T * s2, dtype=np.float64)
    e = W * residual[:, None]
    S = e.T @ e
    for lag in range(1, min(hac_lags, n - 1) + 1):
        G = e[lag:].T @ e[:-lag]
        S += (1.0 - lag / (hac_lags + 1.0)) * (G + G.T)
    S *= n / max(n - p, 1)
    return np.asarray(A_inv @ S @ A_inv.T, dtype=np.float64)


def least_squares(X: FloatArray, y: FloatArray, hac_lags: int = 0) -> LeastSquaresFit:
    """Ordinary least squares with parameter standard errors.  X (N, p), y (N,), N > p.

    Standard errors from the residual variance and (X^T X)^-1, or with ``hac_lags`` > 0
    the Newey-West estimate (see :func:`parameter_covariance`).
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if X.ndim != 2 or y.shape != (X.shape[0],):
        raise ValueError(f"least_squares: X must be (N, p) and y (N,), got {X.shape} and {y.shape}")
    n, p = X.shape
    if n <= p:
        raise ValueError(f"least_squares: need more samples than parameters, got N = {n}, p = {p}")
    XtX = X.T @ X
    if np.linalg.cond(XtX) > 1e12:
        raise ValueError("least_squares: the regressors are (nearly) collinear; is the input excited?")
    theta = np.linalg.solve(XtX, X.T @ y)
    r = y - X @ theta
    cov = parameter_covariance(X, r, hac_lags)
    stderr = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return LeastSquaresFit(np.asarray(theta, dtype=np.float64), np.asarray(stderr, dtype=np.float64), r)


# ---------------------------------------------------------------- delay / lag regressor


def _chain_matrices(lag_s: float, order: int) -> tuple[FloatArray, FloatArray]:
    """A (n, n), B (n,) of ``order`` real poles at -1/lag_s in a chain, unit DC gain, output = last state."""
    n = order
    A = (np.eye(n, k=-1) - np.eye(n)) / lag_s
    B = np.zeros(n)
    B[0] = 1.0 / lag_s
    return A, B


def _chain_exp(lag_s: float, order: int, s: float) -> tuple[FloatArray, FloatArray]:
    """Phi = exp(A s) and Gamma = int_0^s exp(A t) dt B for :func:`_chain_matrices`.

    A = (N - I)/lag with N the lower shift (nilpotent), so exp(A s) = exp(-s/lag) sum_j (s/lag)^j N^j / j!.
    """
    n = order
    A, B = _chain_matrices(lag_s, order)
    a = s / lag_s
    N = np.eye(n, k=-1)
    Phi = np.zeros((n, n))
    Nj = np.eye(n)
    for j in range(n):
        Phi += Nj * a**j / math.factorial(j)
        Nj = Nj @ N
    Phi *= math.exp(-a)
    Gamma = np.asarray(np.linalg.solve(A, (Phi - np.eye(n)) @ B), dtype=np.float64)
    return Phi, Gamma


def _shift(x: FloatArray, m: int) -> FloatArray:
    """x (N,) delayed by m >= 0 whole samples, x[0] held before the start."""
    if m == 0:
        return x
    m = min(m, len(x))
    return np.concatenate([np.full(m, x[0]), x[: len(x) - m]])


def _tri_cdf(x: float) -> float:
    """CDF of the unit triangular kernel on [-1, 1]."""
    if x <= -1.0:
        return 0.0
    if x <= 0.0:
        return 0.5 * (x + 1.0) ** 2
    if x <= 1.0:
        return 1.0 - 0.5 * (1.0 - x) ** 2
    return 1.0


def _triangle_average(u: FloatArray, delay_samples: float) -> FloatArray:
    """The stepwise input u (held over [k, k+1)), delayed by ``delay_samples``, averaged under a
    triangle of half-width one sample centred on every sample instant: the second difference of
    a doubly integrated signal sees exactly this."""
    d = delay_samples
    m_lo = math.floor(-2.0 - d)
    m_hi = math.ceil(1.0 - d)
    out = np.zeros(len(u))
    for m in range(m_lo, m_hi + 1):
        wgt = _tri_cdf(m + 1 + d) - _tri_cdf(m + d)
        if wgt > 0.0:
            # out[k] += wgt * u[k + m] (m <= 0 after the delay; an m > 0 term is a lead).
            out += wgt * (_shift(u, -m) if m <= 0 else np.concatenate([u[m:], np.full(m, u[-1])]))
    return out


def input_filter(u: FloatArray, dt_s: float, delay_s: float, lag_s: float, order: int) -> FloatArray:
    """What the axis sees of a zero-order-held command u (N,) given every dt_s.

    A transport delay of ``delay_s`` (any value, not only whole samples), then ``order`` real
    poles at -1/lag_s, sampled at the command instants; exact for a stepwise input (the
    delayed steps fall inside sample intervals, so each interval has two input pieces).
    With ``order`` 0 or ``lag_s`` 0 the output steps, and a second difference of mocap
    samples sees it averaged under a triangle of +-dt around each instant: that average is
    returned.  Starts at rest at u[0].
    """
    if not (delay_s >= 0 and lag_s >= 0):
        raise ValueError(f"input_filter: delay_s ({delay_s}) and lag_s ({lag_s}) must be >= 0")
    if not dt_s > 0:
        raise ValueError(f"input_filter: dt_s ({dt_s}) must be > 0")
    u = np.asarray(u, dtype=np.float64)
    dd = delay_s / dt_s
    d0 = math.floor(dd + 1e-9)
    f = max(dd - d0, 0.0)
    if order == 0 or lag_s == 0.0:
        return _triangle_average(u, dd)
    # x_{k+1} = Phi(dt) x_k + Phi((1-f) dt) Gamma(f dt) u_{k-d0-1} + Gamma((1-f) dt) u_{k-d0};  y_k = C x_k.
    Ad, _ = _chain_exp(lag_s, order, dt_s)
    Phi_b, Gamma_b = _chain_exp(lag_s, order, (1.0 - f) * dt_s)
    _, Gamma_f = _chain_exp(lag_s, order, f * dt_s)
    Ga = Phi_b @ Gamma_f
    C = np.zeros((1, order))
    C[0, -1] = 1.0
    y = np.zeros(len(u))
    for G, m in ((Gamma_b, d0), (Ga, d0 + 1)):
        if not np.any(G):
            continue
        num, den = ss2tf(Ad, G[:, None], C, np.zeros((1, 1)))
        num = np.asarray(num[0], dtype=np.float64)
        x = _shift(u, m)
        y += lfilter(num, den, x, zi=lfilter_zi(num, den) * x[0])[0]
    return y


def _sse(X: FloatArray, y: FloatArray) -> float:
    """Residual sum of squares of the least-squares fit of y on X (normal equations; for the grid search)."""
    XtX = X.T @ X
    Xty = X.T @ y
    try:
        th = np.linalg.solve(XtX, Xty)
    except np.linalg.LinAlgError:
        return math.inf
    return float(y @ y - th @ Xty)


@dataclass(frozen=True)
class AxisFit:
    """The fit of one axis: the model, and measured and predicted s'' (N,) on the fit samples."""

    axis: str
    model: AxisModel
    measured: FloatArray
    predicted: FloatArray
    damping: bool
    compensated: bool


def fit_axis(
    accel: FloatArray,
    u: FloatArray,
    dt_s: float,
    cfg: SysIdConfig,
    rate: FloatArray | None = None,
    lag_order: int = 0,
    compensate: bool = True,
    trim: int = 0,
    axis: str = "",
    delay_lag_s: tuple[float, float] | None = None,
    instrument: FloatArray | None = None,
) -> AxisFit:
    """Fit s'' = k u' + [k2 s'] + b on one axis (eq. 1, or eq. 2 when ``rate`` is given).

    accel, u, rate (N,).  u' is the raw command, or with ``compensate`` the command through
    :func:`input_filter` with (delay, lag) = ``delay_lag_s``, or if that is None the pair
    with the smallest residual on a grid (delay in half-sample steps up to
    ``cfg.delay_max_s``, lag in ``cfg.lag_step_s`` steps up to ``cfg.lag_max_s``; then three
    5x finer grids around the best).  Every regressor is smoothed by the same kernel g as
    the measurement (:func:`smoothing_kernel`).  ``trim`` samples are dropped at both ends.

    ``instrument`` (N,), the injected excitation, turns the final fit into an
    instrumental-variable (IV) fit: under closed-loop excitation the feedback puts the air
    disturbance into u and the disturbance drives s', so both regressors correlate with the
    residual and least squares is biased; the excitation does not.  Instruments: the
    excitation through the same filters for u', its leaky integral (time constant
    ``cfg.iv_rate_time_constant_s``) for s', and 1.  Needs ``delay_lag_s`` (take it from a
    least-squares fit).
    """
    if instrument is not None and (delay_lag_s is None or not compensate):
        raise ValueError(f"fit_axis {axis}: an instrumental-variable fit needs compensate=True and delay_lag_s")
    n = len(accel)
    if n - 2 * trim < 20:
        raise ValueError(f"fit_axis {axis}: {n - 2 * trim} samples left after trimming; need >= 20")
    g = smoothing_kernel(cfg, dt_s)
    if len(g) > n:
        raise ValueError(f"fit_axis {axis}: {n} samples is shorter than the smoothing window ({len(g)})")
    trim = max(trim, len(g) // 2 + 2)
    if n - 2 * trim < 20:
        raise ValueError(f"fit_axis {axis}: {n - 2 * trim} samples left after trimming; need >= 20")
    sl = slice(trim, n - trim)

    def smooth(x: FloatArray) -> FloatArray:
        return apply_kernel(g, x)

    y = np.asarray(accel, dtype=np.float64)[sl]
    # The rate is already smoothed by g (see mocap_derivatives).
    cols_extra = [np.asarray(rate, dtype=np.float64)[sl]] if rate is not None else []
    ones = np.ones(len(y))
    # Smoothing, delay and lag are all linear and time-invariant, so they commute: smooth u once.
    u_s = smooth(np.asarray(u, dtype=np.float64))

    def design(delay: float, lag: float) -> FloatArray:
        reg = input_filter(u_s, dt_s, delay, lag, lag_order) if compensate else u_s
        return np.column_stack([reg[sl], *cols_extra, ones])

    d, lag = 0.0, 0.0
    if compensate and delay_lag_s is not None:
        d, lag = delay_lag_s
    elif compensate:
        step_d = dt_s / 2.0
        step_l = cfg.lag_step_s if lag_order > 0 else 0.0
        delays = np.arange(0.0, cfg.delay_max_s + 1e-9, step_d)
        lags = np.arange(0.0, cfg.lag_max_s + 1e-9, step_l) if lag_order > 0 else np.zeros(1)
        best = (math.inf, 0.0, 0.0)
        # A coarse grid, then three 5x finer grids around the best: the gain is sensitive to
        # the delay and lag (1 ms of delay is ~1 % of yaw gain), so they are resolved to ~0.05 ms.
        for _ in range(_GRID_ROUNDS):
            for lg in np.unique(lags):
                for dl in np.unique(delays):
                    sse = _sse(design(float(dl), float(lg)), y)
                    if sse < best[0]:
                        best = (sse, float(dl), float(lg))
            _, d, lag = best
            delays = np.clip(np.linspace(d - step_d, d + step_d, 11), 0.0, cfg.delay_max_s)
            step_d /= 5.0
            if lag_order > 0:
                lags = np.clip(np.linspace(lag - step_l, lag + step_l, 11), 0.0, cfg.lag_max_s)
                step_l /= 5.0
    X = design(d, lag)
    hac = round(cfg.stderr_correlation_s / dt_s)
    if instrument is not None:
        z_u = input_filter(smooth(np.asarray(instrument, dtype=np.float64)), dt_s, d, lag, lag_order)
        zc = [z_u[sl]]
        if rate is not None:
            a = math.exp(-dt_s / cfg.iv_rate_time_constant_s)
            zc.append(lfilter([dt_s], [1.0, -a], z_u)[sl])
        Z = np.column_stack([*zc, ones])
        th = np.linalg.solve(Z.T @ X, Z.T @ y)
        r = y - X @ th
        se = np.sqrt(np.maximum(np.diag(parameter_covariance(X, r, hac, Z)), 0.0))
        f = LeastSquaresFit(np.asarray(th, dtype=np.float64), np.asarray(se, dtype=np.float64), r)
    else:
        f = least_squares(X, y, hac)
    th, se = f.theta, f.stderr
    if compensate and delay_lag_s is None:
        # The delay and lag were fitted too: the standard errors come from the Jacobian of the
        # whole nonlinear fit (k, [k2], b, delay, lag), whose delay/lag columns are the
        # k-weighted derivatives of the regressor (central differences).
        eps_d = 0.25 * dt_s
        cols = [X]
        if d >= eps_d:
            cols.append(th[0] * ((design(d + eps_d, lag) - design(d - eps_d, lag))[:, :1] / (2 * eps_d)))
        if lag_order > 0 and lag > 1e-3:
            eps_l = min(0.25 * cfg.lag_step_s, 0.5 * lag)
            cols.append(th[0] * ((design(d, lag + eps_l) - design(d, lag - eps_l))[:, :1] / (2 * eps_l)))
        J = np.hstack(cols)
        se = np.sqrt(np.maximum(np.diag(parameter_covariance(J, f.residual, hac)), 0.0))[: X.shape[1]]
    if rate is not None:
        k, k2, b = float(th[0]), float(th[1]), float(th[2])
        k_se, k2_se, b_se = float(se[0]), float(se[1]), float(se[2])
    else:
        k, b, k2 = float(th[0]), float(th[1]), 0.0
        k_se, b_se, k2_se = float(se[0]), float(se[1]), 0.0
    model = AxisModel(
        k=k,
        b=b,
        k2=k2,
        k_stderr=k_se,
        b_stderr=b_se,
        k2_stderr=k2_se,
        residual_std=f.residual_std,
        delay_s=d,
        lag_s=lag,
        lag_order=lag_order if (compensate and lag > 0) else 0,
    )
    return AxisFit(axis, model, y, X @ th, rate is not None, compensate)


# ---------------------------------------------------------------- the whole identification


@dataclass(frozen=True)
class SysIdResult:
    """Every fit of an identification run.

    ``model`` is hoverfly's model: eq. 1 with the compensated regressor for pitch, roll and
    thrust (as the paper), eq. 2 for yaw (see :mod:`hoverfly.control.model`).  ``eq1_raw``
    fits eq. 1 on the raw command, ``eq2`` / ``eq2_raw`` fit eq. 2 with / without
    compensation; ``eq2_iv`` fits eq. 2 by instrumental variables (when the excitation is
    known; see :func:`fit_axis`); ``fits`` holds the per-axis fits of ``model`` for plotting.
    """

    model: LinearModel
    eq1: LinearModel
    eq1_raw: LinearModel
    eq2: LinearModel
    eq2_raw: LinearModel
    eq2_iv: LinearModel | None = None
    fits: dict[str, AxisFit] = field(default_factory=dict)
    samples: int = 0


def identify(data: SysIdData, cfg: SysIdConfig) -> SysIdResult:
    """Fit eq. 1 and eq. 2 on every axis, with and without delay/lag compensation.

    The delay and lag are properties of the onboard loop, not of the model equation, so
    they are searched once per axis with the richer eq. 2 (whose damping term absorbs the
    drag that eq. 1 leaves in the residual) and the eq. 1 fit reuses them.
    """
    dt = data.dt_s
    trim = round(cfg.trim_s / dt)
    orders = {"pitch": cfg.attitude_lag_order, "roll": cfg.attitude_lag_order, "thrust": cfg.thrust_lag_order, "yaw": 0}
    fits: dict[tuple[str, bool, bool], AxisFit] = {}
    iv: dict[str, AxisFit] = {}
    for i, a in enumerate(AXES):
        acc, u, rate = data.accel[:, i], data.u[:, i], data.rate[:, i]
        kw: dict[str, Any] = {"lag_order": orders[a], "trim": trim, "axis": a}
        e2 = fit_axis(acc, u, dt, cfg, rate=rate, compensate=True, **kw)
        fits[(a, True, True)] = e2
        dl = (e2.model.delay_s, e2.model.lag_s)
        fits[(a, False, True)] = fit_axis(acc, u, dt, cfg, compensate=True, delay_lag_s=dl, **kw)
        if data.excitation is not None:
            iv[a] = fit_axis(acc, u, dt, cfg, rate=rate, delay_lag_s=dl, instrument=data.excitation[:, i], **kw)
        fits[(a, True, False)] = fit_axis(acc, u, dt, cfg, rate=rate, compensate=False, **kw)
        fits[(a, False, False)] = fit_axis(acc, u, dt, cfg, compensate=False, **kw)

    def lm(damping: bool, comp: bool, desc: str) -> LinearModel:
        m = [fits[(a, damping, comp)].model for a in AXES]
        return LinearModel(m[0], m[1], m[2], m[3], desc)

    model_fits = {a: fits[(a, a == "yaw", True)] for a in AXES}
    model = LinearModel(
        model_fits["pitch"].model,
        model_fits["roll"].model,
        model_fits["thrust"].model,
        model_fits["yaw"].model,
        "sysid: eq. 1 (pitch, roll, thrust) and eq. 2 (yaw) on the delay/lag-compensated command",
    )
    return SysIdResult(
        model=model,
        eq1=lm(False, True, "eq. 1, delay/lag-compensated regressor"),
        eq1_raw=lm(False, False, "eq. 1, raw command"),
        eq2=lm(True, True, "eq. 2, delay/lag-compensated regressor"),
        eq2_raw=lm(True, False, "eq. 2, raw command"),
        eq2_iv=None
        if not iv
        else LinearModel(
            iv["pitch"].model, iv["roll"].model, iv["thrust"].model, iv["yaw"].model, "eq. 2, instrumental variables"
        ),
        fits=model_fits,
        samples=len(data.t_s) - 2 * trim,
    )


def gain_errors(model: LinearModel, truth: LinearModel) -> dict[str, float]:
    """|k_fit - k_true| / |k_true| per axis (keys = :data:`AXES`) and their max (``max``)."""
    errs = {a: abs(model.axis(a).k - truth.axis(a).k) / abs(truth.axis(a).k) for a in AXES}
    errs["max"] = max(errs.values())
    return errs


def model_metrics(model: LinearModel, prefix: str = "", suffix: str = "", damping: bool = False) -> dict[str, float]:
    """Flat metrics of a model: k_<axis><suffix>, k_<axis><suffix>_stderr, b_..., and (damping) k2_...."""
    m: dict[str, float] = {}
    for a in AXES:
        ax = model.axis(a)
        names = ["k", "b"] + (["k2"] if damping else [])
        for nm in names:
            m[f"{prefix}{nm}_{a}{suffix}"] = getattr(ax, nm)
            m[f"{prefix}{nm}_{a}{suffix}_stderr"] = getattr(ax, f"{nm}_stderr")
        m[f"{prefix}residual_std_{a}{suffix}"] = ax.residual_std
        m[f"{prefix}delay_s_{a}{suffix}"] = ax.delay_s
        m[f"{prefix}lag_s_{a}{suffix}"] = ax.lag_s
    return m
