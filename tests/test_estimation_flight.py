"""Synthetic flights for the estimation tests, and checks of the synthesis itself.

The simulator's vehicle and sensors (hoverfly.sim) are stepped here exactly as
``simulate_flight`` does (vehicle at 400 Hz, autopilot and attitude at 100 Hz, IMU at
200 Hz, laser at 40 Hz with its sweep), keeping what the flight log does not have: the
truth at every IMU sample and the IMU's and attitude sensor's true biases.  Scan-matcher
poses are synthesised from the laser's true pose plus Gaussian noise of a known
covariance (the scan matcher itself is tested elsewhere).  Other estimation tests import
this module (pytest puts tests/ on sys.path).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hoverfly.estimation.ekf import Ekf, EkfConfig
from hoverfly.estimation.height import HeightMeasurement, height_from_scan
from hoverfly.messages import AttitudeSample, ImuSample, LaserScan
from hoverfly.sim.autopilot import WaypointAutopilot
from hoverfly.sim.config import SimConfig
from hoverfly.sim.sensors import AttitudeSensor, Imu, Laser
from hoverfly.sim.vehicle import Vehicle, VehicleState
from hoverfly.transform import rot_from_rpy, se2_compose, se2_relative, wrap_angle
from hoverfly.world.builtin import builtin_world
from hoverfly.world.raycast import RaycastIndex

FloatArray = NDArray[np.float64]
CFG = SimConfig()
ROOM_WAYPOINTS = np.array(
    [[4.0, 3.0, 1.0], [6.0, 3.0, 1.2], [6.0, 4.5, 1.0], [2.5, 4.0, 1.1], [2.5, 1.5, 0.9], [4.0, 3.0, 1.0]]
)
POSE_COV = np.diag([0.01**2, 0.01**2, math.radians(0.2) ** 2])
IMU_EV, ATT_EV, SCAN_EV = 0, 1, 2


@dataclass
class SyntheticFlight:
    """Sensor events in time order and the truth.

    ``events``: (stamp_s, kind, payload) with kind IMU_EV (ImuSample), ATT_EV
    (AttitudeSample) or SCAN_EV (scan index j); equal stamps in that kind order.
    Truth rows k are at the IMU stamps ``t_s`` (K,): p (K, 3), v (K, 3), rpy (K, 3),
    accel_bias (K, 3), gyro_bias (K, 3) of the IMU sample at that stamp.  Scans j:
    ``scans[j]`` and the laser's true planar pose ``laser_xyt[j]`` (world) at its stamp.
    """

    events: list[tuple[float, int, Any]]
    t_s: FloatArray
    p: FloatArray
    v: FloatArray
    rpy: FloatArray
    accel_bias: FloatArray
    gyro_bias: FloatArray
    attitude_bias_rad: tuple[float, float]
    scans: list[LaserScan]
    scan_t_s: FloatArray
    laser_xyt: FloatArray
    start_xyz_yaw: tuple[float, float, float, float]


def laser_planar_pose(state: VehicleState, offset_body_m: tuple[float, float, float]) -> FloatArray:
    """The laser's (x, y, yaw) in the world: the body pose moved by the rotated mount offset."""
    R = rot_from_rpy(*(float(a) for a in state.rpy_rad))
    o = R @ np.asarray(offset_body_m)
    return np.array([state.position_m[0] + o[0], state.position_m[1] + o[1], state.rpy_rad[2]])


