"""Rigid-body math: SE(2) poses as (x, y, theta) arrays, 3D rotations from roll-pitch-yaw.

Conventions: angles in radians; ``R_world_body = Rz(yaw) @ Ry(pitch) @ Rx(roll)``;
quaternions are (qx, qy, qz, qw) as in the TUM trajectory format.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@overload
def wrap_angle(a: float) -> float: ...


@overload
def wrap_angle(a: ArrayLike) -> FloatArray: ...


def wrap_angle(a: ArrayLike) -> float | FloatArray:
    """Wrap angles (rad) to [-pi, pi): a float (numpy float scalars included) gives a float, anything else
    an array of its shape.  Both paths give the same bits (float ``%`` and numpy's remainder agree)."""
    if isinstance(a, float):
        # A plain-float path: a per-scan or per-sample scalar pays numpy's call overhead otherwise.
        return (a + math.pi) % (2.0 * math.pi) - math.pi
    return np.asarray((np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi)


def se2_compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """a (+) b for poses (..., 3) = (x, y, theta): b expressed in a's frame, result in a's parent frame."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape == (3,) and b.shape == (3,):
        # Single poses (several per scan in flight) in plain floats: numpy's per-call overhead dominates.
        ax, ay, at = a.tolist()
        bx, by, bt = b.tolist()
        ca, sa = math.cos(at), math.sin(at)
        return np.array([ax + ca * bx - sa * by, ay + sa * bx + ca * by, wrap_angle(at + bt)])
    c = np.cos(a[..., 2])
    s = np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def se2_inverse(a: ArrayLike) -> FloatArray:
    """Inverse of poses (..., 3): se2_compose(a, se2_inverse(a)) is the identity."""
    a = np.asarray(a, dtype=np.float64)
    if a.shape == (3,):
        ax, ay, at = a.tolist()
        ca, sa = math.cos(at), math.sin(at)
        return np.array([-ca * ax - sa * ay, sa * ax - ca * ay, wrap_angle(-at)])
    c = np.cos(a[..., 2])
    s = np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def se2_relative(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """The pose of b in a's frame: a (+) se2_relative(a, b) == b."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape == (3,) and b.shape == (3,):
        ax, ay, at = a.tolist()
        bx, by, bt = b.tolist()
        ca, sa = math.cos(at), math.sin(at)
        dx, dy = bx - ax, by - ay
        return np.array([ca * dx + sa * dy, -sa * dx + ca * dy, wrap_angle(bt - at)])
    return se2_compose(se2_inverse(a), b)


def se2_transform_points(pose: ArrayLike, points: ArrayLike) -> FloatArray:
    """Points (M, 2) given in the frame of ``pose`` (3,), in the frame the pose is expressed in."""
    p = np.asarray(pose, dtype=np.float64)
    c, s = math.cos(p[2]), math.sin(p[2])
    return np.asarray(np.asarray(points, dtype=np.float64) @ np.array([[c, s], [-s, c]]) + p[:2])


def rot_from_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """R_world_body (3, 3) = Rz(yaw) @ Ry(pitch) @ Rx(roll) from roll, pitch, yaw (rad); its columns are the
    body axes in the world."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_from_rot(R: ArrayLike) -> FloatArray:
    """(roll, pitch, yaw) (rad) of a rotation matrix (3, 3); pitch in [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=np.float64)
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def quat_from_rpy(rpy: ArrayLike) -> FloatArray:
    """Quaternions (..., 4) as (qx, qy, qz, qw) from roll, pitch, yaw (..., 3), Z-Y-X order."""
    rpy = np.asarray(rpy, dtype=np.float64)
    hr, hp, hy = rpy[..., 0] / 2.0, rpy[..., 1] / 2.0, rpy[..., 2] / 2.0
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    qw = cr * cp * cy + sr * sp * sy
    qx = sr * cp * cy - cr * sp * sy
    qy = cr * sp * cy + sr * cp * sy
    qz = cr * cp * sy - sr * sp * cy
    return np.stack([qx, qy, qz, qw], axis=-1)


def rpy_from_quat(q: ArrayLike) -> FloatArray:
    """(roll, pitch, yaw) (..., 3) from quaternions (..., 4) given as (qx, qy, qz, qw)."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    qx, qy, qz, qw = np.moveaxis(q / n, -1, 0)
    roll = np.arctan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return np.stack([roll, pitch, yaw], axis=-1)
