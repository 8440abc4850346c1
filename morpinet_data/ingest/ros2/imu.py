"""One bag IMU topic -> one raw-contract export (:class:`~morpinet_data.ingest.dot_csv.DotExport`).

The steps of :func:`imu_export`: check the messages (stamps, values), check the rate,
mount the values into the DOT sensor frame (accel m/s^2, gyro deg/s), keep the
orientation where given, then pass a 120 Hz topic through or resample it onto the
120 Hz grid, and lay the samples out as the CSV path's columns and preamble.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.dot_csv import DotExport, PacketGap
from morpinet_data.ingest.ros2.bag import IMU_TYPE, BagImu, BagTopics
from morpinet_data.ingest.ros2.checks import (
    MAX_ACCEL_MPS2,
    MAX_GYRO_RPS,
    RANGE_WHY,
    check_bound,
    check_finite,
    check_stamps,
)
from morpinet_data.ingest.ros2.mount import Mount
from morpinet_data.ingest.ros2.reports import SAMPLE_TIME, BagImuReport, log_minus_header_ns
from morpinet_data.ingest.ros2.resample import (
    IMU_GRID_HZ,
    MIN_IMU_HZ,
    StampGaps,
    find_gaps,
    imu_grid,
    is_grid_rate,
    median_rate_hz,
    resample_imu,
    resample_kernel,
)

__all__ = ["imu_export", "sensor_orientation"]

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]
_UNIT_QUAT_TOL = 1e-3  # |norm - 1| of a given orientation (REP-145: unit quaternions)
_HEADERS = ["PacketCounter", "SampleTimeFine", "Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z"]


def _matrix_to_quat(r: F64) -> F64:
    """(N, 3, 3) rotations -> (N, 4) quaternions (w, x, y, z), w >= 0."""
    w = np.sqrt(np.maximum(0.0, 1 + r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2])) / 2
    x = np.sqrt(np.maximum(0.0, 1 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2])) / 2
    y = np.sqrt(np.maximum(0.0, 1 - r[:, 0, 0] + r[:, 1, 1] - r[:, 2, 2])) / 2
    z = np.sqrt(np.maximum(0.0, 1 - r[:, 0, 0] - r[:, 1, 1] + r[:, 2, 2])) / 2
    x = np.copysign(x, r[:, 2, 1] - r[:, 1, 2])
    y = np.copysign(y, r[:, 0, 2] - r[:, 2, 0])
    z = np.copysign(z, r[:, 1, 0] - r[:, 0, 1])
    return np.column_stack([w, x, y, z])


def sensor_orientation(
    bag: BagTopics, imu: BagImu, mount: Mount
) -> tuple[F64 | None, dict[str, object]]:
    """(N, 4) w, x, y, z of the sensor frame in the message's reference frame, NaN where
    the message has none; None when no message has one."""
    q = imu.orientation_xyzw
    none_cov = imu.orientation_cov0 == -1
    finite: npt.NDArray[np.bool_] = np.asarray(np.isfinite(q).all(axis=1))
    with np.errstate(over="ignore"):  # a damaged message's huge numbers: inf, refused below
        norm = np.where(finite, np.linalg.norm(np.where(finite[:, None], q, 0.0), axis=1), np.nan)
    zero = norm == 0
    have = ~none_cov & ~zero & finite
    odd = np.flatnonzero(have & (np.abs(norm - 1) > _UNIT_QUAT_TOL))
    if odd.size:
        i = int(odd[0])
        raise InputFormatError(
            bag.path,
            None,
            f"{imu.topic} message {i}: orientation {q[i].tolist()} has norm {norm[i]:.6g}, "
            f"expected a unit quaternion (or all zero / orientation_covariance[0] = -1: none; "
            f"{odd.size} message(s))",
        )
    info: dict[str, object] = {
        "messages_with_orientation": int(have.sum()),
        "covariance0_minus1": int(none_cov.sum()),
        "all_zero_quaternion": int((zero & ~none_cov).sum()),
    }
    if not have.any():
        return None, info
    from morpinet_data.ingest.ros2.mount import quats_to_matrices

    ref_imu = quats_to_matrices(q[have] / norm[have, None])
    ref_sensor = ref_imu @ mount.sensor_from_imu.T
    out = np.full((q.shape[0], 4), np.nan)
    out[have] = _matrix_to_quat(ref_sensor)
    info["stored"] = "quat_w..quat_z: the sensor frame's orientation in the message's frame"
    return out, info


def _nlerp(t: I64, q: F64, g: I64) -> F64:
    """(N, 4) unit quaternions at ``t`` -> (M, 4) at ``g``: sign-aligned normalised lerp."""
    j = np.clip(np.searchsorted(t, g), 1, t.size - 1)
    a, b = q[j - 1], q[j].copy()
    flip = (a * b).sum(axis=1) < 0
    b[flip] *= -1
    w = ((g - t[j - 1]) / (t[j] - t[j - 1]))[:, None]
    out = (1 - w) * a + w * b
    return np.asarray(out / np.linalg.norm(out, axis=1, keepdims=True), dtype=np.float64)


def _check_imu_messages(bag: BagTopics, imu: BagImu) -> None:
    """Stamps increasing and steady; accel and gyro finite and within any IMU's range."""
    topic = imu.topic
    check_stamps(bag, topic, imu.header_ns, imu.log_ns)
    check_finite(bag, topic, "linear_acceleration", imu.accel_mps2)
    check_finite(bag, topic, "angular_velocity", imu.gyro_rps)
    check_bound(
        bag, topic, "linear_acceleration", imu.accel_mps2, MAX_ACCEL_MPS2, "m/s^2", RANGE_WHY
    )
    check_bound(bag, topic, "angular_velocity", imu.gyro_rps, MAX_GYRO_RPS, "rad/s", RANGE_WHY)


