"""Configuration: one frozen dataclass per component, nested in a root config.

Every field carries its unit in its name.  Validation happens in ``__post_init__``
and names the field and the allowed range.  YAML is read and written only at the
edge (the CLI) through :func:`load_config` / :func:`dump_config`.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hoverfly.validation import ConfigError, check_choice, check_int, check_number

_check = check_number
_check_int = check_int
_check_choice = check_choice


@dataclass(frozen=True)
class VehicleConfig:
    """Truth dynamics of an attitude-stabilized quadrotor (AscTec Hummingbird class).

    Commands follow paper eq. 1: u = [pitch, roll, thrust, yaw rate].  Pitch and roll
    track their commands through the onboard attitude loop, modelled as a transport
    delay followed by a critically damped second-order lag with time constant
    ``attitude_time_constant_s``.  Thrust is a normalized command in [0, 1] scaled by
    ``max_thrust_n``.
    """

    mass_kg: float = 0.71
    gravity_mps2: float = 9.81
    max_thrust_n: float = 2.0 * 0.71 * 9.81
    thrust_time_constant_s: float = 0.04
    attitude_time_constant_s: float = 0.07
    attitude_delay_s: float = 0.02
    max_tilt_rad: float = 0.35
    yaw_rate_time_constant_s: float = 0.1
    max_yaw_rate_radps: float = 1.5
    drag_per_s: float = 0.05
    disturbance_accel_std_mps2: float = 0.03
    disturbance_correlation_s: float = 2.0
    radius_m: float = 0.28
    height_m: float = 0.15
    rate_hz: float = 400.0

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check(n, "mass_kg", self.mass_kg, 0.0, lo_open=True)
        _check(n, "gravity_mps2", self.gravity_mps2, 0.0)
        _check(n, "max_thrust_n", self.max_thrust_n, self.mass_kg * self.gravity_mps2, lo_open=True)
        _check(n, "thrust_time_constant_s", self.thrust_time_constant_s, 0.0, 1.0, lo_open=True)
        _check(n, "attitude_time_constant_s", self.attitude_time_constant_s, 0.0, 1.0, lo_open=True)
        _check(n, "attitude_delay_s", self.attitude_delay_s, 0.0, 0.5)
        _check(n, "max_tilt_rad", self.max_tilt_rad, 0.0, 1.2, lo_open=True)
        _check(n, "yaw_rate_time_constant_s", self.yaw_rate_time_constant_s, 0.0, 1.0, lo_open=True)
        _check(n, "max_yaw_rate_radps", self.max_yaw_rate_radps, 0.0, lo_open=True)
        _check(n, "drag_per_s", self.drag_per_s, 0.0, 5.0)
        _check(n, "disturbance_accel_std_mps2", self.disturbance_accel_std_mps2, 0.0, 5.0)
        _check(n, "disturbance_correlation_s", self.disturbance_correlation_s, 0.0, lo_open=True)
        _check(n, "radius_m", self.radius_m, 0.0, 2.0, lo_open=True)
        _check(n, "height_m", self.height_m, 0.0, 2.0, lo_open=True)
        _check(n, "rate_hz", self.rate_hz, 200.0, 5000.0)

    @property
    def hover_thrust(self) -> float:
        """Normalized thrust command that balances gravity when level."""
        return self.mass_kg * self.gravity_mps2 / self.max_thrust_n


@dataclass(frozen=True)
class LaserConfig:
    """A Hokuyo UTM-30LX-class scanning laser, mounted level on the body.

    Beams sweep counter-clockwise from ``angle_min_rad`` in the body x-y plane, so the
    scan plane tilts with roll and pitch.  The first ``deflected_beams`` beams (at the
    ``angle_min_rad`` end) hit a mirror ``mirror_distance_m`` from the laser and go
    straight down (body -z); their range includes the laser-to-mirror leg.
    """

    beams: int = 1081
    angle_min_rad: float = -math.radians(135.0)
    fov_rad: float = math.radians(270.0)
    rate_hz: float = 40.0
    range_min_m: float = 0.1
    range_max_m: float = 30.0
    noise_std_near_m: float = 0.01
    noise_std_far_m: float = 0.03
    noise_near_limit_m: float = 10.0
    deflected_beams: int = 20
    mirror_distance_m: float = 0.05
    offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.08)
    sweep_motion: bool = True

    def __post_init__(self) -> None:
        n = type(self).__name__
        if not isinstance(self.beams, int) or self.beams < 2:
            raise ConfigError(f"{n}.beams = {self.beams!r}: must be an integer >= 2")
        _check(n, "fov_rad", self.fov_rad, 0.0, 2 * math.pi, lo_open=True)
        _check(n, "angle_min_rad", self.angle_min_rad, -2 * math.pi, 2 * math.pi)
        _check(n, "rate_hz", self.rate_hz, 0.0, 1000.0, lo_open=True)
        _check(n, "range_min_m", self.range_min_m, 0.0)
        _check(n, "range_max_m", self.range_max_m, self.range_min_m, lo_open=True)
        _check(n, "noise_std_near_m", self.noise_std_near_m, 0.0, 1.0)
        _check(n, "noise_std_far_m", self.noise_std_far_m, 0.0, 1.0)
        _check(n, "noise_near_limit_m", self.noise_near_limit_m, 0.0)
        if not isinstance(self.deflected_beams, int) or not 0 <= self.deflected_beams < self.beams:
            raise ConfigError(f"{n}.deflected_beams = {self.deflected_beams!r}: must be an integer in [0, beams)")
        _check(n, "mirror_distance_m", self.mirror_distance_m, 0.0, 0.5)
        if len(self.offset_body_m) != 3:
            raise ConfigError(f"{n}.offset_body_m: expected 3 values (x, y, z), got {self.offset_body_m!r}")
        object.__setattr__(self, "offset_body_m", tuple(float(v) for v in self.offset_body_m))

    @property
    def angle_increment_rad(self) -> float:
        return self.fov_rad / (self.beams - 1)


@dataclass(frozen=True)
class ImuConfig:
    """A MEMS IMU in the body frame; noise in Kalibr's continuous-time convention.

    White noise std per sample is density * sqrt(rate_hz); the bias is a random walk
    whose increment std per sample is random_walk / sqrt(rate_hz).  The accelerometer
    measures specific force (gravity included: level and still it reads +g on z).
    """

    rate_hz: float = 200.0
    accel_noise_density_mps2_per_sqrt_hz: float = 2.0e-3
    accel_random_walk_mps3_per_sqrt_hz: float = 3.0e-4
    accel_bias_initial_std_mps2: float = 0.05
    gyro_noise_density_radps_per_sqrt_hz: float = 2.0e-4
    gyro_random_walk_radps2_per_sqrt_hz: float = 2.0e-5
    gyro_bias_initial_std_radps: float = 0.005

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check(n, "rate_hz", self.rate_hz, 1.0, 2000.0)
        for f in dataclasses.fields(self):
            if f.name != "rate_hz":
                _check(n, f.name, getattr(self, f.name), 0.0, 10.0)


@dataclass(frozen=True)
class AttitudeSensorConfig:
    """The onboard attitude estimate (roll, pitch) that the vehicle reports."""

    rate_hz: float = 100.0
    noise_std_rad: float = 0.003
    bias_std_rad: float = 0.005

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check(n, "rate_hz", self.rate_hz, 1.0, 2000.0)
        _check(n, "noise_std_rad", self.noise_std_rad, 0.0, 0.5)
        _check(n, "bias_std_rad", self.bias_std_rad, 0.0, 0.5)


@dataclass(frozen=True)
class MocapConfig:
    """Motion-capture (Vicon-like) truth: pose at ``rate_hz`` with small noise."""

    rate_hz: float = 100.0
    position_noise_std_m: float = 0.0005
    angle_noise_std_rad: float = 0.001

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check(n, "rate_hz", self.rate_hz, 1.0, 2000.0)
        _check(n, "position_noise_std_m", self.position_noise_std_m, 0.0, 0.1)
        _check(n, "angle_noise_std_rad", self.angle_noise_std_rad, 0.0, 0.1)


@dataclass(frozen=True)
class RaycastConfig:
    """The 2D uniform-grid acceleration structure of the 3D ray caster."""

    cell_size_m: float = 1.0

    def __post_init__(self) -> None:
        _check(type(self).__name__, "cell_size_m", self.cell_size_m, 0.05, 50.0)


@dataclass(frozen=True)
class ScanMatcherConfig:
    """The laser scan matcher (paper §5.1, after Olson, "Real-time correlative scan matching", ICRA 2009).

    Likelihood: the reference is reduced to piece-wise linear contours (consecutive points
    closer than ``contour_gap_m``, or than ``contour_gap_ratio`` times the arc between
    their beams, are joined, then simplified to ``contour_tolerance_m``),
    rasterized at ``table_resolution_m``; a point at distance d from the nearest contour
    has log-likelihood max(-d / sigma_m, ln score_floor) nats, so a point far from every
    contour (occlusion, 3D effects) costs at most -ln score_floor.

    Search: a grid of (x, y, theta) candidates ``step_xy_m`` and ``step_theta_rad`` apart,
    within +-``window_xy_m`` and +-``window_theta_rad`` of the centre; ``step_xy_m`` must
    be a whole multiple of ``table_resolution_m`` (translations are then integer cell
    shifts).  ``strategy`` is "multires" (exact branch and bound over ``multires_levels``
    max-pooled tables) or "exhaustive"; both return the same best candidate.

    Query points: beams beyond ``range_max_m`` are dropped and the remaining points are
    thinned along the scan to at least ``point_min_spacing_m`` apart (0 keeps all); with
    ``thinning_smoothing_points`` > 0 the thinning decides on the points smoothed by a moving
    average of that many neighbours each side (plain thinning of noisy points biases yaw,
    see ``matcher.thin_points_debiased``).

    Refinement: the best grid candidate is refined continuously by ``refine_iterations``
    Gauss-Newton steps with L1 reweighting.

    Covariance: the candidates within +-``cov_half_steps`` steps of the best (the support
    is widened where the likelihood has not decayed at its edge) weighted by
    exp(n_eff / n * (L - L_best)), L the log-likelihood in nats, n_eff =
    min(n, ``cov_effective_points``): the scan's points are not independent, so it counts
    as at most that many independent measurements.  Plus a floor of step^2 / 12 per axis.

    Failure: fewer than ``min_points`` query points, a best score per point (fraction of
    the on-contour score, in [0, 1]) under ``min_score_per_point``, or a covariance whose
    largest xy standard deviation exceeds ``max_std_xy_m`` (or theta std ``max_std_theta_rad``).

    Odometry (``ScanMatcher``): ``keyframe_policy`` "local_map" matches against the last
    ``keyframes_kept`` keyframes, a new one taken after moving ``keyframe_distance_m`` or
    turning ``keyframe_angle_rad`` from the last; "previous" matches against the previous
    scan.  Without a prediction the search centre is the last motion repeated
    (``prediction`` "constant_velocity") or no motion ("zero").  After a low-score failure
    the match is retried once with the window scaled by ``retry_window_scale`` (1 disables).
    With ``deskew`` the motion during each sweep (the predicted motion over the time
    since the previous scan) is removed from the points before matching.
    After ``reset_after_failures`` failures in a row the local map restarts from the
    current scan at the predicted pose.  ``keyframe_min_inlier_fraction`` > 0 also takes a
    new keyframe when fewer than that fraction of a matched scan's points lie within the
    table's saturation distance of the map (the scan sees what the map does not), so in a
    room whose walls stay in view a keyframe is kept as long as it still explains the
    scan.  That fraction counts only the points closer than ``keyframe_inlier_range_m`` to the
    sensor (default: all): at 20-30 m the beams are 9-13 cm apart and a keyframe's contours
    there are broken, so in a lobby far points would take a new keyframe on every scan.
    """

    range_max_m: float = 30.0
    point_min_spacing_m: float = 0.075
    sigma_m: float = 0.03
    score_floor: float = 0.05
    table_resolution_m: float = 0.0075
    contour_gap_m: float = 0.25
    contour_gap_ratio: float = 10.0
    contour_tolerance_m: float = 0.01
    step_xy_m: float = 0.0075
    step_theta_rad: float = math.radians(0.15)
    window_xy_m: float = 0.3
    window_theta_rad: float = math.radians(10.0)
    strategy: str = "multires"
    multires_levels: int = 6
    cov_half_steps: int = 4
    cov_effective_points: float = 50.0
    min_points: int = 30
    min_score_per_point: float = 0.3
    max_std_xy_m: float = 0.1
    max_std_theta_rad: float = math.radians(3.0)
    keyframe_policy: str = "local_map"
    keyframe_distance_m: float = 0.25
    keyframe_angle_rad: float = math.radians(10.0)
    keyframes_kept: int = 5
    prediction: str = "constant_velocity"
    deskew: bool = True
    retry_window_scale: float = 1.0
    reset_after_failures: int = 3
    keyframe_min_inlier_fraction: float = 0.0
    keyframe_inlier_range_m: float = math.inf
    thinning_smoothing_points: int = 0
    refine_iterations: int = 10

    STRATEGIES = ("multires", "exhaustive")
    KEYFRAME_POLICIES = ("local_map", "previous")
    PREDICTIONS = ("constant_velocity", "zero")

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check(n, "range_max_m", self.range_max_m, 0.0, 1000.0, lo_open=True)
        _check(n, "point_min_spacing_m", self.point_min_spacing_m, 0.0, 1.0)
        _check(n, "sigma_m", self.sigma_m, 1e-4, 1.0)
        _check(n, "score_floor", self.score_floor, 1e-6, 0.9)
        _check(n, "table_resolution_m", self.table_resolution_m, 1e-3, 0.5)
        _check(n, "contour_gap_m", self.contour_gap_m, 0.0, 10.0)
        _check(n, "contour_gap_ratio", self.contour_gap_ratio, 0.0, 1000.0)
        _check(n, "contour_tolerance_m", self.contour_tolerance_m, 0.0, 1.0)
        _check(n, "step_xy_m", self.step_xy_m, self.table_resolution_m, 1.0)
        ratio = self.step_xy_m / self.table_resolution_m
        if abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ConfigError(
                f"{n}.step_xy_m = {self.step_xy_m}: must be a whole multiple of table_resolution_m "
                f"({self.table_resolution_m})"
            )
        _check(n, "step_theta_rad", self.step_theta_rad, 1e-5, 0.2)
        _check(n, "window_xy_m", self.window_xy_m, 0.0, 20.0)
        _check(n, "window_theta_rad", self.window_theta_rad, 0.0, math.pi)
        if self.window_xy_m / self.step_xy_m > 2000:
            raise ConfigError(f"{n}.window_xy_m = {self.window_xy_m}: at most 2000 steps of step_xy_m each side")
        if self.window_theta_rad / self.step_theta_rad > 2000:
            raise ConfigError(
                f"{n}.window_theta_rad = {self.window_theta_rad}: at most 2000 steps of step_theta_rad each side"
            )
        _check_choice(n, "strategy", self.strategy, self.STRATEGIES)
        _check_int(n, "multires_levels", self.multires_levels, 1, 12)
        _check_int(n, "cov_half_steps", self.cov_half_steps, 1, 50)
        _check(n, "cov_effective_points", self.cov_effective_points, 1.0)
        _check_int(n, "min_points", self.min_points, 1, 100000)
        _check(n, "min_score_per_point", self.min_score_per_point, 0.0, 1.0)
        _check(n, "max_std_xy_m", self.max_std_xy_m, 0.0, lo_open=True)
        _check(n, "max_std_theta_rad", self.max_std_theta_rad, 0.0, lo_open=True)
        _check_choice(n, "keyframe_policy", self.keyframe_policy, self.KEYFRAME_POLICIES)
        _check(n, "keyframe_distance_m", self.keyframe_distance_m, 0.0, 100.0)
        _check(n, "keyframe_angle_rad", self.keyframe_angle_rad, 0.0, 2 * math.pi)
        _check_int(n, "keyframes_kept", self.keyframes_kept, 1, 100)
        _check_choice(n, "prediction", self.prediction, self.PREDICTIONS)
        if not isinstance(self.deskew, bool):
            raise ConfigError(f"{n}.deskew = {self.deskew!r}: must be true or false")
        _check(n, "retry_window_scale", self.retry_window_scale, 1.0, 20.0)
        _check_int(n, "reset_after_failures", self.reset_after_failures, 1, 1000000)
        _check(n, "keyframe_min_inlier_fraction", self.keyframe_min_inlier_fraction, 0.0, 1.0)
        if not (isinstance(self.keyframe_inlier_range_m, (int, float)) and self.keyframe_inlier_range_m > 0.0):
            raise ConfigError(f"{n}.keyframe_inlier_range_m = {self.keyframe_inlier_range_m!r}: must be > 0 (inf: all)")
        _check_int(n, "thinning_smoothing_points", self.thinning_smoothing_points, 0, 100)
        _check_int(n, "refine_iterations", self.refine_iterations, 1, 100)


@dataclass(frozen=True)
class SimConfig:
    """The whole simulator: vehicle truth and every sensor."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    laser: LaserConfig = field(default_factory=LaserConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    attitude: AttitudeSensorConfig = field(default_factory=AttitudeSensorConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    raycast: RaycastConfig = field(default_factory=RaycastConfig)


