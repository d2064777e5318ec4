"""``hoverfly station``: the simulated vehicle, the server, and the URL printed with its session token."""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
from collections.abc import Callable
from typing import Any

from hoverfly.config import HoverflyConfig, with_run
from hoverfly.control.model import LinearModel
from hoverfly.station import protocol as P
from hoverfly.station.link import LinkConfig, SimVehicle
from hoverfly.station.server import Station, serve
from hoverfly.world.builtin import BUILTIN_WORLDS


def sim_link_factory(
    cfg: HoverflyConfig,
    model: LinearModel,
    link_cfg: LinkConfig,
    load_world: Callable[[str], Any],
    explore: bool = True,
    max_duration_s: float = 3600.0,
    start: str | None = None,
) -> Callable[[str, int, int], SimVehicle]:
    """``(world, seed, mission_id) -> SimVehicle``: a mission in that world, ready to start."""
    from hoverfly.pipelines.explore import start_pose

    def make(world: str, seed: int, mission_id: int) -> SimVehicle:
        w = load_world(world)
        c = with_run(cfg, world=world, seed=seed, command="explore")
        s0 = start_pose(w, start if mission_id == 0 else None, c.mission.height_m)
        return SimVehicle(w, world, c, model, s0, mission_id, link_cfg, explore, max_duration_s)

    return make


def run_station(
    cfg: HoverflyConfig,
    model: LinearModel,
    world: str,
    load_world: Callable[[str], Any],
    host: str = "127.0.0.1",
    port: int = 8765,
    link_cfg: LinkConfig | None = None,
    explore: bool = True,
    max_duration_s: float = 3600.0,
    token: str | None = None,
    rerun: str | None = None,
    start: str | None = None,
) -> None:
    """Serve the station on ``host``:``port`` until Ctrl-C: the first mission in ``world``, then whatever the
    operator starts.  ``rerun``: also show it in Rerun ("spawn" a viewer, or a path to save a .rrd file)."""
    link_cfg = link_cfg or LinkConfig()
    observers: list[Callable[[P.Telemetry], None]] = []
    view = None
    if rerun is not None:
        from hoverfly.station.rerun_view import RerunView

        view = RerunView(rerun, load_world)
        observers.append(view)
    make = sim_link_factory(cfg, model, link_cfg, load_world, explore, max_duration_s, start)
    station = Station(make, world, cfg.run.seed, tuple(BUILTIN_WORLDS), token, observers=tuple(observers))

    async def main() -> None:
        runner, url = await serve(station, host, port)
        print(f"hoverfly station: {url}", flush=True)
        print(f"session token: {station.token} (controls need it; the URL above carries it)", flush=True)
        if host not in ("127.0.0.1", "localhost", "::1"):
            print(f"warning: listening on {host}, not only this machine", file=sys.stderr, flush=True)
        done = asyncio.Event()
        with contextlib.suppress(NotImplementedError):  # SIGTERM ends it as Ctrl-C does
            asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, done.set)
        try:
            await done.wait()
        finally:
            await runner.cleanup()

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        print("hoverfly station: stopped", file=sys.stderr)
    finally:
        if view is not None:
            view.close()
