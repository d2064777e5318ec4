"""Position controllers: sign conventions, saturation, the delayed-truth pilot, and the §3.2
result on a short flight: proportional control oscillates with growing amplitude, LQR holds."""

import math

import numpy as np
import pytest

from hoverfly.control.controller import (
    DelayedTruthPilot,
    PositionController,
    ProportionalController,
    estimate_from_truth,
)
from hoverfly.control.lqr import LqrConfig
from hoverfly.control.model import true_small_angle_model
from hoverfly.messages import Command, Setpoint, StateEstimate
from hoverfly.sim.config import SimConfig, VehicleConfig
from hoverfly.sim.vehicle import VehicleState

MODEL = true_small_angle_model(VehicleConfig())


def _est(
    xyz=(0.0, 0.0, 1.0), v=(0.0, 0.0, 0.0), yaw: float = 0.0, yaw_rate: float = 0.0, t: float = 0.0
) -> StateEstimate:
    return StateEstimate(t, np.array(xyz, float), np.array(v, float), np.zeros(3), yaw, yaw_rate, np.zeros((8, 8)))


def _sp(xyz=(0.0, 0.0, 1.0), yaw: float = 0.0, t: float = 0.0, **kw: np.ndarray) -> Setpoint:
    return Setpoint(t, np.array(xyz, float), yaw, **kw)


@pytest.mark.parametrize("ctl", [PositionController(MODEL), ProportionalController(MODEL)])
def test_sign_conventions(ctl: PositionController) -> None:
    hover = ctl.command(_est(), _sp())
    assert hover.pitch_rad == pytest.approx(0.0) and hover.roll_rad == pytest.approx(0.0)
    assert hover.thrust == pytest.approx(VehicleConfig().hover_thrust)
    assert hover.yaw_rate_radps == pytest.approx(0.0)
    ahead = ctl.command(_est(), _sp((0.5, 0.0, 1.0)))
    assert ahead.pitch_rad > 0 and ahead.roll_rad == pytest.approx(0.0)  # nose down -> +x
    left = ctl.command(_est(), _sp((0.0, 0.5, 1.0)))
    assert left.roll_rad < 0 and left.pitch_rad == pytest.approx(0.0)  # positive roll accelerates to -y
    up = ctl.command(_est(), _sp((0.0, 0.0, 1.5)))
    assert up.thrust > hover.thrust
    # Yawed 90 deg left: world +x is the body's right (-y body), so the vehicle must roll right (positive).
    yawed = ctl.command(_est(yaw=math.pi / 2), _sp((0.5, 0.0, 1.0), yaw=math.pi / 2))
    assert yawed.roll_rad == pytest.approx(-left.roll_rad)
    assert abs(yawed.pitch_rad) < 1e-12
    turn = ctl.command(_est(yaw=0.0), _sp(yaw=0.5))
    assert turn.yaw_rate_radps > 0
    wrap = ctl.command(_est(yaw=3.0), _sp(yaw=-3.0))  # the short way round is +0.28 rad
    assert 0 < wrap.yaw_rate_radps < turn.yaw_rate_radps


def test_lqr_damps_velocity_and_proportional_does_not() -> None:
    lqr, p = PositionController(MODEL), ProportionalController(MODEL)
    moving = _est(v=(0.5, 0.0, 0.2), yaw_rate=0.3)
    assert lqr.command(moving, _sp()).pitch_rad < 0  # brake
    assert lqr.command(moving, _sp()).thrust < lqr.command(_est(), _sp()).thrust
    assert p.command(moving, _sp()).pitch_rad == pytest.approx(0.0)
    assert p.command(moving, _sp()).thrust == pytest.approx(p.command(_est(), _sp()).thrust)
    assert p.gains.horizontal.kp == pytest.approx(lqr.gains.horizontal.kp)
    assert p.gains.horizontal.kd == 0.0
    # Feed-forward velocity cancels the damping of a vehicle that moves as planned.
    ff = lqr.command(_est(v=(0.5, 0.0, 0.0)), _sp(velocity_mps=np.array([0.5, 0.0, 0.0])))
    assert ff.pitch_rad == pytest.approx(0.0, abs=1e-12)
    acc = lqr.command(_est(), _sp(acceleration_mps2=np.array([0.981, 0.0, 0.0])))
    assert acc.pitch_rad == pytest.approx(0.1)


