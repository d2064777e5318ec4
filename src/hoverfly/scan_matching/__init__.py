"""Laser scan matching after Olson: likelihood tables, exhaustive and multi-resolution search, covariance.

Paper §5.1; Olson, "Real-time correlative scan matching", ICRA 2009.  Public API:
:class:`ScanMatcher` (laser odometry), :func:`match` / :func:`match_table` (one pair),
the parts they use (:func:`scan_points`, :func:`build_likelihood_table`,
:func:`search_exhaustive`, :func:`search_multires`, :func:`estimate_covariance`) and
:func:`wide_window_config` (a preset for logs with large motion between scans).
"""

from hoverfly.scan_matching.covariance import CovarianceEstimate, estimate_covariance, likelihood_moments
from hoverfly.scan_matching.likelihood import (
    QMAX,
    LikelihoodTable,
    SegmentIndex,
    build_likelihood_table,
    chain_starts,
    contour_segments,
)
from hoverfly.scan_matching.matcher import MatchResult, ScanMatcher, match, match_table, wide_window_config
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

__all__ = [
    "QMAX",
    "CovarianceEstimate",
    "LikelihoodTable",
    "MatchResult",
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
]
