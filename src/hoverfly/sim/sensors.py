"""Simulated sensors: scanning laser (with mirror-deflected beams), IMU, attitude, motion capture.

Every sample is a :mod:`hoverfly.messages` record stamped with the truth state's time.

Laser (Hokuyo UTM-30LX class, the sensor of Bachrach, He, Roy, "Autonomous Flight in
Unknown Indoor Environments", §4): beams sweep counter-clockwise in the body x-y plane
from the laser mount ``offset_body_m``, so the scan plane tilts with roll and pitch and
sits at the vehicle's height.  The first ``deflected_beams`` beams hit a mirror
``mirror_distance_m`` out along their own direction and continue along body -z; their
range is mirror_distance_m + the distance from the mirror down to whatever it hits.
The head spins once per 1 / ``rate_hz`` and covers ``fov_rad`` of it, so consecutive
beams are (1 / rate_hz) (fov / 2 pi) / (beams - 1) apart (17.4 us, a 18.75 ms sweep, for
the UTM-30LX).  With ``sweep_motion`` and an end state, beam i's pose is interpolated in
time between the two states (position linearly, orientation along the geodesic), so
motion during the sweep skews the scan as on the real sensor.  Range noise is Gaussian,
``noise_std_near_m`` up to ``noise_near_limit_m`` of true range, ``noise_std_far_m``
beyond; a reading outside [range_min_m, range_max_m] (or no hit) is +inf.  A beam that
starts inside geometry (the ray caster returns 0) therefore reads +inf too.

IMU: specific force f_body = R_body_world (a_world + g e_z) plus bias plus white noise, and
gyro = omega_body + bias + white noise.  Noise follows Kalibr's continuous-time
convention (white std per sample = density sqrt(rate); the bias random-walks with
per-sample increment std random_walk / sqrt(rate)); biases start from N(0, initial std).

The truer model (``LaserConfig`` and ``ImuConfig`` say what each field does; all off by
default) draws from its own generator (``effects_rng``), so the ideal model's draws, and
with them every flight made with the defaults, are exactly as they were.  Laser, in this
order: ranges through the world's materials (:func:`hoverfly.world.raycast.cast_rays_detailed`)
and people; range noise growing with range and incidence (Pomerleau et al., "Noise
characterization of depth sensors for surface inspections", 2012, and Kneip et al.,
"Characterization of the compact Hokuyo URG-04LX 2D laser range scan finder", 2009, measure
both); mixed pixels at depth edges, where a beam's footprint straddles two surfaces (Tuley,
Vandapel, Hebert, "Analysis and removal of artifacts in 3-D LADAR data", ICRA 2005);
grazing-angle and random dropouts; then the range window.  The stamp jitter and lost scans
are drawn per scan.  IMU: vibration noise scaled by thrust, Poisson bias jumps, clipping.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hoverfly.messages import AttitudeSample, ImuSample, LaserScan, MocapSample
from hoverfly.sim.config import AttitudeSensorConfig, ImuConfig, LaserConfig, MocapConfig
from hoverfly.sim.people import People
from hoverfly.sim.vehicle import VehicleState
from hoverfly.transform import wrap_angle
from hoverfly.world.raycast import RaycastIndex, cast_rays_detailed

FloatArray = NDArray[np.float64]


def _skew(w: FloatArray) -> FloatArray:
    """[w]x (3, 3) so that [w]x v = w x v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def rotation_log(R: FloatArray) -> FloatArray:
    """Rotation vector (3,) rad (axis times angle, angle in [0, pi]) of a rotation matrix R (3, 3)."""
    cos_t = min(1.0, max(-1.0, 0.5 * (float(np.trace(R)) - 1.0)))
    t = math.acos(cos_t)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if t < 1e-6:
        return 0.5 * v
    if math.pi - t > 1e-4:
        return v * (t / (2.0 * math.sin(t)))
    # Near pi the skew part vanishes; the axis comes from the symmetric part R + I = 2 k k^T (approx.).
    B = 0.5 * (R + np.eye(3))
    i = int(np.argmax(np.diag(B)))
    k = B[:, i] / math.sqrt(max(B[i, i], 1e-300))
    if float(np.dot(k, v)) < 0.0:
        k = -k
    return k * t


