"""An MCAP file of a run that Foxglove (and any ROS 2 tool: ``ros2 bag``, rosbags) opens, written with the
``mcap`` and ``mcap-ros2-support`` libraries.

Topics (ROS 2 messages, CDR-encoded, their definitions from rosbags' ROS 2 Humble type store; frames
REP 105: ``map`` the world or odometry frame of the run, ``base_link`` the vehicle, ``laser`` the laser):

=========================  ==============================  ==================================================
topic                      type                            what
=========================  ==============================  ==================================================
``/scan``                  sensor_msgs/msg/LaserScan       every scan, frame ``laser``, no return as +inf
``/tf``                    tf2_msgs/msg/TFMessage          ``map`` -> ``base_link``, the estimated pose
``/tf_static``             tf2_msgs/msg/TFMessage          ``base_link`` -> ``laser``, the mounting
``/trajectory``            nav_msgs/msg/Path               the whole estimated trajectory
``/reference``             nav_msgs/msg/Path               the truth or reference trajectory, where known
``/map``                   nav_msgs/msg/OccupancyGrid      the run's final map (0 free, 100 occupied, -1 unknown)
``/plan``                  nav_msgs/msg/Path               each plan, at the time it was made
``/goals``                 visualization_msgs/msg/Marker   the goals chosen so far (spheres)
``/frontiers``             visualization_msgs/msg/Marker   the final map's frontier cells (points)
=========================  ==============================  ==================================================

Whole-run messages (trajectories, map, frontiers) are stamped at the run's first time, so a viewer
shows them from the start of playback.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.messages import LaserScan
from hoverfly.transform import quat_from_rpy

FloatArray = NDArray[np.float64]

__all__ = ["RunRecording", "frontier_cells", "write_run_mcap"]


@dataclass
class RunRecording:
    """What goes into a run's MCAP file, each stream in time order.

    ``scans`` with ``scan_frame`` their frame; ``pose_stamps_s`` (N,), ``positions_m`` (N, 3), ``rpy_rad``
    (N, 3): the estimated pose of ``pose_frame`` in ``map``; ``T_base_laser`` (x, y, z, yaw) the laser's
    mounting when the poses are the vehicle's (None: the poses are the laser's own); ``reference_*`` the
    truth or reference trajectory; ``occupancy`` (H, W) int8 (row 0 at the map's lowest y) with
    ``map_origin_xy_m`` and ``map_resolution_m``; ``plans`` (t_s, (K, 2) waypoints); ``goals_txy`` (G, 3);
    ``frontiers_xy`` (F, 2).
    """

    scans: list[LaserScan] = field(default_factory=list)
    scan_frame: str = "laser"
    pose_stamps_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    positions_m: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    rpy_rad: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    pose_frame: str = "base_link"
    T_base_laser: tuple[float, float, float, float] | None = None
    reference_stamps_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    reference_positions_m: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    reference_rpy_rad: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    occupancy: NDArray[np.int8] | None = None
    map_origin_xy_m: tuple[float, float] = (0.0, 0.0)
    map_resolution_m: float = 0.05
    plans: list[tuple[float, FloatArray]] = field(default_factory=list)
    goals_txy: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    frontiers_xy: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))


def frontier_cells(occupancy: NDArray[np.int8]) -> NDArray[np.int64]:
    """(F, 2) row, col of the free cells with an unknown 4-neighbour (Yamauchi 1997's frontier cells)."""
    free = occupancy == 0
    unknown = occupancy < 0
    near = np.zeros_like(unknown)
    near[1:, :] |= unknown[:-1, :]
    near[:-1, :] |= unknown[1:, :]
    near[:, 1:] |= unknown[:, :-1]
    near[:, :-1] |= unknown[:, 1:]
    return np.argwhere(free & near).astype(np.int64)


@cache
def _msgdef(typename: str) -> str:
    from rosbags.typesys import Stores, get_typestore

    text, _ = get_typestore(Stores.ROS2_HUMBLE).generate_msgdef(typename, ros_version=2)
    return text


def _time(t_s: float) -> dict[str, int]:
    ns = round(t_s * 1e9)
    return {"sec": ns // 10**9, "nanosec": ns % 10**9}


def _header(t_s: float, frame: str) -> dict[str, Any]:
    return {"stamp": _time(t_s), "frame_id": frame}


def _quat(rpy: FloatArray) -> dict[str, float]:
    q = quat_from_rpy(np.asarray(rpy, dtype=np.float64).reshape(1, 3))[0]
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _pose(p: FloatArray, rpy: FloatArray) -> dict[str, Any]:
    return {"position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}, "orientation": _quat(rpy)}


def _transform(t_s: float, parent: str, child: str, p: FloatArray, rpy: FloatArray) -> dict[str, Any]:
    return {
        "header": _header(t_s, parent),
        "child_frame_id": child,
        "transform": {
            "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
            "rotation": _quat(rpy),
        },
    }


def _path(t_s: float, stamps: FloatArray, positions: FloatArray, rpy: FloatArray) -> dict[str, Any]:
    return {
        "header": _header(t_s, "map"),
        "poses": [
            {"header": _header(float(stamps[i]), "map"), "pose": _pose(positions[i], rpy[i])}
            for i in range(len(stamps))
        ],
    }


def _marker(t_s: float, ns: str, kind: int, xy: FloatArray, scale_m: float, rgba: tuple[float, ...]) -> dict[str, Any]:
    z0 = {"x": 0.0, "y": 0.0, "z": 0.0}
    return {
        "header": _header(t_s, "map"),
        "ns": ns,
        "id": 0,
        "type": kind,
        "action": 0,
        "pose": {"position": z0, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "scale": {"x": scale_m, "y": scale_m, "z": scale_m},
        "color": dict(zip("rgba", rgba, strict=True)),
        "lifetime": {"sec": 0, "nanosec": 0},
        "frame_locked": False,
        "points": [{"x": float(x), "y": float(y), "z": 0.0} for x, y in xy],
        "colors": [],
        "texture_resource": "",
        "texture": {"header": _header(t_s, ""), "format": "", "data": b""},
        "uv_coordinates": [],
        "text": "",
        "mesh_resource": "",
        "mesh_file": {"filename": "", "data": b""},
        "mesh_use_embedded_materials": False,
    }


def _scan(s: LaserScan, frame: str) -> dict[str, Any]:
    n = s.n_beams
    return {
        "header": _header(s.stamp_s, frame),
        "angle_min": s.angle_min_rad,
        "angle_max": s.angle_min_rad + s.angle_increment_rad * (n - 1),
        "angle_increment": s.angle_increment_rad,
        "time_increment": s.time_increment_s,
        "scan_time": 0.0,
        "range_min": s.range_min_m,
        "range_max": s.range_max_m,
        "ranges": np.where(s.deflected_mask, np.nan, s.ranges_m).astype(np.float32).tolist(),
        "intensities": [],
    }


Event = tuple[float, int, str, str, Callable[[], dict[str, Any]]]
MARKER_SPHERE_LIST = 7
MARKER_POINTS = 8


def write_run_mcap(path: str | Path, rec: RunRecording) -> dict[str, int]:
    """Write ``rec`` as an MCAP file at ``path`` (zstd chunks); returns the message count per topic.

    Deflected beams (a flight's mirror beams to the floor) are written as NaN: no planar return."""
    from mcap_ros2.writer import Writer

    p = Path(path)
    starts = [t for t in (rec.scans[0].stamp_s if rec.scans else None,) if t is not None]
    starts += [float(a[0]) for a in (rec.pose_stamps_s, rec.reference_stamps_s) if len(a)]
    t0 = min(starts) if starts else 0.0
    counts: dict[str, int] = {}
    with open(p, "wb") as f:
        w = Writer(f)
        schemas: dict[str, Any] = {}

        def put(topic: str, typename: str, msg: dict[str, Any], t_s: float) -> None:
            if typename not in schemas:
                schemas[typename] = w.register_msgdef(typename, _msgdef(typename))
            ns = round(t_s * 1e9)
            w.write_message(topic, schemas[typename], msg, log_time=ns, publish_time=ns, sequence=counts.get(topic, 0))
            counts[topic] = counts.get(topic, 0) + 1

        whole: list[Event] = []

        def later(t_s: float, topic: str, typename: str, msg: dict[str, Any]) -> None:
            whole.append((t_s, len(whole), topic, typename, lambda: msg))

        if rec.T_base_laser is not None:
            x, y, z, yaw = rec.T_base_laser
            tf = _transform(t0, "base_link", rec.scan_frame, np.array([x, y, z]), np.array([0.0, 0.0, yaw]))
            later(t0, "/tf_static", "tf2_msgs/msg/TFMessage", {"transforms": [tf]})
        if len(rec.pose_stamps_s):
            later(t0, "/trajectory", "nav_msgs/msg/Path", _path(t0, rec.pose_stamps_s, rec.positions_m, rec.rpy_rad))
        if len(rec.reference_stamps_s):
            ref = _path(t0, rec.reference_stamps_s, rec.reference_positions_m, rec.reference_rpy_rad)
            later(t0, "/reference", "nav_msgs/msg/Path", ref)
        if rec.occupancy is not None:
            h, wd = rec.occupancy.shape
            grid = {
                "header": _header(t0, "map"),
                "info": {
                    "map_load_time": _time(t0),
                    "resolution": rec.map_resolution_m,
                    "width": wd,
                    "height": h,
                    "origin": _pose(np.array([*rec.map_origin_xy_m, 0.0]), np.zeros(3)),
                },
                "data": rec.occupancy.astype(np.int8).ravel().tolist(),
            }
            later(t0, "/map", "nav_msgs/msg/OccupancyGrid", grid)
        if len(rec.frontiers_xy):
            fr = _marker(t0, "frontiers", MARKER_POINTS, rec.frontiers_xy, rec.map_resolution_m, (0.1, 0.4, 1.0, 1.0))
            later(t0, "/frontiers", "visualization_msgs/msg/Marker", fr)
        for t, xy in rec.plans:
            n = xy.shape[0]
            plan = _path(t, np.full(n, t), np.column_stack([xy, np.zeros(n)]), np.zeros((n, 3)))
            later(t, "/plan", "nav_msgs/msg/Path", plan)
        for k in range(rec.goals_txy.shape[0]):
            t = float(rec.goals_txy[k, 0])
            goals = _marker(t, "goals", MARKER_SPHERE_LIST, rec.goals_txy[: k + 1, 1:3], 0.3, (1.0, 0.3, 0.1, 1.0))
            later(t, "/goals", "visualization_msgs/msg/Marker", goals)
        whole.sort(key=lambda e: (e[0], e[1]))
        # Scans and poses are many: built one at a time as the merge in time order reaches them.
        scans: Iterator[Event] = (
            (s.stamp_s, -2, "/scan", "sensor_msgs/msg/LaserScan", lambda s=s: _scan(s, rec.scan_frame))
            for s in sorted(rec.scans, key=lambda s: s.stamp_s)
        )
        poses: Iterator[Event] = (
            (
                float(rec.pose_stamps_s[i]),
                -1,
                "/tf",
                "tf2_msgs/msg/TFMessage",
                lambda i=i: {
                    "transforms": [
                        _transform(
                            float(rec.pose_stamps_s[i]), "map", rec.pose_frame, rec.positions_m[i], rec.rpy_rad[i]
                        )
                    ]
                },
            )
            for i in range(len(rec.pose_stamps_s))
        )
        for t, _, topic, typename, make in heapq.merge(iter(whole), scans, poses, key=lambda e: (e[0], e[1])):
            put(topic, typename, make(), t)
        w.finish()
    return counts
