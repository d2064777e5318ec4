"""The ground station's web server: one page, its static files, and a WebSocket per browser (aiohttp).

aiohttp because one established package gives the asyncio HTTP server, WebSockets and a test client,
with no separate ASGI server to pick and configure (Starlette needs uvicorn and a WebSocket library
beside it); the station is a handful of routes, so a framework's routing and validation layers
would add nothing.

Data flow: the vehicle link (:class:`~hoverfly.station.link.SimVehicle`, or any :class:`VehicleLink`)
fills a bounded queue; :meth:`Station._pump` empties it every ``poll_s``, updates the
:class:`~hoverfly.station.state.StationState`, encodes each message once and hands the text to every
browser's own bounded queue.  A browser too slow to keep up loses its queue and is sent the whole
current state instead (as on connecting), so a slow browser never holds the others or the vehicle
back.  Commands come back on the same socket; only a connection opened with the session token may
send them, and a goal is checked against the station's map before the vehicle sees it.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import math
import queue
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from typing import Any, Protocol

from aiohttp import WSMsgType, web

from hoverfly.station import protocol as P
from hoverfly.station.state import StationState

STATIC_FILES = {"index.html": "text/html", "station.js": "text/javascript", "station.css": "text/css"}
_CSP = "default-src 'self'; img-src 'self' data:; connect-src 'self'; style-src 'self'; script-src 'self'"


class VehicleLink(Protocol):
    """A vehicle as the station sees it (the simulated one: :class:`hoverfly.station.link.SimVehicle`)."""

    mission_id: int
    outbox: queue.Queue[P.Telemetry]

    def start(self) -> None: ...

    def command(self, cmd: P.Command) -> None: ...

    def stop(self, timeout_s: float = 30.0) -> None: ...


# (world, seed, mission id) -> a link not started yet
LinkFactory = Callable[[str, int, int], VehicleLink]


@dataclass
class Traffic:
    """What the station sent: messages and bytes per message type (to one browser), since the start."""

    started_wall_s: float
    messages: dict[str, int]
    bytes: dict[str, int]

    def as_dict(self) -> dict[str, Any]:
        return {
            "elapsed_s": time.perf_counter() - self.started_wall_s,
            "messages": dict(self.messages),
            "bytes": dict(self.bytes),
        }


_RESYNC = object()


class _Client:
    def __init__(self, ws: web.WebSocketResponse, can_control: bool, size: int) -> None:
        self.ws = ws
        self.can_control = can_control
        self.q: asyncio.Queue[Any] = asyncio.Queue(size)
        self.resyncing = False
        self.resyncs = 0

    def push(self, text: str) -> None:
        if self.resyncing:
            return
        try:
            self.q.put_nowait(text)
        except asyncio.QueueFull:
            self.resync()

    def resync(self, drop: bool = True) -> None:
        """Send the whole current state next (dropping what waits, unless not ``drop``)."""
        while drop and not self.q.empty():
            self.q.get_nowait()
        self.resyncing = True
        self.resyncs += 1
        self.q.put_nowait(_RESYNC)


class Station:
    """The server: ``make_link(world, seed, mission_id)`` builds the vehicle link of each mission;
    ``world`` and ``seed`` the first; ``worlds`` those a browser may start a mission in; ``token`` the
    session token controls need."""

    def __init__(
        self,
        make_link: LinkFactory,
        world: str,
        seed: int,
        worlds: tuple[str, ...],
        token: str | None = None,
        poll_s: float = 0.02,
        client_queue: int = 256,
        observers: tuple[Callable[[P.Telemetry], None], ...] = (),
    ) -> None:
        self.make_link = make_link
        self.worlds = worlds if world in worlds else (world, *worlds)
        self.token = token or secrets.token_urlsafe(12)
        self.poll_s = poll_s
        self.client_queue = client_queue
        self.observers = observers
        self.state = StationState()
        self.clients: set[_Client] = set()
        self.traffic = Traffic(time.perf_counter(), {}, {})
        self.mission_id = 0
        self._first = (world, seed)
        self.link: VehicleLink | None = None
        self._switching = False
        self._pump_task: asyncio.Task[None] | None = None
        self._static = {
            name: resources.files("hoverfly.station").joinpath("static", name).read_bytes() for name in STATIC_FILES
        }
        self.app = web.Application()
        self.app.router.add_get("/", self._index)
        self.app.router.add_get("/static/{name}", self._static_file)
        self.app.router.add_get("/ws", self._ws)
        self.app.router.add_get("/stats", self._stats)
        self.app.router.add_get("/favicon.ico", self._no_icon)
        self.app.on_startup.append(self._on_startup)
        self.app.on_shutdown.append(self._on_shutdown)

    # --- lifecycle ---------------------------------------------------------------------------------
    async def _on_startup(self, _app: web.Application) -> None:
        world, seed = self._first
        self.link = await asyncio.get_running_loop().run_in_executor(None, self.make_link, world, seed, 0)
        self.link.start()
        self._pump_task = asyncio.create_task(self._pump())

    async def _on_shutdown(self, _app: web.Application) -> None:
        if self._pump_task is not None:
            self._pump_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._pump_task
        for c in list(self.clients):
            await c.ws.close()
        if self.link is not None:
            await asyncio.get_running_loop().run_in_executor(None, self.link.stop)

    async def _pump(self) -> None:
        while True:
            link = self.link
            for _ in range(2000):
                if link is None:
                    break
                try:
                    msg = link.outbox.get_nowait()
                except queue.Empty:
                    break
                self._publish(msg)
            await asyncio.sleep(self.poll_s)

    def _publish(self, msg: P.Telemetry) -> None:
        if not self.state.apply(msg):
            return
        for obs in self.observers:
            obs(msg)
        self._broadcast(msg)

    def _count(self, msg: P.Message, n: int) -> None:
        name = P.TYPE_NAMES[type(msg)]
        self.traffic.messages[name] = self.traffic.messages.get(name, 0) + 1
        self.traffic.bytes[name] = self.traffic.bytes.get(name, 0) + n

    def _broadcast(self, msg: P.Message) -> None:
        text = P.encode(msg)
        self._count(msg, len(text))
        for c in self.clients:
            c.push(text)

    # --- HTTP ------------------------------------------------------------------------------------------
    async def _index(self, _request: web.Request) -> web.Response:
        return self._file("index.html")

    async def _static_file(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in STATIC_FILES:
            raise web.HTTPNotFound()
        return self._file(name)

    def _file(self, name: str) -> web.Response:
        return web.Response(
            body=self._static[name],
            content_type=STATIC_FILES[name],
            headers={"Content-Security-Policy": _CSP, "Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"},
        )

    async def _no_icon(self, _request: web.Request) -> web.Response:
        return web.Response(status=204)

    async def _stats(self, _request: web.Request) -> web.Response:
        return web.json_response(
            {
                **self.traffic.as_dict(),
                "clients": len(self.clients),
                "resyncs": sum(c.resyncs for c in self.clients),
                "mission_id": self.mission_id,
            }
        )

    # --- WebSocket ---------------------------------------------------------------------------------
    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        # No permessage-deflate: it cost the flight's process more than the whole station (the map tiles are
        # deflated already, and the scan points packed).
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=1 << 16, compress=False)
        await ws.prepare(request)
        token = request.query.get("token", "")
        client = _Client(
            ws, bool(token) and hmac.compare_digest(token.encode(), self.token.encode()), self.client_queue
        )
        self.clients.add(client)
        client.push(P.encode(P.Welcome(P.PROTOCOL_VERSION, client.can_control, self.worlds)))
        client.resync(drop=False)
        sender = asyncio.create_task(self._send_loop(client))
        try:
            async for m in ws:
                if m.type == WSMsgType.TEXT:
                    await self._on_text(client, m.data)
                elif m.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.discard(client)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender
        return ws

    async def _send_loop(self, client: _Client) -> None:
        with contextlib.suppress(ConnectionError, RuntimeError):
            while not client.ws.closed:
                item = await client.q.get()
                if item is _RESYNC:
                    client.resyncing = False
                    for msg in self.state.messages():
                        await client.ws.send_str(P.encode(msg))
                else:
                    await client.ws.send_str(item)

    async def _on_text(self, client: _Client, text: str) -> None:
        try:
            cmd = P.decode(text)
        except P.ProtocolError as e:
            await self._answer(client, _id_of(text), False, f"not understood: {e}")
            return
        if not isinstance(cmd, P.COMMAND_TYPES):
            await self._answer(client, _id_of(text), False, f"{type(cmd).__name__} is not a command")
            return
        accepted, reason = await self._command(client, cmd)
        await self._answer(client, cmd.id, accepted, reason)

    async def _answer(self, client: _Client, cmd_id: int, accepted: bool, reason: str) -> None:
        client.push(P.encode(P.CommandResult(cmd_id, accepted, reason)))

    async def _command(self, client: _Client, cmd: P.Command) -> tuple[bool, str]:
        if not client.can_control:
            return False, "refused: this page has no session token (open the URL the station printed)"
        if self._switching:
            return False, "refused: a new mission is starting"
        link = self.link
        if link is None:
            return False, "refused: no mission"
        if isinstance(cmd, P.NewMission):
            return await self._new_mission(cmd)
        status = self.state.latest.get(P.Status)
        if isinstance(status, P.Status) and status.ended:
            return False, f"refused: the mission has ended ({status.ended}); start a new one"
        if isinstance(cmd, P.GoalCommand):
            why = self.state.goal_refusal(cmd.x_m, cmd.y_m)
            if why is not None:
                return False, f"goal refused: {why}"
            link.command(cmd)
            return True, f"goal ({cmd.x_m:.2f}, {cmd.y_m:.2f}) m queued"
        link.command(cmd)
        return True, {
            P.ClearGoals: "goals cleared",
            P.SetExploring: "exploring " + ("on" if getattr(cmd, "on", False) else "off"),
            P.Hold: "holding" if getattr(cmd, "on", False) else "resuming",
            P.Land: "landing",
        }[type(cmd)]

    async def _new_mission(self, cmd: P.NewMission) -> tuple[bool, str]:
        if cmd.world not in self.worlds:
            return False, f"refused: world {cmd.world!r} is not one of {list(self.worlds)}"
        if cmd.seed < 0:
            return False, f"refused: seed {cmd.seed} must be >= 0"
        self._switching = True
        loop = asyncio.get_running_loop()
        try:
            old = self.link
            if old is not None:
                await loop.run_in_executor(None, old.stop)
            self.mission_id += 1
            try:
                self.link = await loop.run_in_executor(None, self.make_link, cmd.world, cmd.seed, self.mission_id)
            except Exception as e:  # e.g. a world file that no longer loads: the old mission has stopped
                return False, f"refused: mission {self.mission_id} in {cmd.world!r} could not start: {e}"
            self.link.start()
        finally:
            self._switching = False
        return True, f"mission {self.mission_id} started in {cmd.world!r}, seed {cmd.seed}"


def _id_of(text: str) -> int:
    with contextlib.suppress(ValueError, TypeError, AttributeError):
        v = json.loads(text).get("id")
        if isinstance(v, int) and not isinstance(v, bool):
            return v
    return -1


async def serve(station: Station, host: str, port: int) -> tuple[web.AppRunner, str]:
    """Start ``station`` on ``host``:``port`` (0: any free port); the runner and the page's URL with the token."""
    runner = web.AppRunner(station.app, access_log=None, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    addr = runner.addresses[0]
    h = f"[{addr[0]}]" if ":" in str(addr[0]) else addr[0]
    return runner, f"http://{h}:{addr[1]}/?token={station.token}"


class ServerThread:
    """A station served from a thread of its own with its own event loop (for tests and benchmarks):
    ``with ServerThread(station) as s: ... s.url ...``; leaving the block stops the server and the vehicle."""

    def __init__(self, station: Station, host: str = "127.0.0.1", port: int = 0, timeout_s: float = 60.0) -> None:
        self.station = station
        self.host, self.port, self.timeout_s = host, port, timeout_s
        self.url = ""
        self.cpu_s = math.nan  # once stopped: the CPU time of the server's thread
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._main, name="station-server", daemon=True)

    def _main(self) -> None:
        c0 = time.thread_time()

        async def main() -> None:
            self._loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()
            try:
                runner, self.url = await serve(self.station, self.host, self.port)
            except BaseException as e:
                self._error = e
                self._ready.set()
                raise
            self._ready.set()
            try:
                await self._stop.wait()
            finally:
                await runner.cleanup()

        with contextlib.suppress(Exception):
            asyncio.run(main())
        self.cpu_s = time.thread_time() - c0

    def __enter__(self) -> ServerThread:
        self._thread.start()
        if not self._ready.wait(self.timeout_s):
            raise TimeoutError(f"the station did not start within {self.timeout_s} s")
        if self._error is not None:
            raise RuntimeError(f"the station did not start: {self._error}") from self._error
        return self

    def __exit__(self, *_exc: object) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(self.timeout_s)
