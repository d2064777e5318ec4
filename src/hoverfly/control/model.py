"""The linear vehicle model of Bachrach, He, Roy, "Autonomous Flight in Unknown Indoor
Environments" (§4, eq. 1 and eq. 2), with parameter uncertainties and a YAML file format.

With the onboard attitude loop closed, each axis is a second-order system in its command
u = [pitch, roll, thrust, yaw rate] (:class:`hoverfly.messages.Command`)::

    x_b'' = k_pitch u_pitch + b_pitch      z''     = k_thrust u_thrust + b_thrust
    y_b'' = k_roll  u_roll  + b_roll       theta'' = k_yaw    u_yaw    + b_yaw       (eq. 1)

x_b and y_b are the horizontal accelerations in the yaw-rotated frame (world x-y turned by
the heading; not tilted with pitch and roll).  Eq. 2 adds a damping term on the axis
rate, s'' = k u + k2 s' + b; eq. 1 is eq. 2 with k2 = 0.

With hoverfly's sign conventions (FLU body, right-handed angles, positive pitch tips the
nose down) k_pitch ~= +g and k_roll ~= -g; k_thrust ~= max_thrust / mass and
b_thrust ~= -g.  The yaw command is a *rate*, which the onboard loop tracks through a
first-order lag tau: theta'' = (u - theta') / tau, which is eq. 2 with k = 1/tau,
k2 = -1/tau.  Eq. 1 cannot represent that (its least-squares k depends on the excitation
spectrum), so hoverfly stores the yaw axis as an eq. 2 model.

``delay_s`` and ``lag_s`` record the input delay and lag (``lag_order`` equal real poles
at -1/lag_s) that the identification put in front of u; the paper's model has none (0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from hoverfly.sim.config import VehicleConfig

AXES: tuple[str, ...] = ("pitch", "roll", "thrust", "yaw")
"""Model axes in Command order: pitch -> x_b, roll -> y_b, thrust -> z, yaw rate -> yaw."""

MODEL_FORMAT = "hoverfly-linear-model"
MODEL_VERSION = 1


class ModelError(ValueError):
    """A model (or model file) that is invalid; the message names the file, axis and field."""


@dataclass(frozen=True)
class AxisModel:
    """One axis of eq. 2: s'' = k u + k2 s' + b (k2 = 0 is eq. 1).

    Units: s'' in m/s^2 (rad/s^2 for yaw); k in (m/s^2) per command unit (rad, normalized
    thrust, or rad/s); b in m/s^2; k2 in 1/s.  ``*_stderr`` are one-sigma standard errors
    of the fit (0 when not fitted); ``residual_std`` is the std of the fit residual in the
    units of s''.  ``delay_s`` / ``lag_s`` / ``lag_order`` describe the input filter the
    fit assumed (transport delay, then ``lag_order`` real poles at -1/lag_s).
    """

    k: float
    b: float = 0.0
    k2: float = 0.0
    k_stderr: float = 0.0
    b_stderr: float = 0.0
    k2_stderr: float = 0.0
    residual_std: float = 0.0
    delay_s: float = 0.0
    lag_s: float = 0.0
    lag_order: int = 0

    def __post_init__(self) -> None:
        n = type(self).__name__
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "lag_order":
                if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 4:
                    raise ModelError(f"{n}.lag_order = {v!r}: must be an integer in [0, 4]")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ModelError(f"{n}.{f.name} = {v!r}: must be a finite number")
            object.__setattr__(self, f.name, float(v))
        if self.k == 0.0:
            raise ModelError(f"{n}.k = 0: the command gain must be non-zero (the axis could not be controlled)")
        for name in ("k_stderr", "b_stderr", "k2_stderr", "residual_std", "delay_s", "lag_s"):
            if getattr(self, name) < 0.0:
                raise ModelError(f"{n}.{name} = {getattr(self, name)}: must be >= 0")
        if self.delay_s > 1.0 or self.lag_s > 1.0:
            raise ModelError(f"{n}: delay_s ({self.delay_s}) and lag_s ({self.lag_s}) must be <= 1 s")


@dataclass(frozen=True)
class LinearModel:
    """Paper eq. 1 / 2 for all four axes; ``description`` says where it came from."""

    pitch: AxisModel
    roll: AxisModel
    thrust: AxisModel
    yaw: AxisModel
    description: str = ""

    def __post_init__(self) -> None:
        for a in AXES:
            if not isinstance(getattr(self, a), AxisModel):
                raise ModelError(f"LinearModel.{a}: expected an AxisModel, got {type(getattr(self, a)).__name__}")

    def axis(self, name: str) -> AxisModel:
        """The model of axis ``name`` (one of :data:`AXES`)."""
        if name not in AXES:
            raise ModelError(f"unknown axis {name!r}; allowed: {list(AXES)}")
        m: AxisModel = getattr(self, name)
        return m

    @property
    def hover_thrust(self) -> float:
        """The normalized thrust that holds altitude when level and still: -b_thrust / k_thrust."""
        return -self.thrust.b / self.thrust.k

    def to_dict(self) -> dict[str, Any]:
        """A YAML-safe dict (the file format of :func:`save_model`)."""
        axes = {a: {f.name: getattr(self.axis(a), f.name) for f in fields(AxisModel)} for a in AXES}
        return {"format": MODEL_FORMAT, "version": MODEL_VERSION, "description": self.description, "axes": axes}

    @staticmethod
    def from_dict(data: Any, where: str = "model") -> LinearModel:
        """Build from :meth:`to_dict` output; errors name ``where``, the axis and the field."""
        if not isinstance(data, dict):
            raise ModelError(f"{where}: expected a mapping, got {type(data).__name__}")
        if data.get("format") != MODEL_FORMAT:
            raise ModelError(f"{where}: field 'format' must be {MODEL_FORMAT!r}, got {data.get('format')!r}")
        if data.get("version") != MODEL_VERSION:
            raise ModelError(f"{where}: field 'version' must be {MODEL_VERSION}, got {data.get('version')!r}")
        top = ["axes", "description", "format", "version"]
        unknown = sorted(set(data) - set(top))
        if unknown:
            raise ModelError(f"{where}: unknown field(s) {unknown}; allowed: {top}")
        axes = data.get("axes")
        if not isinstance(axes, dict):
            raise ModelError(f"{where}: field 'axes' must be a mapping of {list(AXES)}")
        missing = [a for a in AXES if a not in axes]
        extra = sorted(set(axes) - set(AXES))
        if missing or extra:
            raise ModelError(f"{where}: axes must be exactly {list(AXES)}; missing {missing}, unknown {extra}")
        allowed = {f.name for f in fields(AxisModel)}
        built: dict[str, AxisModel] = {}
        for a in AXES:
            entry = axes[a]
            if not isinstance(entry, dict):
                raise ModelError(f"{where}: axes.{a}: expected a mapping, got {type(entry).__name__}")
            bad = sorted(set(entry) - allowed)
            if bad:
                raise ModelError(f"{where}: axes.{a}: unknown field(s) {bad}; allowed: {sorted(allowed)}")
            if "k" not in entry:
                raise ModelError(f"{where}: axes.{a}: missing field 'k'")
            try:
                built[a] = AxisModel(**entry)
            except ModelError as e:
                raise ModelError(f"{where}: axes.{a}: {e}") from None
        desc = data.get("description", "")
        if not isinstance(desc, str):
            raise ModelError(f"{where}: field 'description' must be a string, got {desc!r}")
        return LinearModel(built["pitch"], built["roll"], built["thrust"], built["yaw"], desc)


def save_model(model: LinearModel, path: str | Path) -> None:
    """Write ``model`` as YAML (see :meth:`LinearModel.to_dict`)."""
    Path(path).write_text(yaml.safe_dump(model.to_dict(), sort_keys=False))


def load_model(path: str | Path) -> LinearModel:
    """Read a model written by :func:`save_model`; errors name the file and the field."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ModelError(f"{p}: no such model file") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ModelError(f"{p}: not valid YAML: {e}") from None
    return LinearModel.from_dict(data, str(p))


