"""The moving path reference: speed limits, stopping at the end, waiting for a lagging vehicle."""

import numpy as np
import pytest

from hoverfly.control.reference import PathReference, PathReferenceConfig


def test_reference_moves_at_cruise_speed_and_stops_at_the_end() -> None:
    wp = np.array([[0.0, 0.0, 1.0], [10.0, 0.0, 1.0]])
    ref = PathReference(wp, PathReferenceConfig(cruise_speed_mps=0.5, accel_max_mps2=1.0))
    speeds = []
    here = wp[0].copy()
    for k in range(3001):  # 30 s at 100 Hz, the vehicle exactly where the last setpoint was
        t = k * 0.01
        sp = ref.update(t, here)
        here = sp.position_m
        assert sp.velocity_mps is not None
        speeds.append(float(np.linalg.norm(sp.velocity_mps)))
    assert max(speeds) == pytest.approx(0.5, abs=1e-9)
    assert np.all(np.diff(speeds) <= 1.0 * 0.01 + 1e-9)
    np.testing.assert_allclose(sp.position_m, wp[-1], atol=1e-6)
    assert ref.done and speeds[-1] == pytest.approx(0.0, abs=1e-3)
    assert sp.yaw_rad == pytest.approx(0.0)


def test_reference_waits_for_a_vehicle_that_lags() -> None:
    wp = np.array([[0.0, 0.0, 1.0], [10.0, 0.0, 1.0]])
    ref = PathReference(wp, PathReferenceConfig(cruise_speed_mps=1.0, max_lag_m=0.5))
    stuck = np.array([0.0, 0.0, 1.0])
    for k in range(1000):
        sp = ref.update(k * 0.01, stuck)
    # It stops within the lag plus its braking distance (v^2 / 2a = 0.5 m) and waits there.
    assert float(np.linalg.norm(sp.position_m - stuck)) <= 0.5 + 0.5 + 1e-6
    assert sp.velocity_mps is not None and float(np.linalg.norm(sp.velocity_mps)) == 0.0
    assert not ref.done


def test_reference_bad_input() -> None:
    with pytest.raises(ValueError, match=r"waypoints_m: expected finite values of shape \(K, 3\)"):
        PathReference(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="cruise_speed_mps = 0"):
        PathReferenceConfig(cruise_speed_mps=0)


def test_the_reference_slows_for_a_bend_and_not_on_a_straight() -> None:
    import math as _m

    cfg = PathReferenceConfig(cruise_speed_mps=0.5, accel_max_mps2=0.5, lateral_accel_max_mps2=0.3)
    bend = PathReference(np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 2.0, 1.0]]), cfg)
    straight = PathReference(np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [4.0, 0.0, 1.0]]), cfg)
    v_bend, v_straight = [], []
    for k in range(1, 600):
        t = 0.01 * k
        sb = bend.update(t, bend._point(bend._s)[0])
        ss = straight.update(t, straight._point(straight._s)[0])
        if abs(bend._s - 2.0) < 0.02:
            v_bend.append(float(np.linalg.norm(sb.velocity_mps)))
        if abs(straight._s - 2.0) < 0.02:
            v_straight.append(float(np.linalg.norm(ss.velocity_mps)))
    # The corner's limit: sqrt(0.3 m/s^2 x 2 m / (pi / 2)) = 0.62 m/s > cruise: make it tighter.
    assert v_straight and min(v_straight) > 0.45
    tight = PathReference(
        np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.1, 0.1, 1.0], [2.1, 2.0, 1.0]]),
        PathReferenceConfig(cruise_speed_mps=0.5, accel_max_mps2=0.5, lateral_accel_max_mps2=0.3),
    )
    v_corner = []
    for k in range(1, 800):
        sp = tight.update(0.01 * k, tight._point(tight._s)[0])
        if abs(tight._s - 2.0) < 0.03:
            v_corner.append(float(np.linalg.norm(sp.velocity_mps)))
    limit = _m.sqrt(0.3 * 0.5 * (2.0 + _m.hypot(0.1, 0.1)) / (_m.pi / 4))
    assert v_corner and max(v_corner) <= limit + 0.02
    assert v_bend and max(v_bend) <= 0.5 + 1e-9
    with pytest.raises(ValueError, match="lateral_accel_max_mps2"):
        PathReferenceConfig(lateral_accel_max_mps2=-1.0)


def test_speed_caps_slow_the_reference_where_given() -> None:
    wp = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [4.0, 0.0, 1.0]])
    caps = np.array([0.5, 0.15, 0.5])
    ref = PathReference(wp, PathReferenceConfig(cruise_speed_mps=0.5, accel_max_mps2=0.5), speed_caps_mps=caps)
    excess, speeds = [], []
    for k in range(1, 1500):
        s_before = ref._s
        sp = ref.update(0.01 * k, ref._point(ref._s)[0])
        if 1.0 < s_before <= 2.0:
            # Braking at accel_max for the cap at s = 2 m: v^2 <= cap^2 + 2 a (2 - s).
            bound = np.sqrt(0.15**2 + 2.0 * 0.5 * (2.0 - s_before))
            excess.append(float(np.linalg.norm(sp.velocity_mps)) - bound)
            speeds.append(float(np.linalg.norm(sp.velocity_mps)))
    assert excess and max(excess) <= 0.01
    assert max(speeds) > 0.45  # and it cruises until it must brake
    with pytest.raises(ValueError, match="speed_caps_mps"):
        PathReference(wp, speed_caps_mps=np.array([0.5, 0.0, 0.5]))
