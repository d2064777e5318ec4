"""LQR gains: the closed-form double integrator, stability on fitted models, config errors."""

import math

import numpy as np
import pytest

from hoverfly.control.lqr import (
    LqrConfig,
    axis_gains,
    closed_loop_eigenvalues,
    design_lqr,
    horizontal_axis,
    lag_time_constant_s,
    lqr,
)
from hoverfly.control.model import AxisModel, LinearModel, true_small_angle_model
from hoverfly.sim.config import VehicleConfig
from hoverfly.validation import ConfigError


def test_double_integrator_matches_the_hand_solution() -> None:
    """x'' = k u, cost q_p e^2 + q_v e'^2 + r u^2:  K = [sqrt(q_p/r), sqrt(q_v/r + 2 sqrt(q_p/r)/k)]."""
    for k, qp, qv, r in ((9.81, 4.0, 1.0, 100.0), (1.0, 1.0, 0.0, 1.0), (19.6, 16.0, 2.0, 400.0)):
        K, P = lqr(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [k]]), np.diag([qp, qv]), np.array([[r]]))
        k1 = math.sqrt(qp / r)
        k2 = math.sqrt(qv / r + 2.0 * k1 / k)
        assert K[0] == pytest.approx([k1, k2], rel=1e-9)
        assert np.allclose(P, P.T)
        assert np.all(np.linalg.eigvalsh(P) > 0)
    g = axis_gains(AxisModel(k=1.0), 1.0, 0.0, 1.0)
    # The textbook case: poles of s^2 + sqrt(2) s + 1, i.e. damping 1/sqrt(2) at 1 rad/s.
    assert sorted(e.imag for e in g.eigenvalues) == pytest.approx([-math.sqrt(0.5), math.sqrt(0.5)])
    assert all(e.real == pytest.approx(-math.sqrt(0.5)) for e in g.eigenvalues)


@pytest.mark.parametrize("lag_augmented", [False, True])
def test_gains_stabilise_the_model(lag_augmented: bool) -> None:
    model = true_small_angle_model(VehicleConfig())
    g = design_lqr(model, LqrConfig(lag_augmented=lag_augmented))
    for ax in (g.horizontal, g.height, g.yaw):
        assert ax.stable
        assert ax.kp > 0 and ax.kd > 0
    assert g.horizontal.k_lag > 0 if lag_augmented else g.horizontal.k_lag == 0
    assert g.horizontal.lag_tau_s == pytest.approx(0.16 if lag_augmented else 0.0)
    # The acceleration gains close the loop on the design axis (with its damping) in the left half plane.
    h = horizontal_axis(model)
    assert np.all(closed_loop_eigenvalues(h, g.horizontal.kp, g.horizontal.kd).real < 0)
    # Without damping gain the undamped model sits on the imaginary axis (marginal: the §3.2 problem).
    undamped = AxisModel(k=9.81)
    assert np.allclose(closed_loop_eigenvalues(undamped, g.horizontal.kp, 0.0).real, 0.0)


def test_default_horizontal_design_is_well_damped() -> None:
    g = design_lqr(true_small_angle_model(VehicleConfig()), LqrConfig()).horizontal
    w = math.sqrt(g.kp)
    zeta = g.kd / (2 * w)
    assert 1.2 < w < 1.6
    assert 0.65 < zeta < 0.9


def test_horizontal_axis_averages_pitch_and_roll() -> None:
    m = LinearModel(
        AxisModel(k=9.7, k2=-0.04), AxisModel(k=-9.9, k2=-0.06), AxisModel(k=19.6, b=-9.81), AxisModel(k=10.0)
    )
    h = horizontal_axis(m)
    assert h.k == pytest.approx(9.8)
    assert h.k2 == pytest.approx(-0.05)
    assert lag_time_constant_s(AxisModel(k=1.0, delay_s=0.02, lag_s=0.07, lag_order=2)) == pytest.approx(0.16)


def test_lqr_errors() -> None:
    with pytest.raises(ValueError, match=r"lqr: shapes do not fit"):
        lqr(np.eye(2), np.ones((3, 1)), np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match=r"lqr: no stabilizing solution"):
        # An unstable mode the input cannot reach.
        lqr(np.diag([1.0, 0.0]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"xy_r_per_rad2": 0.0}, r"LqrConfig.xy_r_per_rad2 = 0.0: must be in \(0.0, 100000000.0\]"),
        ({"z_q_velocity_s2_per_m2": -1.0}, r"LqrConfig.z_q_velocity_s2_per_m2 = -1.0: must be in \[0.0"),
        ({"max_tilt_rad": 2.0}, r"LqrConfig.max_tilt_rad = 2.0: must be in \(0.0, 1.0\]"),
        ({"thrust_min": 0.6, "thrust_max": 0.5}, r"LqrConfig.thrust_max = 0.5: must be > thrust_min \(0.6\)"),
        ({"max_yaw_rate_radps": float("nan")}, r"LqrConfig.max_yaw_rate_radps: expected a finite number"),
        ({"lag_augmented": 1}, r"LqrConfig.lag_augmented = 1: must be true or false"),
    ],
)
def test_lqr_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        LqrConfig(**kwargs)
