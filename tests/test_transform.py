"""Group laws and round trips of the rigid-body helpers, on random input."""

import math

import numpy as np
import pytest

from hoverfly.transform import (
    quat_from_rpy,
    rot_from_rpy,
    rpy_from_quat,
    rpy_from_rot,
    se2_compose,
    se2_inverse,
    se2_relative,
    wrap_angle,
)

rng = np.random.default_rng(7)
POSES = np.column_stack([rng.uniform(-10, 10, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])
POSES2 = np.column_stack([rng.uniform(-10, 10, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])


def test_wrap_angle_range_and_equivalence() -> None:
    a = rng.uniform(-50, 50, 1000)
    w = wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)


def test_wrap_angle_of_a_float_is_the_array_path_bit_for_bit() -> None:
    a = np.concatenate([rng.uniform(-50, 50, 500), [-np.pi, np.pi, 0.0, -0.0, 3 * np.pi, 1e-300]])
    scalar = np.array([wrap_angle(float(v)) for v in a])
    assert all(isinstance(wrap_angle(float(v)), float) for v in a[:5])
    assert np.array_equal(scalar, wrap_angle(a)) and np.array_equal(np.signbit(scalar), np.signbit(wrap_angle(a)))


def test_single_pose_paths_equal_the_batch_paths() -> None:
    one = np.array([se2_compose(p, q) for p, q in zip(POSES, POSES2, strict=True)])
    assert np.array_equal(one, se2_compose(POSES[:, None, :], POSES2[:, None, :])[:, 0])
    assert np.array_equal(np.array([se2_inverse(p) for p in POSES]), se2_inverse(POSES[:, None, :])[:, 0])
    rel = np.array([se2_relative(p, q) for p, q in zip(POSES, POSES2, strict=True)])
    np.testing.assert_allclose(rel, se2_relative(POSES[:, None, :], POSES2[:, None, :])[:, 0], atol=1e-12)


def test_rotation_is_the_zyx_product() -> None:
    r = np.random.default_rng(3)
    for roll, pitch, yaw in r.uniform(-1.5, 1.5, size=(20, 3)):
        c, s = math.cos, math.sin
        rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
        ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
        rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
        np.testing.assert_allclose(rot_from_rpy(roll, pitch, yaw), rz @ ry @ rx, atol=1e-12)


def test_se2_inverse_gives_identity() -> None:
    ident = se2_compose(POSES, se2_inverse(POSES))
    np.testing.assert_allclose(ident, 0.0, atol=1e-9)


def test_se2_relative_recovers_b() -> None:
    rel = se2_relative(POSES, POSES2)
    back = se2_compose(POSES, rel)
    np.testing.assert_allclose(back[:, :2], POSES2[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(back[:, 2] - POSES2[:, 2]), 0.0, atol=1e-9)


def test_se2_compose_associative() -> None:
    c = POSES[::-1]
    lhs = se2_compose(se2_compose(POSES, POSES2), c)
    rhs = se2_compose(POSES, se2_compose(POSES2, c))
    np.testing.assert_allclose(lhs[:, :2], rhs[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(lhs[:, 2] - rhs[:, 2]), 0.0, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_rotation_round_trips(seed: int) -> None:
    r = np.random.default_rng(seed)
    rpy = np.array([r.uniform(-1.2, 1.2), r.uniform(-1.2, 1.2), r.uniform(-3.1, 3.1)])
    R = rot_from_rpy(*rpy)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(rpy_from_rot(R), rpy, atol=1e-9)
    np.testing.assert_allclose(rpy_from_quat(quat_from_rpy(rpy)), rpy, atol=1e-9)


def test_positive_pitch_tilts_thrust_forward() -> None:
    thrust_world = rot_from_rpy(0.0, 0.1, 0.0) @ np.array([0.0, 0.0, 1.0])
    assert thrust_world[0] > 0
    thrust_world = rot_from_rpy(0.1, 0.0, 0.0) @ np.array([0.0, 0.0, 1.0])
    assert thrust_world[1] < 0
