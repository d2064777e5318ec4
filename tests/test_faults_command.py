"""``hoverfly faults`` (pipelines/faults.py): the default set, the table and the run folders, bad input."""

from __future__ import annotations

import bz2
import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.io.flightlog import FLIGHT_LOG_NAME
from hoverfly.pipelines.faults import (
    COLUMNS,
    DEFAULT_FAULTS,
    DEFAULT_WORLDS,
    check_run_folder,
    parse_kinds,
    parse_worlds,
)
from hoverfly.sim.config import FaultKind


def test_the_default_set_flies_every_fault_kind_in_two_worlds() -> None:
    assert {f.kind for f in DEFAULT_FAULTS.values()} == set(FaultKind)
    assert len({w for w, _ in DEFAULT_WORLDS}) >= 2
    assert {m for _, m in DEFAULT_WORLDS} == {"route", "explore"}


@pytest.fixture(scope="module")
def suite(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    out = tmp_path_factory.mktemp("faults") / "suite"
    args = ["faults", "--out", str(out), "--worlds", "room", "--faults", "laser_dropout_long"]
    r = CliRunner().invoke(app, [*args, "--duration", "17"])
    return out, r.exit_code, r.output


def test_the_command_writes_one_row_and_one_intact_folder_per_run(suite: tuple[Path, int, str]) -> None:
    out, code, output = suite
    assert code == 0, output
    with (out / "faults.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["fault"] for r in rows] == ["laser_dropout_long"]
    (landed,) = rows
    assert list(landed) == list(COLUMNS) and landed["world"] == "room" and landed["mission"] == "route"
    assert landed["ended"] == "landed_failsafe" and landed["collisions"] == "0"
    assert "failsafe_hold" in landed["vehicle_did"] and "failsafe_land" in landed["vehicle_did"]
    assert landed["log_intact"] == "yes" and float(landed["est_error_max_m"]) < 0.5
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["ended"] == "complete" and summary["runs"] == 1 and summary["landed_failsafe"] == 1
    assert (out / "config.yaml").is_file() and (out / "faults.md").read_text().count("\n") == 2 + 1
    events = (out / "room-route-laser_dropout_long" / "failsafe_events.csv").read_text()
    assert events.startswith("t_s,event,reason\n") and "laser gone" in events


def test_a_broken_run_folder_is_reported(suite: tuple[Path, int, str], tmp_path: Path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(suite[0] / "room-route-laser_dropout_long", run)
    assert check_run_folder(run) == ""
    log = run / FLIGHT_LOG_NAME
    data = bz2.decompress(log.read_bytes())
    log.write_bytes(bz2.compress(data)[:-200])  # cut short, as a killed writer leaves it
    assert "truncated" in check_run_folder(run) or FLIGHT_LOG_NAME in check_run_folder(run)
    metrics = json.loads((run / "metrics.json").read_text())
    del metrics["ended"]
    (run / "metrics.json").write_text(json.dumps(metrics))
    assert check_run_folder(run) == "metrics.json has no 'ended'"


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--faults", "laser_dropout,nope"], "unknown fault"),
        (["--worlds", "room:fly"], "must be one of"),
        (["--worlds", "atlantis"], "atlantis"),
        (["--duration", "5"], "must exceed the faults' start"),
        (["--set", "sim.faults=[{kind: gust, start_s: 1, duration_s: 1}]"], "already schedules faults"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args: list[str], match: str, tmp_path: Path) -> None:
    r = CliRunner().invoke(app, ["faults", "--out", str(tmp_path / "x"), *args])
    assert r.exit_code == 2, r.output
    assert match in r.output and "Traceback" not in r.output


def test_parse_helpers() -> None:
    assert parse_worlds("room, lab:explore") == (("room", "route"), ("lab", "explore"))
    assert parse_worlds(None) == DEFAULT_WORLDS
    assert parse_kinds("gust") == ("gust",)
    with pytest.raises(ValueError, match="no world"):
        parse_worlds(" , ")


def test_a_failsafe_landing_exits_with_code_5(tmp_path: Path) -> None:
    # fly --goals runs the mission; the laser goes for good at 2 s: hold, land, exit 5 with the reason.
    fault = "sim.faults=[{kind: laser_dropout, start_s: 2.0, duration_s: .inf}]"
    args = ["fly", "--world", "room", "--goals", "3.5,3.0", "--duration", "20", "--no-flight-log", "--set", fault]
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run")])
    assert r.exit_code == 5, r.output
    assert "landed_failsafe" in r.output and "laser gone" in r.output


def test_faults_is_a_campaign_pipeline(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from hoverfly.campaign import expand_jobs, spec_from_dict
    from hoverfly.campaign.worker import run_job
    from hoverfly.pipelines import faults as faults_mod

    spec = spec_from_dict({"pipeline": "faults", "axes": {"worlds": ["room", "lab"]}, "metrics": ["collisions"]})
    jobs = expand_jobs(spec)
    assert [j.params["world"] for j in jobs] == ["room", "lab"]
    seen: list[tuple] = []
    monkeypatch.setattr(faults_mod, "run_faults", lambda out, cfg, worlds, **kw: seen.append((worlds, kw)) or {})
    for j in jobs:
        run_job(j.payload(), tmp_path / j.name)
    assert [w for w, _ in seen] == [(("room", "route"),), (("lab", "route"),)]
    assert seen[0][1]["duration_s"] == 30.0
