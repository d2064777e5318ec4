"""The ground station in a real browser: the system's Chromium, driven by Playwright, against
``hoverfly station`` (its own process, as an operator starts it) flying a simulated mission in `room`
at 4x real time.  The tests run in order on one station and page: the map and pose update,
exploration toggles, a clicked goal is flown to, a refused goal shows its reason, a reconnecting page
(and a second one) gets the current state, landing and a new mission."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

pytest.importorskip("aiohttp", reason="the station extra (aiohttp) is not installed: pip install -e '.[station]'")
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed: pip install -e '.[dev]'")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip("no Chromium on this machine: apt-get install chromium (as .ci/run does)", allow_module_level=True)

TOKEN = "browser-test"


@pytest.fixture(scope="module")
def server_url() -> Iterator[str]:
    cmd = [sys.executable, "-m", "hoverfly.cli", "station", "--world", "room", "--port", "0", "--speed", "4"]
    cmd += ["--no-explore", "--token", TOKEN, "--max-duration", "600"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
    assert proc.stdout is not None
    lines = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120.0:
        line = proc.stdout.readline()
        lines.append(line)
        if line.startswith("hoverfly station: http") or not line:
            break
    if not lines[-1].startswith("hoverfly station: http"):
        proc.kill()
        raise AssertionError("hoverfly station did not print its URL:\n" + "".join(lines))
    assert lines[-1].split("?token=")[1].strip() == TOKEN
    try:
        yield lines[-1].split(": ", 1)[1].strip()
    finally:
        proc.send_signal(signal.SIGTERM)  # as Ctrl-C: it lands the vehicle and stops
        try:
            proc.wait(30.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
        assert proc.returncode == 0, proc.stdout.read()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(server_url: str, browser: Any) -> Iterator[Any]:
    pg = browser.new_page(viewport={"width": 1280, "height": 800})
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(server_url)
    yield pg
    assert not errors, errors
    pg.close()


def wait_for(page: Any, js: str, timeout_s: float = 30.0) -> Any:
    """Poll the page until the expression ``js`` is truthy; its value."""
    t0 = time.monotonic()
    while True:
        v = page.evaluate(js)
        if v:
            return v
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"the page never satisfied {js!r} in {timeout_s} s")
        time.sleep(0.1)


def until(pred: Callable[[], Any], what: str, timeout_s: float = 30.0) -> Any:
    t0 = time.monotonic()
    while not (v := pred()):
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        time.sleep(0.1)
    return v


def last_result(page: Any) -> dict[str, Any]:
    return page.evaluate("station.results[station.results.length - 1]")  # type: ignore[no-any-return]


def test_the_page_shows_the_map_and_the_pose_as_they_update(page: Any) -> None:
    wait_for(page, "station.connected && station.canControl && station.tiles.size > 0 && station.pose")
    t0 = page.evaluate("station.pose.t_s")
    n0 = page.evaluate("station.stats.tilesDecoded")
    wait_for(page, f"station.pose.t_s > {t0} + 1 && station.stats.tilesDecoded > {n0}")
    assert page.evaluate("station.scan.points_m.length") > 100
    assert "hovering" in page.inner_text("#status")
    assert page.evaluate("station.stats.frames") > 2


def test_exploration_toggles_on_and_off(page: Any) -> None:
    page.click("#explore")
    wait_for(page, "station.status.exploring && station.status.mode === 'exploring'")
    assert page.get_attribute("#explore", "aria-pressed") == "true"
    page.click("#explore")
    wait_for(page, "!station.status.exploring && station.status.mode === 'hovering'")
    assert page.inner_text("#explore") == "Explore: off"


def test_a_clicked_goal_is_flown_to(page: Any) -> None:
    x0, y0 = page.evaluate("station.pose.position_m.slice(0, 2)")
    goal = (x0 + 1.0, y0 + 0.5)
    cx, cy = page.evaluate(f"station.worldToClient({goal[0]}, {goal[1]})")
    page.mouse.click(cx, cy)
    wait_for(page, "station.results.length > 0")
    r = last_result(page)
    assert r["accepted"], r
    wait_for(page, "station.status.mode.startsWith('goal')", 10.0)
    assert page.locator("#goals li").count() == 1

    def near() -> bool:
        x, y = page.evaluate("station.pose.position_m.slice(0, 2)")
        return math.hypot(x - goal[0], y - goal[1]) < 0.35

    until(near, "the vehicle at the clicked goal", 60.0)
    wait_for(page, "station.status.mode === 'hovering' && station.plan.queued_goals_xy_m.length === 0")


def test_a_goal_outside_the_map_is_refused_with_the_reason_shown(page: Any) -> None:
    _, y0, x1, y1 = page.evaluate("station.extent")
    n = page.evaluate("station.results.length")
    cx, cy = page.evaluate(f"station.worldToClient({x1 + 0.2}, {(y0 + y1) / 2})")
    page.mouse.click(cx, cy)
    wait_for(page, f"station.results.length > {n}")
    r = last_result(page)
    assert not r["accepted"] and "outside the map" in r["reason"], r
    assert "outside the map" in page.inner_text("#log li.refused")
    assert page.evaluate("station.plan.queued_goals_xy_m.length") == 0


def test_a_reconnecting_page_and_a_second_one_get_the_current_state(page: Any, browser: Any, server_url: str) -> None:
    tiles = page.evaluate("station.tiles.size")
    trail = page.evaluate("station.trail.length")
    page.evaluate("station.disconnect()")
    wait_for(page, "!station.connected", 5.0)
    wait_for(page, f"station.connected && station.tiles.size >= {tiles} && station.trail.length >= {trail}")
    other = browser.new_page()
    other.goto(server_url.split("?")[0])  # without the token: it may watch, not command
    wait_for(other, f"station.connected && station.tiles.size >= {tiles} && station.trail.length >= {trail}")
    assert other.evaluate("station.canControl") is False
    assert other.is_disabled("#land") and other.is_visible("#viewonly")
    other.close()


def test_land_then_start_a_new_mission(page: Any) -> None:
    page.click("#land")
    wait_for(page, "station.status && station.status.ended === 'landed'")
    assert page.is_disabled("#land")
    page.fill("#seed", "1")
    page.click("#start")
    wait_for(page, "station.info.mission_id === 1 && station.info.seed === 1 && station.tiles.size > 0", 60.0)
    wait_for(page, "station.status && station.status.mission_id === 1 && !station.status.ended")