def make_flight(
    seed: int = 1,
    duration_s: float = 25.0,
    waypoints: FloatArray = ROOM_WAYPOINTS,
    world_name: str = "room",
    with_scans: bool = True,
) -> SyntheticFlight:
    """Fly ``waypoints`` with the truth autopilot for ``duration_s`` and record every sensor."""
    cfg = CFG
    world = builtin_world(world_name)
    vcfg = cfg.vehicle
    start = (float(waypoints[0, 0]), float(waypoints[0, 1]), float(waypoints[0, 2]), 0.0)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)]
    vehicle = Vehicle(vcfg, VehicleState.hovering(vcfg, np.array(start[:3]), start[3]), rngs[0])
    imu = Imu(cfg.imu, rngs[1], vcfg.gravity_mps2)
    att = AttitudeSensor(cfg.attitude, rngs[2])
    laser = Laser(cfg.laser, RaycastIndex.build(world, cfg.raycast), rngs[3]) if with_scans else None
    pilot = WaypointAutopilot(waypoints, vcfg.hover_thrust, vcfg.gravity_mps2, vcfg.max_tilt_rad)
    steps_per = {k: round(vcfg.rate_hz / r) for k, r in (("imu", 200.0), ("att", 100.0), ("las", 40.0))}
    assert cfg.imu.rate_hz == 200.0 and cfg.attitude.rate_hz == 100.0 and cfg.laser.rate_hz == 40.0
    sweep_steps = math.ceil(laser.sweep_duration_s * vcfg.rate_hz - 1e-9) if laser else 0
    events: list[tuple[float, int, Any]] = []
    rows: list[list[float]] = []
    ab: list[FloatArray] = []
    gb: list[FloatArray] = []
    scans: list[LaserScan] = []
    scan_t: list[float] = []
    lxyt: list[FloatArray] = []
    pending: list[tuple[int, VehicleState]] = []
    cmd = vehicle.hover_command()
    n_steps = round(duration_s * vcfg.rate_hz)
    for k in range(n_steps + 1):
        st = vehicle.state
        t = st.stamp_s
        if k % 4 == 0:
            cmd = pilot.command(t, st.position_m, st.velocity_mps, float(st.rpy_rad[2]))
        if k % steps_per["imu"] == 0:
            events.append((t, IMU_EV, imu.sample(st)))
            rows.append([t, *st.position_m, *st.velocity_mps, *st.rpy_rad])
            ab.append(imu.accel_bias_mps2)
            gb.append(imu.gyro_bias_radps)
        if k % steps_per["att"] == 0:
            events.append((t, ATT_EV, att.sample(st)))
        if laser is not None:
            if k % steps_per["las"] == 0:
                pending.append((k, st))
            if pending and k == pending[0][0] + sweep_steps:
                _, s0 = pending.pop(0)
                scans.append(laser.scan(s0, st))
                scan_t.append(s0.stamp_s)
                lxyt.append(laser_planar_pose(s0, cfg.laser.offset_body_m))
                events.append((s0.stamp_s, SCAN_EV, len(scans) - 1))
        if k == n_steps:
            break
        vehicle.step(cmd)
    events.sort(key=lambda e: (e[0], e[1]))
    tr = np.array(rows)
    return SyntheticFlight(
        events=events,
        t_s=tr[:, 0],
        p=tr[:, 1:4],
        v=tr[:, 4:7],
        rpy=tr[:, 7:10],
        accel_bias=np.array(ab),
        gyro_bias=np.array(gb),
        attitude_bias_rad=att.bias_rad,
        scans=scans,
        scan_t_s=np.array(scan_t),
        laser_xyt=np.array(lxyt).reshape(-1, 3),
        start_xyz_yaw=start,
    )


def synth_poses(
    flight: SyntheticFlight,
    cov: FloatArray = POSE_COV,
    seed: int = 0,
    outlier_every: int = 0,
    outlier_offset_m: float = 1.0,
) -> list[tuple[float, FloatArray, FloatArray]]:
    """Scan-matcher poses (stamp, odom xyt, cov) for every scan: the laser's true pose relative to the
    first scan's, plus N(0, cov) noise (none on the first, the matcher's origin); every
    ``outlier_every``-th pose (if > 0) is moved ``outlier_offset_m`` along x of the odometry frame."""
    rng = np.random.default_rng(seed)
    L = np.linalg.cholesky(cov)
    out = []
    for j, t in enumerate(flight.scan_t_s):
        z = se2_relative(flight.laser_xyt[0], flight.laser_xyt[j])
        if j > 0:
            z = z + L @ rng.standard_normal(3)
            if outlier_every and j % outlier_every == 0:
                z[0] += outlier_offset_m
        z[2] = float(wrap_angle(z[2]))
        out.append((float(t), z, cov.copy()))
    return out


