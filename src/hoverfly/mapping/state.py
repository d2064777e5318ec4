"""What SLAM leaves at the end of a run, to be used again: the map, the pose graph and the scans at its nodes.

A :class:`SlamState` is data only (the file format is :mod:`hoverfly.io.slam_state`).  Frame: the SLAM map
frame, the x-y plane in which the run's first processed scan sits at the filter's initial pose ((0, 0, 0)
for ``replay``).  Every pose is the laser's, (x m, y m, theta rad) in that frame.

* ``grid``: the occupancy grid of the keyframes placed at the node poses (the run's ``map.pgm``).
* The pose graph: ``node_poses_xyt`` (K, 3), their stamps (K,) s and their scans' indices in the source log
  (K,); edges ``edge_pairs`` (E, 2) node i -> node j with the measured relative pose ``edge_relative_xyt``
  (E, 3) (j in i's frame), its standard deviations ``edge_std_xyt`` (E, 3), and ``edge_loop`` (E,) True for
  a loop edge, False for a chain edge between consecutive nodes.
* ``keyframes``: the scans at the nodes (K), as read from the log (sensor frame), with the sensor's roll and
  pitch (K, 2) rad used to level them: what the particle filter's map of a particle is made of, so that
  mapping can continue (:meth:`hoverfly.mapping.rbpf.Rbpf.start_from`); ``keyframe_twist_xyt_per_s`` (K, 3)
  the sensor's twist each was de-skewed with (zeros: not; None in a state saved before de-skewing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hoverfly.mapping.grid import OccupancyGrid
from hoverfly.messages import LaserScan

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class SlamState:
    """The map, the pose graph and the keyframes of a SLAM run (see the module docstring for each field)."""

    grid: OccupancyGrid
    node_poses_xyt: FloatArray
    node_stamps_s: FloatArray
    node_scan_index: IntArray
    keyframes: tuple[LaserScan, ...]
    keyframe_roll_pitch_rad: FloatArray
    edge_pairs: IntArray
    edge_relative_xyt: FloatArray
    edge_std_xyt: FloatArray
    edge_loop: BoolArray
    source_log: str = ""
    mode: str = ""
    keyframe_twist_xyt_per_s: FloatArray | None = None

    def __post_init__(self) -> None:
        k = int(np.asarray(self.node_poses_xyt).shape[0]) if np.ndim(self.node_poses_xyt) == 2 else -1
        e = int(np.asarray(self.edge_pairs).shape[0]) if np.ndim(self.edge_pairs) == 2 else -1
        checks = (
            ("node_poses_xyt", self.node_poses_xyt, (k, 3)),
            ("node_stamps_s", self.node_stamps_s, (k,)),
            ("node_scan_index", self.node_scan_index, (k,)),
            ("keyframe_roll_pitch_rad", self.keyframe_roll_pitch_rad, (k, 2)),
            ("edge_pairs", self.edge_pairs, (e, 2)),
            ("edge_relative_xyt", self.edge_relative_xyt, (e, 3)),
            ("edge_std_xyt", self.edge_std_xyt, (e, 3)),
            ("edge_loop", self.edge_loop, (e,)),
        )
        for name, value, shape in checks:
            if k < 1 or e < 0 or np.shape(value) != shape:
                raise ValueError(
                    f"SlamState.{name}: expected shape {shape} (K >= 1 nodes, E edges), got {np.shape(value)}"
                )
        tw = self.keyframe_twist_xyt_per_s
        if tw is not None and np.shape(tw) != (k, 3):
            raise ValueError(f"SlamState.keyframe_twist_xyt_per_s: expected shape ({k}, 3), got {np.shape(tw)}")
        if len(self.keyframes) != k:
            raise ValueError(f"SlamState.keyframes: {len(self.keyframes)} scans for {k} nodes")
        if not np.all(np.isfinite(self.node_poses_xyt)):
            raise ValueError("SlamState.node_poses_xyt: poses must be finite")
        if e and (np.min(self.edge_pairs) < 0 or np.max(self.edge_pairs) >= k):
            raise ValueError(f"SlamState.edge_pairs: node indices must lie in [0, {k})")

    @property
    def n_nodes(self) -> int:
        return int(self.node_poses_xyt.shape[0])

    @property
    def n_edges(self) -> int:
        return int(self.edge_pairs.shape[0])
