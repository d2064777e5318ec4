"""Ctrl-C and SIGTERM sent to a real ``hoverfly`` process: the run stops at a safe point, its folder is
consistent (config.yaml, metrics.json with ``ended``, the trajectory so far), no child process is left, and the
exit code says what happened."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
INTEL = REAL / "carmen_corrected" / "intel-corrected.log.gz"


def _start(args: list[str]) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "hoverfly.cli", *args],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )


def _wait_for(p: subprocess.Popen[str], text: str, timeout_s: float = 120.0) -> None:
    assert p.stderr is not None
    t0 = time.monotonic()
    seen = []
    while time.monotonic() - t0 < timeout_s:
        line = p.stderr.readline()
        if not line and p.poll() is not None:
            break
        seen.append(line)
        if text in line:
            return
    p.kill()
    raise AssertionError(f"never saw {text!r}; stderr: {''.join(seen)[-2000:]}")


def _group_gone(pgid: int) -> bool:
    for _ in range(50):
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.skipif(not INTEL.exists(), reason=f"the shared real logs are not here ({INTEL})")
def test_ctrl_c_during_scanmatch_leaves_the_scans_done(tmp_path: Path) -> None:
    out = tmp_path / "sm"
    p = _start(["scanmatch", str(INTEL), "--out", str(out)])
    _wait_for(p, "/ 910 scans")
    p.send_signal(signal.SIGINT)
    assert p.wait(timeout=60) == 130
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "interrupted" and 0 < m["scans"] < 910
    assert (out / "config.yaml").exists() and len((out / "trajectory.tum").read_text().splitlines()) == m["scans"] + 1
    assert _group_gone(p.pid)


@pytest.mark.skipif(not INTEL.exists(), reason=f"the shared real logs are not here ({INTEL})")
def test_sigterm_during_replay_writes_a_consistent_folder(tmp_path: Path) -> None:
    out = tmp_path / "replay"
    p = _start(["replay", str(INTEL), "--particles", "4", "--no-pose-graph", "--out", str(out)])
    _wait_for(p, "/ 910 scans")
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) == 143
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "terminated" and m["scans"] > 0
    assert (out / "map.pgm").exists() and (out / "trajectory.tum").exists()
    assert _group_gone(p.pid)


def test_sigterm_during_a_mission_stops_the_slam_worker_and_keeps_the_map(tmp_path: Path) -> None:
    out = tmp_path / "explore"
    p = _start(["explore", "--world", "room", "--max-duration", "120", "--out", str(out)])
    _wait_for(p, "s simulated")
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) == 143
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "terminated" and m["duration_s"] < 120
    for name in ("config.yaml", "map.pgm", "map.yaml", "estimate.tum", "truth.tum", "flight.log.bz2"):
        assert (out / name).exists(), name
    assert _group_gone(p.pid), "a child of the mission (the SLAM worker) outlived it"


def test_a_collision_is_not_exit_code_0(tmp_path: Path) -> None:
    out = tmp_path / "hit"
    script = tmp_path / "pitch.csv"  # hover, then pitch forward until the wall
    script.write_text("t_s,pitch_rad,roll_rad,thrust,yaw_rate_radps\n0,0,0,0.5,0\n2,0.15,0,0.52,0\n20,0.15,0,0.52,0\n")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "hoverfly.cli",
            "simulate",
            "--world",
            "room",
            "--commands",
            str(script),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 3, r.stderr
    assert json.loads((out / "metrics.json").read_text())["ended"] == "collision"
    assert "the run ended: collision: prism" in r.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["fly", "--world", "room", "--waypoints", "-5,2"], "--waypoints: point 1 (-5, 2) is outside the world"),
        (["fly", "--world", "room", "--waypoints", "4,3;4.0,-0.1"], "--waypoints: point 2 (4, -0.1)"),
        (["fly", "--world", "room", "--goals", "40,2"], "--goals: goal 1 (40, 2) is outside the world"),
        (["explore", "--world", "room", "--start", "-3,0"], "--start '-3,0': (-3, 0) is outside the world"),
    ],
)
def test_points_outside_the_world_or_in_walls_are_refused_up_front(
    tmp_path: Path, args: list[str], message: str
) -> None:
    from typer.testing import CliRunner

    from hoverfly.cli import app

    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and message in r.output, r.output
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_a_full_disk_leaves_no_half_file_and_exits_4(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    import hoverfly.io.atomic
    from hoverfly.cli import main
    from test_replay_command import _write_log

    log = tmp_path / "syn-corrected.log"
    _write_log(log)
    real_replace = os.replace

    def full(src: str, dst: str) -> None:
        if str(dst).endswith(".pgm"):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(hoverfly.io.atomic.os, "replace", full)
    monkeypatch.setattr("hoverfly.signals.install", lambda: None)  # keep pytest's own Ctrl-C
    out = tmp_path / "run"
    monkeypatch.setattr(sys, "argv", ["hoverfly", "replay", str(log), "--particles", "2", "--out", str(out)])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 4
    assert not (out / "map.pgm").exists() and not list(out.glob(".*.tmp"))
    assert (out / "config.yaml").exists() and (out / "trajectory.tum").exists()
