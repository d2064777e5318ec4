"""End-to-end scripted flights: autopilot, determinism, collision, interruption, and the CLI once."""

import json
from pathlib import Path

import numpy as np
import pytest

from hoverfly.io.flightlog import read_flight_log
from hoverfly.messages import Command
from hoverfly.sim.autopilot import CommandScript, WaypointAutopilot
from hoverfly.sim.config import SimConfig
from hoverfly.sim.route import default_route
from hoverfly.sim.simulate import ScriptPilot, WaypointPilot, simulate_flight
from hoverfly.sim.vehicle import VehicleState
from hoverfly.world.builtin import builtin_world

CFG = SimConfig()


def _pilot(wp: np.ndarray) -> WaypointPilot:
    v = CFG.vehicle
    return WaypointPilot(WaypointAutopilot(wp, v.hover_thrust, v.gravity_mps2, v.max_tilt_rad))


def test_autopilot_flies_the_default_route_in_room(tmp_path: Path) -> None:
    world = builtin_world("room")
    s = world.start_xyz_yaw
    assert s is not None
    xy = default_route(world, (s[0], s[1]), 1.0, clearance_m=0.7, legs=1)
    assert len(xy) >= 2
    wp = np.column_stack([xy, np.ones(len(xy))])
    pilot = _pilot(wp)
    res = simulate_flight(
        world,
        CFG,
        pilot,
        40.0,
        seed=3,
        start_xyz_yaw=(xy[0, 0], xy[0, 1], 1.0, s[3]),
        log_path=tmp_path / "f.log",
        stop_when=lambda: pilot.autopilot.done,
    )
    assert res.collision is None
    assert pilot.autopilot.done, f"reached {pilot.autopilot.reached} of {len(wp)}"
    assert np.linalg.norm(res.positions_m[-1, :2] - xy[-1]) < 0.35
    assert abs(res.positions_m[:, 2].mean() - 1.0) < 0.1
    # Every stream arrives at its configured rate.
    dur = res.duration_s
    assert res.scans == pytest.approx(dur * CFG.laser.rate_hz, abs=2)
    assert res.imu_samples == pytest.approx(dur * CFG.imu.rate_hz, abs=2)
    log = read_flight_log(tmp_path / "f.log")
    assert len(log.scans) == res.scans and len(log.imu) == res.imu_samples
    assert log.truth.shape[0] == res.mocap_samples


def test_same_seed_same_flight_different_seed_different_noise() -> None:
    world = builtin_world("room")
    s = world.start_xyz_yaw
    assert s is not None
    wp = np.array([[s[0], s[1], 1.0], [s[0] + 1.0, s[1], 1.0]])
    a = simulate_flight(world, CFG, _pilot(wp), 3.0, seed=5)
    b = simulate_flight(world, CFG, _pilot(wp), 3.0, seed=5)
    c = simulate_flight(world, CFG, _pilot(wp), 3.0, seed=6)
    np.testing.assert_array_equal(a.positions_m, b.positions_m)
    np.testing.assert_array_equal(a.snapshot_scans[0][0].ranges_m, b.snapshot_scans[0][0].ranges_m)
    assert not np.array_equal(a.positions_m, c.positions_m)


def test_flying_into_a_wall_ends_with_a_collision_event(tmp_path: Path) -> None:
    world = builtin_world("room")
    s = world.start_xyz_yaw
    assert s is not None
    hover = CFG.vehicle.hover_thrust
    # Full forward pitch with a little extra thrust to hold height: it must hit something.
    script = CommandScript(np.array([0.0, 0.5]), np.array([[0.0, 0.0, hover, 0.0], [0.3, 0.0, hover * 1.06, 0.0]]))
    res = simulate_flight(world, CFG, ScriptPilot(script), 20.0, seed=1, log_path=tmp_path / "c.log")
    assert res.collision is not None
    assert res.duration_s < 19.0
    log = read_flight_log(tmp_path / "c.log")
    assert [e[1] for e in log.events] == ["collision"]
    assert log.events[0][2] == " ".join(res.collision.what.split())


def test_interrupted_flight_leaves_a_readable_log(tmp_path: Path) -> None:
    world = builtin_world("room")

    def pilot(t: float, state: VehicleState) -> Command:
        if t > 1.0:
            raise KeyboardInterrupt
        return Command(t, 0.0, 0.0, CFG.vehicle.hover_thrust, 0.0)

    res = simulate_flight(world, CFG, pilot, 10.0, seed=2, log_path=tmp_path / "i.log")
    assert res.interrupted
    log = read_flight_log(tmp_path / "i.log")
    assert log.events[-1][1] == "interrupted"
    assert len(log.scans) >= 38


def test_cli_simulate_writes_a_run_folder(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hoverfly.cli import app

    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["simulate", "--world", "room", "--duration", "4", "--seed", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    for f in ("metrics.json", "config.yaml", "flight.log.bz2", "truth.tum", "flight_top.png", "flight_states.png"):
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "complete" and m["collisions"] == 0
    assert m["duration_s"] == pytest.approx(4.0, abs=0.05)
    assert m["scans"] >= 155
    bad = CliRunner().invoke(app, ["simulate", "--world", "atlantis", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "atlantis" in bad.output