SYNTH_EKF = EkfConfig(
    laser_offset_body_m=CFG.laser.offset_body_m,
    odom_keyframe_std_m=0.0,
    odom_keyframe_std_rad=0.0,
    odom_bias_std_m=0.0,
    odom_bias_std_rad=0.0,
)
"""The filter for :func:`synth_poses`: their odometry does not drift (no keyframes, no bias)."""


def new_ekf(flight: SyntheticFlight, cfg: EkfConfig | None = None, anchored: bool = True) -> Ekf:
    """An EKF started at the flight's true start pose, with the laser mount of the simulator; with
    ``anchored`` its odometry frame is the first scan's true laser pose, known exactly (as
    :func:`synth_poses` make it), else it is set by the first pose, with the start's uncertainty."""
    s = flight.start_xyz_yaw
    ekf = Ekf(cfg or SYNTH_EKF, CFG.imu, np.array(s[:3]), s[3], float(flight.t_s[0]))
    if anchored and len(flight.laser_xyt):
        ekf.set_odom_anchor(flight.laser_xyt[0])
    return ekf


@dataclass
class RunResult:
    """Estimates after every IMU stamp (all inputs at that stamp processed): rows match flight.t_s."""

    p: FloatArray
    v: FloatArray
    yaw: FloatArray
    P_pv: FloatArray  # (K, 6, 6)
    accel_bias: FloatArray
    gyro_bias_z: FloatArray
    min_eig: FloatArray
    max_asym: FloatArray
    pose_accepted: list[bool]
    height_accepted: list[bool]


def flight_heights(flight: SyntheticFlight) -> list[HeightMeasurement | None]:
    """The laser height of every scan, tilt-corrected with the last attitude sample before it."""
    out: list[HeightMeasurement | None] = []
    roll = pitch = 0.0
    for _, kind, payload in flight.events:
        if kind == ATT_EV:
            roll, pitch = payload.roll_rad, payload.pitch_rad
        elif kind == SCAN_EV:
            out.append(height_from_scan(flight.scans[payload], roll, pitch, CFG.laser))
    return out


