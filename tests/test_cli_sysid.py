"""`hoverfly sysid` from the command line: a short excitation flight writes a usable model."""

import json
from pathlib import Path

from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.control.model import load_model


def test_cli_sysid_writes_model_and_metrics(tmp_path: Path) -> None:
    out = tmp_path / "sysid"
    r = CliRunner().invoke(app, ["sysid", "--duration", "20", "--seed", "3", "--out", str(out)])
    assert r.exit_code == 0, r.output
    for f in ("model.yaml", "sysid_fit.png", "config.yaml", "metrics.json"):
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    model = load_model(out / "model.yaml")
    assert model.pitch.k == m["k_pitch"]
    # 20 s is a third of the default flight: the gains still come out within 5 % of the truth.
    assert m["gain_error_max_rel"] < 0.05
    assert m["duration_s"] == 20.0
