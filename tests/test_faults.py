"""Scheduled faults (hoverfly.sim.faults): each kind's effect in its window and not outside it; log events; schema.

Every flight here is open-loop (the commands depend on time only), so with the same seed a
fault-free flight and a faulty one see the same truth and the same noise: the sensor streams
must be identical outside the fault's window.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hoverfly.config import build_config
from hoverfly.io.flightlog import read_flight_log
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan
from hoverfly.sim.config import RUNTIME_FAULT_KINDS, FaultKind, FaultSpec, SimConfig
from hoverfly.sim.faults import load_fault_file
from hoverfly.sim.simulate import FlightResult, simulate_flight
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world

WINDOW = (1.0, 0.5)  # start_s, duration_s
T0, T1 = WINDOW[0], WINDOW[0] + WINDOW[1]


class Recorder:
    def __init__(self) -> None:
        self.scans: list[LaserScan] = []
        self.imu: list[ImuSample] = []
        self.att: list[AttitudeSample] = []

    def on_imu(self, s: ImuSample) -> None:
        self.imu.append(s)

    def on_attitude(self, a: AttitudeSample) -> None:
        self.att.append(a)

    def on_scan(self, s: LaserScan) -> None:
        self.scans.append(s)

    def command(self, t: float) -> Command:
        return Command(t, 0.0, 0.0, 0.5, 0.3)


def fly(*faults: FaultSpec, log: Path | None = None, seed: int = 3) -> tuple[FlightResult, Recorder]:
    rec = Recorder()
    cfg = dataclasses.replace(SimConfig(), faults=tuple(faults))
    res = simulate_flight(builtin_world("room"), cfg, None, 2.5, seed=seed, onboard=rec, log_path=log)
    return res, rec


@pytest.fixture(scope="module")
def baseline() -> tuple[FlightResult, Recorder]:
    return fly()


def inside(t: float) -> bool:
    return T0 <= t < T1


def by_stamp(xs: list) -> dict[float, object]:
    return {round(x.stamp_s, 6): x for x in xs}


def test_laser_dropout_removes_the_scans_in_its_window(baseline: tuple[FlightResult, Recorder]) -> None:
    res, rec = fly(FaultSpec(FaultKind.LASER_DROPOUT, *WINDOW))
    got = by_stamp(rec.scans)
    want = by_stamp(baseline[1].scans)
    assert not any(inside(t) for t in got)
    assert set(got) == {t for t in want if not inside(t)}
    assert res.scans_lost == 20 and all(np.array_equal(got[t].ranges_m, want[t].ranges_m) for t in got)


def test_no_return_scans_arrive_empty_in_their_window(baseline: tuple[FlightResult, Recorder]) -> None:
    _, rec = fly(FaultSpec(FaultKind.LASER_NO_RETURN, *WINDOW))
    want = by_stamp(baseline[1].scans)
    assert len(rec.scans) == len(want)
    for s in rec.scans:
        w = want[round(s.stamp_s, 6)]
        if inside(s.stamp_s):
            assert np.all(np.isinf(s.ranges_m))
        else:
            assert np.array_equal(s.ranges_m, w.ranges_m) and np.isfinite(s.ranges_m).sum() > 900


def test_a_blocked_sector_returns_nothing_in_its_window(baseline: tuple[FlightResult, Recorder]) -> None:
    _, rec = fly(FaultSpec(FaultKind.LASER_BLOCKED_SECTOR, *WINDOW, sector_min_rad=-0.5, sector_max_rad=0.3))
    want = by_stamp(baseline[1].scans)
    for s in rec.scans:
        a = s.angles_rad()
        sector = (a >= -0.5) & (a <= 0.3)
        w = want[round(s.stamp_s, 6)]
        assert np.array_equal(s.ranges_m[~sector], w.ranges_m[~sector])
        if inside(s.stamp_s):
            assert np.all(np.isinf(s.ranges_m[sector]))
        else:
            assert np.array_equal(s.ranges_m[sector], w.ranges_m[sector]) and np.isfinite(w.ranges_m[sector]).all()


def test_an_imu_bias_jump_adds_its_offset_in_its_window(baseline: tuple[FlightResult, Recorder]) -> None:
    f = FaultSpec(FaultKind.IMU_BIAS_JUMP, *WINDOW, accel_bias_mps2=(0.4, 0.0, -0.2), gyro_bias_radps=(0.0, 0.05, 0.0))
    _, rec = fly(f)
    for s, b in zip(rec.imu, baseline[1].imu, strict=True):
        da, dg = s.accel_mps2 - b.accel_mps2, s.gyro_radps - b.gyro_radps
        if inside(s.stamp_s):
            np.testing.assert_allclose(da, f.accel_bias_mps2, atol=1e-12)
            np.testing.assert_allclose(dg, f.gyro_bias_radps, atol=1e-12)
        else:
            assert not da.any() and not dg.any()


def test_an_attitude_glitch_offsets_the_estimate_in_its_window(baseline: tuple[FlightResult, Recorder]) -> None:
    _, rec = fly(FaultSpec(FaultKind.ATTITUDE_GLITCH, *WINDOW, roll_offset_rad=0.1, pitch_offset_rad=-0.05))
    for s, b in zip(rec.att, baseline[1].att, strict=True):
        d = (s.roll_rad - b.roll_rad, s.pitch_rad - b.pitch_rad)
        assert d == ((pytest.approx(0.1), pytest.approx(-0.05)) if inside(s.stamp_s) else (0.0, 0.0))


@pytest.mark.parametrize(
    ("fault", "axis", "push"),
    [
        (FaultSpec(FaultKind.GUST, *WINDOW, accel_world_mps2=(1.5, 0.0, 0.0)), 0, 1.5),
        (FaultSpec(FaultKind.THRUST_LOSS, *WINDOW, thrust_fraction=0.9), 2, -0.1 * 9.81),
    ],
)
def test_gust_and_thrust_loss_push_the_truth_in_their_window(
    baseline: tuple[FlightResult, Recorder], fault: FaultSpec, axis: int, push: float
) -> None:
    res, _ = fly(fault)
    b = baseline[0]
    assert res.collision is None and len(res.stamps_s) == len(b.stamps_s)
    t = res.stamps_s
    before = t < T0
    np.testing.assert_array_equal(res.positions_m[before], b.positions_m[before])
    # Velocity change over the window: the push times the window (drag and the yaw spin change it by < 5 %).
    i0, i1 = np.searchsorted(t, T0), np.searchsorted(t, T1)
    dv = (res.velocities_mps[i1] - b.velocities_mps[i1]) - (res.velocities_mps[i0] - b.velocities_mps[i0])
    assert dv[axis] == pytest.approx(push * WINDOW[1], rel=0.05)
    # After the window the push stops: the velocity difference stays (no further acceleration).
    late = np.searchsorted(t, 2.4)
    dv_late = (res.velocities_mps[late] - b.velocities_mps[late]) - (res.velocities_mps[i1] - b.velocities_mps[i1])
    assert abs(dv_late[axis]) < 0.05 * abs(push * WINDOW[1])


def test_runtime_kinds_are_ignored_by_the_simulator(baseline: tuple[FlightResult, Recorder], tmp_path: Path) -> None:
    assert {k.value for k in RUNTIME_FAULT_KINDS} == {"slam_stall", "slam_crash", "slam_latency_spike"}
    res, rec = fly(
        FaultSpec(FaultKind.SLAM_STALL, *WINDOW),
        FaultSpec(FaultKind.SLAM_LATENCY_SPIKE, *WINDOW, latency_s=3.0),
        FaultSpec(FaultKind.SLAM_CRASH, 0.5, math.inf),
        log=tmp_path / "f.log",
    )
    assert [s.ranges_m.tobytes() for s in rec.scans] == [s.ranges_m.tobytes() for s in baseline[1].scans]
    assert res.fault_events == [] and read_flight_log(tmp_path / "f.log").events == []


def test_the_log_records_each_fault_start_and_end(tmp_path: Path) -> None:
    res, _ = fly(
        FaultSpec(FaultKind.LASER_DROPOUT, *WINDOW),
        FaultSpec(FaultKind.GUST, 0.2, 0.3, accel_world_mps2=(0.0, 0.5, 0.0)),
        FaultSpec(FaultKind.IMU_BIAS_JUMP, 2.0, math.inf, accel_bias_mps2=(0.1, 0.0, 0.0)),
        log=tmp_path / "f.log",
    )
    events = read_flight_log(tmp_path / "f.log").events
    assert [(round(t, 6), k, x.split()[0]) for t, k, x in events] == [
        (0.2, "fault_start", "gust"),
        (0.5, "fault_end", "gust"),
        (1.0, "fault_start", "laser_dropout"),
        (1.5, "fault_end", "laser_dropout"),
        (2.0, "fault_start", "imu_bias_jump"),
    ]
    assert "accel_world_mps2=0,0.5,0" in events[0][2] and "duration_s=inf" in events[4][2]
    assert [e[:2] for e in res.fault_events] == [(t, k) for t, k, _ in events]


# ------------------------------------------------------------------------------------------- schema


def test_faults_from_the_config_and_from_a_fault_file(tmp_path: Path) -> None:
    (tmp_path / "faults.yaml").write_text(
        "faults:\n"
        "  - {kind: laser_dropout, start_s: 10, duration_s: 2}\n"
        "  - {kind: laser_blocked_sector, start_s: 5, duration_s: 3, sector_min_rad: -0.5, sector_max_rad: 0.5}\n"
        "  - {kind: imu_bias_jump, start_s: 20, duration_s: .inf, accel_bias_mps2: [0.3, 0.0, 0.0]}\n"
        "  - {kind: slam_latency_spike, start_s: 30, duration_s: 5, latency_s: 2.5}\n"
    )
    faults = load_fault_file(tmp_path / "faults.yaml")
    assert [f.kind.value for f in faults] == [
        "laser_dropout",
        "laser_blocked_sector",
        "imu_bias_jump",
        "slam_latency_spike",
    ]
    assert faults[2].duration_s == math.inf and faults[3].runtime and not faults[0].runtime
    (tmp_path / "layer.yaml").write_text(
        "sim:\n  faults:\n    - {kind: thrust_loss, start_s: 3, duration_s: 1, thrust_fraction: 0.5}\n"
    )
    cfg = build_config("flight", [tmp_path / "layer.yaml"])
    assert cfg.sim.faults == (FaultSpec(FaultKind.THRUST_LOSS, 3.0, 1.0, thrust_fraction=0.5),)


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"kind": "meteor", "start_s": 0, "duration_s": 1}, r"kind = 'meteor': must be one of \['laser_dropout'"),
        ({"kind": "gust", "start_s": 0}, r"missing required field\(s\) \['duration_s'\]"),
        ({"kind": "gust", "start_s": 0, "duration_s": 0}, "duration_s = 0.0: must be a number > 0"),
        ({"kind": "gust", "start_s": -1, "duration_s": 1}, "start_s = -1.0: must be >= 0.0"),
        (
            {"kind": "laser_dropout", "start_s": 0, "duration_s": 1, "thrust_fraction": 0.5},
            "thrust_fraction: not a parameter of kind 'laser_dropout' \\(its parameters: none\\)",
        ),
        (
            {"kind": "laser_blocked_sector", "start_s": 0, "duration_s": 1, "sector_min_rad": 0.5},
            "needs sector_max_rad",
        ),
        ({"kind": "thrust_loss", "start_s": 0, "duration_s": 1, "thrust_fraction": 1.5}, "thrust_fraction = 1.5"),
        ({"kind": "gust", "start_s": 0, "duration_s": 1, "accel_world_mps2": [1, 2]}, "expected 3 values"),
        ({"kind": "gust", "start_s": 0, "duration_s": 1, "colour": "red"}, r"unknown field\(s\) \['colour'\]"),
    ],
)
def test_bad_fault_entries_are_refused_with_the_field(entry: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        build_config(overrides={"sim.faults": [entry]})
