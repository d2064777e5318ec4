"""Truth dynamics of the attitude-stabilized quadrotor (hoverfly.sim.vehicle)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hoverfly.messages import Command
from hoverfly.sim.config import VehicleConfig
from hoverfly.sim.vehicle import (
    Vehicle,
    VehicleState,
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
)

CALM = VehicleConfig(disturbance_accel_std_mps2=0.0)
CALM_NO_DRAG = dataclasses.replace(CALM, drag_per_s=0.0)


def run(v: Vehicle, cmd: Command, seconds: float) -> list[VehicleState]:
    out = []
    for _ in range(round(seconds * v.cfg.rate_hz)):
        v.step(cmd)
        out.append(v.state)
    return out


def cmd(
    pitch: float = 0.0, roll: float = 0.0, thrust: float | None = None, yaw_rate: float = 0.0, cfg: VehicleConfig = CALM
) -> Command:
    return Command(0.0, pitch, roll, cfg.hover_thrust if thrust is None else thrust, yaw_rate)


def first_time(states: list[VehicleState], values: np.ndarray, level: float) -> float:
    i = int(np.argmax(values >= level))
    assert values[i] >= level
    return states[i].stamp_s


def test_euler_and_body_rates_round_trip() -> None:
    rng = np.random.default_rng(4)
    for roll, pitch, a, b, c in rng.uniform(-1.2, 1.2, size=(20, 5)):
        pqr = euler_rates_to_body_rates(roll, pitch, a, b, c)
        assert np.allclose(body_rates_to_euler_rates(roll, pitch, *pqr), (a, b, c), atol=1e-12)


def test_hover_holds_position_within_a_millimetre() -> None:
    v = Vehicle(CALM, VehicleState.hovering(CALM, np.array([1.0, 2.0, 1.5]), yaw_rad=0.7), np.random.default_rng(0))
    states = run(v, v.hover_command(), 5.0)
    drift = np.linalg.norm(states[-1].position_m - np.array([1.0, 2.0, 1.5]))
    assert drift < 1e-3
    assert states[-1].stamp_s == pytest.approx(5.0)
    assert np.allclose(states[-1].accel_world_mps2, 0.0, atol=1e-9)
    assert v.hover_command().thrust == pytest.approx(CALM.mass_kg * CALM.gravity_mps2 / CALM.max_thrust_n)


def test_low_thrust_descends_with_expected_acceleration() -> None:
    v = Vehicle(CALM, None, np.random.default_rng(0))
    u = 0.5 * CALM.hover_thrust
    states = run(v, cmd(thrust=u), 0.6)
    s = states[-1]
    expected = u * CALM.max_thrust_n / CALM.mass_kg - CALM.gravity_mps2 - CALM.drag_per_s * s.velocity_mps[2]
    assert s.accel_world_mps2[2] == pytest.approx(expected, rel=2e-3)
    assert s.velocity_mps[2] < 0 and s.position_m[2] < 0
    assert s.thrust_n == pytest.approx(u * CALM.max_thrust_n, rel=1e-3)


def test_nothing_moves_during_the_delay() -> None:
    v = Vehicle(CALM, None, np.random.default_rng(0))
    n = round(CALM.attitude_delay_s * CALM.rate_hz)
    assert v.effective_delay_s == pytest.approx(CALM.attitude_delay_s)
    states = run(v, cmd(pitch=0.2, roll=-0.1, thrust=0.9, yaw_rate=1.0), n / CALM.rate_hz)
    s = states[-1]
    assert s.rpy_rad.tolist() == [0.0, 0.0, 0.0]
    assert s.thrust_n == pytest.approx(CALM.mass_kg * CALM.gravity_mps2)
    assert np.allclose(s.position_m, 0.0, atol=1e-12)
    v.step(cmd(pitch=0.2, roll=-0.1, thrust=0.9, yaw_rate=1.0))
    assert v.state.rpy_rad[1] > 0 and v.state.rpy_rad[0] < 0 and v.state.rpy_rad[2] > 0


def test_pitch_step_rise_time_and_settled_acceleration() -> None:
    pitch = 0.15
    v = Vehicle(CALM_NO_DRAG, None, np.random.default_rng(0))
    states = run(v, cmd(pitch=pitch, thrust=CALM.hover_thrust / math.cos(pitch)), 1.2)
    frac = np.array([s.rpy_rad[1] for s in states]) / pitch
    t63 = first_time(states, frac, 1 - math.exp(-1))
    t80 = first_time(states, frac, 0.8)
    # Critically damped double pole, tau = 0.07 s, after a 0.02 s delay: 63 % at 0.170 s, 80 % at 0.229 s.
    assert 0.07 <= t63 <= 0.2
    tau, d = CALM.attitude_time_constant_s, CALM.attitude_delay_s
    assert t63 == pytest.approx(d + 2.146 * tau, abs=1.5 / CALM.rate_hz)
    assert t80 == pytest.approx(d + 2.994 * tau, abs=1.5 / CALM.rate_hz)
    assert frac.max() <= 1.0 + 1e-12  # critically damped: no overshoot
    s = states[-1]
    assert s.rpy_rad[1] == pytest.approx(pitch, abs=1e-5)
    assert s.accel_world_mps2[0] == pytest.approx(CALM.gravity_mps2 * math.tan(pitch), rel=1e-4)
    assert s.accel_world_mps2[2] == pytest.approx(0.0, abs=1e-4)
    assert s.accel_world_mps2[1] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    ("pitch", "roll", "yaw", "axis", "sign"),
    [
        (0.1, 0.0, 0.0, 0, +1),  # +pitch -> +x body
        (0.0, 0.1, 0.0, 1, -1),  # +roll -> -y body
        (0.1, 0.0, math.pi / 2, 1, +1),  # yaw 90 deg: +pitch -> +y world
        (0.0, 0.1, math.pi / 2, 0, +1),  # yaw 90 deg: +roll -> -y body = +x world
    ],
)
def test_sign_conventions(pitch: float, roll: float, yaw: float, axis: int, sign: int) -> None:
    v = Vehicle(CALM_NO_DRAG, VehicleState.hovering(CALM_NO_DRAG, np.zeros(3), yaw), np.random.default_rng(0))
    s = run(v, cmd(pitch=pitch, roll=roll), 1.0)[-1]
    a = s.accel_world_mps2
    other = 1 - axis
    assert sign * a[axis] == pytest.approx(CALM.gravity_mps2 * math.sin(0.1), rel=1e-4)
    assert a[other] == pytest.approx(0.0, abs=1e-9)
    assert sign * s.velocity_mps[axis] > 0


def test_yaw_rate_step_is_a_first_order_lag() -> None:
    v = Vehicle(CALM, None, np.random.default_rng(0))
    states = run(v, cmd(yaw_rate=1.0), 1.0)
    rate = np.array([s.omega_body_radps[2] for s in states])
    t63 = first_time(states, rate, 1 - math.exp(-1))
    assert t63 == pytest.approx(CALM.attitude_delay_s + CALM.yaw_rate_time_constant_s, abs=1.5 / CALM.rate_hz)
    assert rate[-1] == pytest.approx(1.0, abs=1e-4)
    # Yaw is the exact integral of the lagged rate: t - delay - tau (1 - exp(-(t - delay) / tau)).
    t = states[-1].stamp_s - CALM.attitude_delay_s
    tau = CALM.yaw_rate_time_constant_s
    assert states[-1].rpy_rad[2] == pytest.approx(t - tau * (1 - math.exp(-t / tau)), abs=1e-9)
    # Saturation of the yaw rate command.
    v = Vehicle(CALM, None, np.random.default_rng(0))
    s = run(v, cmd(yaw_rate=-10.0), 1.5)[-1]
    assert s.omega_body_radps[2] == pytest.approx(-CALM.max_yaw_rate_radps, abs=1e-3)
    assert -math.pi <= s.rpy_rad[2] < math.pi


def test_thrust_step_gives_expected_vertical_acceleration() -> None:
    v = Vehicle(CALM_NO_DRAG, None, np.random.default_rng(0))
    u = 0.7
    states = run(v, cmd(thrust=u), 0.5)
    t_n = u * CALM.max_thrust_n
    accel = np.array([s.accel_world_mps2[2] for s in states])
    target = t_n / CALM.mass_kg - CALM.gravity_mps2
    t63 = first_time(states, accel / target, 1 - math.exp(-1))
    assert t63 == pytest.approx(CALM.attitude_delay_s + CALM.thrust_time_constant_s, abs=1.5 / CALM.rate_hz)
    assert accel[-1] == pytest.approx(target, rel=1e-4)
    assert states[-1].thrust_n == pytest.approx(t_n, rel=1e-4)
    # Thrust commands are clipped to [0, 1].
    v = Vehicle(CALM_NO_DRAG, None, np.random.default_rng(0))
    s = run(v, cmd(thrust=3.0), 0.5)[-1]
    assert s.thrust_n == pytest.approx(CALM.max_thrust_n, rel=1e-4)
    v = Vehicle(CALM_NO_DRAG, None, np.random.default_rng(0))
    s = run(v, cmd(thrust=-1.0), 0.5)[-1]
    assert s.accel_world_mps2[2] == pytest.approx(-CALM.gravity_mps2, abs=1e-3)


def test_tilt_is_saturated() -> None:
    v = Vehicle(CALM, None, np.random.default_rng(0))
    states = run(v, cmd(pitch=1.0, roll=-1.0), 1.0)
    pitch = np.array([s.rpy_rad[1] for s in states])
    roll = np.array([s.rpy_rad[0] for s in states])
    assert pitch.max() <= CALM.max_tilt_rad and roll.min() >= -CALM.max_tilt_rad
    assert pitch[-1] == pytest.approx(CALM.max_tilt_rad, abs=1e-5)
    # Even starting with a large pitch rate towards the limit the state never exceeds it.
    start = dataclasses.replace(
        VehicleState.hovering(CALM, np.zeros(3)),
        rpy_rad=np.array([0.0, 0.3, 0.0]),
        omega_body_radps=np.array([0, 5.0, 0]),
    )
    v = Vehicle(CALM, start, np.random.default_rng(0))
    states = run(v, cmd(pitch=CALM.max_tilt_rad), 0.5)
    assert max(s.rpy_rad[1] for s in states) <= CALM.max_tilt_rad


def test_initial_attitude_is_held_by_the_delay_line() -> None:
    start = dataclasses.replace(VehicleState.hovering(CALM, np.zeros(3)), rpy_rad=np.array([-0.05, 0.1, 0.3]))
    v = Vehicle(CALM, start, np.random.default_rng(0))
    states = run(v, cmd(pitch=0.1, roll=-0.05), 0.5)
    assert all(abs(s.rpy_rad[1] - 0.1) < 1e-12 and abs(s.rpy_rad[0] + 0.05) < 1e-12 for s in states)
    assert states[-1].rpy_rad[2] == pytest.approx(0.3)


def test_body_rates_match_the_rotation_derivative() -> None:
    v = Vehicle(CALM, None, np.random.default_rng(0))
    run(v, cmd(pitch=0.2, roll=0.1, yaw_rate=1.0), 0.1)
    s0 = v.state
    v.step(cmd(pitch=0.2, roll=0.1, yaw_rate=1.0))
    s1 = v.state
    R0, R1 = s0.rotation_world_body(), s1.rotation_world_body()
    W = (R0.T @ R1 - R1.T @ R0) / (2 * v.dt_s)  # ~ [omega]x at mid-step
    omega_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
    omega_mid = 0.5 * (s0.omega_body_radps + s1.omega_body_radps)
    assert np.allclose(omega_fd, omega_mid, atol=2e-3 * np.linalg.norm(omega_mid))
    assert np.linalg.norm(omega_mid) > 0.5


def test_same_seed_is_deterministic_and_seeds_differ() -> None:
    cfg = VehicleConfig()

    def traj(seed: int) -> np.ndarray:
        v = Vehicle(cfg, None, np.random.default_rng(seed))
        return np.array([s.position_m for s in run(v, v.hover_command(), 2.0)])

    a, b, c = traj(7), traj(7), traj(8)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3


def test_disturbance_is_ornstein_uhlenbeck_with_configured_std() -> None:
    cfg = VehicleConfig(disturbance_accel_std_mps2=0.2, disturbance_correlation_s=0.01)
    v = Vehicle(cfg, None, np.random.default_rng(1))
    d = []
    for _ in range(20000):
        v.step(v.hover_command())
        d.append(v.disturbance_accel_mps2)
    d_arr = np.array(d)
    std = d_arr.std(axis=0)
    assert std[0] == pytest.approx(0.2, rel=0.08) and std[1] == pytest.approx(0.2, rel=0.08)
    assert std[2] == pytest.approx(0.3 * 0.2, rel=0.08)
    lag = round(cfg.disturbance_correlation_s * cfg.rate_hz)
    rho = np.corrcoef(d_arr[:-lag, 0], d_arr[lag:, 0])[0, 1]
    assert rho == pytest.approx(math.exp(-1), abs=0.05)


def test_bad_inputs_are_refused() -> None:
    v = Vehicle(CALM, None, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"Command.thrust = nan: must be finite"):
        v.step(Command(0.0, 0.0, 0.0, math.nan, 0.0))
    with pytest.raises(ValueError, match=r"Command.yaw_rate_radps = inf"):
        v.step(Command(0.0, 0.0, 0.0, 0.5, math.inf))
    good = VehicleState.hovering(CALM, np.zeros(3))
    with pytest.raises(ValueError, match=r"VehicleState.position_m: expected shape \(3,\)"):
        dataclasses.replace(good, position_m=np.zeros(2))
    with pytest.raises(ValueError, match=r"VehicleState.velocity_mps: must be finite"):
        dataclasses.replace(good, velocity_mps=np.array([0.0, math.nan, 0.0]))
    with pytest.raises(ValueError, match=r"VehicleState.thrust_n = -1.0: must be finite and >= 0"):
        dataclasses.replace(good, thrust_n=-1.0)
    with pytest.raises(ValueError, match=r"VehicleState.stamp_s = inf"):
        dataclasses.replace(good, stamp_s=math.inf)


def test_state_arrays_are_read_only() -> None:
    v = Vehicle(CALM, None, np.random.default_rng(0))
    v.step(v.hover_command())
    with pytest.raises(ValueError, match="read-only"):
        v.state.position_m[0] = 1.0
    assert v.state is v.state
