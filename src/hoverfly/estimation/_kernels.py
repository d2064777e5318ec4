"""Private numba kernel of the EKF's IMU prediction.

Call it only through :class:`hoverfly.estimation.ekf.Ekf`; its plain-numpy reference is
:func:`hoverfly.estimation.ekf.propagate_reference`, which a test compares it with.  The
kernel exploits the structure of the transition matrix F (the identity except in the
rows of position, velocity and yaw, see the ekf module) instead of forming F P F^T:
about 2 000 flops instead of two dense (17, 17) products, and one call instead of a
dozen small numpy calls per IMU sample.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def propagate(
    x: np.ndarray,
    P: np.ndarray,
    roll: float,
    pitch: float,
    dt: float,
    f: np.ndarray,
    w: np.ndarray,
    has_imu: bool,
    g: float,
    q: np.ndarray,
) -> tuple[float, float]:
    """One prediction step of dt with the IMU sample (f, w) held over it, in place on the state
    x (N,) and covariance P (N, N) (the first 11 entries p, v, yaw, b_a, b_gz; the rest constant).
    ``q`` (7,): acceleration variance densities x, y, z, gyro, extra yaw, accel bias and gyro bias
    random walks.  Returns the new (roll, pitch)."""
    n = x.shape[0]
    yaw = x[6]
    cr = math.cos(roll)
    sr = math.sin(roll)
    cp = math.cos(pitch)
    h2 = 0.5 * dt * dt
    B = np.zeros((3, 5))
    a0 = a1 = a2 = 0.0
    dyaw = 0.0
    fyb = 0.0
    new_roll = roll
    new_pitch = pitch
    if has_imu:
        wp = w[0]
        wq = w[1]
        wr = w[2] - x[10]
        qs_rc = wq * sr + wr * cr
        droll = (wp + qs_rc * math.tan(pitch)) * dt
        dpitch = (wq * cr - wr * sr) * dt
        dyaw = qs_rc / cp * dt
        rm = roll + 0.5 * droll
        pm = pitch + 0.5 * dpitch
        ym = yaw + 0.5 * dyaw
    else:
        rm = roll
        pm = pitch
        ym = yaw
    c1 = math.cos(rm)
    s1 = math.sin(rm)
    c2 = math.cos(pm)
    s2 = math.sin(pm)
    c3 = math.cos(ym)
    s3 = math.sin(ym)
    R00 = c3 * c2
    R01 = c3 * s2 * s1 - s3 * c1
    R02 = c3 * s2 * c1 + s3 * s1
    R10 = s3 * c2
    R11 = s3 * s2 * s1 + c3 * c1
    R12 = s3 * s2 * c1 - c3 * s1
    R20 = -s2
    R21 = c2 * s1
    R22 = c2 * c1
    B[0, 1] = -R00
    B[0, 2] = -R01
    B[0, 3] = -R02
    B[1, 1] = -R10
    B[1, 2] = -R11
    B[1, 3] = -R12
    B[2, 1] = -R20
    B[2, 2] = -R21
    B[2, 3] = -R22
    if has_imu:
        fx = f[0] - x[7]
        fy = f[1] - x[8]
        fz = f[2] - x[9]
        rf0 = R00 * fx + R01 * fy + R02 * fz
        rf1 = R10 * fx + R11 * fy + R12 * fz
        rf2 = R20 * fx + R21 * fy + R22 * fz
        a0 = rf0
        a1 = rf1
        a2 = rf2 - g
        dym_db = -0.5 * cr / cp * dt
        B[0, 0] = -rf1
        B[1, 0] = rf0
        B[0, 4] = -rf1 * dym_db
        B[1, 4] = rf0 * dym_db
        fyb = -cr / cp * dt
        new_roll = roll + droll
        new_pitch = pitch + dpitch
    # Mean.
    x[0] += x[3] * dt + a0 * h2
    x[1] += x[4] * dt + a1 * h2
    x[2] += x[5] * dt + a2 * h2
    x[3] += a0 * dt
    x[4] += a1 * dt
    x[5] += a2 * dt
    x[6] = (yaw + dyaw + math.pi) % (2.0 * math.pi) - math.pi
    # Covariance: rows of F P, then columns of (F P) F^T, in an order that reads only rows
    # (columns) not yet changed: position reads velocity and 6..10, velocity reads 6..10, yaw reads 10.
    for i in range(3):
        for k in range(n):
            s = dt * P[3 + i, k]
            for j in range(5):
                s += h2 * B[i, j] * P[6 + j, k]
            P[i, k] += s
    for i in range(3):
        for k in range(n):
            s = 0.0
            for j in range(5):
                s += dt * B[i, j] * P[6 + j, k]
            P[3 + i, k] += s
    if fyb != 0.0:
        for k in range(n):
            P[6, k] += fyb * P[10, k]
    for i in range(3):
        for k in range(n):
            s = dt * P[k, 3 + i]
            for j in range(5):
                s += h2 * B[i, j] * P[k, 6 + j]
            P[k, i] += s
    for i in range(3):
        for k in range(n):
            s = 0.0
            for j in range(5):
                s += dt * B[i, j] * P[k, 6 + j]
            P[k, 3 + i] += s
    if fyb != 0.0:
        for k in range(n):
            P[k, 6] += fyb * P[k, 10]
    # Process noise (acceleration held over the step maps through [dt^2 / 2, dt]).
    for i in range(3):
        qa = q[i]
        P[i, i] += qa * h2 * h2 / dt
        P[i, 3 + i] += qa * h2
        P[3 + i, i] += qa * h2
        P[3 + i, 3 + i] += qa * dt
    # The gyro's share of the yaw noise grows as 1 / cos(pitch)^2 (the Euler-rate map).
    P[6, 6] += (q[3] + q[4]) * dt + q[3] * (1.0 / (cp * cp) - 1.0) * dt
    for i in range(7, 10):
        P[i, i] += q[5] * dt
    P[10, 10] += q[6] * dt
    for i in range(n):
        for k in range(i + 1, n):
            m = 0.5 * (P[i, k] + P[k, i])
            P[i, k] = m
            P[k, i] = m
    return new_roll, new_pitch


@numba.njit(cache=True)
def joseph_update(
    x: np.ndarray, P: np.ndarray, y: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float
) -> tuple[bool, float]:
    """Gated Kalman update in place on x (N,) and P (N, N) with innovation y (M,), Jacobian H (M, N) and
    measurement noise R (M, M), the covariance in the Joseph form (I - K H) P (I - K H)^T + K R K^T,
    symmetrised.  Returns (applied, squared Mahalanobis distance); not applied (x, P untouched) when the
    distance exceeds ``gate`` or the innovation covariance is singular (distance inf)."""
    n = x.shape[0]
    m = y.shape[0]
    PHt = P @ H.T
    S = H @ PHt + R
    if np.linalg.det(S) == 0.0:
        return False, np.inf
    Sinv = np.linalg.inv(S)
    d2 = 0.0
    for i in range(m):
        for j in range(m):
            d2 += y[i] * Sinv[i, j] * y[j]
    if not d2 <= gate:
        return False, d2
    K = PHt @ Sinv
    x += K @ y
    A = -K @ H
    for i in range(n):
        A[i, i] += 1.0
    Pn = A @ P @ A.T + K @ R @ K.T
    for i in range(n):
        for k in range(i, n):
            v = 0.5 * (Pn[i, k] + Pn[k, i])
            P[i, k] = v
            P[k, i] = v
    return True, d2
