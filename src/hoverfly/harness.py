"""The simulation harness: the simulator (sim/) flying a mission of the onboard and high levels (runtime/).

runtime/ sees only sensor messages and never imports the simulator; this module wires the two.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly import signals
from hoverfly.config import HoverflyConfig
from hoverfly.control.model import LinearModel
from hoverfly.runtime.mission import Mission
from hoverfly.sim.simulate import FlightResult, Onboard, simulate_flight

FloatArray = NDArray[np.float64]


def run_mission(
    world: Any,
    cfg: HoverflyConfig,
    model: LinearModel,
    start_xyz_yaw: tuple[float, float, float, float],
    seed: int,
    max_duration_s: float,
    goals_xy: FloatArray | None = None,
    log_path: Any = None,
    progress: Callable[[float], None] | None = None,
    route_xyz: FloatArray | None = None,
    observer: Callable[[float, Mission], None] | None = None,
    tap: Callable[[Mission], Onboard] | None = None,
) -> tuple[Mission, FlightResult]:
    """Fly a mission in ``world`` from ``start_xyz_yaw`` (z is the take-off height the vehicle starts at).

    ``progress(t)`` and ``observer(t, mission)`` are called once per simulated second (the observer is
    for evaluation, e.g. coverage over time; it must not change the mission).  ``tap(mission)`` returns
    what the simulator drives instead of the mission: a wrapper that passes every call on (the ground
    station's, :mod:`hoverfly.station.link`, watches the mission and paces it).

    The ``slam_*`` faults of ``cfg.sim.faults`` go to the mission (its SLAM module applies them), the
    others to the simulator.  A floor contact while the mission's failsafe lands it
    (:attr:`Mission.landing`) is its touchdown: the mission ends ``landed_failsafe``."""
    m = Mission(cfg, model, start_xyz_yaw, goals_xy, seed, max_duration_s, route_xyz, cfg.sim.faults)

    def tick(t: float) -> None:
        if progress is not None:
            progress(t)
        if observer is not None:
            observer(t, m)

    try:
        res = simulate_flight(
            world,
            cfg.sim,
            None,
            max_duration_s + 1.0,
            seed,
            start_xyz_yaw,
            log_path=log_path,
            onboard=m if tap is None else tap(m),
            progress=tick if (progress is not None or observer is not None) else None,
            stop_when=lambda: signals.stop_or(m.stop),
        )
    finally:
        if m.slam is not None:
            m.slam.close()
    if res.touchdown is not None:
        m.touchdown(*res.touchdown)
    if not m.ended:
        if res.collision is not None:
            m.ended, m.reason = "collision", f"collided with {res.collision.what}"
        elif res.interrupted:
            m.ended = signals.ended()
            m.reason = "stopped by SIGTERM" if m.ended == signals.TERMINATED else "stopped by the user"
        else:
            m.ended, m.reason = "timeout", f"the mission reached its maximum duration of {max_duration_s:.0f} s"
    elif res.collision is not None:
        m.ended, m.reason = "collision", f"collided with {res.collision.what}"
    return m, res
