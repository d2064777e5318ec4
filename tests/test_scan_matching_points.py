"""Scan points (hoverfly.scan_matching.points): beam geometry, invalid beams, levelling, de-skew, thinning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.messages import LaserScan
from hoverfly.scan_matching.points import (
    beam_points,
    beam_points_reference,
    scan_points,
    thin_points,
    thin_points_reference,
)


@pytest.mark.parametrize(
    ("beams", "fov_deg"),
    [(1081, 270.0), (180, 180.0), (361, 180.0), (681, 240.0)],
)
def test_every_scan_geometry_gives_points_at_the_beam_angles(beams: int, fov_deg: float) -> None:
    fov = math.radians(fov_deg)
    inc = fov / (beams - 1)
    r = np.linspace(1.0, 5.0, beams)
    p = beam_points(r, -fov / 2, inc, 0.0, 30.0)
    assert p.shape == (beams, 2)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), r, atol=1e-12)
    np.testing.assert_allclose(np.arctan2(p[:, 1], p[:, 0]), -fov / 2 + inc * np.arange(beams), atol=1e-12)


def test_invalid_and_deflected_beams_are_dropped() -> None:
    r = np.array([1.0, np.inf, np.nan, 0.0, 0.05, 29.8, 30.0, 12.0, 2.0, 3.0])
    mask = np.zeros(10, dtype=bool)
    mask[9] = True
    p = beam_points(r, 0.0, 0.1, 0.1, 30.0, deflected_mask=mask, clip_range_max_m=10.0)
    # kept: 1.0 (beam 0) and 2.0 (beam 8); 12.0 is beyond the clip, 29.8 beyond 0.99 * range_max
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), [1.0, 2.0])
    np.testing.assert_allclose(np.arctan2(p[:, 1], p[:, 0]), [0.0, 0.8])


def test_scan_points_reads_a_laser_scan() -> None:
    n = 11
    scan = LaserScan(0.0, -0.5, 0.1, 0.1, 30.0, np.full(n, 2.0), np.arange(n) < 2)
    p = scan_points(scan)
    assert p.shape == (n - 2, 2)
    np.testing.assert_allclose(np.arctan2(p[0, 1], p[0, 0]), -0.3)


def test_levelling_projects_tilted_beams_onto_the_horizontal() -> None:
    # A beam along body x with the nose pitched down by 0.2 rad travels r cos(0.2) horizontally; along y, roll.
    r = np.array([3.0, 3.0])
    p = beam_points(r, 0.0, math.pi / 2, 0.0, 30.0, pitch_rad=0.2, roll_rad=0.3)
    np.testing.assert_allclose(p[0], [3.0 * math.cos(0.2), 0.0], atol=1e-12)
    np.testing.assert_allclose(p[1, 1], 3.0 * math.cos(0.3), atol=1e-12)


def test_deskew_moves_each_point_by_the_motion_since_the_first_beam() -> None:
    r = np.full(5, 2.0)
    dt = 0.01
    flat = beam_points(r, 0.0, 0.2, 0.0, 30.0)
    moved = beam_points(r, 0.0, 0.2, 0.0, 30.0, time_increment_s=dt, twist_xyt_per_s=[1.0, -0.5, 0.0])
    np.testing.assert_allclose(moved - flat, np.outer(dt * np.arange(5), [1.0, -0.5]), atol=1e-12)
    turned = beam_points(r, 0.0, 0.2, 0.0, 30.0, time_increment_s=dt, twist_xyt_per_s=[0.0, 0.0, 2.0])
    np.testing.assert_allclose(np.arctan2(turned[:, 1], turned[:, 0]), 0.2 * np.arange(5) + 2.0 * dt * np.arange(5))


def test_thinning_matches_its_reference_and_keeps_the_spacing() -> None:
    rng = np.random.default_rng(0)
    p = np.cumsum(rng.normal(0.0, 0.03, (500, 2)), axis=0)
    for spacing in (0.0, 0.02, 0.05, 0.2):
        a = thin_points(p, spacing)
        np.testing.assert_array_equal(a, thin_points_reference(p, spacing))
        if spacing:
            assert np.all(np.hypot(*np.diff(a, axis=0).T) >= spacing)
    assert thin_points(np.zeros((0, 2)), 0.1).shape == (0, 2)


def test_bad_inputs_say_what_is_wrong() -> None:
    with pytest.raises(ValueError, match="ranges_m must be 1-D"):
        beam_points(np.ones((2, 2)), 0.0, 0.1, 0.0, 30.0)
    with pytest.raises(ValueError, match="deflected_mask has shape"):
        beam_points(np.ones(3), 0.0, 0.1, 0.0, 30.0, deflected_mask=np.zeros(2, dtype=bool))
    with pytest.raises(ValueError, match=r"range_max_m = 0\.0"):
        beam_points(np.ones(3), 0.0, 0.1, 0.0, 0.0)
    with pytest.raises(ValueError, match="angle_min_rad = nan"):
        beam_points(np.ones(3), math.nan, 0.1, 0.0, 30.0)
    with pytest.raises(ValueError, match="max_range_fraction"):
        beam_points(np.ones(3), 0.0, 0.1, 0.0, 30.0, max_range_fraction=1.5)
    with pytest.raises(ValueError, match="clip_range_max_m"):
        beam_points(np.ones(3), 0.0, 0.1, 0.0, 30.0, clip_range_max_m=-1.0)
    with pytest.raises(ValueError, match="twist_xyt_per_s must be 3 finite"):
        beam_points(np.ones(3), 0.0, 0.1, 0.0, 30.0, time_increment_s=0.1, twist_xyt_per_s=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"points must have shape \(N, 2\)"):
        thin_points(np.ones((3, 3)), 0.1)
    with pytest.raises(ValueError, match="NaN or inf"):
        thin_points(np.array([[0.0, np.nan]]), 0.1)
    with pytest.raises(ValueError, match="min_spacing_m = -1"):
        thin_points(np.zeros((2, 2)), -1.0)


def test_beam_points_kernel_equals_its_numpy_reference() -> None:
    rng = np.random.default_rng(4)
    for k in range(6):
        n = int(rng.integers(1, 400))
        r = rng.uniform(-1.0, 35.0, n)
        r[rng.random(n) < 0.1] = np.inf
        r[rng.random(n) < 0.05] = np.nan
        mask = rng.random(n) < 0.1
        kw = dict(
            deflected_mask=mask if k % 2 else None,
            clip_range_max_m=[math.inf, 20.0][k % 2],
            roll_rad=float(rng.normal(0.0, 0.1)) if k > 1 else 0.0,
            pitch_rad=float(rng.normal(0.0, 0.1)) if k > 1 else 0.0,
            time_increment_s=1e-4 if k > 2 else 0.0,
            twist_xyt_per_s=rng.normal(0.0, 1.0, 3) if k > 3 else None,
        )
        got = beam_points(r, -2.3, 0.01, 0.1, 30.0, **kw)  # type: ignore[arg-type]
        want = beam_points_reference(r, -2.3, 0.01, 0.1, 30.0, **kw)  # type: ignore[arg-type]
        assert got.shape == want.shape and got.shape[0] > 0
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
