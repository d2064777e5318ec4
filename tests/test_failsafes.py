"""The mission's failsafes (runtime/mission.py): hold then land when the laser is gone or the estimate lost,
resume when it comes back, fly on the onboard estimate when SLAM stalls or dies.  Short route flights in `room`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from hoverfly.config import HoverflyConfig, preset_config
from hoverfly.harness import run_mission
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan
from hoverfly.pipelines.fly import default_model
from hoverfly.runtime.mission import Mission, MissionConfig
from hoverfly.runtime.slam import SlamWorker
from hoverfly.sim.config import FaultSpec, SimConfig
from hoverfly.sim.simulate import FlightResult, simulate_flight
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world

FLIGHT = preset_config("flight")
WORLD = builtin_world("room")
SX, SY, _, SYAW = WORLD.start_xyz_yaw  # type: ignore[misc]
ROUTE = np.array([[SX, SY, 1.0], [SX + 2.0, SY, 1.0], [SX + 2.0, SY + 1.0, 1.0]])


def config(*faults: dict[str, Any], **mission: Any) -> HoverflyConfig:
    return dataclasses.replace(
        FLIGHT,
        sim=dataclasses.replace(FLIGHT.sim, faults=tuple(FaultSpec(**f) for f in faults)),
        mission=dataclasses.replace(FLIGHT.mission, **mission),
    )


def fly(cfg: HoverflyConfig, route: np.ndarray = ROUTE) -> tuple[Mission, FlightResult]:
    return run_mission(WORLD, cfg, default_model(), (SX, SY, 1.0, SYAW), 0, 25.0, route_xyz=route)


def kinds(m: Mission) -> list[str]:
    return [k for _, k, _ in m.events]


@pytest.mark.parametrize("fault", ["laser_dropout", "laser_no_return"])
def test_a_laser_gone_for_good_holds_then_lands(fault: str) -> None:
    m, res = fly(config({"kind": fault, "start_s": 2.0, "duration_s": 60.0}, failsafe_hold_s=2.0))
    assert m.ended == "landed_failsafe", m.reason
    assert kinds(m) == ["failsafe_hold", "failsafe_land", "touchdown"]
    (t_hold, _, why), (t_land, _, _), (t_down, _, _) = m.events
    assert "laser gone" in why and 2.0 + 0.5 - 0.05 <= t_hold <= 2.0 + 0.5 + 0.05
    assert t_land - t_hold == pytest.approx(2.0, abs=0.02)
    assert res.collision is None and res.touchdown is not None
    # It held where it was and came down there, gently, on the IMU alone.
    i_hold = int(np.searchsorted(res.stamps_s, t_hold))
    assert np.hypot(*(res.positions_m[-1, :2] - res.positions_m[i_hold, :2])) < 0.3
    assert res.positions_m[-1, 2] < 0.1 and res.touchdown[1] < 0.5
    assert t_down - t_land < (1.0 + 0.5) / m.mcfg.failsafe_descent_mps


def test_a_laser_back_during_the_hold_resumes_the_route() -> None:
    m, res = fly(config({"kind": "laser_dropout", "start_s": 2.0, "duration_s": 1.0}))
    assert kinds(m) == ["failsafe_hold", "failsafe_resume"]
    assert m.events[1][0] - m.events[0][0] < m.mcfg.failsafe_hold_s
    assert m.ended == "complete", m.reason
    assert res.collision is None and np.hypot(*(res.positions_m[-1, :2] - ROUTE[-1, :2])) < 0.5


def test_an_estimate_lost_with_the_laser_on_holds_then_lands() -> None:
    # Nearly every beam blocked: scans still arrive (with returns) but no longer match.
    blocked = {"kind": "laser_blocked_sector", "start_s": 2.0, "duration_s": 60.0}
    m, res = fly(config({**blocked, "sector_min_rad": -2.0, "sector_max_rad": 2.3}))
    assert m.ended == "landed_failsafe" and res.collision is None
    assert kinds(m) == ["failsafe_hold", "failsafe_land", "touchdown"]
    assert "consecutive scans failed to match" in m.events[0][2]


def test_without_the_failsafe_a_lost_estimate_ends_the_mission_at_once() -> None:
    blocked = {"kind": "laser_blocked_sector", "start_s": 2.0, "duration_s": 60.0}
    m, res = fly(config({**blocked, "sector_min_rad": -2.0, "sector_max_rad": 2.3}, failsafe=False))
    assert m.ended == "lost" and "consecutive scans failed to match" in m.reason
    assert not m.events and res.touchdown is None


def test_a_slam_crash_leaves_the_mission_flying_on_the_onboard_estimate() -> None:
    m, res = fly(config({"kind": "slam_crash", "start_s": 3.0, "duration_s": 1.0}))
    assert isinstance(m.slam, SlamWorker) and not m.slam._proc.is_alive()
    assert kinds(m) == ["slam_lost"] and m.events[0][0] == pytest.approx(3.0, abs=0.02)
    assert m.ended == "complete" and res.collision is None
    assert all(t < 3.0 for t in m.log.correction_t_s)
    assert m.map.version > 0 and m.slam_state == "lost"


def test_a_slam_stall_is_noticed_and_flown_through() -> None:
    there_and_back = np.vstack([ROUTE, ROUTE[::-1][1:]])
    stall = {"kind": "slam_stall", "start_s": 2.0, "duration_s": 3.0}
    m, res = fly(config(stall, slam_stall_timeout_s=1.0), there_and_back)
    assert kinds(m) == ["slam_stalled", "slam_resumed"]
    t_stall, t_back = m.events[0][0], m.events[1][0]
    # Noticed once the first scan of the stall is its latency (1 s) plus the timeout old; back with a
    # result on time, after the late ones released at the stall's end were skipped.
    assert t_stall == pytest.approx(2.0 + 1.0 + 1.0, abs=0.1) and t_back >= 5.0 + 1.0
    assert m.slam_results_stale > 0
    assert not any(2.0 <= t < 5.0 for t in m.log.correction_t_s)
    assert m.ended == "complete" and res.collision is None


class Sinking:
    """Commands a slow descent into the floor; says it is landing or not."""

    def __init__(self, landing: bool) -> None:
        self.landing = landing

    def on_imu(self, s: ImuSample) -> None: ...

    def on_attitude(self, a: AttitudeSample) -> None: ...

    def on_scan(self, s: LaserScan) -> None: ...

    def command(self, t: float) -> Command:
        return Command(t, 0.0, 0.0, 0.45, 0.0)


@pytest.mark.parametrize("landing", [True, False])
def test_a_floor_contact_is_a_touchdown_only_while_landing(landing: bool) -> None:
    res = simulate_flight(WORLD, SimConfig(), None, 10.0, 0, (SX, SY, 0.4, SYAW), onboard=Sinking(landing))
    if landing:
        assert res.touchdown is not None and res.collision is None and res.touchdown[1] < 1.0
    else:
        assert res.touchdown is None and res.collision is not None and res.collision.what == "floor"


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("failsafe_hold_s", -1.0, "failsafe_hold_s"),
        ("failsafe_laser_timeout_s", 0.0, "failsafe_laser_timeout_s"),
        ("failsafe_descent_mps", 3.0, "failsafe_descent_mps"),
        ("failsafe_min_returns", 0, "failsafe_min_returns"),
        ("failsafe", "yes", "failsafe"),
        ("slam_stall_timeout_s", float("inf"), "slam_stall_timeout_s"),
    ],
)
def test_bad_failsafe_settings_are_refused_with_the_field(field: str, value: Any, match: str) -> None:
    with pytest.raises(ConfigError, match=f"MissionConfig.{match}"):
        MissionConfig(**{field: value})


@pytest.mark.parametrize("recover", ["measurement", "state"])
def test_an_accelerometer_bias_jump_is_flown_through_with_state_recovery(recover: str) -> None:
    # 0.2, -0.1 m/s^2 from 2 s on: the matches stay right, and only the EKF's gated-run recovery decides whether
    # the estimate follows them (docs/failsafes.md, "Faults the estimator now rides through").
    cfg = config(
        {"kind": "imu_bias_jump", "start_s": 2.0, "duration_s": float("inf"), "accel_bias_mps2": [0.2, -0.1, 0.0]}
    )
    cfg = dataclasses.replace(
        cfg, onboard=dataclasses.replace(cfg.onboard, ekf=dataclasses.replace(cfg.onboard.ekf, gate_recover=recover))
    )
    m, res = fly(cfg)
    est = np.array(m.stack.log.position_m).reshape(-1, 3)
    t = np.array(m.stack.log.t_s)
    truth = np.column_stack([np.interp(t, res.stamps_s, res.positions_m[:, i]) for i in range(2)])
    err = float(np.hypot(*(est[:, :2] - truth).T).max())
    if recover == "state":
        assert res.collision is None and m.ended == "complete", m.reason
        assert err < 0.1, err
    else:
        assert err > 0.3, err  # the old recovery let the estimate go (1.2 m mean in the fault suite's route)
