"""Batch matching (hoverfly.scan_matching.batch): cropping, one-kernel tables and matches against their
step-by-step references, bit for bit."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from hoverfly.mapping.rbpf import default_laser_odometry_matcher, default_proposal_matcher
from hoverfly.scan_matching import _kernels
from hoverfly.scan_matching.batch import Query, crop_chains, crop_chains_reference, cropped_table, match_query
from hoverfly.scan_matching.likelihood import (
    build_likelihood_table_reference,
    chain_starts,
    rasterize_reference,
    table_from_points,
)
from hoverfly.scan_matching.matcher import match_table
from hoverfly.scan_matching.points import scan_points
from test_rbpf import _scan, _segments


def _world_scans(poses: np.ndarray, range_m: float = 12.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points of scans taken at ``poses`` in the test world, placed in the world, concatenated with their chain
    starts (computed in each sensor frame) and row offsets."""
    segs = _segments()
    cfg = default_proposal_matcher()
    pts, sts = [], []
    for i, pose in enumerate(poses):
        p = scan_points(_scan(pose, segs, float(i)), range_m)
        sts.append(chain_starts(p, cfg.contour_gap_m, cfg.contour_gap_ratio))
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pts.append(p @ np.array([[c, s], [-s, c]]) + pose[:2])
    off = np.concatenate([[0], np.cumsum([len(p) for p in pts])]).astype(np.int64)
    return np.concatenate(pts), np.concatenate(sts), off