_COS_FLOOR = 0.1
"""Incidence cosines below this count as this in the noise model (a 1/cos blow-up at grazing angles)."""
_JITTER_BOUND_STD = 3.0


class Laser:
    """A planar scanning laser on the body, ranging into a 3D world through ``index``.

    ``rng`` draws the range noise; ``effects_rng`` the truer model's draws (default: a
    generator seeded 0, used only if the config turns a part of it on); ``people`` walk in
    the beams.  Use :meth:`scan` once per 1 / cfg.rate_hz, and :meth:`delivered` to draw
    whether a scan arrives.
    """

    def __init__(
        self,
        cfg: LaserConfig,
        index: RaycastIndex,
        rng: np.random.Generator,
        effects_rng: np.random.Generator | None = None,
        people: People | None = None,
    ) -> None:
        self.cfg = cfg
        self._index = index
        self._rng = rng
        self._fx = effects_rng if effects_rng is not None else np.random.default_rng(0)
        self.people = people
        # Per-surface range offsets: prisms 0..P-1, then the floor and the ceiling (hit codes -2, -3), 0 for none.
        n_p = len(index.world.prisms)
        self._surface_bias = np.zeros(n_p + 3)
        self._biased = cfg.surface_bias_std_m > 0.0 or cfg.floor_bias_std_m > 0.0
        if self._biased:
            z = self._fx.standard_normal(n_p + 2)
            self._surface_bias[:n_p] = cfg.surface_bias_std_m * z[:n_p]
            self._surface_bias[n_p : n_p + 2] = cfg.floor_bias_std_m * z[n_p:]
        n = cfg.beams
        angles = cfg.angle_min_rad + cfg.angle_increment_rad * np.arange(n)
        planar = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(n)])
        offset = np.asarray(cfg.offset_body_m, dtype=np.float64)
        nd = cfg.deflected_beams
        mask = np.zeros(n, dtype=np.bool_)
        mask[:nd] = True
        mask.flags.writeable = False
        self._deflected_mask = mask
        # Per-beam ray origin and direction in the body frame: the mount, or the mirror point and body -z.
        self._origin_body = np.tile(offset, (n, 1))
        self._origin_body[:nd] += cfg.mirror_distance_m * planar[:nd]
        self._dir_body = planar.copy()
        self._dir_body[:nd] = (0.0, 0.0, -1.0)
        self._leg_m = np.where(mask, cfg.mirror_distance_m, 0.0)
        # (3, 2 beams): origins then directions, transposed so that per-beam arithmetic runs along long rows.
        self._body_T = np.ascontiguousarray(np.vstack([self._origin_body, self._dir_body]).T)
        self._time_increment_s = (1.0 / cfg.rate_hz) * (cfg.fov_rad / (2.0 * math.pi)) / (n - 1)
        self._beam_dt_s = self._time_increment_s * np.arange(n)

    @property
    def time_increment_s(self) -> float:
        """Time between consecutive beams (s) on the real sensor."""
        return self._time_increment_s

    @property
    def sweep_duration_s(self) -> float:
        """Time from the first to the last beam (s): pass the state at stamp + this as ``state_end``."""
        return self._time_increment_s * (self.cfg.beams - 1)

    @property
    def deflected_mask(self) -> NDArray[np.bool_]:
        """(beams,) True for the mirror-deflected beams (the first cfg.deflected_beams)."""
        return self._deflected_mask

    def beam_rays_world(
        self, state_start: VehicleState, state_end: VehicleState | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Ray origins (beams, 3) m and unit directions (beams, 3), world frame, of one scan.

        Deflected beams start at their mirror point and point along body -z.  With
        cfg.sweep_motion and ``state_end``, beam i's pose is the interpolation at
        state_start.stamp_s + i * time_increment_s (extrapolated if state_end is earlier
        than the end of the sweep).
        """
        n = self.cfg.beams
        R0 = state_start.rotation_world_body()
        p0 = state_start.position_m
        if state_end is None or not self.cfg.sweep_motion:
            W = R0 @ self._body_T
            W[:, :n] += p0[:, None]
            return W[:, :n].T, W[:, n:].T
        span_s = state_end.stamp_s - state_start.stamp_s
        if not span_s > 0.0:
            raise ValueError(
                f"Laser.scan: state_end.stamp_s ({state_end.stamp_s}) must be after state_start.stamp_s "
                f"({state_start.stamp_s}) for sweep motion"
            )
        frac = self._beam_dt_s * (1.0 / span_s)
        R1 = state_end.rotation_world_body()
        w = rotation_log(R0.T @ R1)
        theta = float(np.linalg.norm(w))
        if theta < 1e-12:
            W = R0 @ self._body_T
        else:
            # R_i = R0 (I + sin(a_i) K + (1 - cos(a_i)) K^2), a_i = frac_i theta: Rodrigues on the relative rotation.
            K = _skew(w / theta)
            RK = R0 @ K
            Y = (np.vstack([R0, RK, RK @ K]) @ self._body_T).reshape(3, 3, 2, n)
            a = frac * theta
            W3 = Y[1] * np.sin(a)
            W3 += Y[0]
            W3 += Y[2] * (1.0 - np.cos(a))
            W = W3.reshape(3, 2 * n)
        W[:, :n] += p0[:, None]
        W[:, :n] += np.multiply.outer(state_end.position_m - p0, frac)
        return W[:, :n].T, W[:, n:].T

    def delivered(self) -> bool:
        """Whether the next scan arrives (False with ``cfg.scan_loss_probability``)."""
        p = self.cfg.scan_loss_probability
        return not (p > 0.0 and self._fx.random() < p)

    def scan(self, state_start: VehicleState, state_end: VehicleState | None = None) -> LaserScan:
        """One scan starting at ``state_start`` (its stamp is the scan's, plus any jitter); see the module docstring."""
        cfg = self.cfg
        origins, dirs = self.beam_rays_world(state_start, state_end)
        hits = cast_rays_detailed(
            self._index, origins, dirs, cfg.range_max_m, cfg.specular_return_cos_min, cfg.max_surfaces
        )
        ranges = hits.range_m
        cos_i = hits.cos_incidence
        if self._biased:
            # hit -2 (floor) and -3 (ceiling) index P and P+1; -1 (none) P+2, which stays 0.
            n_p = len(self._surface_bias) - 3
            code = np.where(hits.hit >= 0, hits.hit, n_p - 2 - hits.hit)
            code = np.where(hits.hit == -1, n_p + 2, code)
            ranges = ranges + self._surface_bias[code]
        if self.people is not None and self.people.count:
            t_people = self.people.cast(origins, dirs)
            seen = t_people < hits.leg_m
            if seen.any():
                ranges = np.where(seen, t_people, ranges)
                cos_i = np.where(seen, 1.0, cos_i)  # a person is round: about square-on at the centre
        true_m = ranges + self._leg_m
        std = np.where(true_m <= cfg.noise_near_limit_m, cfg.noise_std_near_m, cfg.noise_std_far_m)
        if cfg.noise_std_slope_m_per_m > 0.0:
            std = std + cfg.noise_std_slope_m_per_m * np.where(np.isfinite(true_m), true_m, 0.0)
        if cfg.noise_incidence_gain > 0.0:
            c = np.maximum(np.nan_to_num(cos_i, nan=1.0), _COS_FLOOR)
            std = std * (1.0 + cfg.noise_incidence_gain * (1.0 / c - 1.0))
        meas = true_m + std * self._rng.standard_normal(cfg.beams)
        if cfg.truer:
            meas = self._beam_effects(true_m, meas, cos_i)
        meas[~((meas >= cfg.range_min_m) & (meas <= cfg.range_max_m))] = np.inf
        stamp = state_start.stamp_s
        if cfg.stamp_jitter_std_s > 0.0:
            j = cfg.stamp_jitter_std_s * float(self._fx.standard_normal())
            bound = _JITTER_BOUND_STD * cfg.stamp_jitter_std_s
            stamp += min(max(j, -bound), bound)
        return LaserScan(
            stamp_s=stamp,
            angle_min_rad=cfg.angle_min_rad,
            angle_increment_rad=cfg.angle_increment_rad,
            range_min_m=cfg.range_min_m,
            range_max_m=cfg.range_max_m,
            ranges_m=meas,
            deflected_mask=self._deflected_mask,
            time_increment_s=self._time_increment_s if cfg.sweep_motion else 0.0,
        )

    def _beam_effects(self, true_m: FloatArray, meas: FloatArray, cos_i: FloatArray) -> FloatArray:
        """Mixed pixels, grazing and random dropouts on the noisy ranges ``meas`` (beams,)."""
        cfg = self.cfg
        n = cfg.beams
        meas = meas.copy()
        u = self._fx.random((3, n))
        if cfg.mixed_pixel_probability > 0.0:
            # Planar neighbours i, i+1 on either side of a depth edge: the far one reads a mix.
            planar = ~self._deflected_mask
            a, b = true_m[:-1], true_m[1:]
            edge = planar[:-1] & planar[1:] & np.isfinite(a) & np.isfinite(b)
            with np.errstate(invalid="ignore"):
                edge &= np.abs(a - b) > cfg.mixed_pixel_min_jump_m
            edge &= u[0, :-1] < cfg.mixed_pixel_probability
            i = np.flatnonzero(edge)
            far = np.where(a[i] > b[i], i, i + 1)
            near_r = np.minimum(a[i], b[i])
            far_r = np.maximum(a[i], b[i])
            meas[far] = near_r + u[1, i] * (far_r - near_r)
        if cfg.dropout_grazing_cos_max > 0.0:
            with np.errstate(invalid="ignore"):
                meas[cos_i < cfg.dropout_grazing_cos_max] = np.inf
        if cfg.dropout_probability > 0.0:
            meas[u[2] < cfg.dropout_probability] = np.inf
        return meas


class Imu:
    """MEMS accelerometer + gyro in the body frame; call :meth:`sample` once per 1 / cfg.rate_hz.

    ``gravity_mps2`` must match the vehicle's (VehicleConfig.gravity_mps2); ``hover_thrust_n``
    (the vehicle's m g) scales the vibration noise with the thrust; ``effects_rng`` draws the
    truer model (vibration, bias jumps), only if the config turns it on.
    """

    def __init__(
        self,
        cfg: ImuConfig,
        rng: np.random.Generator,
        gravity_mps2: float = 9.81,
        effects_rng: np.random.Generator | None = None,
        hover_thrust_n: float | None = None,
    ) -> None:
        self.cfg = cfg
        self._rng = rng
        self._fx = effects_rng if effects_rng is not None else np.random.default_rng(0)
        self._hover_thrust_n = hover_thrust_n
        self._p_jump = 1.0 - math.exp(-cfg.bias_jump_rate_per_s / cfg.rate_hz)
        self._gravity = np.array([0.0, 0.0, float(gravity_mps2)])
        self._bias_a = cfg.accel_bias_initial_std_mps2 * rng.standard_normal(3)
        self._bias_g = cfg.gyro_bias_initial_std_radps * rng.standard_normal(3)
        sq = math.sqrt(cfg.rate_hz)
        self._white = np.repeat(
            [cfg.accel_noise_density_mps2_per_sqrt_hz * sq, cfg.gyro_noise_density_radps_per_sqrt_hz * sq], 3
        )
        self._walk = np.repeat(
            [cfg.accel_random_walk_mps3_per_sqrt_hz / sq, cfg.gyro_random_walk_radps2_per_sqrt_hz / sq], 3
        )
        self._n = 0

    @property
    def accel_bias_mps2(self) -> FloatArray:
        """Accelerometer bias (3,) body, m/s^2, in the last sample (the initial bias before any)."""
        return self._bias_a.copy()

    @property
    def gyro_bias_radps(self) -> FloatArray:
        """Gyro bias (3,) body, rad/s, in the last sample (the initial bias before any)."""
        return self._bias_g.copy()

    def sample(self, state: VehicleState) -> ImuSample:
        """Biased, noisy specific force and angular rate at ``state``.

        The bias random-walks one step before each sample except the first.
        """
        n = self._rng.standard_normal(12)
        if self._n:
            walk = self._walk * n[6:12]
            self._bias_a = self._bias_a + walk[0:3]
            self._bias_g = self._bias_g + walk[3:6]
        self._n += 1
        white = self._white * n[0:6]
        R = state.rotation_world_body()
        f_body = (state.accel_world_mps2 + self._gravity) @ R
        if not self.cfg.truer:
            return ImuSample(
                stamp_s=state.stamp_s,
                accel_mps2=f_body + self._bias_a + white[0:3],
                gyro_radps=state.omega_body_radps + self._bias_g + white[3:6],
            )
        cfg = self.cfg
        fx = self._fx.standard_normal(12)
        if self._p_jump > 0.0 and self._fx.random() < self._p_jump:
            self._bias_a = self._bias_a + cfg.accel_bias_jump_std_mps2 * fx[6:9]
            self._bias_g = self._bias_g + cfg.gyro_bias_jump_std_radps * fx[9:12]
        scale = state.thrust_n / self._hover_thrust_n if self._hover_thrust_n else 1.0
        accel = f_body + self._bias_a + white[0:3] + (cfg.vibration_accel_std_mps2 * scale) * fx[0:3]
        gyro = state.omega_body_radps + self._bias_g + white[3:6] + (cfg.vibration_gyro_std_radps * scale) * fx[3:6]
        return ImuSample(
            stamp_s=state.stamp_s,
            accel_mps2=np.clip(accel, -cfg.accel_range_mps2, cfg.accel_range_mps2),
            gyro_radps=np.clip(gyro, -cfg.gyro_range_radps, cfg.gyro_range_radps),
        )


class AttitudeSensor:
    """The vehicle's onboard roll/pitch estimate: truth + a constant bias drawn at start + white noise."""

    def __init__(self, cfg: AttitudeSensorConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        b = cfg.bias_std_rad * rng.standard_normal(2)
        self._bias_roll = float(b[0])
        self._bias_pitch = float(b[1])

    @property
    def bias_rad(self) -> tuple[float, float]:
        """(roll, pitch) bias, rad."""
        return (self._bias_roll, self._bias_pitch)

    def sample(self, state: VehicleState) -> AttitudeSample:
        n = self.cfg.noise_std_rad * self._rng.standard_normal(2)
        return AttitudeSample(
            stamp_s=state.stamp_s,
            roll_rad=float(state.rpy_rad[0]) + self._bias_roll + float(n[0]),
            pitch_rad=float(state.rpy_rad[1]) + self._bias_pitch + float(n[1]),
        )


class Mocap:
    """Motion-capture pose: truth position and roll, pitch, yaw with small white noise (yaw wrapped to [-pi, pi))."""

    def __init__(self, cfg: MocapConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng

    def sample(self, state: VehicleState) -> MocapSample:
        n = self._rng.standard_normal(6)
        rpy = state.rpy_rad + self.cfg.angle_noise_std_rad * n[3:6]
        rpy[2] = wrap_angle(float(rpy[2]))
        return MocapSample(
            stamp_s=state.stamp_s,
            position_m=state.position_m + self.cfg.position_noise_std_m * n[0:3],
            rpy_rad=rpy,
        )