def test_saturation() -> None:
    cfg = LqrConfig(max_tilt_rad=0.2, max_yaw_rate_radps=0.5, thrust_min=0.2, thrust_max=0.8)
    ctl = PositionController(MODEL, cfg)
    far = ctl.command(_est(), _sp((30.0, 40.0, 1.0)))
    assert math.hypot(far.pitch_rad, far.roll_rad) == pytest.approx(0.2)
    assert far.pitch_rad / -far.roll_rad == pytest.approx(0.75)  # direction kept: 30 ahead, 40 left
    assert ctl.command(_est(), _sp((0.0, 0.0, 50.0))).thrust == pytest.approx(0.8)
    assert ctl.command(_est(), _sp((0.0, 0.0, -50.0))).thrust == pytest.approx(0.2)
    assert ctl.command(_est(), _sp(yaw=3.0)).yaw_rate_radps == pytest.approx(0.5)
    assert ctl.command(_est(), _sp(yaw=-3.0)).yaw_rate_radps == pytest.approx(-0.5)
    # Tilted, the thrust grows so the vertical component still holds the height.
    tilted = ctl.command(_est(), _sp((30.0, 0.0, 1.0)))
    assert tilted.thrust == pytest.approx(VehicleConfig().hover_thrust / math.cos(0.2))


def test_lag_augmented_controller_predicts_its_own_acceleration() -> None:
    ctl = PositionController(MODEL, LqrConfig(lag_augmented=True))
    first = ctl.command(_est(t=0.0), _sp((1.0, 0.0, 1.0), t=0.0))
    later = [ctl.command(_est(t=0.01 * i), _sp((1.0, 0.0, 1.0), t=0.01 * i)) for i in range(1, 40)]
    # The same error asks for less tilt once the predicted acceleration builds up.
    assert 0 < later[-1].pitch_rad < first.pitch_rad
    ctl.reset()
    assert ctl.command(_est(t=5.0), _sp((1.0, 0.0, 1.0), t=5.0)).pitch_rad == pytest.approx(first.pitch_rad)


class _Recorder:
    def __init__(self) -> None:
        self.seen: list[float] = []

    def command(self, estimate: StateEstimate, setpoint: Setpoint) -> Command:
        self.seen.append(estimate.stamp_s)
        return Command(setpoint.stamp_s, 0.0, 0.0, 0.5, 0.0)


def test_delayed_truth_pilot_hands_over_old_estimates() -> None:
    rec = _Recorder()
    pilot = DelayedTruthPilot(rec, _sp(), delay_s=0.05)
    cfg = VehicleConfig()
    for i in range(20):
        st = VehicleState.hovering(cfg, np.array([0.01 * i, 0.0, 1.0]), stamp_s=0.01 * i)
        cmd = pilot(0.01 * i, st)
        assert cmd.stamp_s == pytest.approx(0.01 * i)
    assert rec.seen[:6] == pytest.approx([0.0] * 6)
    assert rec.seen[-1] == pytest.approx(0.19 - 0.05)
    with pytest.raises(ValueError, match=r"delay_s = -1.0: must be >= 0 s"):
        DelayedTruthPilot(rec, _sp(), -1.0)


def test_estimate_from_truth_gives_the_euler_yaw_rate() -> None:
    s = VehicleState(
        np.zeros(3), np.ones(3), np.array([0.2, 0.1, 0.3]), np.array([0.0, 0.1, 0.5]), np.zeros(3), 7.0, 1.0
    )
    e = estimate_from_truth(s)
    assert e.yaw_rad == pytest.approx(0.3)
    assert e.yaw_rate_radps == pytest.approx((0.1 * math.sin(0.2) + 0.5 * math.cos(0.2)) / math.cos(0.1))
    assert e.stamp_s == 1.0


def test_proportional_oscillates_and_lqr_holds_under_sensor_delay() -> None:
    """Paper §3.2 on a 1 m step with the truth 100 ms late (12 s of flight each)."""
    from hoverfly.pipelines.sysid import fly_step_response

    sim = SimConfig()
    p = fly_step_response(ProportionalController(MODEL), sim, delay_s=0.1, duration_s=12.0)
    lqr = fly_step_response(PositionController(MODEL), sim, delay_s=0.1, duration_s=12.0)
    # P: undamped plant + delay -> an oscillation that grows far past the step.
    assert p.metrics["overshoot_pct"] > 100.0
    assert p.metrics["amplitude_late_m"] > 1.0
    assert p.metrics["growth"] > 1.2
    assert math.isnan(p.metrics["settling_s"])
    # LQR: settles within 5 cm in under 5 s and stays.
    assert lqr.metrics["overshoot_pct"] < 15.0
    assert lqr.metrics["settling_s"] < 5.0
    assert lqr.metrics["max_error_late_m"] < 0.05
    assert lqr.collision == ""
