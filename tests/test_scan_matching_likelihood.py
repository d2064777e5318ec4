"""Olson likelihood tables (hoverfly.scan_matching.likelihood): contours, rasterization, max-table pyramid."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import hoverfly.scan_matching.likelihood as lk
from hoverfly.scan_matching import _kernels
from hoverfly.scan_matching.config import MatchConfig
from hoverfly.scan_matching.likelihood import (
    QMAX,
    build_likelihood_table,
    build_likelihood_table_reference,
    chain_starts,
    contour_segments,
    contour_segments_reference,
    pool_reference,
    pool_strided_reference,
    rasterize_reference,
)

CFG = MatchConfig()


def wiggly_scans(rng: np.random.Generator, n_scans: int = 2) -> list[np.ndarray]:
    """Ordered points along noisy polylines with occasional jumps (depth discontinuities)."""
    scans = []
    for _ in range(n_scans):
        steps = rng.normal(0.0, 0.02, (300, 2)) + np.array([0.03, 0.0])
        jumps = rng.random(300) < 0.03
        steps[jumps] += rng.normal(0.0, 1.0, (int(jumps.sum()), 2))
        scans.append(np.cumsum(steps, axis=0) + rng.normal(0.0, 3.0, 2))
    return scans


def test_contours_match_the_recursive_reference() -> None:
    rng = np.random.default_rng(1)
    for seed in range(4):
        scans = wiggly_scans(np.random.default_rng(seed), 3)
        for gap, tol, ratio in ((0.25, 0.01, 0.0), (0.1, 0.0, 10.0), (1.0, 0.05, 3.0)):
            a = contour_segments(scans, gap, tol, ratio)
            b = contour_segments_reference(scans, gap, tol, ratio)
            np.testing.assert_array_equal(a, b)
    single = rng.normal(size=(1, 2))
    np.testing.assert_array_equal(contour_segments(single, 0.25, 0.01), np.hstack([single, single]))


def test_contours_never_join_two_scans_or_a_gap() -> None:
    a = np.column_stack([np.linspace(0.0, 1.0, 11), np.zeros(11)])
    b = a + np.array([1.05, 0.0])  # closer than the gap to a's last point, but another scan
    segs = contour_segments([a, b], 0.25, 0.001)
    assert segs.shape == (2, 4)  # each straight run simplifies to one segment
    np.testing.assert_allclose(segs[0], [0.0, 0.0, 1.0, 0.0])
    gap = np.vstack([a, a[-1] + [[0.5, 0.0]]])
    assert contour_segments(gap, 0.25, 0.001).shape == (2, 4)  # the far point stands alone


def test_grazing_walls_stay_one_contour_but_depth_jumps_break_it() -> None:
    # Beams 0.25° apart hit a wall y = 1 down a corridor at 7-20° incidence: hits 4-40 cm apart, one surface.
    a = np.radians(np.arange(7.0, 20.0, 0.25))
    wall = np.column_stack([1.0 / np.tan(a), np.ones_like(a)])
    assert chain_starts(wall, 0.25, 10.0).sum() == 1
    assert chain_starts(wall, 0.25, 0.0).sum() > 1
    # A chair at 2 m in front of a wall at 5 m: the jump is hundreds of beam spacings.
    b = np.radians(np.arange(0.0, 2.0, 0.25))
    jump = np.vstack(
        [2.0 * np.column_stack([np.cos(b), np.sin(b)]), 5.0 * np.column_stack([np.cos(b + 0.035), np.sin(b + 0.035)])]
    )
    np.testing.assert_array_equal(np.flatnonzero(chain_starts(jump, 0.25, 10.0)), [0, len(b)])
    with pytest.raises(ValueError, match="must be >= 0"):
        chain_starts(jump, 0.25, -1.0)
    with pytest.raises(ValueError, match="chain-start mask 0 has shape"):
        contour_segments([jump], 0.25, 0.01, starts=[np.ones(3, dtype=bool)])


def test_rasterizer_matches_the_numpy_reference() -> None:
    rng = np.random.default_rng(2)
    segs = np.vstack(
        [
            rng.uniform(0.0, 1.5, (40, 4)),
            [[0.3, 0.3, 0.3, 0.3], [0.1, 0.7, 1.2, 0.7], [0.9, 0.1, 0.9, 1.4]],  # a point, along y, along x
        ]
    )
    for res, dsat in ((0.0075, 0.09), (0.02, 0.15), (0.05, 0.05)):
        n = math.ceil(1.8 / res)
        t = np.empty((n, n + 3), dtype=np.uint8)
        _kernels.rasterize(segs, t, -0.1, -0.15, res, dsat, QMAX)
        np.testing.assert_array_equal(t, rasterize_reference(segs, t.shape, (-0.1, -0.15), res, dsat))


def test_pooling_kernels_match_their_references() -> None:
    rng = np.random.default_rng(3)
    for h, w in ((1, 1), (7, 4), (50, 77)):
        src = rng.integers(0, 256, (h, w)).astype(np.uint8)
        for shift in (1, 2, 8, 100):
            out = np.empty_like(src)
            _kernels.pool(src, shift, out)
            np.testing.assert_array_equal(out, pool_reference(src, shift))
        for c in (1, 8, 16):
            out = np.empty(((h + 1) // 2, (w + 1) // 2), dtype=np.uint8)
            _kernels.pool_strided(src, c, out)
            np.testing.assert_array_equal(out, pool_strided_reference(src, c))


@pytest.mark.parametrize("cells_per_step", [1, 2])
def test_every_pyramid_level_bounds_every_candidate_of_its_blocks(cells_per_step: int) -> None:
    cfg = dataclasses.replace(CFG, table_resolution_m=0.01, step_xy_m=0.01 * cells_per_step)
    scans = wiggly_scans(np.random.default_rng(4), 2)
    table = build_likelihood_table(scans, cfg)
    t0 = table.table.astype(np.int64)
    h, w = t0.shape
    m = cells_per_step
    rng = np.random.default_rng(5)
    for k in range(1, table.n_coarse_levels + 1):
        lev = table.level(k).astype(np.int64)
        sh = int(table.level_shifts[k])
        n = 1 << k
        for u, v in rng.integers(-3, max(h, w), (300, 2)):
            if u < 0 or v < 0 or u >= h or v >= w:
                continue
            block = [t0[a, b] for a in range(u, u + n * m, m) for b in range(v, v + n * m, m) if a < h and b < w]
            assert lev[u >> sh, v >> sh] >= max(block), (k, u, v)
        # A block whose corner lies outside the table (a lookup that reads 0) covers no content: the margin.
        for u in range(-(n * m + (1 << sh)), 0):
            assert t0[: max(0, u + n * m), :].max(initial=0) == 0
    assert table.level_shapes[-1, 0] < h  # the top levels are stored at a stride


def test_table_values_follow_the_distance_to_the_contour() -> None:
    wall = np.column_stack([np.linspace(-2.0, 2.0, 401), np.zeros(401)])
    table = build_likelihood_table(wall, CFG)
    dsat = table.saturation_m
    assert dsat == pytest.approx(-CFG.sigma_m * math.log(CFG.score_floor))
    for d in (0.0, 0.01, 0.03, 0.06):
        v = int(table.value_at([[0.3, d]])[0])
        expect = QMAX * (1.0 - d / dsat)
        assert abs(v - expect) <= QMAX * (0.75 * CFG.table_resolution_m) / dsat + 1
    assert table.value_at([[0.3, dsat + 0.02], [100.0, 100.0]]).tolist() == [0, 0]
    # log-likelihood in nats: 0 on the contours, n ln(floor) at the floor.
    assert table.log_likelihood_nats(QMAX * 10, 10) == pytest.approx(0.0)
    assert table.log_likelihood_nats(0, 10) == pytest.approx(10 * math.log(CFG.score_floor))


def test_segment_index_finds_the_nearest_contour_within_its_pad() -> None:
    scans = wiggly_scans(np.random.default_rng(6), 2)
    table = build_likelihood_table(scans, CFG)
    segs = table.index.segments
    q = np.concatenate(scans)[::7] + np.random.default_rng(7).normal(0.0, 0.04, (1, 2))
    d, _ = table.index.nearest(q)
    a, dv = segs[:, :2], segs[:, 2:] - segs[:, :2]
    l2 = np.maximum(np.sum(dv * dv, axis=1), 1e-300)
    t = np.clip(np.einsum("ksd,sd->ks", q[:, None] - a[None], dv) / l2, 0.0, 1.0)
    brute = np.linalg.norm(q[:, None] - (a[None] + t[:, :, None] * dv[None]), axis=2).min(axis=1)
    near = brute < table.index.pad_m
    np.testing.assert_allclose(d[near], brute[near], atol=1e-12)
    assert np.all(np.isinf(d[~near]))


def test_bad_references_say_what_is_wrong(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="has no points"):
        build_likelihood_table(np.zeros((0, 2)), CFG)
    with pytest.raises(ValueError, match=r"reference scan 1 must have shape \(M, 2\)"):
        build_likelihood_table([np.zeros((3, 2)), np.zeros((3, 3))], CFG)
    with pytest.raises(ValueError, match="reference scan 0 contains NaN"):
        build_likelihood_table(np.array([[0.0, np.nan]]), CFG)
    with pytest.raises(ValueError, match="coarse_levels = 13"):
        build_likelihood_table(np.zeros((3, 2)), CFG, coarse_levels=13)
    with pytest.raises(ValueError, match="contour_tolerance_m"):
        contour_segments(np.zeros((3, 2)), 0.25, -1.0)
    monkeypatch.setattr(lk, "MAX_TABLE_CELLS", 1000)
    with pytest.raises(ValueError, match=r"lower MatchConfig\.range_max_m or raise table_resolution_m"):
        build_likelihood_table(np.array([[0.0, 0.0], [5.0, 5.0]]), CFG)


@pytest.mark.parametrize("levels", [0, 3, 6])
def test_the_one_kernel_table_equals_the_step_by_step_reference(levels: int) -> None:
    cfg = dataclasses.replace(CFG, table_resolution_m=0.01, step_xy_m=0.02)
    scans = wiggly_scans(np.random.default_rng(6), 3)
    for starts in (None, [chain_starts(sc, cfg.contour_gap_m) for sc in scans]):
        ours = build_likelihood_table(scans, cfg, coarse_levels=levels, starts=starts)
        ref = build_likelihood_table_reference(scans, cfg, coarse_levels=levels, starts=starts)
        assert ours.origin_xy_m == ref.origin_xy_m and ours.n_points == ref.n_points
        for name in ("pyramid", "level_offsets", "level_shapes", "level_shifts"):
            assert np.array_equal(getattr(ours, name), getattr(ref, name)), name
        for name in ("segments", "offsets", "ids", "packed"):
            assert np.array_equal(getattr(ours.index, name), getattr(ref.index, name)), name
        assert ours.index.shape == ref.index.shape and ours.index.origin_xy_m == ref.index.origin_xy_m
