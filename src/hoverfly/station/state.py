"""What the station knows of the vehicle: the latest of each message, every map tile, the whole trail.

A browser that connects (or reconnects) is sent :meth:`StationState.messages`, the current state as
protocol messages, and then the live stream.  :meth:`StationState.goal_refusal` checks an operator goal
against the map the station holds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.station import protocol as P


class StationState:
    """The current state, built from the vehicle's messages as they come (:meth:`apply`)."""

    def __init__(self) -> None:
        self._reset()

    def _reset(self) -> None:
        self.info: P.MissionInfo | None = None
        self.tiles: dict[tuple[int, int], P.Tile] = {}
        self.map_seq = -1
        self.map_t_s = 0.0
        self.extent_xy_m: tuple[float, float, float, float] | None = None
        self.trail: list[tuple[float, float]] = []
        self.latest: dict[type[Any], P.Telemetry] = {}
        self._decoded: dict[tuple[int, int], tuple[P.Tile, NDArray[np.uint8]]] = {}

    def apply(self, msg: P.Telemetry) -> bool:
        """Take one telemetry message; False (ignored) if it belongs to another mission than the current."""
        if isinstance(msg, P.MissionInfo):
            if self.info is None or msg.mission_id != self.info.mission_id:
                self._reset()
            self.info = msg
            return True
        if self.info is None or msg.mission_id != self.info.mission_id:
            return False
        if isinstance(msg, P.MapUpdate):
            if msg.reset:
                self.tiles.clear()
            for t in msg.tiles:
                self.tiles[(t.row, t.col)] = t
            self.map_seq, self.map_t_s, self.extent_xy_m = msg.seq, msg.t_s, msg.extent_xy_m
        elif isinstance(msg, P.Trail):
            del self.trail[msg.start :]
            if msg.start == len(self.trail):
                self.trail.extend(msg.xy_m)
        else:
            self.latest[type(msg)] = msg
        return True

    def messages(self) -> list[P.Telemetry]:
        """The current state as messages: what a newly connected browser is sent first."""
        if self.info is None:
            return []
        mid = self.info.mission_id
        out: list[P.Telemetry] = [self.info]
        if self.extent_xy_m is not None:
            out.append(P.MapUpdate(mid, self.map_seq, self.map_t_s, self.extent_xy_m, tuple(self.tiles.values()), True))
        out.append(P.Trail(mid, 0, tuple(self.trail)))
        for cls in (P.VehicleState, P.ScanView, P.PlanView, P.Status):
            if cls in self.latest:
                out.append(self.latest[cls])
        return out

    # --- goals ----------------------------------------------------------------------------------------
    def _cells(self, key: tuple[int, int]) -> NDArray[np.uint8] | None:
        t = self.tiles.get(key)
        if t is None:
            return None
        hit = self._decoded.get(key)
        if hit is None or hit[0] is not t:
            assert self.info is not None
            hit = (t, P.decode_tile(t, self.info.tile_cells))
            self._decoded[key] = hit
        return hit[1]

    def window(self, x_m: float, y_m: float, radius_m: float) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
        """The cell bytes (K,) within ``radius_m`` of (x_m, y_m) and their distances (K,) m (unknown (128)
        where no tile is held)."""
        info = self.info
        assert info is not None
        res, n = info.resolution_m, info.tile_cells
        ax, ay = info.anchor_xy_m
        c0 = math.floor((x_m - radius_m - ax) / res)
        c1 = math.floor((x_m + radius_m - ax) / res)
        r0 = math.floor((y_m - radius_m - ay) / res)
        r1 = math.floor((y_m + radius_m - ay) / res)
        rows, cols = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
        d = np.hypot(ax + (cols + 0.5) * res - x_m, ay + (rows + 0.5) * res - y_m)
        out = np.full(rows.shape, 128, dtype=np.uint8)
        for tr in range(r0 // n, r1 // n + 1):
            for tc in range(c0 // n, c1 // n + 1):
                cells = self._cells((tr, tc))
                if cells is None:
                    continue
                sel = (rows // n == tr) & (cols // n == tc)
                out[sel] = cells[rows[sel] - tr * n, cols[sel] - tc * n]
        inside = d <= radius_m
        return out[inside], d[inside]

    def goal_refusal(self, x_m: float, y_m: float) -> str | None:
        """Why a goal at (x_m, y_m) is refused, or None: no map yet, outside the map, in an obstacle (an
        occupied cell within the planner's lethal radius), or in unexplored space (no free cell within
        the mission's goal snap distance)."""
        info, ext = self.info, self.extent_xy_m
        where = f"({x_m:.2f}, {y_m:.2f}) m"
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            return "the goal is not a finite position"
        if info is None or ext is None:
            return "no map yet"
        x0, y0, x1, y1 = ext
        if not (x0 <= x_m <= x1 and y0 <= y_m <= y1):
            return f"{where} is outside the map (x {x0:.1f} to {x1:.1f} m, y {y0:.1f} to {y1:.1f} m)"
        cells, d = self.window(x_m, y_m, max(info.lethal_radius_m, info.goal_snap_m))
        occ = (cells > 255.0 * info.occ_threshold) & (d <= info.lethal_radius_m)
        if occ.any():
            return (
                f"{where} is in an obstacle: a cell mapped occupied {float(d[occ].min()):.2f} m from it, "
                f"within the vehicle's {info.lethal_radius_m:.2f} m"
            )
        if not (cells < 255.0 * info.free_threshold).any():
            return f"{where} is in unexplored space: no cell mapped free within {info.goal_snap_m:.1f} m"
        return None
