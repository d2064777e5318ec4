"""State history and delayed corrections (hoverfly.estimation.history, paper §5.3)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hoverfly.estimation.ekf import I_YAW, Ekf, EkfConfig
from hoverfly.estimation.height import HeightMeasurement, height_from_scan
from hoverfly.estimation.history import CorrectionResult, Estimator, HistoryConfig
from hoverfly.io.flightlog import read_flight_log
from hoverfly.messages import AttitudeSample, ImuSample
from hoverfly.sim.autopilot import WaypointAutopilot
from hoverfly.sim.simulate import WaypointPilot, simulate_flight
from hoverfly.transform import rot_from_rpy, se2_compose, se2_relative
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world
from test_estimation_flight import (
    CFG,
    IMU_EV,
    POSE_COV,
    SCAN_EV,
    SyntheticFlight,
    flight_heights,
    make_flight,
    new_ekf,
    run,
    synth_poses,
)

CORR_COV = np.diag([0.02**2, 0.02**2, 0.005**2])


@pytest.fixture(scope="module")
def flight() -> SyntheticFlight:
    return make_flight(seed=2, duration_s=9.0)


@pytest.fixture(scope="module")
def inputs(flight: SyntheticFlight) -> tuple[list, list[HeightMeasurement | None]]:
    return synth_poses(flight, seed=7), flight_heights(flight)


def scan_near(flight: SyntheticFlight, t: float) -> tuple[int, float]:
    j = int(np.argmin(np.abs(flight.scan_t_s - t)))
    return j, float(flight.scan_t_s[j])


def pose3(ekf: Ekf) -> np.ndarray:
    return ekf.x[[0, 1, I_YAW]]


def test_a_correction_two_seconds_late_equals_having_it_on_time(flight: SyntheticFlight, inputs: tuple) -> None:
    poses, heights = inputs
    j, tc = scan_near(flight, 5.0)
    corr = flight.laser_xyt[j] + np.array([0.06, -0.04, 0.015])  # SLAM says the drifted odometry was off
    late = Estimator(new_ekf(flight), HistoryConfig(horizon_s=10.0))
    run(flight, late, poses, heights, until_s=tc + 2.0)
    before = pose3(late.ekf)
    res = late.correction(tc, corr, CORR_COV)
    assert isinstance(res, CorrectionResult) and res.accepted and res.reason == ""
    # Every input after tc was re-run: 2 s of 200 Hz IMU, 100 Hz attitude, 40 Hz poses and heights.
    assert 740 <= res.replayed_inputs <= 780
    print(f"re-propagated {res.replayed_inputs} inputs (2 s) in {1e3 * res.compute_s:.1f} ms")

    on_time = Estimator(new_ekf(flight), HistoryConfig(horizon_s=10.0))
    done: list[CorrectionResult] = []

    def at(t: float) -> None:
        if not done and t >= tc:
            done.append(on_time.correction(tc, corr, CORR_COV))

    run(flight, on_time, poses, heights, until_s=tc + 2.0, on_stamp=at)
    assert done[0].accepted and done[0].replayed_inputs == 0
    np.testing.assert_allclose(late.ekf.x, on_time.ekf.x, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(late.ekf.P, on_time.ekf.P, rtol=0.0, atol=1e-15)
    assert late.ekf.counters == on_time.ekf.counters
    np.testing.assert_allclose(res.delta_xyt, done[0].delta_xyt, atol=1e-12)
    # The present estimate moved, by about the rigid motion the correction applied at tc.
    shift = pose3(late.ekf) - before
    np.testing.assert_allclose(res.shift_xyt, shift, atol=1e-12)
    expected = se2_compose(res.delta_xyt, before)
    np.testing.assert_allclose(pose3(late.ekf)[:2], expected[:2], atol=0.01)
    assert abs(shift[2] - 0.015) < 0.003 and np.linalg.norm(shift[:2]) > 0.03
    # And the scan-matcher poses after it did not pull the estimate back: the anchor moved with it.
    assert late.ekf.odom_anchor_xyt is not None
    np.testing.assert_allclose(late.ekf.odom_anchor_xyt, se2_compose(res.delta_xyt, flight.laser_xyt[0]), atol=0.003)


def test_a_translation_correction_shifts_the_present_by_the_same_translation(
    flight: SyntheticFlight, inputs: tuple
) -> None:
    poses, heights = inputs
    est = Estimator(new_ekf(flight))
    _, tc = scan_near(flight, 4.0)
    until = tc + 1.5
    # Stop at tc to read the filter's own laser pose there, then go on.
    run(flight, est, poses, heights, until_s=tc)
    laser_tc = est.ekf.laser_pose_xyt()
    run(flight, est, poses, heights, since_s=tc, until_s=until)
    before = pose3(est.ekf)
    res = est.correction(tc, laser_tc + np.array([0.10, 0.0, 0.0]), CORR_COV)
    assert res.accepted
    np.testing.assert_allclose(res.shift_xyt, [0.10, 0.0, 0.0], atol=0.004)
    np.testing.assert_allclose(pose3(est.ekf) - before, res.shift_xyt, atol=1e-12)


def test_corrections_too_old_in_the_future_or_before_the_start_are_refused(
    flight: SyntheticFlight, inputs: tuple
) -> None:
    poses, heights = inputs
    est = Estimator(new_ekf(flight), HistoryConfig(horizon_s=2.0))
    run(flight, est, poses, heights, until_s=6.0)
    x, P, n = est.ekf.x, est.ekf.P, len(est.history)
    now = est.stamp_s
    old = est.correction(now - 2.5, np.zeros(3), CORR_COV)
    assert not old.accepted and "older than the history horizon of 2.0 s" in old.reason
    future = est.correction(now + 0.5, np.zeros(3), CORR_COV)
    assert not future.accepted and "after the filter time" in future.reason
    for r in (old, future):
        assert r.replayed_inputs == 0 and np.array_equal(r.shift_xyt, np.zeros(3))
    assert np.array_equal(est.ekf.x, x) and np.array_equal(est.ekf.P, P) and len(est.history) == n
    # At the start, nothing is stored before the first state.
    fresh = Estimator(new_ekf(flight), HistoryConfig(horizon_s=5.0))
    run(flight, fresh, poses, heights, until_s=0.5)
    early = fresh.correction(-0.1, np.zeros(3), CORR_COV)
    assert not early.accepted and "before the oldest stored state" in early.reason
    # Right at the horizon's edge it is still accepted.
    edge = est.correction(now - 1.9, pose3(est.ekf), CORR_COV)
    assert edge.accepted


def test_late_scan_matcher_poses_are_inserted_at_their_stamp(flight: SyntheticFlight, inputs: tuple) -> None:
    poses, heights = inputs
    until = 4.0
    in_order = Estimator(new_ekf(flight))
    run(flight, in_order, poses, heights, until_s=until)
    # The same poses and heights, each delivered 30 ms (a sweep plus a match) after its scan's stamp.
    late = Estimator(new_ekf(flight))
    pending: list[tuple[float, int]] = []
    accepted = []
    for t, kind, payload in flight.events:
        if t > until:
            break
        while pending and pending[0][0] + 0.030 <= t:
            _, j = pending.pop(0)
            accepted.append(late.pose(poses[j]))
            h = heights[j]
            assert h is not None
            late.height(h.stamp_s, h.height_m, h.var_m2)
        if kind == IMU_EV:
            late.imu(payload)
        elif kind == SCAN_EV:
            pending.append((t, payload))
        else:
            late.attitude(payload)
    for _, j in pending:  # flush what is still in flight
        accepted.append(late.pose(poses[j]))
        h = heights[j]
        assert h is not None
        late.height(h.stamp_s, h.height_m, h.var_m2)
    # All but the last scan (flushed at its own stamp) arrived after later IMU samples.
    assert late.late_inputs == 2 * (len(accepted) - 1) and late.refused_inputs == 0
    assert all(accepted[1:])
    np.testing.assert_allclose(late.ekf.x, in_order.ekf.x, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(late.ekf.P, in_order.ekf.P, rtol=0.0, atol=1e-15)
    assert late.estimate().stamp_s == in_order.estimate().stamp_s


def test_late_inputs_older_than_the_horizon_are_refused(flight: SyntheticFlight, inputs: tuple) -> None:
    poses, heights = inputs
    est = Estimator(new_ekf(flight), HistoryConfig(horizon_s=1.0))
    run(flight, est, poses, heights, until_s=3.0)
    x = est.ekf.x
    assert not est.pose(poses[10])  # stamped 0.25 s
    assert not est.attitude(AttitudeSample(0.5, 0.0, 0.0))
    assert not est.height(0.5, 1.0, 1e-4)
    assert est.refused_inputs == 3 and np.array_equal(est.ekf.x, x)
    assert est.attitude(AttitudeSample(2.5, 0.01, 0.0))  # within the horizon: inserted
    assert est.late_inputs == 1


def test_the_history_is_pruned_to_its_horizon(flight: SyntheticFlight, inputs: tuple) -> None:
    poses, heights = inputs
    est = Estimator(new_ekf(flight), HistoryConfig(horizon_s=1.0))
    run(flight, est, poses, heights, until_s=8.0)
    h = est.history
    per_s = 200 + 100 + 40 + 40
    assert len(h) <= per_s * 1.0 + 256 + 10
    assert est.stamp_s - 1.0 - 1.0 < h.oldest_stamp_s <= est.stamp_s - 1.0
    assert h.newest_stamp_s == est.stamp_s


def test_bad_calls_raise(flight: SyntheticFlight) -> None:
    est = Estimator(new_ekf(flight))
    est.imu(ImuSample(0.01, np.array([0.0, 0.0, 9.81]), np.zeros(3)))
    with pytest.raises(ValueError, match=r"IMU samples drive the filter's clock and must come in time order"):
        est.imu(ImuSample(0.005, np.array([0.0, 0.0, 9.81]), np.zeros(3)))
    with pytest.raises(ValueError, match=r"CorrectionInput.pose_xyt_world: must be finite"):
        est.correction(0.0, np.array([0.0, math.nan, 0.0]), CORR_COV)
    with pytest.raises(ValueError, match=r"CorrectionInput.covariance: must be symmetric"):
        est.correction(0.0, np.zeros(3), np.triu(np.ones((3, 3))))
    with pytest.raises(ValueError, match=r"CorrectionInput.stamp_s: expected a finite time"):
        est.correction(math.nan, np.zeros(3), CORR_COV)
    with pytest.raises(ValueError, match=r"PoseInput.covariance: must be positive semi-definite"):
        est.pose((0.0, np.zeros(3), -np.eye(3)))
    with pytest.raises(ValueError, match=r"Estimator: ekf must be an Ekf"):
        Estimator("ekf")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"HistoryConfig.horizon_s = 0.0: must be a number in \(0, 600\] seconds"):
        HistoryConfig(horizon_s=0.0)
    assert est.stamp_s == 0.01 and len(est.history) == 2


def test_estimator_on_a_simulated_flight_log_with_scans_arriving_after_their_sweep(tmp_path: Path) -> None:
    """The runtime's path: a ``simulate_flight`` log, each scan delivered when its sweep ends
    (its pose and height go into the past), judged on the estimate available in real time."""
    world = builtin_world("room")
    v = CFG.vehicle
    wp = np.array([[4.0, 3.0, 1.0], [6.0, 3.5, 1.1], [5.0, 4.5, 1.0], [3.0, 2.0, 1.0]])
    pilot = WaypointPilot(WaypointAutopilot(wp, v.hover_thrust, v.gravity_mps2, v.max_tilt_rad))
    simulate_flight(world, CFG, pilot, 12.0, seed=4, start_xyz_yaw=(4.0, 3.0, 1.0, 0.0), log_path=tmp_path / "f.log")
    log = read_flight_log(tmp_path / "f.log")
    sweep_s = float(log.params["laser_time_increment_s"]) * (CFG.laser.beams - 1)
    tt, truth = log.truth_stamps_s, log.truth
    # The laser's true planar pose at each scan stamp: the logged body pose moved by the tilted mount offset.
    rng = np.random.default_rng(11)
    Lc = np.linalg.cholesky(POSE_COV)
    laser_w = []
    for sc, body in zip(log.scans, log.scan_true_pose, strict=True):
        roll, pitch = (float(np.interp(sc.stamp_s, tt, truth[:, k])) for k in (6, 7))
        o = rot_from_rpy(roll, pitch, float(body[2])) @ np.array(CFG.laser.offset_body_m)
        laser_w.append(np.array([body[0] + o[0], body[1] + o[1], body[2]]))
    arrivals: list[tuple[float, int, object]] = [(s.stamp_s, 0, s) for s in log.imu]
    arrivals += [(a.stamp_s, 1, a) for a in log.attitude]
    arrivals += [(sc.stamp_s + sweep_s, 2, j) for j, sc in enumerate(log.scans)]
    arrivals.sort(key=lambda e: (e[0], e[1]))
    est = Estimator(Ekf(EkfConfig(), CFG.imu, np.array([4.0, 3.0, 1.0]), 0.0, 0.0))
    truth_row = {round(t, 6): k for k, t in enumerate(tt)}
    ep, ev = [], []
    for _, kind, item in arrivals:
        if kind == 0:
            assert isinstance(item, ImuSample)
            est.imu(item)
            k = truth_row.get(round(item.stamp_s, 6))
            if k is not None:
                e = est.estimate()
                ep.append(np.linalg.norm(e.position_m - truth[k, 0:3]))
                ev.append(np.linalg.norm(e.velocity_mps - truth[k, 3:6]))
        elif kind == 1:
            assert isinstance(item, AttitudeSample)
            est.attitude(item)
        else:
            assert isinstance(item, int)
            sc = log.scans[item]
            z = se2_relative(laser_w[0], laser_w[item])
            if item:
                z = z + Lc @ rng.standard_normal(3)
            est.pose((sc.stamp_s, z, POSE_COV))
            roll, pitch = est.roll_pitch_at(sc.stamp_s)
            h = height_from_scan(sc, roll, pitch, CFG.laser)
            assert h is not None
            est.height(h.stamp_s, h.height_m, h.var_m2)
    p_err, v_err = np.array(ep), np.array(ev)
    print(f"log replay, real-time estimate: pos {p_err.mean():.4f} m, vel {v_err.mean():.4f} +- {v_err.std():.4f} m/s")
    assert len(p_err) > 1000
    assert est.late_inputs >= 2 * (len(log.scans) - 1)
    assert p_err.mean() < 0.015 and v_err.mean() < 0.02 and v_err.std() < 0.025
    st = est.ekf.counters
    assert st.heights_rejected <= 2 and st.poses_rejected <= 3


def test_a_scans_pose_and_height_go_in_together_with_one_re_run(flight: SyntheticFlight, inputs: tuple) -> None:
    """``Estimator.scan``: the pose and the height of a late scan inserted with one re-run give the filter
    that inserting them one after the other gives (the same inputs in the same order)."""
    poses, heights = inputs
    until = 3.0
    one_by_one, together = Estimator(new_ekf(flight)), Estimator(new_ekf(flight))
    pending: list[int] = []
    for t, kind, payload in flight.events:
        if t > until:
            break
        while pending and flight.scan_t_s[pending[0]] + 0.025 <= t:
            j = pending.pop(0)
            h = heights[j]
            assert h is not None
            assert one_by_one.pose(poses[j]) and one_by_one.height(h.stamp_s, h.height_m, h.var_m2)
            assert together.scan(poses[j], (h.stamp_s, h.height_m, h.var_m2)) == (True, True)
        if kind == IMU_EV:
            one_by_one.imu(payload)
            together.imu(payload)
        elif kind == SCAN_EV:
            pending.append(payload)
        else:
            one_by_one.attitude(payload)
            together.attitude(payload)
    np.testing.assert_allclose(together.ekf.x, one_by_one.ekf.x, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(together.ekf.P, one_by_one.ekf.P, rtol=0.0, atol=1e-15)
    assert together.late_inputs == one_by_one.late_inputs
    # One re-run per scan instead of two: about half the inputs re-run.
    assert together.replayed_inputs < 0.6 * one_by_one.replayed_inputs
    # Either part may be missing; nothing at all is a no-op.
    assert together.scan(None, None) == (False, False)
    t_now = together.stamp_s
    assert together.scan(None, (t_now, float(together.ekf.x[2]), 1e-4)) == (False, True)


def test_the_odometry_prediction_at_a_past_stamp_leaves_the_filter_alone(
    flight: SyntheticFlight, inputs: tuple
) -> None:
    poses, heights = inputs
    est = Estimator(new_ekf(flight))
    run(flight, est, poses, heights, until_s=2.0)
    j, t_scan = scan_near(flight, 1.5)
    x, P = est.ekf.x, est.ekf.P
    pred = est.odom_pose_at(t_scan)
    assert pred is not None
    z, C = pred
    # The synthetic odometry is the truth relative to the first scan (plus noise): the prediction is close,
    # and as close as its covariance says.
    truth = se2_relative(flight.laser_xyt[0], flight.laser_xyt[j])
    e = z - truth
    assert C.shape == (3, 3) and np.all(np.linalg.eigvalsh(C) > 0.0)
    assert np.linalg.norm(e[:2]) < 0.02 and float(e @ np.linalg.solve(C, e)) < 16.27
    assert np.array_equal(est.ekf.x, x) and np.array_equal(est.ekf.P, P)
    assert est.odom_pose_at(-1.0) is None
    now = est.odom_pose_at(est.stamp_s + 1.0)
    assert now is not None and np.array_equal(now[0], est.ekf.predicted_odom_pose()[0])  # type: ignore[index]