def _imu_rate_hz(bag: BagTopics, imu: BagImu, min_hz: float) -> float:
    """The topic's median stamp rate (Hz), refused below ``min_hz`` (0.5 % slack)."""
    t = imu.header_ns
    rate = median_rate_hz(t)
    n = t.size
    if n < 2 or rate < min_hz * (1 - 0.005):
        raise InputFormatError(
            bag.path,
            None,
            f"{imu.topic}: IMU at {rate:.1f} Hz ({n} messages), expected at least {min_hz:g} Hz: "
            f"below {MIN_IMU_HZ:g} Hz the IMU holds nothing above {MIN_IMU_HZ / 2:g} Hz, half the "
            f"band of the {IMU_GRID_HZ} Hz 24-sample window (--min-imu-rate lowers the floor "
            "for a raw MCAP to sync, not for D-Net)",
        )
    return rate


def _ros_info(
    imu: BagImu, rate_hz: float, gaps: StampGaps, mount: Mount, orientation: dict[str, object]
) -> dict[str, object]:
    """The report's ``ros`` of an IMU topic (``resampling`` is added by the grid step)."""
    t = imu.header_ns
    return {
        "topic": imu.topic,
        "type": IMU_TYPE,
        "frame_ids": imu.frame_ids,
        "messages": t.size,
        "sample_time": SAMPLE_TIME,
        "log_minus_header_ns": log_minus_header_ns(imu.log_ns, t),
        "rate_hz": rate_hz,
        "stamp_steps": {
            "period_ns": 1e9 / rate_hz,
            "step_jitter_ns": gaps.step_jitter_ns,
            "long_steps": gaps.long_steps,
            "jitter_steps": gaps.jitter_steps,
            "gaps": gaps.size,
            "lost_samples": int(gaps.lost.sum()),
            "rule": "a step over 1.5 periods is a gap when the clock phase "
            "((t - t0) / P - i, median of 4 stamps each side) rises across it",
        },
        "mount": {"spec": mount.spec, "body_from_imu": mount.body_from_imu.tolist()},
        "frame_conversion": "raw = diag(-1, 1, -1) @ body_from_imu @ msg (DOT sensor frame)",
        "orientation": orientation,
    }


@dataclass(frozen=True)
class _Gridded:
    """An IMU's samples on the 120 Hz grid.

    Attributes:
        t_ns: (M,) sample times (ns).
        values: (M, 6) accel (m/s^2) and gyro (deg/s), DOT sensor frame.
        source: (M,) index of the message each sample comes from (or is nearest after).
        packet_counter: (M,) the ``PacketCounter`` column.
        quat: (M, 4) orientation w, x, y, z, or None.
        resampling: the report's ``ros.resampling``.
        gaps: the report's packet gaps (passed-through topics only).
    """

    t_ns: I64
    values: F64
    source: I64
    packet_counter: I64
    quat: F64 | None
    resampling: dict[str, object]
    gaps: list[PacketGap]