def test_crop_chains_matches_its_reference() -> None:
    rng = np.random.default_rng(4)
    poses = np.array([[-4.0, -4.0, 0.1], [-3.5, -4.1, 0.15], [-3.0, -4.0, 0.3]])
    pts, starts, off = _world_scans(poses)
    for _ in range(10):
        lo = rng.uniform(-7.0, 0.0, 2)
        box = (float(lo[0]), float(lo[1]), float(lo[0] + rng.uniform(1.0, 8.0)), float(lo[1] + rng.uniform(1.0, 8.0)))
        a, sa = crop_chains(pts, starts, off, box)
        b, sb = crop_chains_reference(pts, starts, off, box)
        assert np.array_equal(a, b) and np.array_equal(sa, sb)
        inside = (a[:, 0] >= box[0]) & (a[:, 0] <= box[2]) & (a[:, 1] >= box[1]) & (a[:, 1] <= box[3])
        assert inside.all() and (a.shape[0] == 0 or sa[0])
    with pytest.raises(ValueError, match="offsets must rise"):
        crop_chains(pts, starts, [0, 5], (0.0, 0.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="starts must have shape"):
        crop_chains(pts, starts[:-1], off, (0.0, 0.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="pts must have shape"):
        crop_chains_reference(pts[:, :1], starts, off, (0.0, 0.0, 1.0, 1.0))


def test_table_from_points_is_build_likelihood_table_bit_for_bit() -> None:
    """The one-kernel table (proposal: 3 full-resolution max-tables; laser odometry: 6 levels, strided ones
    included) equals the step-by-step reference, array for array."""
    poses = np.array([[-4.0, -4.0, 0.1], [-3.4, -4.1, 0.2], [-2.9, -3.9, 0.35]])
    exhaustive = dataclasses.replace(default_proposal_matcher(), strategy="exhaustive")
    for cfg, box in (
        (default_proposal_matcher(), (-6.0, -6.0, 1.0, 0.5)),
        (default_laser_odometry_matcher(), None),
        (exhaustive, None),
    ):
        pts, starts, off = _world_scans(poses, cfg.range_max_m)
        if box is not None:
            pts, starts = crop_chains(pts, starts, off, box)
        ours = table_from_points(pts, starts, cfg)
        ref = build_likelihood_table_reference([pts], cfg, starts=[starts])
        for name in ("origin_xy_m", "resolution_m", "cells_per_step", "n_points", "sigma_m", "score_floor"):
            assert getattr(ours, name) == getattr(ref, name), name
        for name in ("pyramid", "level_offsets", "level_shapes", "level_shifts"):
            a, b = getattr(ours, name), getattr(ref, name)
            assert a.dtype == b.dtype and np.array_equal(a, b), name
        oi, ri = ours.index, ref.index
        assert (oi.origin_xy_m, oi.shape, oi.bucket_m, oi.pad_m) == (ri.origin_xy_m, ri.shape, ri.bucket_m, ri.pad_m)
        for name in ("segments", "offsets", "ids", "packed"):
            a, b = getattr(oi, name), getattr(ri, name)
            assert a.dtype == b.dtype and np.array_equal(a, b), name
    with pytest.raises(ValueError, match="table_from_points: the reference has no points"):
        table_from_points(np.zeros((0, 2)), np.zeros(0, dtype=bool), default_proposal_matcher())
    assert cropped_table(pts, starts, off, (50.0, 50.0, 51.0, 51.0), default_proposal_matcher()) is None


def test_rasterize_matches_the_reference() -> None:
    """The (vectorized) rasterizer of the tables equals the plain-numpy reference: short and long segments,
    axis-aligned ones and single points."""
    rng = np.random.default_rng(7)
    for k in range(12):
        segs = rng.uniform(0.0, 3.0, size=(int(rng.integers(1, 25)), 4))
        segs[::4, 2:] = segs[::4, :2] + rng.normal(0.0, 0.1, size=segs[::4, :2].shape)
        segs[1::5, 2] = segs[1::5, 0]
        segs[2::5, 3] = segs[2::5, 1]
        segs[3::6, 2:] = segs[3::6, :2]
        res, dsat = (0.05, 0.15) if k % 2 else (0.02, 0.1)
        shape = (int(3.4 / res), int(3.2 / res))
        ours = np.empty(shape, dtype=np.uint8)
        _kernels.rasterize(segs, ours, -0.2, -0.1, res, dsat, 255)
        assert np.array_equal(ours, rasterize_reference(segs, shape, (-0.2, -0.1), res, dsat))
        assert ours.max() > 200  # a non-trivial table (cell centres near the segments)


def test_match_query_is_match_table_bit_for_bit() -> None:
    """Matches around offset predictions, in the proposal's narrow and loop windows and in a place the scan was
    not taken (a low-score failure), give the same results as match_table, field for field."""
    segs = _segments()
    poses = np.array([[-4.0, -4.0, 0.1], [-3.4, -4.1, 0.2], [-2.9, -3.9, 0.35]])
    pts, starts, _ = _world_scans(poses)
    pc = default_proposal_matcher()
    table = table_from_points(pts, starts, pc)
    truth = np.array([-2.5, -3.95, 0.4])
    q = scan_points(_scan(truth, segs, 9.0), pc.range_max_m)
    query = Query.from_points(q, pc)
    cases = [
        (truth + np.array([0.05, -0.04, 0.02]), dataclasses.replace(pc, window_xy_m=0.12, window_theta_rad=0.06)),
        (truth + np.array([-0.3, 0.2, -0.1]), dataclasses.replace(pc, window_xy_m=1.0, window_theta_rad=0.17)),
        (np.array([3.0, 3.0, 2.0]), pc),
        (truth, dataclasses.replace(pc, window_xy_m=0.03, window_theta_rad=0.03, cov_max_extent_m=0.6)),
    ]
    for (center, cfg), near in itertools.product(cases, (math.inf, 3.0)):
        a = match_query(table, query, center, cfg, inlier_range_m=near)
        b = match_table(table, q, center, cfg, inlier_range_m=near)
        for name in ("pose_xyt", "grid_pose_xyt", "covariance"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        for name in (
            "score_per_point",
            "n_points",
            "ok",
            "failure",
            "failure_detail",
            "candidates",
            "evaluated",
            "inlier_fraction",
        ):
            assert getattr(a, name) == getattr(b, name), name
        assert a.score == b.score or (math.isnan(a.score) and math.isnan(b.score))
    assert match_query(table, query, cases[0][0], cases[0][1]).ok
    assert not match_query(table, query, cases[2][0], cases[2][1]).ok
    with pytest.raises(
        ValueError, match=r"match_query: the query was thinned to 0\.1 m, cfg\.point_min_spacing_m is 0\.2"
    ):
        match_query(table, query, truth, dataclasses.replace(pc, point_min_spacing_m=0.2))