@dataclass(frozen=True)
class HoverflyConfig:
    """Root configuration."""

    sim: SimConfig = field(default_factory=SimConfig)
    scan_matcher: ScanMatcherConfig = field(default_factory=ScanMatcherConfig)


T = TypeVar("T")


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, YAML-safe dict of a config dataclass (tuples become lists)."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v

    out = conv(cfg)
    assert isinstance(out, dict)
    return out


def from_dict(cls: type[T], data: Any, where: str = "") -> T:
    """Build a config dataclass from a dict, refusing unknown keys and wrong types."""
    prefix = where or cls.__name__
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix}: expected a mapping, got {type(data).__name__}")
    assert dataclasses.is_dataclass(cls)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{prefix}: unknown field(s) {unknown}; allowed: {sorted(names)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        hint = hints[key]
        sub = f"{where}.{key}" if where else key
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            kwargs[key] = from_dict(hint, value, sub)
        elif hint is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{sub}: expected a number, got {value!r}")
            kwargs[key] = float(value)
        elif hint is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{sub}: expected an integer, got {value!r}")
            kwargs[key] = value
        elif hint is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"{sub}: expected true or false, got {value!r}")
            kwargs[key] = value
        elif typing.get_origin(hint) is tuple:
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"{sub}: expected a list, got {value!r}")
            kwargs[key] = tuple(float(v) for v in value)
        elif hint is str or (isinstance(hint, types.UnionType) and str in typing.get_args(hint)):
            kwargs[key] = value
        else:
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except ConfigError as e:
        raise ConfigError(f"{where + ': ' if where else ''}{e}") from None


def load_config(path: str | Path) -> HoverflyConfig:
    """Read a root config from YAML; missing fields take their defaults."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: not valid YAML: {e}") from None
    try:
        return from_dict(HoverflyConfig, data, "")
    except ConfigError as e:
        raise ConfigError(f"{p}: {e}") from None


def dump_config(cfg: Any, path: str | Path) -> None:
    """Write the effective config as YAML."""
    Path(path).write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