def _pass_through(t: I64, values: F64, quat: F64 | None, gaps: StampGaps) -> _Gridded:
    """A 120 Hz topic as it is; its gaps become packet gaps, as the CSV path's."""
    source = np.arange(t.size, dtype=np.int64)
    packet_gaps = [
        PacketGap(i + 2, i, lost, int(t[i + 1] - t[i]) // 1000)
        for i, lost in zip(gaps.index.tolist(), gaps.lost.tolist(), strict=True)
    ]
    resampling: dict[str, object] = {"method": "none: 120 Hz passes through untouched"}
    return _Gridded(t, values, source, source, quat, resampling, packet_gaps)


def _resampled(
    bag: BagTopics,
    topic: str,
    t: I64,
    values: F64,
    quat: F64 | None,
    gaps: StampGaps,
    rate_hz: float,
    anchor_ns: int,
) -> _Gridded:
    """A topic at another rate, gap-free, resampled onto the 120 Hz grid from ``anchor_ns``."""
    n = t.size
    if gaps.size:
        i = int(gaps.index[0])
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i + 1}: a gap of {(t[i + 1] - t[i]) / 1e6:.1f} ms after "
            f"message {i} ({int(gaps.lost[0])} sample(s) lost at {rate_hz:.1f} Hz; "
            f"{gaps.size} gap(s), {int(gaps.lost.sum())} sample(s) in all); an IMU "
            f"resampled to {IMU_GRID_HZ} Hz must be gap-free",
        )
    fc, half = resample_kernel(rate_hz)
    grid_t = imu_grid(anchor_ns, int(t[0]), int(t[-1]), half)
    if grid_t.size < 2:
        raise InputFormatError(bag.path, None, f"{topic}: too short to resample ({n} messages)")
    resampling: dict[str, object] = {
        "method": "windowed-sinc interpolation at the 120 Hz grid times (Kaiser beta 6, "
        "+-48 periods of the slower rate), weights by the stamps' spacing, normalised",
        "cutoff_hz": fc,
        "half_width_ns": half,
        "anti_alias": rate_hz > IMU_GRID_HZ,
        "grid_anchor_ns": anchor_ns,
    }
    return _Gridded(
        t_ns=grid_t,
        values=resample_imu(t, values, grid_t, rate_hz),
        source=np.clip(np.searchsorted(t, grid_t), 0, n - 1),
        packet_counter=np.arange(grid_t.size, dtype=np.int64),
        quat=None if quat is None else _nlerp(t, quat, grid_t),
        resampling=resampling,
        gaps=[],
    )


def _columns(g: _Gridded) -> tuple[dict[str, object], list[str]]:
    """The raw contract's columns of the gridded samples and the CSV headers they stand for."""
    cols: dict[str, object] = {
        "line": g.source + 1,
        "device_time_ns": g.t_ns.astype(np.int64),
        "packet_counter": g.packet_counter,
        "sample_time_fine_us": g.t_ns // 1000,
    }
    for j, ax in enumerate("xyz"):
        cols[f"accel_{ax}_mps2"] = g.values[:, j]
    for j, ax in enumerate("xyz"):
        cols[f"gyro_{ax}_dps"] = g.values[:, 3 + j]
    headers = list(_HEADERS)
    if g.quat is not None:
        for j, ax in enumerate("wxyz"):
            cols[f"quat_{ax}"] = g.quat[:, j]
        headers += ["Quat_W", "Quat_X", "Quat_Y", "Quat_Z"]
    return cols, headers


def _preamble(imu: BagImu, rate_hz: float, mount: Mount, start_ns: int) -> dict[str, str]:
    """The export's preamble: where the samples come from, their rates, time and mounting."""
    start = dt.datetime.fromtimestamp(start_ns / 1e9, tz=dt.UTC)
    return {
        "DeviceTag": f"ros2:{imu.topic}",
        "Source": "rosbag2",
        "Topic": imu.topic,
        "FrameId": ", ".join(imu.frame_ids),
        "OutputRate": f"{IMU_GRID_HZ}Hz",
        "SourceRate": f"{rate_hz:.6g}Hz",
        "SampleTime": SAMPLE_TIME,
        "Mount": mount.spec,
        # The stamps are ROS time (UTC): the ingest timeline reads StartTime at UTC+00:00.
        "StartTime": start.strftime("%Y-%m-%d %H:%M:%S.%f"),
    }


def imu_export(
    bag: BagTopics,
    imu_id: str,
    imu: BagImu,
    mount: Mount,
    anchor_ns: int,
    min_hz: float,
) -> DotExport:
    """One decoded Imu topic as the raw contract's export of IMU ``imu_id``, on the 120 Hz
    grid (from ``anchor_ns`` when resampled), DOT sensor frame, accel m/s^2, gyro deg/s.

    Raises:
        InputFormatError: a bad stamp or value, a rate below ``min_hz``, a gap in a
            topic to resample, a non-unit orientation.
    """
    _check_imu_messages(bag, imu)
    rate = _imu_rate_hz(bag, imu, min_hz)
    t = imu.header_ns
    accel = mount.apply(imu.accel_mps2)
    gyro = np.rad2deg(mount.apply(imu.gyro_rps))
    quat, qinfo = sensor_orientation(bag, imu, mount)
    gaps = find_gaps(t, 1e9 / rate)
    ros = _ros_info(imu, rate, gaps, mount, qinfo)
    values = np.column_stack([accel, gyro])
    if is_grid_rate(rate):
        g = _pass_through(t, values, quat, gaps)
    else:
        g = _resampled(bag, imu.topic, t, values, quat, gaps, rate, anchor_ns)
    ros["resampling"] = g.resampling
    report = BagImuReport(rows_read=t.size, gaps=g.gaps, rows_kept=int(g.t_ns.size), ros=ros)
    cols, headers = _columns(g)
    return DotExport(
        path=bag.files[0],  # the first storage file (the provenance lists them all)
        imu_id=imu_id,
        preamble=_preamble(imu, rate, mount, int(g.t_ns[0])),
        headers=headers,
        data=pl.DataFrame(cols),
        nominal_period_us=1e6 / IMU_GRID_HZ,
        report=report,
    )
