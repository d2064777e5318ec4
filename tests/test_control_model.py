"""The linear model (paper eq. 1 / 2): validation, inversion, YAML round trip and every bad-file error."""

from pathlib import Path

import pytest
import yaml

from hoverfly.control.model import (
    AXES,
    AxisModel,
    LinearModel,
    ModelError,
    load_model,
    save_model,
    true_small_angle_model,
)
from hoverfly.sim.config import VehicleConfig


def _model() -> LinearModel:
    return LinearModel(
        pitch=AxisModel(
            k=9.8, b=0.01, k_stderr=0.03, b_stderr=0.001, residual_std=0.1, delay_s=0.02, lag_s=0.07, lag_order=2
        ),
        roll=AxisModel(k=-9.7, b=-0.02, k_stderr=0.02),
        thrust=AxisModel(k=19.4, b=-9.7, k2=-0.05, k2_stderr=0.02, lag_s=0.04, lag_order=1),
        yaw=AxisModel(k=10.0, k2=-10.0),
        description="test model",
    )


def test_true_small_angle_model_matches_the_vehicle_docstring() -> None:
    v = VehicleConfig()
    m = true_small_angle_model(v)
    assert m.pitch.k == pytest.approx(v.gravity_mps2)
    assert m.roll.k == pytest.approx(-v.gravity_mps2)
    assert m.thrust.k == pytest.approx(v.max_thrust_n / v.mass_kg)
    assert m.thrust.b == pytest.approx(-v.gravity_mps2)
    assert m.yaw.k == pytest.approx(1.0 / v.yaw_rate_time_constant_s)
    assert m.yaw.k2 == pytest.approx(-1.0 / v.yaw_rate_time_constant_s)
    assert m.pitch.k2 == pytest.approx(-v.drag_per_s)
    assert m.hover_thrust == pytest.approx(v.hover_thrust)


def test_yaml_round_trip(tmp_path: Path) -> None:
    m = _model()
    save_model(m, tmp_path / "model.yaml")
    back = load_model(tmp_path / "model.yaml")
    assert back == m
    assert back.axis("thrust").lag_order == 1


def test_axis_lookup_rejects_unknown_names() -> None:
    assert [_model().axis(a).k for a in AXES] == [9.8, -9.7, 19.4, 10.0]
    with pytest.raises(ModelError, match=r"unknown axis 'x'; allowed: \['pitch', 'roll', 'thrust', 'yaw'\]"):
        _model().axis("x")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"k": 0.0}, r"AxisModel.k = 0: the command gain must be non-zero"),
        ({"k": float("nan")}, r"AxisModel.k = nan: must be a finite number"),
        ({"k": 1.0, "b": "x"}, r"AxisModel.b = 'x': must be a finite number"),
        ({"k": 1.0, "k_stderr": -1.0}, r"AxisModel.k_stderr = -1.0: must be >= 0"),
        ({"k": 1.0, "delay_s": 2.0}, r"delay_s \(2.0\) and lag_s \(0.0\) must be <= 1 s"),
        ({"k": 1.0, "lag_order": 7}, r"AxisModel.lag_order = 7: must be an integer in \[0, 4\]"),
        ({"k": 1.0, "lag_order": 1.5}, r"AxisModel.lag_order = 1.5: must be an integer"),
    ],
)
def test_axis_model_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        AxisModel(**kwargs)


def test_linear_model_needs_axis_models() -> None:
    a = AxisModel(k=1.0)
    with pytest.raises(ModelError, match=r"LinearModel.yaw: expected an AxisModel, got float"):
        LinearModel(a, a, a, 1.0)  # type: ignore[arg-type]


def _write(tmp_path: Path, data: object) -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_load_errors_name_the_file_and_field(tmp_path: Path) -> None:
    good = _model().to_dict()
    with pytest.raises(ModelError, match=r"nope.yaml: no such model file"):
        load_model(tmp_path / "nope.yaml")
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("axes: [1, 2\n")
    with pytest.raises(ModelError, match=r"bad.yaml: not valid YAML"):
        load_model(bad_yaml)
    with pytest.raises(ModelError, match=r"m.yaml: expected a mapping, got list"):
        load_model(_write(tmp_path, [1, 2]))
    with pytest.raises(ModelError, match=r"m.yaml: field 'format' must be 'hoverfly-linear-model', got 'other'"):
        load_model(_write(tmp_path, {**good, "format": "other"}))
    with pytest.raises(ModelError, match=r"m.yaml: field 'version' must be 1, got 2"):
        load_model(_write(tmp_path, {**good, "version": 2}))
    with pytest.raises(ModelError, match=r"m.yaml: unknown field\(s\) \['extra'\]"):
        load_model(_write(tmp_path, {**good, "extra": 1}))
    with pytest.raises(ModelError, match=r"m.yaml: field 'axes' must be a mapping"):
        load_model(_write(tmp_path, {**good, "axes": [1]}))
    axes = dict(good["axes"])
    del axes["yaw"]
    with pytest.raises(ModelError, match=r"m.yaml: axes must be exactly .*missing \['yaw'\], unknown \[\]"):
        load_model(_write(tmp_path, {**good, "axes": axes}))
    with pytest.raises(ModelError, match=r"m.yaml: axes.roll: expected a mapping, got int"):
        load_model(_write(tmp_path, {**good, "axes": {**good["axes"], "roll": 3}}))
    with pytest.raises(ModelError, match=r"m.yaml: axes.roll: unknown field\(s\) \['gain'\]"):
        load_model(_write(tmp_path, {**good, "axes": {**good["axes"], "roll": {"k": 1.0, "gain": 2}}}))
    with pytest.raises(ModelError, match=r"m.yaml: axes.roll: missing field 'k'"):
        load_model(_write(tmp_path, {**good, "axes": {**good["axes"], "roll": {"b": 1.0}}}))
    with pytest.raises(ModelError, match=r"m.yaml: axes.thrust: AxisModel.k = 0"):
        load_model(_write(tmp_path, {**good, "axes": {**good["axes"], "thrust": {"k": 0}}}))
    with pytest.raises(ModelError, match=r"m.yaml: field 'description' must be a string"):
        load_model(_write(tmp_path, {**good, "description": 5}))
