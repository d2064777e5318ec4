"""System identification (paper §4): least squares, the delay/lag regressor, the derivative
filter, and a short simulated excitation flight that must recover the truth gains within 5 %."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import savgol_filter

from hoverfly.config import HoverflyConfig
from hoverfly.control.model import load_model, true_small_angle_model
from hoverfly.control.sysid import (
    Excitation,
    SysIdConfig,
    SysIdData,
    apply_kernel,
    fit_axis,
    gain_errors,
    identify,
    input_filter,
    least_squares,
    savgol_window_samples,
    smoothing_kernel,
)
from hoverfly.sim.config import SimConfig
from hoverfly.validation import ConfigError
from hoverfly.world.model import Prism, World

CFG = SysIdConfig()
DT = 0.01


def test_least_squares_recovers_eq1_within_its_standard_errors() -> None:
    """y = k u + b + white noise: the estimates scatter around the truth as their stderr says."""
    rng = np.random.default_rng(1)
    k_true, b_true, sigma = 9.81, -0.3, 0.2
    z_k, z_b = [], []
    for _ in range(300):
        u = 0.1 * rng.standard_normal(400)
        y = k_true * u + b_true + sigma * rng.standard_normal(400)
        f = least_squares(np.column_stack([u, np.ones_like(u)]), y)
        z_k.append((f.theta[0] - k_true) / f.stderr[0])
        z_b.append((f.theta[1] - b_true) / f.stderr[1])
        assert f.residual_std == pytest.approx(sigma, rel=0.2)
    for z in (np.array(z_k), np.array(z_b)):
        assert 0.6 < np.mean(np.abs(z) < 1.0) < 0.76  # ~68 % inside one standard error
        assert np.mean(np.abs(z) < 3.0) > 0.98
        assert np.std(z) == pytest.approx(1.0, abs=0.15)


def test_newey_west_standard_errors_cover_correlated_noise() -> None:
    """With AR(1) residuals the white-noise stderr is too small; the Newey-West one is not."""
    rng = np.random.default_rng(2)
    n, a = 1500, 0.9
    ks, se_white, se_hac = [], [], []
    for _ in range(60):
        u = np.repeat(rng.standard_normal(n // 30), 30)[:n] * 0.1  # slow input
        e = np.zeros(n)
        w = rng.standard_normal(n) * 0.1
        for i in range(1, n):
            e[i] = a * e[i - 1] + w[i]
        X = np.column_stack([u, np.ones(n)])
        y = 2.0 * u + e
        ks.append(least_squares(X, y).theta[0])
        se_white.append(least_squares(X, y).stderr[0])
        se_hac.append(least_squares(X, y, hac_lags=60).stderr[0])
    spread = float(np.std(ks))
    assert np.mean(se_white) < 0.6 * spread
    assert 0.6 * spread < np.mean(se_hac) < 1.6 * spread


def test_least_squares_errors() -> None:
    with pytest.raises(ValueError, match=r"X must be \(N, p\) and y \(N,\)"):
        least_squares(np.zeros((5, 2)), np.zeros(4))
    with pytest.raises(ValueError, match=r"need more samples than parameters, got N = 2, p = 2"):
        least_squares(np.eye(2), np.zeros(2))
    with pytest.raises(ValueError, match=r"collinear; is the input excited"):
        least_squares(np.column_stack([np.ones(10), np.ones(10)]), np.arange(10.0))


def _fine_reference(u: np.ndarray, delay_s: float, lag_s: float, order: int, fine: int = 200) -> np.ndarray:
    """Brute force: the stepwise u, delayed, through `order` first-order stages, at fine steps."""
    h = DT / fine
    uf = np.repeat(u, fine)
    d = round(delay_s / h)
    ud = np.concatenate([np.full(d, u[0]), uf[: len(uf) - d]])
    if order == 0:  # triangle of +-1 sample around each instant, midpoint rule over the fine cells
        tri = 1.0 - np.abs((np.arange(-fine, fine) + 0.5) / fine)
        tri /= tri.sum()
        return np.array([np.dot(tri, ud[k * fine - fine : k * fine + fine]) for k in range(2, len(u) - 2)])
    x = np.full(order, u[0])
    out = []
    a = math.exp(-h / lag_s)
    for j in range(len(ud)):
        if j % fine == 0:
            out.append(x[-1])
        prev = x.copy()
        x[0] = ud[j] + (x[0] - ud[j]) * a
        for i in range(1, order):
            inp = 0.5 * (prev[i - 1] + x[i - 1])
            x[i] = inp + (x[i] - inp) * a
    return np.array(out)[2 : len(u) - 2]


@pytest.mark.parametrize(
    ("delay_s", "lag_s", "order"), [(0.0, 0.0, 0), (0.023, 0.0, 0), (0.017, 0.04, 1), (0.023, 0.07, 2)]
)
def test_input_filter_is_exact_for_stepwise_inputs(delay_s: float, lag_s: float, order: int) -> None:
    u = np.random.default_rng(3).standard_normal(40)
    y = input_filter(u, DT, delay_s, lag_s, order)[2:38]
    tol = 1e-4  # the brute-force reference's own discretization
    assert np.max(np.abs(y - _fine_reference(u, delay_s, lag_s, order))) < tol
    with pytest.raises(ValueError, match=r"delay_s \(-1.0\) and lag_s \(0.0\) must be >= 0"):
        input_filter(u, DT, -1.0, 0.0, 0)


def test_smoothing_kernel_reproduces_the_savitzky_golay_second_derivative() -> None:
    x = np.cumsum(np.cumsum(np.random.default_rng(4).standard_normal(300))) * 1e-3
    g = smoothing_kernel(CFG, DT)
    w = savgol_window_samples(CFG.savgol_window_s, DT, CFG.savgol_polyorder)
    assert len(g) == w - 2
    assert np.sum(g) == pytest.approx(1.0)
    d2 = np.zeros_like(x)
    d2[1:-1] = (x[2:] - 2 * x[1:-1] + x[:-2]) / DT**2
    sg = savgol_filter(x, w, CFG.savgol_polyorder, deriv=2, delta=DT)
    inner = slice(w, -w)
    assert np.allclose(apply_kernel(g, d2)[inner], sg[inner], atol=1e-9 * np.max(np.abs(sg)))


def test_fit_axis_recovers_gain_delay_and_lag_on_synthetic_data() -> None:
    """Data generated from eq. 2 behind a delay and a second-order lag: the grid search finds them."""
    rng = np.random.default_rng(5)
    n = 3000
    u = np.repeat(rng.standard_normal(n // 15), 15)[:n] * 0.05
    rate = np.cumsum(rng.standard_normal(n)) * 0.002
    g = smoothing_kernel(CFG, DT)
    truth_acc = 9.81 * input_filter(u, DT, 0.02, 0.07, 2) - 0.05 * rate + 0.03
    acc = apply_kernel(g, truth_acc) + 0.02 * rng.standard_normal(n)
    f = fit_axis(acc, u, DT, CFG, rate=apply_kernel(g, rate), lag_order=2, trim=50)
    m = f.model
    assert m.k == pytest.approx(9.81, abs=4 * m.k_stderr + 1e-3)
    assert m.k2 == pytest.approx(-0.05, abs=4 * m.k2_stderr + 1e-3)
    assert m.b == pytest.approx(0.03, abs=4 * m.b_stderr + 1e-3)
    assert m.delay_s == pytest.approx(0.02, abs=0.002)
    assert m.lag_s == pytest.approx(0.07, abs=0.003)
    raw = fit_axis(acc, u, DT, CFG, rate=apply_kernel(g, rate), compensate=False, trim=50)
    assert raw.model.k < 0.9 * 9.81  # ignoring the lag loses gain at the excited frequencies
    with pytest.raises(ValueError, match=r"instrumental-variable fit needs compensate=True and delay_lag_s"):
        fit_axis(acc, u, DT, CFG, instrument=u)


def test_excitation_peaks_and_channels() -> None:
    ex = Excitation(CFG, 60.0)
    t = np.arange(0.0, 1.0 / CFG.freq_min_hz, 0.005)
    u = np.array([ex.at(float(s)) for s in t])
    amp = [CFG.pitch_amplitude_rad, CFG.roll_amplitude_rad, CFG.thrust_amplitude, CFG.yaw_rate_amplitude_radps]
    assert np.allclose(np.max(np.abs(u), axis=0), amp, rtol=1e-6)
    c = np.corrcoef(u.T)
    assert np.max(np.abs(c - np.eye(4))) < 0.02  # disjoint harmonic lines: uncorrelated over a period
    prbs = Excitation(SysIdConfig(excitation="prbs"), 10.0, seed=1)
    levels = np.array([prbs.at(float(s)) for s in np.arange(0, 10, 0.05)])
    assert np.allclose(np.abs(levels), amp)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"excitation": "chirp"}, r"SysIdConfig.excitation = 'chirp': must be one of \['multisine', 'prbs'\]"),
        ({"pitch_amplitude_rad": 0.5}, r"SysIdConfig.pitch_amplitude_rad = 0.5: must be in \(0.0, 0.3\]"),
        ({"freq_max_hz": 0.1}, r"SysIdConfig.freq_max_hz = 0.1: must be in \[0.2, 10.0\]"),
        ({"savgol_polyorder": 1}, r"SysIdConfig.savgol_polyorder = 1: must be an integer in \[2, 6\]"),
        ({"attitude_lag_order": 5}, r"SysIdConfig.attitude_lag_order = 5: must be an integer in \[0, 4\]"),
        ({"trim_s": float("inf")}, r"SysIdConfig.trim_s: expected a finite number"),
        ({"world": ""}, r"SysIdConfig.world = '': must be a world name or file"),
    ],
)
def test_sysid_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        SysIdConfig(**kwargs)


def test_sysid_data_validation() -> None:
    t = np.arange(30) * DT
    z = np.zeros((30, 4))
    with pytest.raises(ValueError, match=r"SysIdData.accel: expected shape \(30, 4\), got \(29, 4\)"):
        SysIdData(t, z, z[:29], z)
    with pytest.raises(ValueError, match=r"SysIdData: 10 samples is too few"):
        SysIdData(t[:10], z[:10], z[:10], z[:10])
    t2 = t.copy()
    t2[5] += 0.004
    with pytest.raises(ValueError, match=r"SysIdData.t_s: samples must be uniformly spaced"):
        SysIdData(t2, z, z, z)


def test_sysid_flight_recovers_the_truth_gains_within_5_percent(tmp_path: Path) -> None:
    """A 40 s excitation flight in `room`: the command wires model.yaml, the plot and metrics.json."""
    from hoverfly.pipelines.sysid import run_sysid

    m = run_sysid(tmp_path, HoverflyConfig(), seed=1, duration_s=40.0, quiet=True)
    for name in ("model.yaml", "sysid_fit.png", "config.yaml", "metrics.json"):
        assert (tmp_path / name).is_file()
    assert json.loads((tmp_path / "metrics.json").read_text())["gain_error_max_rel"] == pytest.approx(
        m["gain_error_max_rel"]
    )
    assert m["ended"] == "complete"
    assert m["gain_error_max_rel"] < 0.05
    assert m["gain_error_max_rel_raw"] > 0.1  # the raw-command fit misses the lag
    model = load_model(tmp_path / "model.yaml")
    truth = true_small_angle_model(SimConfig().vehicle)
    assert gain_errors(model, truth)["max"] == pytest.approx(m["gain_error_max_rel"])
    assert model.thrust.b == pytest.approx(-9.81, rel=0.05)
    assert model.hover_thrust == pytest.approx(SimConfig().vehicle.hover_thrust, rel=0.03)
    # Eq. 2: the drag of the truth is -0.05 /s, small against the noise of a short flight.
    for a in ("pitch", "roll", "thrust"):
        assert abs(m[f"k2_{a}"] + 0.05) < 4 * m[f"k2_{a}_stderr"] + 0.02
        assert m[f"k_{a}_stderr"] > 0
    assert m["k2_yaw"] == pytest.approx(-10.0, rel=0.05)
    for key in ("k_pitch", "k_pitch_stderr", "b_pitch", "k2_pitch", "k1_yaw_iv", "duration_s", "wall_s"):
        assert key in m
    assert m["duration_s"] == pytest.approx(40.0, abs=0.05)


def test_sysid_flight_that_collides_says_so() -> None:
    from hoverfly.pipelines.sysid import fly_excitation

    tight = World(
        "closet",
        (Prism.box(0.45, -2.0, 0.6, 2.0, 0.0, 3.0), Prism.box(-0.6, -2.0, -0.45, 2.0, 0.0, 3.0)),
        0.0,
        3.0,
        (0.0, 0.0, 1.0, 0.0),
    )
    cfg = SysIdConfig(hold_kp_per_s2=0.0, hold_kd_per_s=0.0, pitch_amplitude_rad=0.2)
    with pytest.raises(RuntimeError, match=r"sysid excitation flight hit .* in 'closet'; lower the excitation"):
        fly_excitation(tight, SimConfig(), cfg, 20.0)


def test_identify_separates_the_four_fits() -> None:
    """On noise-free synthetic data from the true model, every compensated fit is exact and the raw ones are not."""
    rng = np.random.default_rng(6)
    n = 2500
    u = np.column_stack([np.repeat(rng.standard_normal(n // 10), 10)[:n] * s for s in (0.05, 0.05, 0.02, 0.5)])
    g = smoothing_kernel(CFG, DT)
    yaw_rate = np.zeros(n)
    u_yaw = input_filter(u[:, 3], DT, 0.02, 0.0, 0)
    for i in range(1, n):  # yaw rate: first-order lag of the delayed command (Euler at 100 Hz is fine here)
        yaw_rate[i] = yaw_rate[i - 1] + DT * 10.0 * (u_yaw[i - 1] - yaw_rate[i - 1])
    acc = np.column_stack(
        [
            9.81 * input_filter(u[:, 0], DT, 0.02, 0.07, 2),
            -9.81 * input_filter(u[:, 1], DT, 0.02, 0.07, 2),
            19.62 * input_filter(u[:, 2], DT, 0.02, 0.04, 1) - 9.81,
            10.0 * (u_yaw - yaw_rate),
        ]
    )
    rate = np.column_stack([np.cumsum(acc[:, :3], axis=0) * DT, yaw_rate])
    data = SysIdData(np.arange(n) * DT, u, apply_kernel(g, acc), apply_kernel(g, rate))
    r = identify(data, CFG)
    assert r.model.pitch.k == pytest.approx(9.81, rel=1e-3)
    assert r.model.roll.k == pytest.approx(-9.81, rel=1e-3)
    assert r.model.thrust.k == pytest.approx(19.62, rel=1e-3)
    assert r.model.thrust.b == pytest.approx(-9.81, rel=1e-3)
    assert r.model.yaw.k == pytest.approx(10.0, rel=0.02)
    assert r.model.yaw.k2 == pytest.approx(-10.0, rel=0.02)
    assert r.eq2_iv is None  # no excitation given
    assert abs(r.eq1_raw.pitch.k - 9.81) > 0.05 * 9.81
