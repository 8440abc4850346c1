"""Frames: Movella DOT sensor frame to robot body frame, and WGS84 to local NED.

* Sensor frame (DOT, as exported): x, y, z with z up (at rest Acc_Z is about +g).
* Body frame (morpinet-data): x forward, y right, z down (at rest accel_z is about
  -g: the accelerometer measures specific force). On the MoRPINet plate
  body = diag(-1, 1, -1) @ sensor, for both accel and gyro, as the public
  dataset's README states.
* Local NED: north, east, down metres about a stated WGS84 origin (pymap3d).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pymap3d

__all__ = ["SENSOR_TO_BODY", "geodetic_to_ned", "ned_to_geodetic", "sensor_to_body"]

SENSOR_TO_BODY: npt.NDArray[np.float64] = np.diag([-1.0, 1.0, -1.0])


def sensor_to_body(xyz_sensor: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Rotate (N, 3) sensor-frame vectors (any unit) into the body frame.

    The rotation is a pure sign flip, so values are exact (no rounding).
    """
    v = np.asarray(xyz_sensor, dtype=np.float64)
    return v * np.diag(SENSOR_TO_BODY)


def geodetic_to_ned(
    lat_deg: npt.NDArray[np.float64],
    lon_deg: npt.NDArray[np.float64],
    h_m: npt.NDArray[np.float64],
    origin: tuple[float, float, float],
) -> npt.NDArray[np.float64]:
    """WGS84 geodetic (deg, deg, m ellipsoidal) to (N, 3) NED metres about ``origin``."""
    n, e, d = pymap3d.geodetic2ned(
        np.asarray(lat_deg), np.asarray(lon_deg), np.asarray(h_m), *origin, deg=True
    )
    return np.column_stack([n, e, d]).astype(np.float64)


def ned_to_geodetic(
    ned_m: npt.NDArray[np.float64], origin: tuple[float, float, float]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(N, 3) NED metres about ``origin`` to WGS84 (lat deg, lon deg, h m ellipsoidal)."""
    ned = np.asarray(ned_m, dtype=np.float64)
    lat, lon, h = pymap3d.ned2geodetic(ned[:, 0], ned[:, 1], ned[:, 2], *origin, deg=True)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)
