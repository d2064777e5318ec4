"""The truer sensor and world model (off by default): each effect as configured, and the defaults unchanged."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from hoverfly.config import build_config, to_dict
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan
from hoverfly.sim.config import ImuConfig, LaserConfig, PeopleConfig, SimConfig, VehicleConfig
from hoverfly.sim.people import People
from hoverfly.sim.sensors import Imu, Laser
from hoverfly.sim.simulate import simulate_flight
from hoverfly.sim.vehicle import Vehicle, VehicleState
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world
from hoverfly.world.files import load_world_file, save_world_file
from hoverfly.world.model import Prism, World
from hoverfly.world.raycast import RaycastIndex, cast_rays, collides

VCFG = VehicleConfig()
# A narrow fan of level beams straight ahead (+-5 deg), no deflected beams, no sweep.
FAN = LaserConfig(
    beams=101, angle_min_rad=-math.radians(5.0), fov_rad=math.radians(10.0), deflected_beams=0, sweep_motion=False
)


def hover(x: float, y: float, z: float = 1.0, yaw: float = 0.0, stamp_s: float = 0.0) -> VehicleState:
    return VehicleState.hovering(VCFG, np.array([x, y, z]), yaw, stamp_s)


def wall_world(x_m: float, material: str = "opaque") -> World:
    return World("wall", (Prism.box(x_m, -50.0, x_m + 1.0, 50.0, 0.0, 3.0, name="wall", material=material),))


def residuals(cfg: LaserConfig, world: World, state: VehicleState, scans: int, seed: int = 0) -> np.ndarray:
    """(scans, beams) measured minus true range."""
    index = RaycastIndex.build(world)
    laser = Laser(cfg, index, np.random.default_rng(seed), np.random.default_rng(seed + 1))
    origins, dirs = laser.beam_rays_world(state)
    true = cast_rays(index, origins, dirs, cfg.range_max_m)
    with np.errstate(invalid="ignore"):  # inf - inf where neither sees anything
        return np.array([laser.scan(state).ranges_m - true for _ in range(scans)])


# --------------------------------------------------------------------------- the defaults are the ideal model


class _Recorder:
    """An onboard stack that hashes every sensor message and flies open-loop commands (no feedback)."""

    def __init__(self) -> None:
        self.h = hashlib.sha256()
        self.scans: list[LaserScan] = []
        self.imu: list[ImuSample] = []
        self.att: list[AttitudeSample] = []

    def on_imu(self, s: ImuSample) -> None:
        self.h.update(np.concatenate([[s.stamp_s], s.accel_mps2, s.gyro_radps]).tobytes())
        self.imu.append(s)

    def on_attitude(self, a: AttitudeSample) -> None:
        self.h.update(np.array([a.stamp_s, a.roll_rad, a.pitch_rad]).tobytes())
        self.att.append(a)

    def on_scan(self, s: LaserScan) -> None:
        self.h.update(np.array([s.stamp_s]).tobytes())
        self.h.update(np.asarray(s.ranges_m).tobytes())
        self.scans.append(s)

    def command(self, t: float) -> Command:
        return Command(t, 0.02 * np.sin(t), 0.01, 0.5 + 0.01 * np.cos(2 * t), 0.2)


# Recorded with the simulator of commit 5dbbe48, before the truer model existed.
IDEAL_DIGEST = "8601c2720c5b265b9511a86a99766a6a603946e4373eac2899e4a3499de6b357"


def test_defaults_give_the_ideal_flight_bit_for_bit() -> None:
    rec = _Recorder()
    res = simulate_flight(builtin_world("room"), SimConfig(), None, 2.0, seed=1, onboard=rec)
    rec.h.update(res.positions_m.tobytes())
    rec.h.update(res.rpy_rad.tobytes())
    assert len(rec.scans) == 80
    assert rec.h.hexdigest() == IDEAL_DIGEST
    # The ideal preset pins the same model, over the flight preset's values.
    ideal = build_config("ideal")
    assert ideal.sim == build_config("flight").sim == SimConfig()
    assert dataclasses.replace(ideal, run=build_config("flight").run) == build_config("flight")


def test_realistic_preset_is_flight_plus_the_truer_model() -> None:
    real, flight = build_config("realistic"), build_config("flight")
    assert real.onboard == flight.onboard and real.slam == flight.slam and real.exploration == flight.exploration
    assert real.run.preset == "realistic"
    assert real.sim != SimConfig() and real.sim.laser.truer and real.sim.imu.truer
    d = to_dict(real.sim)
    assert d["laser"]["mixed_pixel_probability"] > 0 and d["people"]["count"] >= 0


# --------------------------------------------------------------------------- laser


@pytest.mark.parametrize("distance_m", [2.0, 8.0, 20.0])
def test_noise_std_grows_with_range_as_configured(distance_m: float) -> None:
    cfg = dataclasses.replace(FAN, noise_std_slope_m_per_m=0.002, noise_near_limit_m=100.0)
    r = residuals(cfg, wall_world(distance_m), hover(0.0, 0.0), 300)
    want = cfg.noise_std_near_m + cfg.noise_std_slope_m_per_m * distance_m  # +-5 deg: 1/cos < 1.004
    assert np.std(r) == pytest.approx(want, rel=0.05)
    assert abs(np.mean(r)) < 0.1 * want


def test_noise_std_grows_with_incidence_as_configured() -> None:
    cfg = dataclasses.replace(
        FAN, noise_incidence_gain=1.0, angle_min_rad=-math.radians(0.5), fov_rad=math.radians(1.0)
    )
    # A wall at 30 deg to the beams: they meet it 60 deg off its normal, so 1 / cos = 2 and the std doubles.
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    slanted = World("slanted", (Prism.segment_wall(5.0 - 20 * c, -20 * s, 5.0 + 20 * c, 20 * s, 0.2, 0.0, 3.0),))
    square = residuals(cfg, wall_world(5.0), hover(0.0, 0.0), 300)
    tilted = residuals(cfg, slanted, hover(0.0, 0.0), 300)
    assert np.std(square) == pytest.approx(0.01, rel=0.05)
    assert np.std(tilted) == pytest.approx(0.01 * (1.0 + 1.0 * (2.0 - 1.0)), rel=0.06)


def test_surface_bias_is_one_offset_per_surface_for_the_flight() -> None:
    cfg = dataclasses.replace(FAN, noise_std_near_m=0.0, noise_std_far_m=0.0, surface_bias_std_m=0.02)
    r = residuals(cfg, wall_world(4.0), hover(0.0, 0.0), 5)
    assert np.ptp(r) < 1e-12 and abs(r[0, 0]) > 0.0  # the same offset on every beam of every scan
    offsets = [residuals(cfg, wall_world(4.0), hover(0.0, 0.0), 1, seed=s)[0, 0] for s in range(200)]
    assert np.std(offsets) == pytest.approx(0.02, rel=0.15)


def test_floor_bias_is_apart_from_the_prisms() -> None:
    exact = LaserConfig(noise_std_near_m=0.0, noise_std_far_m=0.0)
    open_world = World("open", (), floor_z_m=0.0, ceiling_z_m=50.0)
    for field, floor_moves in (("surface_bias_std_m", False), ("floor_bias_std_m", True)):
        cfg = dataclasses.replace(exact, **{field: 0.02})
        r = residuals(cfg, open_world, hover(0.0, 0.0), 3)
        # The beams the mirror sends down to the floor; their range also holds the laser-to-mirror leg.
        deflected = r[:, : cfg.deflected_beams] - cfg.mirror_distance_m
        assert np.ptp(deflected) < 1e-12
        assert (abs(deflected[0, 0]) > 1e-4) == floor_moves


def test_glass_and_mirror_in_a_scan() -> None:
    # A mirror 2 m ahead square-on to the middle beam; the specular cone holds the central beams only.
    cfg = dataclasses.replace(FAN, noise_std_near_m=0.0, noise_std_far_m=0.0, specular_return_cos_min=math.cos(0.02))
    back = Prism.box(-8.0, -50.0, -7.0, 50.0, 0.0, 3.0, name="behind-the-vehicle")
    for material in ("mirror", "glass"):
        world = World(
            "m", (Prism.box(2.0, -50.0, 2.1, 50.0, 0.0, 3.0, material=material), back, *wall_world(6.0).prisms)
        )
        index = RaycastIndex.build(world)
        scan = Laser(cfg, index, np.random.default_rng(0)).scan(hover(0.0, 0.0))
        ang = scan.angles_rad()
        central = np.abs(ang) < 0.019
        assert np.allclose(scan.ranges_m[central], 2.0 / np.cos(ang[central]))  # the surface itself
        side = np.abs(ang) > 0.021
        if material == "glass":  # through the pane onto the wall at x = 6
            assert np.allclose(scan.ranges_m[side], 6.0 / np.cos(ang[side]))
        else:  # folded back past the vehicle onto the wall at x = -7: at the mirrored distance 2 + 9
            assert np.allclose(scan.ranges_m[side], (2.0 + 9.0) / np.cos(ang[side]))


def test_absorber_returns_nothing() -> None:
    cfg = dataclasses.replace(FAN, noise_std_near_m=0.0)
    index = RaycastIndex.build(wall_world(3.0, "absorber"))
    assert np.all(np.isinf(Laser(cfg, index, np.random.default_rng(0)).scan(hover(0.0, 0.0)).ranges_m))


def test_mixed_pixels_fall_between_the_two_surfaces_at_a_depth_edge() -> None:
    # A post covering the left half of the fan, 2 m out, in front of a wall at 6 m.
    world = World("edge", (Prism.box(2.0, 0.0, 2.2, 1.0, 0.0, 3.0, name="post"), *wall_world(6.0).prisms))
    base = dataclasses.replace(FAN, noise_std_near_m=0.0, noise_std_far_m=0.0)

    def between(p: float) -> np.ndarray:
        cfg = dataclasses.replace(base, mixed_pixel_probability=p, mixed_pixel_min_jump_m=0.5)
        r = residuals(cfg, world, hover(0.0, 0.0), 200)
        index = RaycastIndex.build(world)
        laser = Laser(cfg, index, np.random.default_rng(0))
        true = cast_rays(index, *laser.beam_rays_world(hover(0.0, 0.0)), cfg.range_max_m)
        k = int(np.argmax(np.abs(np.diff(true)) > 1.0))
        far = k if true[k] > true[k + 1] else k + 1  # the far beam next to the edge
        assert true[far] == pytest.approx(6.0, abs=0.01)
        return (true + r)[:, far]

    assert np.all(np.abs(between(0.0) - 6.0) < 0.01)
    mixed = between(1.0)
    assert np.all((mixed > 2.0) & (mixed < 6.02)) and np.std(mixed) > 0.5  # uniform between near and far
    half = between(0.5)
    assert 0.35 < np.mean(half < 5.9) < 0.65


def test_random_and_grazing_dropouts() -> None:
    cfg = dataclasses.replace(FAN, dropout_probability=0.2)
    r = residuals(cfg, wall_world(4.0), hover(0.0, 0.0), 200)
    assert np.mean(np.isinf(r)) == pytest.approx(0.2, abs=0.02)
    # Beams meeting a wall at more than 84 deg (|cos| < 0.1) return nothing; square-on ones all return.
    grazing = dataclasses.replace(FAN, dropout_grazing_cos_max=0.1)
    along = World("along", (Prism.box(0.0, 0.3, 60.0, 1.3, 0.0, 3.0),))  # a wall 0.3 m to the left, running ahead
    r = residuals(grazing, along, hover(0.0, 0.0), 1)[0]
    scan_true = cast_rays(
        RaycastIndex.build(along),
        *Laser(grazing, RaycastIndex.build(along), np.random.default_rng(0)).beam_rays_world(hover(0.0, 0.0)),
        30.0,
    )
    hits = np.isfinite(scan_true)
    assert hits.sum() > 20 and np.all(np.isinf(r[hits]))
    assert not np.any(np.isinf(residuals(grazing, wall_world(4.0), hover(0.0, 0.0), 1)))


def test_stamp_jitter_stays_within_its_bound_and_lost_scans_are_counted() -> None:
    cfg = dataclasses.replace(FAN, stamp_jitter_std_s=0.002)
    laser = Laser(cfg, RaycastIndex.build(wall_world(4.0)), np.random.default_rng(0), np.random.default_rng(1))
    j = np.array([laser.scan(hover(0.0, 0.0, stamp_s=10.0)).stamp_s - 10.0 for _ in range(2000)])
    assert np.max(np.abs(j)) <= 3 * 0.002 + 1e-12 and np.std(j) == pytest.approx(0.002, rel=0.1)
    with pytest.raises(ConfigError, match="stamp_jitter_std_s"):
        LaserConfig(stamp_jitter_std_s=0.01)  # 3 std past half a 40 Hz period: stamps could swap
    sim = dataclasses.replace(SimConfig(), laser=dataclasses.replace(LaserConfig(), scan_loss_probability=0.3))
    rec = _Recorder()
    res = simulate_flight(builtin_world("room"), sim, None, 3.0, seed=2, onboard=rec)
    assert res.scans + res.scans_lost == 120 and res.scans == len(rec.scans)
    assert res.scans_lost == pytest.approx(36, abs=15)
    # Jittered flight stamps move about their sweep starts, within the bound, and stay in order.
    sim = dataclasses.replace(SimConfig(), laser=dataclasses.replace(LaserConfig(), stamp_jitter_std_s=0.003))
    rec = _Recorder()
    simulate_flight(builtin_world("room"), sim, None, 3.0, seed=2, onboard=rec)
    stamps = np.array([s.stamp_s for s in rec.scans])
    nominal = np.arange(len(stamps)) / 40.0
    assert np.max(np.abs(stamps - nominal)) <= 0.009 + 0.0025 and np.all(np.diff(stamps) > 0)
    assert np.std(stamps - nominal) > 0.001


# --------------------------------------------------------------------------- people


def test_a_person_occludes_a_beam_while_on_its_path() -> None:
    # A person walks across the beam at 3 m, from y = -2 to y = 2 at 1 m/s, in front of a wall at 6 m.
    cfg = PeopleConfig(count=1, speed_mps=1.0, clearance_m=0.0)
    people = People(cfg, [np.array([[3.0, -2.0], [3.0, 2.0]])])
    laser_cfg = dataclasses.replace(FAN, beams=3, fov_rad=math.radians(0.2), angle_min_rad=-math.radians(0.1))
    laser = Laser(laser_cfg, RaycastIndex.build(wall_world(6.0)), np.random.default_rng(0), people=people)
    seen = []
    for t in np.arange(0.0, 4.01, 0.1):
        people.advance(float(t), np.array([0.0, 0.0]), 0.28)
        r = laser.scan(hover(0.0, 0.0, stamp_s=float(t))).ranges_m[1]
        y = people.positions_xy_m()[0, 1]
        on = abs(y) < 0.25 - 0.02
        off = abs(y) > 0.25 + 0.02
        if on:
            assert r == pytest.approx(3.0 - math.sqrt(0.25**2 - y**2), abs=0.05)
        if off:
            assert r == pytest.approx(6.0, abs=0.05)
        seen.append(on)
    assert 3 <= sum(seen) <= 6  # about 0.5 m of the 4 m walk at 1 m/s, sampled every 0.1 s
    # Back and forth: after 4 m the person turns back.
    people.advance(5.0, np.array([0.0, 0.0]), 0.28)
    assert people.positions_xy_m()[0, 1] == pytest.approx(1.0, abs=1e-9)


def test_people_back_away_from_the_vehicle_and_collide_with_it() -> None:
    people = People(PeopleConfig(count=1, speed_mps=1.0, clearance_m=0.5), [np.array([[0.0, 0.0], [10.0, 0.0]])])
    people.advance(0.0, np.array([2.0, 0.0]), 0.28)
    people.advance(1.0, np.array([2.0, 0.0]), 0.28)  # 1 m: still more than 0.25 + 0.28 + 0.5 away at the start
    assert people.positions_xy_m()[0, 0] == pytest.approx(1.0)
    people.advance(1.5, np.array([2.0, 0.0]), 0.28)  # now within the clearance: steps back, away from the vehicle
    assert people.positions_xy_m()[0, 0] == pytest.approx(0.5)
    people.advance(2.5, np.array([2.0, 0.0]), 0.28)  # clear again: walks on towards the vehicle
    assert people.positions_xy_m()[0, 0] == pytest.approx(1.5)
    assert people.collides(np.array([1.9, 0.0, 1.0]), 0.28, 0.075) == "person 0"
    assert people.collides(np.array([2.1, 0.0, 1.0]), 0.28, 0.075) is None
    assert people.collides(np.array([1.9, 0.0, 2.5]), 0.28, 0.075) is None  # over their head


def test_people_paths_are_clear_enclosed_far_from_the_start_and_seeded() -> None:
    world = builtin_world("hallways")
    index = RaycastIndex.build(world)
    cfg = PeopleConfig(count=4)
    start = world.start_xyz_yaw
    assert start is not None
    a = People.generate(cfg, index, (start[0], start[1]), np.random.default_rng(3))
    b = People.generate(cfg, index, (start[0], start[1]), np.random.default_rng(3))
    assert a.count == 4 and all(np.array_equal(p, q) for p, q in zip(a.paths_xy_m, b.paths_xy_m, strict=True))
    for path in a.paths_xy_m:
        for s in np.linspace(0.0, 1.0, 50):
            for k in range(len(path) - 1):
                p = path[k] + s * (path[k + 1] - path[k])
                assert collides(index, np.array([p[0], p[1], 0.875]), cfg.radius_m, 0.87) is None
                assert math.hypot(p[0] - start[0], p[1] - start[1]) >= cfg.min_start_distance_m
        length = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
        assert 0.5 <= length <= cfg.path_length_m + 1e-9


def test_people_in_a_flight_are_seen_by_the_laser() -> None:
    world = builtin_world("room")
    sim = dataclasses.replace(SimConfig(), people=PeopleConfig(count=2, min_start_distance_m=1.0))
    rec, ideal = _Recorder(), _Recorder()
    res = simulate_flight(world, sim, None, 2.0, seed=4, onboard=rec)
    simulate_flight(world, SimConfig(), None, 2.0, seed=4, onboard=ideal)
    assert len(res.people_paths_xy_m) == 2
    differ = [np.sum(np.abs(a.ranges_m - b.ranges_m) > 0.1) for a, b in zip(rec.scans, ideal.scans, strict=True)]
    assert max(differ) > 5  # some beams end on a person instead of the room


# --------------------------------------------------------------------------- IMU and gusts


def _imu_at_rest(cfg: ImuConfig, n: int, thrust_scale: float = 1.0) -> np.ndarray:
    imu = Imu(cfg, np.random.default_rng(0), 9.81, np.random.default_rng(1), hover_thrust_n=VCFG.mass_kg * 9.81)
    s = dataclasses.replace(hover(0.0, 0.0), thrust_n=thrust_scale * VCFG.mass_kg * 9.81)
    return np.array([np.concatenate([imu.sample(s).accel_mps2, imu.sample(s).gyro_radps]) for _ in range(n)])


def test_vibration_noise_grows_with_thrust() -> None:
    quiet = ImuConfig(accel_bias_initial_std_mps2=0.0, gyro_bias_initial_std_radps=0.0)
    cfg = dataclasses.replace(quiet, vibration_accel_std_mps2=0.5, vibration_gyro_std_radps=0.02)
    white_a = quiet.accel_noise_density_mps2_per_sqrt_hz * math.sqrt(quiet.rate_hz)
    for scale in (1.0, 2.0):
        x = _imu_at_rest(cfg, 4000, scale)
        assert np.std(x[:, 0]) == pytest.approx(math.hypot(white_a, 0.5 * scale), rel=0.06)
        assert np.std(x[:, 3]) == pytest.approx(0.02 * scale, rel=0.06)


def test_bias_jumps_arrive_at_their_rate() -> None:
    cfg = ImuConfig(
        accel_random_walk_mps3_per_sqrt_hz=0.0,
        gyro_random_walk_radps2_per_sqrt_hz=0.0,
        bias_jump_rate_per_s=2.0,
        accel_bias_jump_std_mps2=0.5,
        gyro_bias_jump_std_radps=0.05,
    )
    imu = Imu(cfg, np.random.default_rng(0), 9.81, np.random.default_rng(5))
    biases = []
    for _ in range(int(100 * cfg.rate_hz)):
        imu.sample(hover(0.0, 0.0))
        biases.append(imu.accel_bias_mps2)
    jumps = np.sum(np.any(np.diff(np.array(biases), axis=0) != 0.0, axis=1))
    assert jumps == pytest.approx(200, abs=45)  # Poisson(200): 3 std


def test_saturation_clips_each_axis() -> None:
    cfg = ImuConfig(accel_range_mps2=20.0, gyro_range_radps=1.0)
    imu = Imu(cfg, np.random.default_rng(0), 9.81, np.random.default_rng(1))
    s = dataclasses.replace(
        hover(0.0, 0.0), accel_world_mps2=np.array([50.0, -3.0, 0.0]), omega_body_radps=np.array([0.0, 4.0, -4.0])
    )
    x = imu.sample(s)
    assert (
        x.accel_mps2[0] == 20.0 and abs(x.accel_mps2[1] + 3.0) < 0.2 and x.accel_mps2[2] == pytest.approx(9.81, abs=0.3)
    )
    assert x.gyro_radps[1] == 1.0 and x.gyro_radps[2] == -1.0
    with pytest.raises(ConfigError, match="accel_range_mps2"):
        ImuConfig(accel_range_mps2=0.0)


def test_gusts_are_one_minus_cosine_pulses_at_their_rate() -> None:
    cfg = dataclasses.replace(VCFG, gust_rate_per_s=0.2, gust_peak_accel_mps2=1.0, gust_duration_s=1.0)
    v = Vehicle(cfg, hover(0.0, 0.0), np.random.default_rng(0), np.random.default_rng(9))
    g = []
    for _ in range(int(400 * cfg.rate_hz)):
        v.step(v.hover_command())
        g.append(np.hypot(*v.gust_accel_mps2))
    g = np.array(g)
    starts = np.sum((g[1:] > 0) & (g[:-1] == 0))
    assert starts == pytest.approx(80, abs=27)  # Poisson(400 s x 0.2 / s)
    assert g.max() <= 1.0 + 1e-12 and g.max() > 0.9
    assert np.mean(g > 0) == pytest.approx(starts * 1.0 / 400.0, rel=0.05)  # each lasts gust_duration_s
    # Off by default: no gust draws, nothing added.
    v0 = Vehicle(VCFG, hover(0.0, 0.0), np.random.default_rng(0))
    v0.step(v0.hover_command())
    assert v0.gust_accel_mps2 == (0.0, 0.0)


# --------------------------------------------------------------------------- world files and config


def test_world_file_material_round_trip(tmp_path: Path) -> None:
    w = World("g", (Prism.box(0, 0, 1, 1, 0, 2, name="pane", material="glass"), Prism.box(2, 0, 3, 1, 0, 2)))
    p = save_world_file(w, tmp_path / "g.yaml")
    assert "material: glass" in p.read_text() and p.read_text().count("material") == 1
    back = load_world_file(p).prisms
    assert [(q.name, q.material) for q in back] == [("pane", "glass"), ("", "opaque")]
    assert all(np.array_equal(q.footprint_xy_m, r.footprint_xy_m) for q, r in zip(back, w.prisms, strict=True))
    (tmp_path / "bad.yaml").write_text("prisms:\n  - {box: [0, 0, 1, 1], z: [0, 1], material: chrome}\n")
    with pytest.raises(Exception, match=r"prisms\[0\]: material: 'chrome' is not one of opaque, glass"):
        load_world_file(tmp_path / "bad.yaml")


def test_materials_rules_in_the_sim_config() -> None:
    cfg = build_config(overrides={"sim.materials": ["kind:cabinet=mirror", "corridor_n*=glass"]})
    assert cfg.sim.material_rules == (("kind:cabinet", "mirror"), ("corridor_n*", "glass"))
    for bad, match in ((["cabinet"], "expected 'PATTERN=MATERIAL'"), (["x=chrome"], "material must be one of")):
        with pytest.raises(ConfigError, match=match):
            build_config(overrides={"sim.materials": bad})
    with pytest.raises(ConfigError, match="expected a list of strings"):
        build_config(overrides={"sim.materials": [3]})
