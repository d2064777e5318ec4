"""Laser height from the mirror-deflected beams (hoverfly.estimation.height)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hoverfly.estimation.height import HeightConfig, beam_heights_m, height_from_scan
from hoverfly.messages import LaserScan
from hoverfly.sim.config import LaserConfig, RaycastConfig
from hoverfly.sim.sensors import Laser
from hoverfly.sim.vehicle import VehicleState
from hoverfly.transform import rot_from_rpy
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world
from hoverfly.world.model import Prism, World
from hoverfly.world.raycast import RaycastIndex

LCFG = LaserConfig()
ND = LCFG.deflected_beams


def analytic_scan(
    height_m: float, roll: float, pitch: float, surface_z_m: np.ndarray | None = None, cfg: LaserConfig = LCFG
) -> LaserScan:
    """A scan whose deflected beams hit horizontal surfaces at z = surface_z_m[i] (default the floor, 0)
    from a body at height_m with roll/pitch; planar beams read +inf."""
    n = cfg.beams
    R = rot_from_rpy(roll, pitch, 0.7)
    ang = cfg.angle_min_rad + cfg.angle_increment_rad * np.arange(ND)
    off = np.asarray(cfg.offset_body_m)
    m_body = off + cfg.mirror_distance_m * np.column_stack([np.cos(ang), np.sin(ang), np.zeros(ND)])
    z_mirror = height_m + m_body @ R[2]
    surf = np.zeros(ND) if surface_z_m is None else surface_z_m
    d = (z_mirror - surf) / R[2, 2]
    ranges = np.full(n, np.inf)
    ranges[:ND] = cfg.mirror_distance_m + d
    mask = np.zeros(n, dtype=bool)
    mask[:ND] = True
    return LaserScan(1.5, cfg.angle_min_rad, cfg.angle_increment_rad, cfg.range_min_m, cfg.range_max_m, ranges, mask)


@pytest.mark.parametrize(("roll", "pitch"), [(0.0, 0.0), (0.2, -0.15), (-0.3, 0.25)])
def test_exact_height_level_and_tilted(roll: float, pitch: float) -> None:
    m = height_from_scan(analytic_scan(1.234, roll, pitch), roll, pitch, LCFG)
    assert m is not None
    assert m.height_m == pytest.approx(1.234, abs=1e-12)
    assert (m.n_used, m.n_rejected) == (ND, 0)
    assert m.stamp_s == 1.5
    # Ignoring the tilt would read the slant range: wrong by centimetres at these angles.
    if roll or pitch:
        level = height_from_scan(analytic_scan(1.234, roll, pitch), 0.0, 0.0, LCFG)
        assert level is not None and abs(level.height_m - 1.234) > 0.01


def test_variance_shrinks_with_beams_and_grows_with_tilt() -> None:
    level = height_from_scan(analytic_scan(1.0, 0.0, 0.0), 0.0, 0.0, LCFG)
    tilted = height_from_scan(analytic_scan(1.0, 0.3, 0.0), 0.3, 0.0, LCFG)
    assert level is not None and tilted is not None
    cfg = HeightConfig()
    assert level.var_m2 >= cfg.range_noise_std_m**2 / ND
    assert level.var_m2 < 2.0 * cfg.range_noise_std_m**2 / ND
    assert tilted.var_m2 > level.var_m2


def test_a_desk_under_part_of_the_beams_is_rejected() -> None:
    surf = np.zeros(ND)
    surf[:7] = 0.74
    m = height_from_scan(analytic_scan(1.1, 0.1, 0.05, surf), 0.1, 0.05, LCFG)
    assert m is not None
    assert m.height_m == pytest.approx(1.1, abs=1e-12)
    assert (m.n_used, m.n_rejected) == (ND - 7, 7)


def test_a_desk_under_most_beams_gives_the_height_above_the_desk() -> None:
    # The majority surface wins; the EKF's gate rejects such a jump (tests/test_estimation_ekf.py).
    surf = np.full(ND, 0.74)
    surf[:6] = 0.0
    m = height_from_scan(analytic_scan(1.1, 0.0, 0.0, surf), 0.0, 0.0, LCFG)
    assert m is not None
    assert m.height_m == pytest.approx(1.1 - 0.74, abs=1e-12)
    assert m.n_rejected == 6


def test_no_valid_beam_or_too_few_agreeing_gives_none() -> None:
    s = analytic_scan(1.0, 0.0, 0.0)
    r = s.ranges_m.copy()
    r[:ND] = np.inf
    assert height_from_scan(dataclasses.replace(s, ranges_m=r), 0.0, 0.0, LCFG) is None
    r[:ND] = LCFG.mirror_distance_m * 0.5  # shorter than the mirror leg: not a floor return
    assert height_from_scan(dataclasses.replace(s, ranges_m=r), 0.0, 0.0, LCFG) is None
    # Two good beams, everything else scattered: fewer than min_beams agree with the median.
    r = s.ranges_m.copy()
    r[2:ND] = np.linspace(1.5, 9.0, ND - 2)
    assert height_from_scan(dataclasses.replace(s, ranges_m=r), 0.0, 0.0, LCFG, HeightConfig(min_beams=5)) is None
    # No deflected beams at all.
    no_mirror = dataclasses.replace(s, deflected_mask=np.zeros(s.n_beams, dtype=bool))
    assert height_from_scan(no_mirror, 0.0, 0.0, LCFG) is None


def _scan_at(index: RaycastIndex, pos: list[float], rpy: list[float], seed: int, cfg: LaserConfig = LCFG) -> LaserScan:
    st = VehicleState(np.array(pos), np.zeros(3), np.array(rpy), np.zeros(3), np.zeros(3), 7.0, 0.0)
    return Laser(cfg, index, np.random.default_rng(seed)).scan(st)


@pytest.mark.parametrize(("roll", "pitch"), [(0.0, 0.0), (0.15, -0.2)])
def test_simulated_laser_height_in_room(roll: float, pitch: float) -> None:
    world = builtin_world("room")
    index = RaycastIndex.build(world, RaycastConfig())
    errs = []
    for seed in range(8):
        m = height_from_scan(_scan_at(index, [4.0, 3.0, 1.05], [roll, pitch, 0.4], seed), roll, pitch, LCFG)
        assert m is not None and m.n_used >= ND - 2
        errs.append(m.height_m - 1.05)
    e = np.array(errs)
    # 20 beams of 1 cm noise: a few millimetres per scan, no bias.
    assert np.max(np.abs(e)) < 0.012
    assert abs(e.mean()) < 0.006


def test_simulated_laser_over_a_desk_edge() -> None:
    # A desk whose edge runs between the feet of beams 6 and 7: beams 0-6 land on the desk top.
    ang = LCFG.angle_min_rad + LCFG.angle_increment_rad * np.arange(ND)
    foot_x = LCFG.mirror_distance_m * np.cos(ang)  # relative to the body, level flight, yaw 0
    assert np.all(np.diff(foot_x) > 0)
    px = 2.0
    edge = px + 0.5 * (foot_x[6] + foot_x[7])
    desk = Prism.box(edge - 1.0, 1.0, edge, 3.0, 0.0, 0.74, "desk", "desk")
    world = World("desk-edge", (desk,), floor_z_m=0.0, ceiling_z_m=3.0)
    index = RaycastIndex.build(world, RaycastConfig())
    exact = dataclasses.replace(LCFG, noise_std_near_m=0.0, noise_std_far_m=0.0)
    scan = _scan_at(index, [px, 2.0, 1.2], [0.0, 0.0, 0.0], 0, exact)
    h, _ = beam_heights_m(scan, 0.0, 0.0, exact)
    assert np.allclose(h[:7], 1.2 - 0.74, atol=1e-9) and np.allclose(h[7:], 1.2, atol=1e-9)
    m = height_from_scan(scan, 0.0, 0.0, exact)
    assert m is not None
    assert m.height_m == pytest.approx(1.2, abs=1e-9)
    assert m.n_rejected == 7


def test_bad_inputs_raise() -> None:
    s = analytic_scan(1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"roll_rad must be a finite angle"):
        height_from_scan(s, math.nan, 0.0, LCFG)
    with pytest.raises(ValueError, match=r"pitch_rad = 1.3: must be in \(-1.2, 1.2\)"):
        height_from_scan(s, 0.0, 1.3, LCFG)
    with pytest.raises(ValueError, match=r"expected a LaserScan"):
        height_from_scan("scan", 0.0, 0.0, LCFG)  # type: ignore[arg-type]
    bad = dataclasses.replace(s, deflected_mask=np.zeros(5, dtype=bool))
    with pytest.raises(ValueError, match=r"must be equal 1-D shapes"):
        height_from_scan(bad, 0.0, 0.0, LCFG)


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ConfigError, match=r"HeightConfig.range_noise_std_m = -0.1: must be a number in \[0.0, 1.0\]"):
        HeightConfig(range_noise_std_m=-0.1)
    with pytest.raises(ConfigError, match=r"HeightConfig.outlier_threshold_m = 0.0: must be > 0"):
        HeightConfig(outlier_threshold_m=0.0)
    with pytest.raises(ConfigError, match=r"HeightConfig.min_beams = 0: must be an integer >= 1"):
        HeightConfig(min_beams=0)
    assert HeightConfig().min_beams == 3
