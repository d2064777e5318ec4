"""The root configuration: every section shown, presets and layers, errors naming the file, section and field,
and every run repeated from its own config.yaml."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.config import HoverflyConfig, build_config, preset_config, preset_names, to_dict
from hoverfly.validation import ConfigError

SECTIONS = ["sim", "onboard", "slam", "exploration", "mission", "sysid", "replay", "run"]


def test_hoverfly_config_shows_every_section_and_the_presets() -> None:
    r = CliRunner().invoke(app, ["config", "--preset", "flight"])
    assert r.exit_code == 0, r.output
    data = yaml.safe_load(r.stdout)
    assert list(data) == SECTIONS
    assert data["onboard"]["match"]["window_xy_m"] == 0.05 and data["slam"]["rbpf"]["particles"] == 10
    assert {"flight", "replay", "wide"} <= set(preset_names())
    listed = CliRunner().invoke(app, ["config", "--list"])
    assert "flight" in listed.stdout and "replay" in listed.stdout


def test_a_user_file_changes_any_tuned_value(tmp_path: Path) -> None:
    f = tmp_path / "mine.yaml"
    f.write_text(
        "slam:\n  rbpf:\n    particles: 60\nexploration:\n  strategy: nearest\nmission:\n  waypoint_radius_m: 0.5\n"
    )
    cfg = build_config("flight", [f])
    assert cfg.slam.rbpf.particles == 60 and cfg.exploration.strategy == "nearest"
    assert cfg.mission.waypoint_radius_m == 0.5
    # The rest of the flight preset stays under the user's file.
    assert cfg.slam.rbpf.linear_update_m == 0.4 and cfg.onboard.match.window_xy_m == 0.05
    r = CliRunner().invoke(app, ["config", "--preset", "flight", "--config", str(f), "--set", "slam.rbpf.threads=2"])
    shown = yaml.safe_load(r.stdout)
    assert shown["slam"]["rbpf"]["particles"] == 60 and shown["slam"]["rbpf"]["threads"] == 2
    # Layers merge in order: defaults, preset, file, command line.
    assert build_config("flight", [f], {"slam.rbpf.particles": 7}).slam.rbpf.particles == 7
    assert preset_config("replay").slam.rbpf.linear_update_m == 0.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("slam:\n  rbpf:\n    particles: 0\n", r"bad\.yaml: slam\.rbpf: RbpfConfig\.particles"),
        ("slam:\n  rbpf:\n    particle: 3\n", r"bad\.yaml: slam\.rbpf: unknown field\(s\) \['particle'\]"),
        ("exploration:\n  strategy: random\n", r"bad\.yaml: exploration\.strategy = 'random': must be one of"),
        ("onboard:\n  match:\n    sigma_m: fast\n", r"bad\.yaml: onboard\.match\.sigma_m: expected a number"),
        ("planets: 3\n", r"bad\.yaml: HoverflyConfig: unknown field\(s\) \['planets'\]; allowed: \['sim', 'onboard'"),
        ("- 1\n- 2\n", r"bad\.yaml: expected a mapping of sections"),
        ("a: [\n", r"bad\.yaml: not valid YAML"),
    ],
)
def test_errors_name_the_file_the_section_and_the_field(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=message):
        build_config("flight", [f])
    r = CliRunner().invoke(app, ["fly", "--config", str(f), "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and "bad.yaml" in r.output and "Traceback" not in r.output


def test_bad_config_files_and_presets_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such config file"):
        build_config(None, [tmp_path / "missing.yaml"])
    with pytest.raises(ConfigError, match="is a directory"):
        build_config(None, [tmp_path])
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(ConfigError, match="not a text file"):
        build_config(None, [binary])
    with pytest.raises(ConfigError, match=r"preset 'fast': no such preset; available: \['flight'"):
        build_config("fast")
    with pytest.raises(ConfigError, match=r"command line: run: RunConfig\.seed = -1: must be an integer >= 0"):
        build_config(None, overrides={"run.seed": -1})


def test_the_written_config_round_trips() -> None:
    cfg = preset_config("flight")
    again = build_config(None, overrides=to_dict(cfg))
    assert again == cfg and isinstance(again, HoverflyConfig)


def _rerun(tmp_path: Path, args: list[str], files: list[str], positional: int = 0) -> tuple[Path, Path]:
    first, second = tmp_path / "first", tmp_path / "again"
    r = CliRunner().invoke(app, [*args, "--out", str(first)])
    assert r.exit_code == 0, r.output
    again = [*args[: 1 + positional], "--config", str(first / "config.yaml"), "--out", str(second)]
    r = CliRunner().invoke(app, again)
    assert r.exit_code == 0, r.output
    for name in files:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    m1, m2 = (json.loads((d / "metrics.json").read_text()) for d in (first, second))
    timing = {
        k for k in m1 if any(w in k for w in ("wall", "wait", "realtime", "ms_per", "_ms", "compute", "memory", "_mb"))
    }
    assert {k: v for k, v in m1.items() if k not in timing} == {k: v for k, v in m2.items() if k not in timing}
    assert (first / "config.yaml").read_text() == (second / "config.yaml").read_text()
    return first, second


def test_fly_writes_its_run_folder_and_repeats_from_its_own_config(tmp_path: Path) -> None:
    from test_fly import METRIC_KEYS

    first, _ = _rerun(tmp_path, ["fly", "--world", "room", "--seed", "3", "--duration", "2"], ["estimate.tum"])
    for name in ("metrics.json", "estimate.tum", "truth.tum", "estimate_vs_truth.png", "config.yaml", "flight.log.bz2"):
        assert (first / name).is_file() and (first / name).stat().st_size > 0, name
    m = json.loads((first / "metrics.json").read_text())
    assert all(k in m and m[k] is not None for k in METRIC_KEYS), sorted(set(METRIC_KEYS) - set(m))
    assert m["duration_s"] == pytest.approx(2.0, abs=0.02) and m["collisions"] == 0
    cfg = yaml.safe_load((first / "config.yaml").read_text())
    run = cfg["run"]
    assert run["seed"] == 3 and run["world"] == "room" and run["duration_s"] == 2.0 and run["preset"] == "flight"
    # The config written is the one flown: the scan matcher with its flight settings.
    assert cfg["onboard"]["odometry"]["keyframe_min_inlier_fraction"] == 0.8
    assert cfg["onboard"]["match"]["window_xy_m"] == 0.05


def test_explore_repeats_from_its_own_config(tmp_path: Path) -> None:
    args = ["explore", "--world", "room", "--seed", "2", "--max-duration", "8", "--strategy", "nearest"]
    first, _ = _rerun(tmp_path, args, ["estimate.tum", "map.pgm"])
    assert yaml.safe_load((first / "config.yaml").read_text())["exploration"]["strategy"] == "nearest"


def test_replay_repeats_from_its_own_config(tmp_path: Path) -> None:
    from test_replay_command import _write_log

    log = tmp_path / "syn-corrected.log"
    _write_log(log)
    first, _ = _rerun(
        tmp_path, ["replay", str(log), "--particles", "3", "--seed", "4"], ["trajectory.tum", "map.pgm"], 1
    )
    cfg = yaml.safe_load((first / "config.yaml").read_text())
    assert cfg["slam"]["rbpf"]["particles"] == 3 and cfg["slam"]["rbpf"]["seed"] == 4 and cfg["run"]["seed"] == 4


def test_a_flag_wins_over_set_and_a_repeated_run_keeps_its_preset(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["fly", "--world", "room", "--duration", "1", "--seed", "2", "--set", "run.seed=5", "--out", str(out)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert yaml.safe_load((out / "config.yaml").read_text())["run"]["seed"] == 2
    f = tmp_path / "wide.yaml"
    f.write_text(config_yaml_of(build_config("wide")))
    assert build_config("flight", [f]).run.preset == "wide"


def config_yaml_of(cfg: HoverflyConfig) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