def true_small_angle_model(cfg: VehicleConfig) -> LinearModel:
    """The simulator truth's small-angle gains (see :mod:`hoverfly.sim.vehicle`) as a model.

    k_pitch = g, k_roll = -g, k_thrust = max_thrust_n / mass_kg, b_thrust = -g; yaw as eq. 2
    with k = 1/tau, k2 = -1/tau (tau the yaw-rate lag).  Drag (k2 = -drag_per_s) and the
    attitude and thrust lags are included as k2 and delay/lag so the model is the best linear
    description of the truth; the reference values sysid is scored against are the k's.
    """
    g = cfg.gravity_mps2
    d = cfg.attitude_delay_s
    tau_a = cfg.attitude_time_constant_s
    drag = -cfg.drag_per_s
    tau_y = cfg.yaw_rate_time_constant_s
    return LinearModel(
        pitch=AxisModel(k=g, k2=drag, delay_s=d, lag_s=tau_a, lag_order=2),
        roll=AxisModel(k=-g, k2=drag, delay_s=d, lag_s=tau_a, lag_order=2),
        thrust=AxisModel(
            k=cfg.max_thrust_n / cfg.mass_kg,
            b=-g,
            k2=drag,
            delay_s=d,
            lag_s=cfg.thrust_time_constant_s,
            lag_order=1,
        ),
        yaw=AxisModel(k=1.0 / tau_y, k2=-1.0 / tau_y, delay_s=d),
        description="simulator truth, small-angle gains",
    )
