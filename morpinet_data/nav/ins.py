"""Strapdown INS, 3D and planar 2D, vectorized.

Body frame x forward, y right, z down; navigation frame NED; gravity 9.796 m/s^2
(the publisher's). Attitude is integrated per sample as a quaternion product
``q_k = q_(k-1) * exp(w_k dt / 2)``, computed with a parallel prefix scan of
quaternion products (log2(N) vectorized steps, no Python loop over samples);
velocity and position are trapezoidal integrals. The initial attitude is
levelled from the accelerometer and given the initial heading; initial velocity
is zero (the recordings start at the motion onset).

* 3D: full attitude; ``a_n = R f_b + (0, 0, g)``.
* 2D (planar): ``fz = 0``, ``gx = gy = 0``: heading from the integrated yaw rate,
  horizontal specific force rotated by it.

Bias: a zero-order bias from a static period (its mean gyro, and the mean accel
minus gravity in the levelled body frame), where the recording has one.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from morpinet_data.core.numerics import cumtrapz

__all__ = ["GRAVITY_MPS2", "ins_2d", "ins_3d", "quaternion_scan", "static_bias"]

Array = npt.NDArray[np.float64]
GRAVITY_MPS2 = 9.796


def _qmul(p: Array, q: Array) -> Array:
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quaternion_scan(dq: Array) -> Array:
    """Running products ``dq_0 * dq_1 * ... * dq_k`` for every k (Hillis-Steele scan)."""
    out = np.array(dq, dtype=np.float64, copy=True)
    shift = 1
    while shift < out.shape[0]:
        out[shift:] = _qmul(out[:-shift], out[shift:])
        shift *= 2
    unit: Array = out / np.linalg.norm(out, axis=1, keepdims=True)
    return unit


def _rotate(q: Array, v: Array) -> Array:
    """Rotate (N, 3) vectors by (N, 4) unit quaternions (body -> nav)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    rotated: Array = np.einsum("nij,nj->ni", r, v)
    return rotated


def static_bias(imu: Array) -> tuple[Array, Array]:
    """(accel bias m/s^2, gyro bias rad/s) from a static block (N, 6), body frame."""
    f = imu[:, :3].mean(axis=0)
    g_body = f / np.linalg.norm(f) * GRAVITY_MPS2
    return f - g_body, imu[:, 3:].mean(axis=0)


def ins_3d(
    imu: Array,
    heading0_ccw: float,
    rate_hz: float = 120.0,
    level_samples: int = 24,
    bias: tuple[Array, Array] | None = None,
) -> Array:
    """(N, 2) East, North positions (m) from a 3D strapdown INS.

    ``heading0_ccw``: initial heading from East toward North (rad), as the GT convention.
    """
    dt = 1.0 / rate_hz
    acc = np.asarray(imu[:, :3], dtype=np.float64)
    gyr = np.asarray(imu[:, 3:], dtype=np.float64)
    if bias is not None:
        acc, gyr = acc - bias[0], gyr - bias[1]
    f = acc[:level_samples].mean(axis=0)
    roll, pitch = np.arctan2(-f[1], -f[2]), np.arctan2(f[0], np.hypot(f[1], f[2]))
    yaw = np.pi / 2 - heading0_ccw  # NED yaw: from north, clockwise
    cr, sr, cp, sp = np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    q0 = np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )
    angle = np.linalg.norm(gyr, axis=1) * dt
    axis = gyr / np.maximum(np.linalg.norm(gyr, axis=1, keepdims=True), 1e-12)
    dq = np.column_stack([np.cos(angle / 2), axis * np.sin(angle / 2)[:, None]])
    dq[0] = q0  # the scan starts from the initial attitude
    q = quaternion_scan(dq)
    a_n = _rotate(q, acc) + np.array([0.0, 0.0, GRAVITY_MPS2])
    v = cumtrapz(a_n, dt)
    p = cumtrapz(v, dt)
    return np.column_stack([p[:, 1], p[:, 0]])  # East, North


def ins_2d(
    imu: Array, heading0_ccw: float, rate_hz: float = 120.0, bias: tuple[Array, Array] | None = None
) -> Array:
    """(N, 2) East, North positions (m) from the planar INS (fz = 0, gx = gy = 0)."""
    dt = 1.0 / rate_hz
    fx, fy, gz = (np.asarray(imu[:, i], dtype=np.float64) for i in (0, 1, 5))
    if bias is not None:
        fx, fy, gz = fx - bias[0][0], fy - bias[0][1], gz - bias[1][2]
    # Body z down: a positive gz turns clockwise, i.e. decreases the CCW heading.
    psi = heading0_ccw - cumtrapz(gz, dt)
    # Body x forward, y right: right of heading psi is psi - 90 deg.
    a_e = fx * np.cos(psi) + fy * np.sin(psi)
    a_n = fx * np.sin(psi) - fy * np.cos(psi)
    v = cumtrapz(np.column_stack([a_e, a_n]), dt)
    return cumtrapz(v, dt)
