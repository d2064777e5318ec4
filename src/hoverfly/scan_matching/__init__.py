"""Laser scan matching after Olson: likelihood tables, exhaustive and multi-resolution search, covariance.

Paper §5.1; Olson, "Real-time correlative scan matching", ICRA 2009.  Public API:
:class:`ScanMatcher` (laser odometry), :func:`match` / :func:`match_table` (one pair),
the parts they use (:func:`scan_points`, :func:`build_likelihood_table`,
:func:`search_exhaustive`, :func:`search_multires`, :func:`estimate_covariance`) and
:func:`wide_window_config` / :func:`wide_window_odometry` (a preset for logs with large motion between
scans).  :class:`MatchConfig` configures one match, :class:`OdometryConfig` the laser odometry around it;
:class:`MatchFailure` says why a match failed.

Only the configs are imported with the package (the root config needs them); the rest, which loads
numba, on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from hoverfly.messages import MatchFailure
from hoverfly.scan_matching.config import MatchConfig, OdometryConfig

if TYPE_CHECKING:
    from hoverfly.scan_matching.covariance import CovarianceEstimate, estimate_covariance, likelihood_moments
    from hoverfly.scan_matching.likelihood import (
        QMAX,
        LikelihoodTable,
        SegmentIndex,
        build_likelihood_table,
        chain_starts,
        contour_segments,
    )
    from hoverfly.scan_matching.matcher import (
        MatchResult,
        ScanMatcher,
        match,
        match_table,
        wide_window_config,
        wide_window_odometry,
    )
    from hoverfly.scan_matching.points import beam_points, scan_points, thin_points
    from hoverfly.scan_matching.search import (
        SearchResult,
        SearchWindow,
        refine_pose,
        refine_subgrid,
        score_offsets,
        search_exhaustive,
        search_multires,
    )

_MODULE_OF = {
    "CovarianceEstimate": "covariance",
    "estimate_covariance": "covariance",
    "likelihood_moments": "covariance",
    "QMAX": "likelihood",
    "LikelihoodTable": "likelihood",
    "SegmentIndex": "likelihood",
    "build_likelihood_table": "likelihood",
    "chain_starts": "likelihood",
    "contour_segments": "likelihood",
    "MatchResult": "matcher",
    "ScanMatcher": "matcher",
    "match": "matcher",
    "match_table": "matcher",
    "wide_window_config": "matcher",
    "wide_window_odometry": "matcher",
    "beam_points": "points",
    "scan_points": "points",
    "thin_points": "points",
    "SearchResult": "search",
    "SearchWindow": "search",
    "refine_pose": "search",
    "refine_subgrid": "search",
    "score_offsets": "search",
    "search_exhaustive": "search",
    "search_multires": "search",
}


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'hoverfly.scan_matching' has no attribute {name!r}")
    return getattr(importlib.import_module(f"hoverfly.scan_matching.{module}"), name)


__all__ = [
    "QMAX",
    "CovarianceEstimate",
    "LikelihoodTable",
    "MatchConfig",
    "MatchFailure",
    "MatchResult",
    "OdometryConfig",
    "ScanMatcher",
    "SearchResult",
    "SearchWindow",
    "SegmentIndex",
    "beam_points",
    "build_likelihood_table",
    "chain_starts",
    "contour_segments",
    "estimate_covariance",
    "likelihood_moments",
    "match",
    "match_table",
    "refine_pose",
    "refine_subgrid",
    "scan_points",
    "score_offsets",
    "search_exhaustive",
    "search_multires",
    "thin_points",
    "wide_window_config",
    "wide_window_odometry",
]
