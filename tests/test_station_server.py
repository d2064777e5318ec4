"""The station's server with a fake vehicle (no simulator, no browser): the page, the socket, the token,
goal checks, reconnects, slow browsers and new missions; and the real link never waiting for a station."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import queue
from collections.abc import Awaitable, Callable
from typing import Any

import numpy as np
import pytest

pytest.importorskip("aiohttp", reason="the station extra (aiohttp) is not installed: pip install -e '.[station]'")

from aiohttp.test_utils import TestClient, TestServer

from hoverfly.config import preset_config
from hoverfly.pipelines.fly import default_model
from hoverfly.runtime.mission import Mission
from hoverfly.station import protocol as P
from hoverfly.station.link import LinkConfig, SimVehicle
from hoverfly.station.server import Station
from hoverfly.world.builtin import builtin_world


class FakeLink:
    """A vehicle that reports a mapped 6.4 x 6.4 m square and records the commands it is sent."""

    def __init__(self, world: str, seed: int, mission_id: int) -> None:
        self.world, self.seed, self.mission_id = world, seed, mission_id
        self.outbox: queue.Queue[P.Telemetry] = queue.Queue(1000)
        self.commands: list[P.Command] = []
        self.started = self.stopped = False

    def start(self) -> None:
        self.started = True
        mid = self.mission_id
        info = P.MissionInfo(mid, self.world, self.seed, (1.0, 1.0, 0.0), 0.1, 64, (0.0, 0.0), 0.65, 0.25, 0.35, 1.0, 0)
        self.outbox.put(info)
        lo = np.full((64, 64), -3.0, np.float32)
        lo[:, 40] = 3.0  # a wall at x = 4.05 m
        self.outbox.put(P.MapUpdate(mid, 0, 0.5, (0.0, 0.0, 6.4, 6.4), (P.encode_tile(0, 0, lo),), True))
        self.outbox.put(P.Trail(mid, 0, ((1.0, 1.0), (1.1, 1.0))))
        self.outbox.put(status(mid))

    def command(self, cmd: P.Command) -> None:
        self.commands.append(cmd)

    def stop(self, timeout_s: float = 30.0) -> None:
        self.stopped = True


def status(mid: int, t_s: float = 1.0, ended: str = "") -> P.Status:
    return P.Status(
        mid, t_s, "exploring", ended, "", True, False, "inline", 3, 1.0, 0, 3, 0.01, 40, 0, 0, 0, "", (), 1.0, 0
    )


Run = Callable[[TestClient[Any, Any], Station, list[FakeLink]], Awaitable[None]]


def serve(test: Run, **kw: Any) -> None:
    links: list[FakeLink] = []

    def make(world: str, seed: int, mid: int) -> FakeLink:
        links.append(FakeLink(world, seed, mid))
        return links[-1]

    st = Station(make, "room", 0, ("room", "lab"), token="sesame", poll_s=0.005, **kw)

    async def main() -> None:
        async with TestClient(TestServer(st.app)) as client:
            await test(client, st, links)

    asyncio.run(asyncio.wait_for(main(), 30.0))


async def until(ws: Any, pred: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
    """The first message from ``ws`` that ``pred`` accepts (failing after 5 s)."""
    async with asyncio.timeout(5.0):
        while True:
            m = json.loads((await ws.receive()).data)
            if pred(m):
                return m


def command(ws: Any, msg: P.Command) -> Awaitable[None]:
    return ws.send_str(P.encode(msg))  # type: ignore[no-any-return]


def test_the_page_and_its_static_files_are_served_with_a_strict_policy() -> None:
    async def t(client: TestClient[Any, Any], st: Station, links: list[FakeLink]) -> None:
        r = await client.get("/?token=sesame")
        assert r.status == 200 and "hoverfly ground station" in await r.text()
        assert "default-src 'self'" in r.headers["Content-Security-Policy"]
        for name in ("station.js", "station.css"):
            r = await client.get(f"/static/{name}")
            assert r.status == 200 and len(await r.read()) > 1000
        assert (await client.get("/static/../server.py")).status == 404
        assert (await client.get("/static/nope.js")).status == 404

    serve(t)


def test_controls_need_the_token_and_goals_are_checked_before_the_vehicle_sees_them() -> None:
    async def t(client: TestClient[Any, Any], st: Station, links: list[FakeLink]) -> None:
        viewer = await client.ws_connect("/ws")
        w = await until(viewer, lambda m: m["type"] == "welcome")
        assert w["can_control"] is False and w["worlds"] == ["room", "lab"]
        await command(viewer, P.Land(1))
        r = await until(viewer, lambda m: m["type"] == "command_result")
        assert r == {"v": 1, "type": "command_result", "id": 1, "accepted": False, "reason": r["reason"]}
        assert "session token" in r["reason"]
        bad = await client.ws_connect("/ws?token=sesame2")
        assert (await until(bad, lambda m: m["type"] == "welcome"))["can_control"] is False

        op = await client.ws_connect("/ws?token=sesame")
        assert (await until(op, lambda m: m["type"] == "welcome"))["can_control"] is True
        await until(op, lambda m: m["type"] == "map_update")
        answers = {}
        for i, (x, y) in enumerate([(2.0, 3.0), (4.0, 3.0), (20.0, 3.0)]):
            await command(op, P.GoalCommand(10 + i, x, y))
            answers[10 + i] = await until(op, lambda m: m["type"] == "command_result")
        assert answers[10]["accepted"] and "queued" in answers[10]["reason"]
        assert not answers[11]["accepted"] and "in an obstacle" in answers[11]["reason"]
        assert not answers[12]["accepted"] and "outside the map" in answers[12]["reason"]
        for i, cmd in enumerate([P.SetExploring(20, False), P.Hold(21, True), P.ClearGoals(22), P.Land(23)]):
            await command(op, cmd)
            r = await until(op, lambda m: m["type"] == "command_result")
            assert r["id"] == 20 + i and r["accepted"], r
        assert links[0].commands == [P.GoalCommand(10, 2.0, 3.0), P.SetExploring(20, False), P.Hold(21, True),
                                     P.ClearGoals(22), P.Land(23)]  # fmt: skip
        await op.send_str('{"v": 1, "type": "goal", "id": 30, "x_m": "north"}')
        r = await until(op, lambda m: m["type"] == "command_result")
        assert r["id"] == 30 and not r["accepted"] and "expected a finite number" in r["reason"]
        await op.send_str(P.encode(P.CommandResult(31, True, "")))
        r = await until(op, lambda m: m["type"] == "command_result")
        assert r["id"] == 31 and "not a command" in r["reason"]
        # An ended mission takes no more commands but a new mission.
        links[0].outbox.put(status(0, 2.0, ended="landed"))
        await until(op, lambda m: m["type"] == "status" and m["ended"])
        await command(op, P.GoalCommand(32, 2.0, 3.0))
        r = await until(op, lambda m: m["type"] == "command_result")
        assert not r["accepted"] and "has ended (landed)" in r["reason"]

    serve(t)


def test_a_reconnecting_browser_gets_the_current_state_and_several_watch_at_once() -> None:
    async def t(client: TestClient[Any, Any], st: Station, links: list[FakeLink]) -> None:
        a = await client.ws_connect("/ws")
        await until(a, lambda m: m["type"] == "trail")
        links[0].outbox.put(P.Trail(0, 2, ((1.2, 1.0),)))
        assert (await until(a, lambda m: m["type"] == "trail"))["start"] == 2
        b = await client.ws_connect("/ws")
        await a.close()
        # b came late: it is sent the state first, the whole trail in one message.
        first = [await until(b, lambda m: True) for _ in range(5)]
        assert [m["type"] for m in first] == ["welcome", "mission_info", "map_update", "trail", "status"]
        assert first[2]["reset"] and len(first[2]["tiles"]) == 1
        assert first[3]["start"] == 0 and first[3]["xy_m"] == [[1.0, 1.0], [1.1, 1.0], [1.2, 1.0]]
        c = await client.ws_connect("/ws")
        links[0].outbox.put(status(0, 5.0))
        for ws in (b, c):
            assert (await until(ws, lambda m: m["type"] == "status" and m["t_s"] == 5.0))["mode"] == "exploring"
        stats = await (await client.get("/stats")).json()
        assert stats["clients"] == 2 and stats["bytes"]["map_update"] > 0

    serve(t)


def test_a_slow_browser_is_resynced_instead_of_holding_anything_back() -> None:
    async def t(client: TestClient[Any, Any], st: Station, links: list[FakeLink]) -> None:
        ws = await client.ws_connect("/ws")
        await until(ws, lambda m: m["type"] == "status")
        for i in range(50):  # more than its queue holds, while it reads nothing
            links[0].outbox.put(status(0, 10.0 + i))
        await asyncio.sleep(0.2)
        got = []
        while True:
            m = await until(ws, lambda m: True)
            got.append(m["type"])
            if m["type"] == "status" and m["t_s"] == 59.0:
                break
        assert "mission_info" in got  # the state again, then the latest
        assert len(got) < 50

    serve(t, client_queue=8)


def test_a_new_mission_stops_the_old_vehicle_and_starts_from_a_clean_state() -> None:
    async def t(client: TestClient[Any, Any], st: Station, links: list[FakeLink]) -> None:
        ws = await client.ws_connect("/ws?token=sesame")
        await until(ws, lambda m: m["type"] == "status")
        await command(ws, P.NewMission(1, "hallways", 3))
        r = await until(ws, lambda m: m["type"] == "command_result")
        assert not r["accepted"] and "not one of ['room', 'lab']" in r["reason"]
        await command(ws, P.NewMission(2, "lab", 3))
        got: dict[str, dict[str, Any]] = {}
        while len(got) < 2:  # in either order
            m = await until(ws, lambda m: m["type"] in ("mission_info", "command_result"))
            got[m["type"]] = m
        info, r = got["mission_info"], got["command_result"]
        assert info["mission_id"] == 1 and info["world"] == "lab" and info["seed"] == 3
        assert r["accepted"] and "mission 1 started in 'lab'" in r["reason"]
        assert links[0].stopped and links[1].started
        links[0].outbox.put(status(0, 99.0))  # the old vehicle's late words are not heard
        await asyncio.sleep(0.05)
        assert st.state.latest[P.Status].mission_id == 1  # type: ignore[attr-defined]

    serve(t)


def test_the_vehicle_never_waits_for_a_dead_station_and_flies_to_an_operator_goal() -> None:
    world = builtin_world("room")
    sx, sy, _, syaw = world.start_xyz_yaw  # type: ignore[misc]
    cfg = preset_config("flight")
    link = SimVehicle(
        world, "room", cfg, default_model(), (sx, sy, 1.0, syaw), 0, LinkConfig(speed=0.0, queue_size=8), False, 12.0
    )
    link.command(P.GoalCommand(1, sx + 1.2, sy))  # before the mission exists: kept for it
    link.start()
    link.join(120.0)  # nobody reads its queue
    assert not link.alive
    m = link.mission
    assert m is not None and m.operated and not m.exploring
    assert link.dropped > 10 and link.outbox.qsize() == 8
    assert m.ended == "timeout", m.reason
    est = np.array(m.stack.log.position_m[-1][:2])
    assert np.linalg.norm(est - [sx + 1.2, sy]) < 0.4
    assert len(m.queued_goals_xy) == 0 and m.log.goals_xyt


def test_operator_commands_are_checked_and_wait_for_the_control_tick() -> None:
    world = builtin_world("room")
    sx, sy, _, syaw = world.start_xyz_yaw  # type: ignore[misc]
    cfg = preset_config("flight")
    cfg = dataclasses.replace(cfg, slam=dataclasses.replace(cfg.slam, enabled=False))
    m = Mission(cfg, default_model(), (sx, sy, 1.0, syaw))
    with pytest.raises(ValueError, match="kind one of"):
        m.send("teleport")
    with pytest.raises(ValueError, match="xy_m only for goal"):
        m.send("goal")
    with pytest.raises(ValueError, match="xy_m only for goal"):
        m.send("land", (1.0, 2.0))
    m.send("goal", (1.0, 2.0))
    m.send("hold")
    assert not m.operated and len(m.inbox) == 2  # nothing happens before the mission's own tick
    m.command(0.01)
    assert m.operated and m.held and not m.inbox
    assert m.queued_goals_xy.tolist() == [[1.0, 2.0]]
    m.send("clear")
    m.send("land")
    m.command(0.02)
    assert len(m.queued_goals_xy) == 0 and m.ended == "landed" and m.stop()
