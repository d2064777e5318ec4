"""Issue 21: the ground station's figures -- its cost to the flight loop, and what a browser sees.

``rtf``: the flight loop's real-time factor exploring ``--world`` for ``--sim-s`` simulated seconds
as fast as it flies, alone (``run_mission``, no station) and under the station (the tap, its
telemetry, the aiohttp server in the same process, with no browser and with one headless Chromium
watching), interleaved, ``--repeats`` times; the medians and the cost, 1 - station / alone.

``live``: the station at 1x real time for ``--wall-s`` seconds with one headless Chromium page: the
latency from a scan reaching the vehicle's stack to the frame after the one that drew it (the page's
own clock: the scan's wall stamp against ``Date.now()`` after the next animation frame began), the
update rates the page got (scans, frames drawn, map updates), and the bytes per second on its socket
(by message type).

``screenshot``: fly ``--sim-s`` as fast as it flies with a page watching, then save the page (PNG).

Run:
  .venv/bin/python benchmarks/station.py rtf --world hallways --sim-s 60 --repeats 3
  .venv/bin/python benchmarks/station.py live --world hallways --wall-s 60
  .venv/bin/python benchmarks/station.py screenshot --world hallways --sim-s 150 --out docs/img/station_hallways.png
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import statistics
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from hoverfly.config import preset_config, with_run
from hoverfly.harness import run_mission
from hoverfly.pipelines.explore import start_pose
from hoverfly.pipelines.fly import default_model
from hoverfly.station.app import sim_link_factory
from hoverfly.station.link import LinkConfig, SimVehicle
from hoverfly.station.server import ServerThread, Station
from hoverfly.world.builtin import BUILTIN_WORLDS, builtin_world

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@contextlib.contextmanager
def chromium_page() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            yield b.new_page(viewport={"width": 1400, "height": 850})
        finally:
            b.close()


def wait_js(page: Any, js: str, timeout_s: float) -> None:
    """Poll the page until ``js`` is truthy (the page's policy forbids Playwright's eval-based waits)."""
    t0 = time.monotonic()
    while not page.evaluate(js):
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"{js!r}: not within {timeout_s} s")
        time.sleep(0.25)


@dataclass
class Run:
    """One flight: its real-time factor, and CPU seconds per simulated second of the flight's thread and of
    the whole process (the flight, the station's server, the tap; not the SLAM worker, not Chromium)."""

    rtf: float
    thread_cpu: float
    process_cpu: float
    publish_cpu: float = 0.0  # of thread_cpu: the tap making telemetry
    server_cpu: float = 0.0  # the server's thread


def alone(world: str, sim_s: float, seed: int) -> Run:
    """run_mission with no station."""
    cfg = with_run(preset_config("flight"), world=world, seed=seed)
    w = builtin_world(world)
    s0 = start_pose(w, None, cfg.mission.height_m)
    t0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
    m, _ = run_mission(w, cfg, default_model(), s0, seed, sim_s)
    wall, cpu, proc = time.perf_counter() - t0, time.thread_time() - c0, time.process_time() - p0
    return Run(m.t_s / wall, cpu / m.t_s, proc / m.t_s)


def with_station(world: str, sim_s: float, seed: int, page: Any | None, speed: float = 0.0) -> Run:
    """The same mission flown under the station (and a page watching, if given)."""
    cfg = with_run(preset_config("flight"), world=world, seed=seed)
    make = sim_link_factory(cfg, default_model(), LinkConfig(speed=speed), builtin_world, True, sim_s)
    station = Station(make, world, seed, tuple(BUILTIN_WORLDS))
    p0 = time.process_time()
    with ServerThread(station) as srv:
        if page is not None:
            page.goto(srv.url)
        link = station.link
        assert isinstance(link, SimVehicle)
        link.join()
        proc = time.process_time() - p0
    sim = link.sim_s
    return Run(sim / link.wall_s, link.cpu_s / sim, proc / sim, link.publish_s / sim, srv.cpu_s / sim)


def cmd_rtf(a: argparse.Namespace) -> None:
    rows: dict[str, list[Run]] = {"alone": [], "station, no browser": [], "station + Chromium": []}
    for r in range(a.repeats):
        rows["alone"].append(alone(a.world, a.sim_s, a.seed))
        rows["station, no browser"].append(with_station(a.world, a.sim_s, a.seed, None))
        if CHROMIUM is not None:
            with chromium_page() as page:
                rows["station + Chromium"].append(with_station(a.world, a.sim_s, a.seed, page))
        print(f"repeat {r + 1}: " + ", ".join(f"{k} {v[-1]}" for k, v in rows.items() if v), flush=True)

    def med(k: str, f: str) -> float:
        return statistics.median(getattr(x, f) for x in rows[k])

    print(f"\n{a.world}, {a.sim_s:.0f} s simulated, seed {a.seed}, {a.repeats} repeats (interleaved), medians")
    print("\nThe station's own work, measured where it runs: CPU ms per simulated second of the flight's thread, of")
    print("the tap making telemetry in it, of the server's thread; and the station's (tap + server) CPU per wall")
    print("second, which the GIL takes from the flight loop: the bound on its cost to the real-time factor.")
    print("| run | real-time factor | flight thread | the tap | server thread | station per wall s | cost bound |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for k in ("station, no browser", "station + Chromium"):
        for x in rows[k]:
            per_wall = (x.publish_cpu + x.server_cpu) * x.rtf
            print(
                f"| {k} | {x.rtf:.2f}x | {1000 * x.thread_cpu:.0f} | {1000 * x.publish_cpu:.1f} "
                f"| {1000 * x.server_cpu:.1f} | {1000 * per_wall:.1f} ms | {per_wall:.1%} |"
            )
    print("\nWhole flights (noisy on a shared machine):")
    print(
        "| flight loop | real-time factor | flight thread CPU (ms per simulated s) | process CPU (ms per simulated s)"
        " | cost: 1 - alone / station, flight thread CPU | process CPU | real-time factor |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for k, v in rows.items():
        if v:
            print(
                f"| {k} | {med(k, 'rtf'):.2f}x | {1000 * med(k, 'thread_cpu'):.0f} "
                f"| {1000 * med(k, 'process_cpu'):.0f} "
                f"| {1 - med('alone', 'thread_cpu') / med(k, 'thread_cpu'):+.1%} "
                f"| {1 - med('alone', 'process_cpu') / med(k, 'process_cpu'):+.1%} "
                f"| {1 - med(k, 'rtf') / med('alone', 'rtf'):+.1%} |"
            )


def pct(v: list[float], q: float) -> float:
    s = sorted(v)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def cmd_live(a: argparse.Namespace) -> None:
    if CHROMIUM is None:
        sys.exit("live: needs Chromium (apt-get install chromium)")
    cfg = with_run(preset_config("flight"), world=a.world, seed=a.seed)
    make = sim_link_factory(cfg, default_model(), LinkConfig(speed=1.0), builtin_world, True, 3600.0)
    station = Station(make, a.world, a.seed, tuple(BUILTIN_WORLDS))
    with chromium_page() as page, ServerThread(station) as srv:
        page.goto(srv.url)
        wait_js(page, "station.tiles.size > 0", 60.0)
        time.sleep(2.0)  # past the start
        j0 = page.evaluate("JSON.stringify(station.stats)")
        t0 = time.perf_counter()
        time.sleep(a.wall_s)
        j1 = page.evaluate("JSON.stringify(station.stats)")
        dt = time.perf_counter() - t0
        rtf = page.evaluate("station.status.realtime_factor")
        tiles = page.evaluate("station.tiles.size")
    import json

    s0, s1 = json.loads(j0), json.loads(j1)
    lat = s1["scanLatencyMs"][len(s0["scanLatencyMs"]) :] if len(s1["scanLatencyMs"]) < 2000 else s1["scanLatencyMs"]
    n = {k: s1["messages"].get(k, 0) - s0["messages"].get(k, 0) for k in s1["messages"]}
    b = {k: s1["bytes"].get(k, 0) - s0["bytes"].get(k, 0) for k in s1["bytes"]}
    print(f"\n{a.world} at 1x real time, seed {a.seed}: {dt:.0f} s of one headless Chromium page")
    print(f"(the mission's real-time factor {rtf}, {tiles} map tiles at the end)")
    print("| what | value |")
    print("| --- | --- |")
    print(
        f"| scan to screen (ms) | median {statistics.median(lat):.0f}, 95th percentile {pct(lat, 0.95):.0f}, "
        f"max {max(lat):.0f} ({len(lat)} scans) |"
    )
    print(f"| scans shown per second | {n.get('scan', 0) / dt:.1f} |")
    print(f"| frames drawn per second | {(s1['frames'] - s0['frames']) / dt:.1f} |")
    print(f"| map updates per second | {n.get('map_update', 0) / dt:.2f} |")
    print(f"| bytes per second, all | {sum(b.values()) / dt / 1000:.1f} kB/s |")
    for k in sorted(b, key=lambda k: -b[k]):
        print(f"| bytes per second, {k} | {b[k] / dt / 1000:.2f} kB/s ({n[k] / dt:.1f} messages/s) |")


def cmd_screenshot(a: argparse.Namespace) -> None:
    if CHROMIUM is None:
        sys.exit("screenshot: needs Chromium (apt-get install chromium)")
    cfg = with_run(preset_config("flight"), world=a.world, seed=a.seed)
    make = sim_link_factory(cfg, default_model(), LinkConfig(speed=0.0), builtin_world, True, 3600.0)
    station = Station(make, a.world, a.seed, tuple(BUILTIN_WORLDS))
    with chromium_page() as page, ServerThread(station) as srv:
        page.goto(srv.url)
        wait_js(page, f"station.status && station.status.t_s >= {a.sim_s}", 900.0)
        page.screenshot(path=a.out)
        print(f"wrote {a.out} at {page.evaluate('station.status.t_s'):.0f} s simulated")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what")
    for name in ("rtf", "live", "screenshot"):
        p = sub.add_parser(name)
        p.add_argument("--world", default="hallways")
        p.add_argument("--seed", type=int, default=1)
        p.add_argument("--sim-s", type=float, default=60.0 if name == "rtf" else 150.0)
        p.add_argument("--repeats", type=int, default=3)
        p.add_argument("--wall-s", type=float, default=60.0)
        p.add_argument("--out", default="station.png")
    a = ap.parse_args()
    if a.what is None:  # `make bench`: the two tables
        cmd_rtf(ap.parse_args(["rtf"]))
        cmd_live(ap.parse_args(["live"]))
    else:
        {"rtf": cmd_rtf, "live": cmd_live, "screenshot": cmd_screenshot}[a.what](a)


if __name__ == "__main__":
    main()
