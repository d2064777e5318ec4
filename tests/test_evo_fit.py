"""The run folder's trajectories fit evo: ``evo_ape tum truth.tum estimate.tum`` (no alignment, stamps matched)
gives the position error metrics.json reports, and the estimate carries the onboard roll and pitch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hoverfly.config import preset_config
from hoverfly.io.tum import read_tum
from hoverfly.pipelines.fly import run_fly
from hoverfly.world.builtin import builtin_world


def ape_translation(truth: Path, estimate: Path, max_diff_s: float = 0.01) -> np.ndarray:
    """evo's APE on the translation part without alignment: each estimate pose against the truth pose of the
    nearest stamp within ``max_diff_s`` (evo's default association)."""
    gt, est = read_tum(truth), read_tum(estimate)
    j = np.clip(np.searchsorted(gt.stamps_s, est.stamps_s), 1, len(gt) - 1)
    j = np.where(np.abs(gt.stamps_s[j - 1] - est.stamps_s) <= np.abs(gt.stamps_s[j] - est.stamps_s), j - 1, j)
    keep = np.abs(gt.stamps_s[j] - est.stamps_s) <= max_diff_s
    return np.asarray(np.linalg.norm(est.positions_m[keep] - gt.positions_m[j[keep]], axis=1))


def test_evo_ape_gives_the_metrics_figure(tmp_path: Path) -> None:
    m = run_fly(builtin_world("room"), tmp_path, preset_config("flight"), seed=2, duration_s=8.0, quiet=True)
    written = json.loads((tmp_path / "metrics.json").read_text())
    gt, est = read_tum(tmp_path / "truth.tum"), read_tum(tmp_path / "estimate.tum")
    np.testing.assert_array_equal(gt.stamps_s, est.stamps_s)  # the truth is sampled at the estimate's stamps
    e = ape_translation(tmp_path / "truth.tum", tmp_path / "estimate.tum")
    assert e.size == len(est)
    # The files hold micrometres: the figures agree to that.
    assert abs(float(e.mean()) - written["pos_error_mean_m"]) < 2e-6
    assert abs(float(np.sqrt(np.mean(e**2))) - m["pos_error_rms_m"]) < 2e-6
    assert abs(float(e.max()) - m["pos_error_max_m"]) < 2e-6
    # Roll and pitch are the onboard estimate's, close to the truth's (the vehicle tilts to fly).
    assert float(np.max(np.abs(est.rpy_rad[:, :2]))) > 0.01
    assert float(np.max(np.abs(est.rpy_rad[:, :2] - gt.rpy_rad[:, :2]))) < 0.05