def run(
    flight: SyntheticFlight,
    target: Any,
    poses: list[tuple[float, FloatArray, FloatArray]] | None,
    heights: str | list[HeightMeasurement | None] | None = "filter",
    until_s: float = math.inf,
    since_s: float = -math.inf,
    on_stamp: Callable[[float], None] | None = None,
) -> RunResult:
    """Feed ``flight`` to ``target`` (an Ekf, or an Estimator with imu/attitude/pose/height calls).

    Each scan brings its pose ``poses[j]`` (if given) and its laser height: with
    ``heights="filter"`` computed with the filter's roll and pitch at the scan, or taken
    from a list (one per scan, e.g. :func:`flight_heights`), or none.  ``on_stamp(t)`` is
    called after the inputs of each IMU stamp.  Only the inputs in (since_s, until_s] are fed.
    """
    is_ekf = isinstance(target, Ekf)
    ekf: Ekf = target if is_ekf else target.ekf
    cfg_laser = CFG.laser
    rows_p, rows_v, rows_y, rows_P, rows_ba, rows_bg, eig, asym = [], [], [], [], [], [], [], []
    pose_ok: list[bool] = []
    height_ok: list[bool] = []
    ev = flight.events
    n = len(ev)
    for i, (t, kind, payload) in enumerate(ev):
        if t > until_s:
            break
        if t <= since_s:
            continue
        if kind == IMU_EV:
            (target.predict_imu if is_ekf else target.imu)(payload)
        elif kind == ATT_EV:
            (target.set_attitude if is_ekf else target.attitude)(payload)
        else:
            if poses is not None:
                pose_ok.append((target.update_pose if is_ekf else target.pose)(poses[payload]))
            hm: HeightMeasurement | None = None
            if heights == "filter":
                roll, pitch = ekf.roll_pitch_rad
                hm = height_from_scan(flight.scans[payload], roll, pitch, cfg_laser)
            elif isinstance(heights, list):
                hm = heights[payload]
            if hm is not None:
                f = target.update_height if is_ekf else target.height
                height_ok.append(f(hm.stamp_s, hm.height_m, hm.var_m2))
        if i + 1 == n or ev[i + 1][0] != t:
            x = ekf.x
            P = ekf.P
            rows_p.append(x[0:3])
            rows_v.append(x[3:6])
            rows_y.append(x[6])
            rows_P.append(P[0:6, 0:6])
            rows_ba.append(x[7:10])
            rows_bg.append(x[10])
            eig.append(float(np.linalg.eigvalsh(P)[0]))
            asym.append(float(np.max(np.abs(P - P.T))))
            if on_stamp is not None:
                on_stamp(t)
    return RunResult(
        p=np.array(rows_p),
        v=np.array(rows_v),
        yaw=np.array(rows_y),
        P_pv=np.array(rows_P),
        accel_bias=np.array(rows_ba),
        gyro_bias_z=np.array(rows_bg),
        min_eig=np.array(eig),
        max_asym=np.array(asym),
        pose_accepted=pose_ok,
        height_accepted=height_ok,
    )


# ------------------------------------------------------------------ checks of the synthesis


def test_synthetic_flight_streams_rates_and_truth() -> None:
    f = make_flight(seed=4, duration_s=3.0)
    kinds = [e[1] for e in f.events]
    assert kinds.count(IMU_EV) == 601 and kinds.count(ATT_EV) == 301
    assert len(f.scans) == kinds.count(SCAN_EV)
    assert abs(len(f.scans) - 3.0 * 40) <= 2
    # Scan stamps are IMU stamps (every 25 ms), and the first scan is at the start.
    assert np.all(np.isin(np.round(f.scan_t_s, 9), np.round(f.t_s, 9)))
    # Hovering at the start: the accelerometer reads about +g on z.
    first = f.events[0][2]
    assert isinstance(first, ImuSample)
    assert abs(first.accel_mps2[2] - CFG.vehicle.gravity_mps2) < 0.2
    assert isinstance(f.events[1][2], AttitudeSample)
    # The laser's planar pose at a level start is the body's (mount offset only in z).
    np.testing.assert_allclose(f.laser_xyt[0], [f.p[0, 0], f.p[0, 1], f.rpy[0, 2]], atol=1e-12)


def test_synthetic_poses_have_the_stated_covariance_and_frame() -> None:
    f = make_flight(seed=5, duration_s=10.0)
    poses = synth_poses(f, seed=3)
    assert np.array_equal(poses[0][1], np.zeros(3))
    err = []
    for j, (_, z, _) in enumerate(poses[1:], start=1):
        world = se2_compose(f.laser_xyt[0], z)
        e = world - f.laser_xyt[j]
        e[2] = float(wrap_angle(e[2]))
        err.append(e)
    e = np.array(err)
    # The start yaw is 0, so the odometry axes are the world's and the errors have covariance POSE_COV.
    c = np.cov(e.T)
    np.testing.assert_allclose(np.sqrt(np.diag(c)), np.sqrt(np.diag(POSE_COV)), rtol=0.15)
    outl = synth_poses(f, seed=3, outlier_every=10)
    assert abs(outl[10][1][0] - poses[10][1][0] - 1.0) < 1e-12
