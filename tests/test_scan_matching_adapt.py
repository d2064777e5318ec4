"""Fitting the laser odometry to a log: the probe measures the motion between scans, the wide matcher is chosen
only when the configured window would not cover it, and the choice is written so the run repeats."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.config import HoverflyConfig
from hoverfly.io.logs import load_scan_log
from hoverfly.pipelines.simulate import run_scripted_flight
from hoverfly.scan_matching.adapt import adapt_odometry, profile_scans
from hoverfly.scan_matching.config import MatchConfig, OdometryConfig
from hoverfly.world.builtin import builtin_world


def test_a_sparse_log_gets_the_wide_matcher_and_the_choice_repeats(tmp_path: Path) -> None:
    from test_replay_command import _write_log

    log = tmp_path / "syn-corrected.log"
    _write_log(log)  # scans 0.6 m apart
    profile = profile_scans(load_scan_log(log).scans)
    assert profile.matched_pairs >= 10 and profile.step_median_m == pytest.approx(0.6, abs=0.05)
    m, o, why = adapt_odometry(MatchConfig(), OdometryConfig(), profile)
    assert m.window_xy_m == 1.6 and o.keyframe_policy == "local_map" and o.retry_last_motion
    assert "exceeds the configured window" in why
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["scanmatch", str(log), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "chose the wide matcher" in r.output
    written = yaml.safe_load((out / "config.yaml").read_text())
    assert written["onboard"]["match"]["window_xy_m"] == 1.6 and written["run"]["adapt"] is False
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["adapted_matcher"] == "wide" and metrics["failed_scans"] == 0
    again = tmp_path / "again"
    r = CliRunner().invoke(app, ["scanmatch", str(log), "--config", str(out / "config.yaml"), "--out", str(again)])
    assert r.exit_code == 0 and "chose" not in r.output
    assert (out / "trajectory.tum").read_text() == (again / "trajectory.tum").read_text()
    # A preset is the user's choice: no probe then.
    r = CliRunner().invoke(app, ["scanmatch", str(log), "--preset", "wide", "--out", str(tmp_path / "p")])
    assert r.exit_code == 0 and "chose" not in r.output


def test_a_dense_flight_log_keeps_the_configured_window(tmp_path: Path) -> None:
    run_scripted_flight(builtin_world("room"), tmp_path, HoverflyConfig(), quiet=True, duration_s=3.0)
    profile = profile_scans(load_scan_log(tmp_path / "flight.log.bz2").scans)
    assert profile.matched_pairs >= 10 and profile.step_p95_m < 0.05
    m, o, why = adapt_odometry(MatchConfig(), OdometryConfig(), profile)
    assert m == MatchConfig() and o == OdometryConfig() and why.startswith("kept the configured window")
