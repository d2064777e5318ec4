"""Settings of SLAM over a recorded log (``hoverfly replay``) beyond the RBPF's own."""

from __future__ import annotations

from dataclasses import dataclass, field

from hoverfly.scan_matching.config import MatchConfig
from hoverfly.validation import check_bool, check_number


@dataclass(frozen=True)
class ReplayConfig:
    """``odometry`` uses the log's wheel odometry (False: laser only, the flying case);
    ``pose_graph`` refines the best trajectory by loop closures once the filter is done;
    ``json_match_s`` how close a GMapping JSON entry's stamp must be to a scan's.

    Dense logs (a median scan period under ``dense_period_s``: flight logs, tens of scans a
    second) are processed as the RBPF runs in flight: a scan every ``dense_linear_update_m``
    or ``dense_angular_update_rad``, the laser odometry with ``dense_laser_odometry``.  This
    applies only while the RBPF processes every scan (``slam.rbpf.linear_update_m`` 0).

    ``save_state`` writes the SLAM state (map, pose graph, the scans at its nodes) to the run folder as
    ``slam_state.npz`` (:mod:`hoverfly.io.slam_state`), for ``--localize-on`` and ``--continue-from``.
    """

    odometry: bool = False
    pose_graph: bool = True
    json_match_s: float = 0.05
    dense_period_s: float = 0.2
    dense_linear_update_m: float = 0.4
    dense_angular_update_rad: float = 0.3
    dense_laser_odometry: MatchConfig = field(default_factory=MatchConfig)
    save_state: bool = True

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_bool(n, "odometry", self.odometry)
        check_bool(n, "pose_graph", self.pose_graph)
        check_bool(n, "save_state", self.save_state)
        check_number(n, "json_match_s", self.json_match_s, 0.0, 10.0, lo_open=True)
        check_number(n, "dense_period_s", self.dense_period_s, 0.0, 10.0)
        check_number(n, "dense_linear_update_m", self.dense_linear_update_m, 0.0, 100.0)
        check_number(n, "dense_angular_update_rad", self.dense_angular_update_rad, 0.0, 10.0)
