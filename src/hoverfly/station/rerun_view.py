"""An optional live 3D view in Rerun (the ``rerun`` extra): the station's messages, drawn in 3D.

It watches the same protocol messages the browsers get (:class:`hoverfly.station.server.Station`
calls it for each), so it costs the flight loop nothing beyond them.  Drawn: the world's prisms (from
the simulator's world: a real vehicle has none), the map's occupied cells, the vehicle and its
heading, the estimated path and the plan at flight height, and the latest scan's returns in 3D with a
fan of its beams, which shows the scan plane tilting with the vehicle.  The timeline ``sim`` is the
mission's simulated time.  ``target`` "spawn" starts a viewer (it needs a desktop); anything else is
the path of a ``.rrd`` file to record into (open it later with ``rerun FILE.rrd``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.station import protocol as P

FloatArray = NDArray[np.float64]
ENTITIES = (
    "world/map/occupied",
    "world/vehicle",
    "world/vehicle/heading",
    "world/trail",
    "world/scan/points",
    "world/scan/plane",
    "world/plan",
)


def prism_strips(world: Any) -> list[FloatArray]:
    """Line strips (each (K, 3) m) outlining every prism of ``world``: its bottom and top loops and edges."""
    out: list[FloatArray] = []
    for pr in world.prisms:
        xy = np.asarray(pr.footprint_xy_m, dtype=np.float64)
        loop = np.vstack([xy, xy[:1]])
        lo = np.column_stack([loop, np.full(len(loop), pr.z_min_m)])
        hi = np.column_stack([loop, np.full(len(loop), pr.z_max_m)])
        out += [lo, hi]
        out += [np.array([[x, y, pr.z_min_m], [x, y, pr.z_max_m]]) for x, y in xy]
    return out


class RerunView:
    """Logs each station message to a Rerun recording (module docstring)."""

    def __init__(self, target: str, load_world: Callable[[str], Any] | None = None) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream("hoverfly_station")
        if target == "spawn":
            self.rec.spawn()
        else:
            self.rec.save(target)
        self.load_world = load_world
        self.info: P.MissionInfo | None = None
        self.occupied: dict[tuple[int, int], FloatArray] = {}
        self.trail: list[tuple[float, float]] = []
        self.height_m = 1.0

    def __call__(self, msg: P.Telemetry) -> None:
        rr, rec = self.rr, self.rec
        if isinstance(msg, P.MissionInfo):
            self.info, self.occupied, self.trail = msg, {}, []
            for path in ENTITIES:
                rec.log(path, rr.Clear(recursive=False))
            if self.load_world is not None:
                strips = prism_strips(self.load_world(msg.world))
                rec.log("world/prisms", rr.LineStrips3D(strips, colors=[[150, 150, 160]], radii=0.01), static=True)
            return
        if self.info is None or msg.mission_id != self.info.mission_id:
            return
        rec.set_time("sim", duration=float(getattr(msg, "t_s", 0.0)))
        if isinstance(msg, P.MapUpdate):
            self._map(msg)
        elif isinstance(msg, P.VehicleState):
            p = np.array(msg.position_m)
            self.height_m = float(p[2])
            d = 0.4 * np.array([math.cos(msg.yaw_rad), math.sin(msg.yaw_rad), 0.0])
            rec.log("world/vehicle", rr.Boxes3D(centers=[p], half_sizes=[[0.28, 0.28, 0.05]], colors=[[255, 235, 59]]))
            rec.log("world/vehicle/heading", rr.Arrows3D(origins=[p], vectors=[d], colors=[[255, 235, 59]]))
        elif isinstance(msg, P.Trail):
            del self.trail[msg.start :]
            self.trail.extend(msg.xy_m)
            if len(self.trail) >= 2:
                xyz = np.column_stack([np.array(self.trail), np.full(len(self.trail), self.height_m)])
                rec.log("world/trail", rr.LineStrips3D([xyz], colors=[[229, 57, 53]], radii=0.02))
        elif isinstance(msg, P.ScanView):
            pts = P.decode_points(msg.points_b64, msg.laser_pose_xyt[:2])
            rec.log("world/scan/points", rr.Points3D(pts, colors=[[0, 229, 255]], radii=0.02))
            if len(pts):
                o = np.array([msg.laser_pose_xyt[0], msg.laser_pose_xyt[1], self.height_m])
                fan = [np.vstack([o, q]) for q in pts[:: max(1, len(pts) // 40)]]
                rec.log("world/scan/plane", rr.LineStrips3D(fan, colors=[[0, 150, 170]], radii=0.004))
        elif isinstance(msg, P.PlanView) and len(msg.path_xy_m) >= 2:
            xyz = np.column_stack([np.array(msg.path_xy_m), np.full(len(msg.path_xy_m), self.height_m)])
            rec.log("world/plan", rr.LineStrips3D([xyz], colors=[[30, 136, 229]], radii=0.02))

    def _map(self, msg: P.MapUpdate) -> None:
        info = self.info
        assert info is not None
        if msg.reset:
            self.occupied = {}
        n, res = info.tile_cells, info.resolution_m
        ax, ay = info.anchor_xy_m
        for t in msg.tiles:
            cells = P.decode_tile(t, n)
            r, c = np.nonzero(cells > 255.0 * info.occ_threshold)
            x = ax + (t.col * n + c + 0.5) * res
            y = ay + (t.row * n + r + 0.5) * res
            self.occupied[(t.row, t.col)] = np.column_stack([x, y, np.zeros_like(x)])
        pts = np.vstack(list(self.occupied.values())) if self.occupied else np.zeros((0, 3))
        self.rec.log("world/map/occupied", self.rr.Points3D(pts, colors=[[40, 40, 40]], radii=res / 2))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
