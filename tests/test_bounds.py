"""Inputs are bounded with a clear one-line error: the world's extent, the flight's duration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.world.model import WorldError
from hoverfly.world.resolve import resolve_world


def test_a_floor_plan_kilometres_wide_is_refused(tmp_path: Path) -> None:
    a = np.full((50, 50), 254, np.uint8)
    a[0, :] = a[-1, :] = a[:, 0] = a[:, -1] = 0
    Image.fromarray(a).save(tmp_path / "plan.pgm")
    (tmp_path / "big.yaml").write_text("image: plan.pgm\nresolution: 1000\norigin: [0, 0, 0]\nnegate: 0\n")
    with pytest.raises(WorldError, match=r"the world is 50000 x 50000 m, larger than the 500 m a side"):
        resolve_world(tmp_path / "big.yaml")
    (tmp_path / "ok.yaml").write_text("image: plan.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n")
    assert resolve_world(tmp_path / "ok.yaml").bounds_xy_m()[2] <= 5.0 + 1e-9


@pytest.mark.parametrize(
    ("value", "message"),
    [("inf", "RunConfig.duration_s: expected a finite number, got inf"), ("0", "RunConfig.duration_s = 0.0")],
)
def test_a_duration_that_is_not_a_positive_finite_number_is_refused(tmp_path: Path, value: str, message: str) -> None:
    r = CliRunner().invoke(app, ["fly", "--duration", value, "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and message in r.output
