"""The optional Rerun view records the station's messages (world prisms, map, vehicle, scan, plan) to .rrd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun", reason="the rerun extra (rerun-sdk) is not installed: pip install -e '.[rerun]'")

from hoverfly.station import protocol as P
from hoverfly.station.rerun_view import RerunView, prism_strips
from hoverfly.world.builtin import builtin_world


def test_a_flight_is_recorded_to_an_rrd_file(tmp_path: Path) -> None:
    world = builtin_world("room")
    strips = prism_strips(world)
    assert len(strips) >= 3 * len(world.prisms) and all(s.shape[1] == 3 for s in strips)
    out = tmp_path / "flight.rrd"
    view = RerunView(str(out), builtin_world)
    info = P.MissionInfo(0, "room", 0, (1.0, 1.0, 0.0), 0.05, 64, (0.0, 0.0), 0.65, 0.25, 0.35, 1.0, 1.0)
    lo = np.zeros((64, 64), np.float32)
    lo[10, :] = 3.0
    msgs: list[P.Telemetry] = [
        info,
        P.MapUpdate(0, 0, 0.5, (0.0, 0.0, 3.2, 3.2), (P.encode_tile(0, 0, lo),), True),
        P.VehicleState(0, 0.5, (1.0, 1.0, 1.0), 0.3, (0.1, 0.0, 0.0), (1e-4, 0.0, 1e-4), 0.01),
        P.Trail(0, 0, ((1.0, 1.0), (1.1, 1.0))),
        P.ScanView(0, 0.5, 0.0, True, (1.0, 1.0, 0.3), P.encode_points(np.array([[2.0, 1.0, 1.02]]), (1.0, 1.0))),
        P.PlanView(0, 0.5, ((1.0, 1.0), (2.0, 2.0)), (2.0, 2.0), (), ()),
        P.VehicleState(7, 0.6, (9.0, 9.0, 1.0), 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0),  # another mission's
    ]
    for m in msgs:
        view(m)
    assert list(view.occupied) == [(0, 0)] and view.occupied[(0, 0)].shape == (64, 3)
    view.close()
    assert out.stat().st_size > 2000
