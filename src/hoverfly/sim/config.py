"""The simulator's configs: vehicle truth dynamics, every sensor, people, and scheduled faults.

Every field that makes the simulator less ideal than it was first written (range noise that
grows with range and incidence, mixed pixels, dropouts, glass and mirrors, jitter and lost
scans, IMU vibration, bias jumps and saturation, gusts, people, faults) defaults to off, so the
defaults are the ideal model and every flight with them is bit-identical to one before these
fields existed.  ``presets/realistic.yaml`` turns them on with values calibrated against the
real logs (docs/results.md, "A truer simulator").
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field

from hoverfly.validation import ConfigError, check_int, check_number

_check = check_number
_check_int = check_int


def _check_positive_or_inf(n: str, name: str, value: float) -> None:
    """``value`` a number > 0, +inf allowed (an unlimited range)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) or not value > 0:
        raise ConfigError(f"{n}.{name} = {value!r}: must be a number > 0 (.inf for no limit)")


def _check_probability(n: str, name: str, value: float) -> None:
    _check(n, name, value, 0.0, 1.0)


@dataclass(frozen=True)
class VehicleConfig:
    """Truth dynamics of an attitude-stabilized quadrotor (AscTec Hummingbird class).

    Commands follow paper eq. 1: u = [pitch, roll, thrust, yaw rate].  Pitch and roll
    track their commands through the onboard attitude loop, modelled as a transport
    delay followed by a critically damped second-order lag with time constant
    ``attitude_time_constant_s``.  Thrust is a normalized command in [0, 1] scaled by
    ``max_thrust_n``.

    Gusts (off with ``gust_rate_per_s`` 0): a Poisson process of ``gust_rate_per_s``; each is a
    horizontal "1 - cos" acceleration pulse (the discrete-gust shape of aviation standards) of
    ``gust_duration_s``, in a uniformly random direction, peaking at ``gust_peak_accel_mps2``
    times U(0.5, 1), on top of the Ornstein-Uhlenbeck air disturbance.

    ``touchdown_speed_max_mps``: a floor contact while the onboard stack lands, at most this fast
    downwards, is a touchdown, not a collision (:func:`hoverfly.sim.simulate.simulate_flight`).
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
    gust_rate_per_s: float = 0.0
    gust_peak_accel_mps2: float = 0.0
    gust_duration_s: float = 1.0
    touchdown_speed_max_mps: float = 1.0

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check(n, "touchdown_speed_max_mps", self.touchdown_speed_max_mps, 0.0, 10.0)
        _check(n, "gust_rate_per_s", self.gust_rate_per_s, 0.0, 10.0)
        _check(n, "gust_peak_accel_mps2", self.gust_peak_accel_mps2, 0.0, 20.0)
        _check(n, "gust_duration_s", self.gust_duration_s, 0.01, 60.0)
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

    The truer model, every part off by default (:class:`hoverfly.sim.sensors.Laser` says how
    each is drawn):

    * range noise std = the near/far step above + ``noise_std_slope_m_per_m`` x range, times
      1 + ``noise_incidence_gain`` (1 / cos(incidence) - 1) (cos floored at 0.1);
    * ``surface_bias_std_m``: each prism reads long or short by its own offset, drawn once per
      flight from N(0, std) (paint, colour and finish shift a time-of-flight range by
      centimetres); ``floor_bias_std_m`` the same for the floor and the ceiling, apart because
      the floor is what the deflected beams measure height from: the simulated EKF starts from
      the true height with a tiny std, where a real vehicle would start from its own, equally
      offset, reading (a 1.6 cm floor offset loses the onboard height within 7 s; docs/results.md);
    * ``dropout_grazing_cos_max``: a beam meeting its surface with |cos(incidence)| below this
      returns nothing; ``dropout_probability``: any beam is lost with this probability;
    * mixed pixels: at a depth edge (neighbouring ranges more than ``mixed_pixel_min_jump_m``
      apart) the far beam reads a uniform mix of the two ranges with ``mixed_pixel_probability``;
    * glass and mirrors (world materials) return the beam when |cos(incidence)| >
      ``specular_return_cos_min`` (1.0: never), and a beam meets at most
      ``max_surfaces`` surfaces;
    * ``stamp_jitter_std_s``: each scan's stamp is off by N(0, std), clipped at 3 std
      (the sweep itself is at the true time); ``scan_loss_probability``: a whole scan is lost.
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
    noise_std_slope_m_per_m: float = 0.0
    noise_incidence_gain: float = 0.0
    surface_bias_std_m: float = 0.0
    floor_bias_std_m: float = 0.0
    dropout_grazing_cos_max: float = 0.0
    dropout_probability: float = 0.0
    mixed_pixel_probability: float = 0.0
    mixed_pixel_min_jump_m: float = 0.2
    specular_return_cos_min: float = 1.0
    max_surfaces: int = 8
    stamp_jitter_std_s: float = 0.0
    scan_loss_probability: float = 0.0

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check(n, "noise_std_slope_m_per_m", self.noise_std_slope_m_per_m, 0.0, 0.1)
        _check(n, "noise_incidence_gain", self.noise_incidence_gain, 0.0, 10.0)
        _check(n, "surface_bias_std_m", self.surface_bias_std_m, 0.0, 1.0)
        _check(n, "floor_bias_std_m", self.floor_bias_std_m, 0.0, 1.0)
        _check(n, "dropout_grazing_cos_max", self.dropout_grazing_cos_max, 0.0, 1.0)
        _check_probability(n, "dropout_probability", self.dropout_probability)
        _check_probability(n, "mixed_pixel_probability", self.mixed_pixel_probability)
        _check(n, "mixed_pixel_min_jump_m", self.mixed_pixel_min_jump_m, 0.0, 100.0, lo_open=True)
        _check(n, "specular_return_cos_min", self.specular_return_cos_min, 0.0, 1.0)
        _check_int(n, "max_surfaces", self.max_surfaces, 1, 64)
        # 3 std of jitter stays within half a scan period, so stamps keep their order.
        _check(n, "stamp_jitter_std_s", self.stamp_jitter_std_s, 0.0, 1.0 / (6.0 * max(self.rate_hz, 1e-9)))
        _check_probability(n, "scan_loss_probability", self.scan_loss_probability)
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

    @property
    def truer(self) -> bool:
        """True if any per-beam part of the truer model is on (the ideal model skips them all)."""
        return (
            self.noise_std_slope_m_per_m > 0.0
            or self.noise_incidence_gain > 0.0
            or self.dropout_grazing_cos_max > 0.0
            or self.dropout_probability > 0.0
            or self.mixed_pixel_probability > 0.0
        )


@dataclass(frozen=True)
class ImuConfig:
    """A MEMS IMU in the body frame; noise in Kalibr's continuous-time convention.

    White noise std per sample is density * sqrt(rate_hz); the bias is a random walk
    whose increment std per sample is random_walk / sqrt(rate_hz).  The accelerometer
    measures specific force (gravity included: level and still it reads +g on z).

    The truer model, off by default: rotor vibration, white per sample with std
    ``vibration_accel_std_mps2`` / ``vibration_gyro_std_radps`` at hover thrust and
    proportional to the thrust (the EKF is not told of it); bias jumps, a Poisson process
    of ``bias_jump_rate_per_s`` adding N(0, ``*_bias_jump_std_*``) per axis to the bias,
    which then random-walks on from there; saturation, each axis clipped to
    +-``accel_range_mps2`` and +-``gyro_range_radps`` (.inf: none).
    """

    rate_hz: float = 200.0
    accel_noise_density_mps2_per_sqrt_hz: float = 2.0e-3
    accel_random_walk_mps3_per_sqrt_hz: float = 3.0e-4
    accel_bias_initial_std_mps2: float = 0.05
    gyro_noise_density_radps_per_sqrt_hz: float = 2.0e-4
    gyro_random_walk_radps2_per_sqrt_hz: float = 2.0e-5
    gyro_bias_initial_std_radps: float = 0.005
    vibration_accel_std_mps2: float = 0.0
    vibration_gyro_std_radps: float = 0.0
    bias_jump_rate_per_s: float = 0.0
    accel_bias_jump_std_mps2: float = 0.0
    gyro_bias_jump_std_radps: float = 0.0
    accel_range_mps2: float = math.inf
    gyro_range_radps: float = math.inf

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check(n, "rate_hz", self.rate_hz, 1.0, 2000.0)
        for f in dataclasses.fields(self):
            if f.name not in ("rate_hz", "bias_jump_rate_per_s", "accel_range_mps2", "gyro_range_radps"):
                _check(n, f.name, getattr(self, f.name), 0.0, 10.0)
        _check(n, "bias_jump_rate_per_s", self.bias_jump_rate_per_s, 0.0, 10.0)
        _check_positive_or_inf(n, "accel_range_mps2", self.accel_range_mps2)
        _check_positive_or_inf(n, "gyro_range_radps", self.gyro_range_radps)

    @property
    def truer(self) -> bool:
        """True if vibration, bias jumps or saturation is on (the ideal model skips them)."""
        return (
            self.vibration_accel_std_mps2 > 0.0
            or self.vibration_gyro_std_radps > 0.0
            or self.bias_jump_rate_per_s > 0.0
            or math.isfinite(self.accel_range_mps2)
            or math.isfinite(self.gyro_range_radps)
        )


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
class PeopleConfig:
    """People walking through the world (:mod:`hoverfly.sim.people`); none with ``count`` 0.

    Each is a vertical cylinder of ``radius_m`` from the floor to ``height_m`` that walks
    back and forth at ``speed_mps`` along a path of ``legs`` straight legs (``path_length_m``
    in all) drawn at random through the world's free space, starting at least
    ``min_start_distance_m`` from the vehicle's start.  While the vehicle is within
    ``clearance_m`` of a person (beyond both radii) they back away along their path, or wait,
    as people do around a drone; the laser sees people, and the vehicle collides with them.
    """

    count: int = 0
    radius_m: float = 0.25
    height_m: float = 1.75
    speed_mps: float = 1.2
    path_length_m: float = 10.0
    legs: int = 3
    clearance_m: float = 0.5
    min_start_distance_m: float = 3.0

    def __post_init__(self) -> None:
        n = type(self).__name__
        _check_int(n, "count", self.count, 0, 100)
        _check(n, "radius_m", self.radius_m, 0.05, 2.0)
        _check(n, "height_m", self.height_m, 0.1, 10.0)
        _check(n, "speed_mps", self.speed_mps, 0.0, 10.0)
        _check(n, "path_length_m", self.path_length_m, 0.0, 1000.0, lo_open=True)
        _check_int(n, "legs", self.legs, 1, 50)
        _check(n, "clearance_m", self.clearance_m, 0.0, 10.0)
        _check(n, "min_start_distance_m", self.min_start_distance_m, 0.0, 1000.0)


class FaultKind(str, enum.Enum):
    """What a scheduled fault does.  The simulator applies the first seven; the ``slam_*`` kinds
    belong to the runtime (``runtime/``), which the simulator leaves them to (:data:`RUNTIME_FAULT_KINDS`)."""

    LASER_DROPOUT = "laser_dropout"  # no scans at all
    LASER_NO_RETURN = "laser_no_return"  # every scan arrives with no returns (all +inf)
    LASER_BLOCKED_SECTOR = "laser_blocked_sector"  # beams in [sector_min_rad, sector_max_rad] return nothing
    IMU_BIAS_JUMP = "imu_bias_jump"  # accel_bias_mps2 and gyro_bias_radps added to the IMU's bias
    ATTITUDE_GLITCH = "attitude_glitch"  # roll_offset_rad and pitch_offset_rad added to the attitude estimate
    GUST = "gust"  # accel_world_mps2 added to the vehicle's acceleration (a steady push)
    THRUST_LOSS = "thrust_loss"  # the rotors give thrust_fraction of the commanded thrust
    SLAM_STALL = "slam_stall"  # runtime: the SLAM worker stops answering
    SLAM_CRASH = "slam_crash"  # runtime: the SLAM worker dies
    SLAM_LATENCY_SPIKE = "slam_latency_spike"  # runtime: SLAM results latency_s late


RUNTIME_FAULT_KINDS = frozenset({FaultKind.SLAM_STALL, FaultKind.SLAM_CRASH, FaultKind.SLAM_LATENCY_SPIKE})

# The parameters each kind uses; any other parameter must keep its default (a typo is refused).
_FAULT_PARAMETERS: dict[FaultKind, tuple[str, ...]] = {
    FaultKind.LASER_DROPOUT: (),
    FaultKind.LASER_NO_RETURN: (),
    FaultKind.LASER_BLOCKED_SECTOR: ("sector_min_rad", "sector_max_rad"),
    FaultKind.IMU_BIAS_JUMP: ("accel_bias_mps2", "gyro_bias_radps"),
    FaultKind.ATTITUDE_GLITCH: ("roll_offset_rad", "pitch_offset_rad"),
    FaultKind.GUST: ("accel_world_mps2",),
    FaultKind.THRUST_LOSS: ("thrust_fraction",),
    FaultKind.SLAM_STALL: (),
    FaultKind.SLAM_CRASH: (),
    FaultKind.SLAM_LATENCY_SPIKE: ("latency_s",),
}


@dataclass(frozen=True)
class FaultSpec:
    """One scheduled fault: ``kind`` from ``start_s`` (flight time, s) for ``duration_s`` (.inf: to the end).

    The parameters are those of its kind (:class:`FaultKind`); the others must keep their
    defaults.  Angles are body-frame beam angles (the laser's, 0 straight ahead, counter-clockwise);
    ``accel_world_mps2`` is world frame.  ``slam_crash`` ignores ``duration_s`` (a crash lasts).
    """

    kind: FaultKind
    start_s: float
    duration_s: float
    sector_min_rad: float = 0.0
    sector_max_rad: float = 0.0
    accel_bias_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    roll_offset_rad: float = 0.0
    pitch_offset_rad: float = 0.0
    accel_world_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thrust_fraction: float = 1.0
    latency_s: float = 0.0

    def __post_init__(self) -> None:
        n = type(self).__name__
        try:
            kind = FaultKind(self.kind)
        except ValueError:
            raise ConfigError(f"{n}.kind = {self.kind!r}: must be one of {[k.value for k in FaultKind]}") from None
        object.__setattr__(self, "kind", kind)
        _check(n, "start_s", self.start_s, 0.0, 1e7)
        if (
            isinstance(self.duration_s, bool)
            or not isinstance(self.duration_s, (int, float))
            or not self.duration_s > 0
        ):
            raise ConfigError(f"{n}.duration_s = {self.duration_s!r}: must be a number > 0 (.inf: to the end)")
        for name in ("accel_bias_mps2", "gyro_bias_radps", "accel_world_mps2"):
            v = getattr(self, name)
            if len(v) != 3:
                raise ConfigError(f"{n}.{name}: expected 3 values (x, y, z), got {v!r}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
            for x in getattr(self, name):
                _check(n, name, x, -1e3, 1e3)
        _check(n, "sector_min_rad", self.sector_min_rad, -2 * math.pi, 2 * math.pi)
        _check(n, "sector_max_rad", self.sector_max_rad, -2 * math.pi, 2 * math.pi)
        _check(n, "roll_offset_rad", self.roll_offset_rad, -1.0, 1.0)
        _check(n, "pitch_offset_rad", self.pitch_offset_rad, -1.0, 1.0)
        _check(n, "thrust_fraction", self.thrust_fraction, 0.0, 1.0)
        _check(n, "latency_s", self.latency_s, 0.0, 600.0)
        used = _FAULT_PARAMETERS[kind]
        defaults = FaultSpec.__dataclass_fields__
        for name in (
            "sector_min_rad",
            "sector_max_rad",
            "accel_bias_mps2",
            "gyro_bias_radps",
            "roll_offset_rad",
            "pitch_offset_rad",
            "accel_world_mps2",
            "thrust_fraction",
            "latency_s",
        ):
            if name not in used and getattr(self, name) != defaults[name].default:
                allowed = ", ".join(used) if used else "none"
                raise ConfigError(f"{n}.{name}: not a parameter of kind {kind.value!r} (its parameters: {allowed})")
        if kind is FaultKind.LASER_BLOCKED_SECTOR and not self.sector_max_rad > self.sector_min_rad:
            raise ConfigError(
                f"{n}: laser_blocked_sector needs sector_max_rad ({self.sector_max_rad}) > "
                f"sector_min_rad ({self.sector_min_rad})"
            )

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    @property
    def runtime(self) -> bool:
        """True for the kinds the runtime applies (the simulator ignores them)."""
        return self.kind in RUNTIME_FAULT_KINDS

    def active(self, t_s: float) -> bool:
        """True while the fault acts: start_s <= t_s < end_s."""
        return self.start_s <= t_s < self.end_s

    def describe(self) -> str:
        """One line for the flight log: the kind and the parameters it uses."""
        parts = [self.kind.value, f"start_s={self.start_s:g}", f"duration_s={self.duration_s:g}"]
        for name in _FAULT_PARAMETERS[self.kind]:
            v = getattr(self, name)
            parts.append(f"{name}=" + (",".join(f"{x:g}" for x in v) if isinstance(v, tuple) else f"{v:g}"))
        return " ".join(parts)


def _material_rule(n: str, rule: str) -> tuple[str, str]:
    from hoverfly.world.model import MATERIALS

    if not isinstance(rule, str) or rule.count("=") != 1:
        raise ConfigError(f"{n}.materials: {rule!r}: expected 'PATTERN=MATERIAL', e.g. 'kind:cabinet=mirror'")
    pattern, material = (x.strip() for x in rule.split("="))
    if not pattern or material not in MATERIALS:
        raise ConfigError(f"{n}.materials: {rule!r}: material must be one of {list(MATERIALS)}, after a pattern")
    return pattern, material


@dataclass(frozen=True)
class SimConfig:
    """The whole simulator: vehicle truth, every sensor, people, world materials and faults.

    ``materials``: rules 'PATTERN=MATERIAL' applied to the world's prisms in order (the last
    match wins), PATTERN a shell pattern on the prism's name or on ``kind:<kind>``
    (:func:`hoverfly.world.model.with_materials`), e.g. ``kind:cabinet=mirror``; they give a
    built-in world glass or mirrors without a world file.  ``faults``: the scheduled faults
    (:class:`FaultSpec`; :mod:`hoverfly.sim.faults` applies them and logs their start and end).
    """

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    laser: LaserConfig = field(default_factory=LaserConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    attitude: AttitudeSensorConfig = field(default_factory=AttitudeSensorConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    raycast: RaycastConfig = field(default_factory=RaycastConfig)
    people: PeopleConfig = field(default_factory=PeopleConfig)
    materials: tuple[str, ...] = ()
    faults: tuple[FaultSpec, ...] = ()

    def __post_init__(self) -> None:
        n = type(self).__name__
        object.__setattr__(self, "materials", tuple(self.materials))
        for rule in self.materials:
            _material_rule(n, rule)
        faults = tuple(self.faults)
        for i, f in enumerate(faults):
            if not isinstance(f, FaultSpec):
                raise ConfigError(f"{n}.faults[{i}]: expected a FaultSpec, got {type(f).__name__}")
        object.__setattr__(self, "faults", faults)

    @property
    def material_rules(self) -> tuple[tuple[str, str], ...]:
        """``materials`` as (pattern, material) pairs."""
        return tuple(_material_rule(type(self).__name__, r) for r in self.materials)
