"""How a ROS IMU is mounted: its frame -> this project's body frame, declared, not guessed.

Frames:

* ROS IMU messages follow REP-103 / REP-145: the message's frame (``header.frame_id``)
  is the IMU's own, right-handed; on a robot mounted in the neutral way it is
  ``base_link``'s FLU: x forward, y left, z up (at rest ``linear_acceleration.z`` is
  about +g).
* Body frame (this project): x forward, y right, z down (FRD; at rest accel z is about -g).
* The raw contract stores DOT sensor-frame values (``core/frames.py``:
  ``body = diag(-1, 1, -1) @ sensor``). A bag IMU is stored in the sensor frame that
  ``sync`` turns into the body frame: ``sensor = diag(-1, 1, -1) @ R_body_imu @ v_imu``,
  so after sync the IMU is right in the body frame.

A mounting is ``R_body_imu`` (3 x 3), named or given:

* ``flu`` (the default, REP-103): the IMU frame is ``base_link``'s FLU:
  ``R = diag(1, -1, -1)``.
* ``frd``: the IMU frame already is FRD: ``R = I``.
* ``upside-down``: a REP-103 IMU rolled 180 degrees about its x axis (z down, y right):
  the same matrix as ``frd``, named for what one sees on the robot.
* ``xyzw:X,Y,Z,W`` or four bare numbers (ROS and tf order), ``wxyz:W,X,Y,Z``: the
  IMU frame's orientation in ``base_link`` (FLU), as a static transform
  ``base_link -> imu_link`` gives it (``v_base = R(q) v_imu``).
* ``rpy:R,P,Y`` or three bare numbers: the same transform as roll, pitch, yaw in degrees
  (tf's convention: ``R = Rz(yaw) Ry(pitch) Rx(roll)``).

Rotations given as numbers are checked (a unit quaternion within 1e-6 after
normalisation of a near-unit one; finite angles).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from morpinet_data.core.frames import SENSOR_TO_BODY

__all__ = [
    "FLU_TO_FRD",
    "MOUNT_NAMES",
    "Mount",
    "parse_mount",
    "quat_to_matrix",
    "quats_to_matrices",
]

Matrix = npt.NDArray[np.float64]

FLU_TO_FRD: Matrix = np.diag([1.0, -1.0, -1.0])
MOUNT_NAMES = ("flu", "frd", "upside-down")
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def quats_to_matrices(q_xyzw: Matrix) -> Matrix:
    """The rotation matrices (n, 3, 3) of unit quaternions ``q_xyzw`` (n, 4: x, y, z, w)."""
    x, y, z, w = (q_xyzw[:, k] for k in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_to_matrix(x: float, y: float, z: float, w: float) -> Matrix:
    """The rotation matrix of a unit quaternion (x, y, z, w)."""
    return quats_to_matrices(np.array([[x, y, z, w]], dtype=np.float64)).reshape(3, 3)


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> Matrix:
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return np.asarray(rz @ ry @ rx, dtype=np.float64)


@dataclass(frozen=True)
class Mount:
    """One IMU's mounting.

    Attributes:
        spec: as the user gave it (``flu``, ``rpy:0,0,90``, ...).
        body_from_imu: (3, 3) ``R_body_imu``: body-frame (FRD) vector = R @ IMU-frame vector.
    """

    spec: str
    body_from_imu: Matrix

    def __post_init__(self) -> None:
        r = np.asarray(self.body_from_imu, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-9):
            raise ValueError(f"mount {self.spec!r}: not a rotation")
        if np.linalg.det(r) < 0:
            raise ValueError(f"mount {self.spec!r}: a reflection, not a rotation")

    @property
    def sensor_from_imu(self) -> Matrix:
        """(3, 3) IMU frame -> the raw contract's DOT sensor frame (``diag(-1, 1, -1) R``)."""
        return np.asarray(SENSOR_TO_BODY.T @ self.body_from_imu, dtype=np.float64)

    @property
    def is_signed_permutation(self) -> bool:
        """Every entry is 0 or +-1: the conversion only moves and flips values (exact)."""
        r = self.sensor_from_imu
        return bool(np.all(np.isin(r, (-1.0, 0.0, 1.0))))

    def apply(self, v_imu: Matrix) -> Matrix:
        """(N, 3) IMU-frame vectors -> (N, 3) raw-contract (DOT sensor frame) vectors.

        A signed permutation (the named mountings) is applied by moving and negating
        columns, so values are exact; any other rotation by a matrix product.
        """
        r = self.sensor_from_imu
        v = np.asarray(v_imu, dtype=np.float64)
        if not self.is_signed_permutation:
            return np.asarray(v @ r.T, dtype=np.float64)
        out = np.empty_like(v)
        for i in range(3):
            j = int(np.flatnonzero(r[i])[0])
            out[:, i] = v[:, j] if r[i, j] > 0 else -v[:, j]
        return out


def parse_mount(spec: str) -> Mount:
    """A :class:`Mount` from its text (see the module docstring).

    Raises:
        ValueError: an unknown name, a malformed number list or a non-unit quaternion.
    """
    text = spec.strip().lower()
    if text in ("flu", "rep-103", "rep103"):
        return Mount(spec, FLU_TO_FRD.copy())
    if text in ("frd", "upside-down", "upside_down", "upsidedown"):
        return Mount(spec, np.eye(3))
    kind, _, rest = text.rpartition(":")
    values = rest.split(",")
    if not all(re.fullmatch(_NUMBER, v.strip()) for v in values):
        raise ValueError(
            f"mount {spec!r}: expected {', '.join(MOUNT_NAMES)}, xyzw:X,Y,Z,W, wxyz:W,X,Y,Z "
            "or rpy:ROLL,PITCH,YAW (degrees)"
        )
    nums = [float(v) for v in values]
    if not kind:
        kind = {3: "rpy", 4: "xyzw"}.get(len(nums), "")
    if kind == "rpy" and len(nums) == 3:
        base = _rpy_matrix(*(math.radians(a) for a in nums))
    elif kind in ("xyzw", "wxyz") and len(nums) == 4:
        x, y, z, w = nums if kind == "xyzw" else (*nums[1:], nums[0])
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"mount {spec!r}: quaternion norm {norm:.6f}, expected 1")
        base = quat_to_matrix(x / norm, y / norm, z / norm, w / norm)
    else:
        raise ValueError(
            f"mount {spec!r}: expected rpy: with 3 numbers, xyzw: or wxyz: with 4 (found "
            f"{len(nums)} number(s))"
        )
    return Mount(spec, np.asarray(FLU_TO_FRD @ base, dtype=np.float64))
