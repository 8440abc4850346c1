"""ROS 2 bags in: a rosbag2 recording -> the raw contract's IMU exports and RTK fixes.

``read_bag`` gives what ``ingest`` needs to write the same raw MCAP as the CSV path
(the raw MCAP), so ``sync``, ``windows``, ``train``, ``evaluate`` and
``navigate`` run unchanged on a bag:

* **IMUs**: every ``sensor_msgs/msg/Imu`` topic (or those named, ``id -> topic``); ids
  from the topic's last number when each has its own (``/imu/4/data`` -> ``4``), else
  1, 2, ... in topic order.
* **GNSS**: the one ``sensor_msgs/msg/NavSatFix`` topic, else the one
  ``nmea_msgs/msg/Sentence`` topic (read by the project's NMEA reader,
  ``ingest/rtk/nmea.py``), or the one named.

Time: the **sample time is ``header.stamp``** (when the driver says the sample was
taken; the log time is when the recorder received it, later by the transport's
latency and its jitter). The log minus header spread (min, median, max) of every topic
is in the ingest report. Header stamps must increase (else: out of order, an error
naming the message) and keep a steady offset to the log time: a change of over 1 s
from one message to the next is a jump (the stamps leap, the recorder's clock does
not), an error naming the message; a gap (both leap: the recorder lost that time) is
not (see :mod:`.resample`). Values beyond any IMU's range (:data:`MAX_ACCEL_MPS2`,
:data:`MAX_GYRO_RPS`), fixes off the globe, a non-unit orientation and a
``nanosec`` of 1e9 or more are damaged messages (rosbag2 storage has no checksums).
NMEA sentences carry their own UTC (GGA time of day on the RMC/ZDA date;
the date of the first header stamp for GGA-only logs, unless given).

Frames: see :mod:`.mount` (REP-103 FLU by default, ``--mount`` per IMU); the raw MCAP
stores the DOT sensor frame, which ``sync`` turns into the body frame (x forward,
y right, z down). Units: the raw contract's accel m/s^2 and gyro deg/s (``rad2deg`` of
the message's rad/s). Orientation (``quat_w .. quat_z`` of the sensor frame in the
message's reference frame) is kept where given: ``orientation_covariance[0] == -1``
(REP-145) or an all-zero quaternion means none.

Rates: :mod:`.resample` (120 Hz passes through bit for bit; other rates resampled;
GNSS onto the 10 Hz grid, interpolated epochs listed in the report so ``windows`` flags
their windows). NavSatFix status -1 (no fix) and -2 (unknown) are dropped and counted;
0 (unaugmented) -> single, 1 (SBAS) -> dgps, 2 (GBAS: ground-based augmentation, what
RTK drivers report for a carrier-phase solution) -> fixed. The message's ENU covariance
and its type carry over to ``/rtk/fix`` (``foxglove.LocationFix``); NavSatFix has no
satellite count (0) nor HDOP (null).
"""

from __future__ import annotations

import datetime as dt
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.ingest.dot_csv import DotExport, DotIngestReport, PacketGap
from morpinet_data.ingest.ros2.bag import (
    IMU_TYPE,
    INSTALL_HINT,
    NAVSATFIX_TYPE,
    SENTENCE_TYPE,
    BagFixes,
    BagImu,
    BagTopics,
    open_bag,
    read_fixes,
    read_imu,
    read_sentences,
    require_rosbags,
)
from morpinet_data.ingest.ros2.mount import Mount, parse_mount
from morpinet_data.ingest.ros2.resample import (
    IMU_GRID_HZ,
    MIN_GNSS_HZ,
    MIN_IMU_HZ,
    find_gaps,
    grid_fixes,
    imu_grid,
    is_grid_rate,
    median_rate_hz,
    resample_imu,
    resample_kernel,
)
from morpinet_data.ingest.rtk import FixQuality, RtkFixes, RtkIngestReport

__all__ = [
    "INSTALL_HINT",
    "BagImuReport",
    "BagRecording",
    "BagRtkReport",
    "Mount",
    "parse_mount",
    "read_bag",
    "require_rosbags",
]

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]
SAMPLE_TIME = "header.stamp"
_JUMP_NS = 1_000_000_000
# Beyond the widest ranges IMUs are built with (+-200 g shock accelerometers, +-4000 deg/s
# gyroscopes, with margin) a value is a damaged message, not a measurement: rosbag2
# storage carries no checksums, so bytes changed in a message decode as numbers.
MAX_ACCEL_MPS2 = 2500.0
MAX_GYRO_RPS = 100.0
_RANGE_WHY = "beyond any IMU's range: a damaged message"
MAX_ALTITUDE_M = 100_000.0  # above the ellipsoid: beyond it a fix is a damaged message
_UNIT_QUAT_TOL = 1e-3  # |norm - 1| of a given orientation (REP-145: unit quaternions)
_STATUS_QUALITY = {0: FixQuality.SINGLE, 1: FixQuality.DGPS, 2: FixQuality.FIXED}
_RANK = {q: i for i, q in enumerate(["none", "single", "dgps", "float", "fixed"])}


@dataclass
class BagImuReport(DotIngestReport):
    """A bag IMU's row accounting (``rows_read``: messages, ``rows_kept``: samples
    written) plus ``ros``: topic, frame, sample time, stamp spread, rate, resampling,
    mounting, orientation."""

    ros: dict[str, object] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        """The DOT report's fields and ``ros``."""
        return {**super().to_json(), "ros": self.ros}


@dataclass
class BagRtkReport(RtkIngestReport):
    """A bag GNSS topic's accounting: ``ros`` (topic, statuses, drops, rate, grid) and
    ``gnss_measured_utc_ns``: the 10 Hz epochs that carry a fix (the others are
    interpolated; empty list with ``gnss_interpolated`` false when none is)."""

    ros: dict[str, object] = field(default_factory=dict)
    gnss_interpolated: bool = False
    gnss_measured_utc_ns: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class BagRecording:
    """What :func:`read_bag` read: one export per IMU and the fixes, raw-contract ready."""

    path: Path
    files: list[Path]
    exports: list[DotExport]
    fixes: RtkFixes
    topics: dict[str, str]


def _spread(log_ns: I64, header_ns: I64) -> dict[str, int]:
    d = log_ns - header_ns
    return {"min": int(d.min()), "median": int(np.median(d)), "max": int(d.max())}


def _check_stamps(bag: BagTopics, topic: str, header_ns: I64, log_ns: I64) -> None:
    """Increasing header stamps, at a steady offset to the log times (no step over 1 s)."""
    step = np.diff(header_ns)
    back = np.flatnonzero(step <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i}: header stamp {-int(step[i - 1]) / 1e6:.3f} ms at or before "
            f"message {i - 1}'s (out of order); expected increasing stamps",
        )
    # A jump: the offset of the log time to the stamp changes by over 1 s from one
    # message to the next (the stamps leap while the recorder's clock goes on; a gap
    # moves both). Named where it happens, whichever part of the stream is longer.
    lag = log_ns - header_ns
    step_lag = np.diff(lag)
    jumps = np.flatnonzero(np.abs(step_lag) > _JUMP_NS)
    if jumps.size:
        i = int(jumps[0]) + 1
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i}: header stamp jumps by {-int(step_lag[i - 1]) / 1e9:+.3f} s "
            f"against the log time (after message {i - 1}; {jumps.size} jump(s)); expected "
            "stamps at a steady offset to the log time (within 1 s)",
        )


def _check_finite(bag: BagTopics, topic: str, name: str, values: F64) -> None:
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputFormatError(
            bag.path, None, f"{topic} message {i}: {name} is not finite ({values[i].tolist()})"
        )


def _check_bound(
    bag: BagTopics, topic: str, name: str, values: F64, bound: float, unit: str, why: str
) -> None:
    """Every component within +-``bound``: beyond it a value is a damaged message."""
    bad = np.flatnonzero((np.abs(values) > bound).any(axis=1))
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i}: {name} {[float(f'{v:.6g}') for v in values[i].tolist()]} "
            f"{unit}, expected within +-{bound:g} ({why}; {bad.size} message(s))",
        )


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


def _sensor_orientation(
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
    from morpinet_data.ingest.ros2.mount import quat_to_matrix

    qn = q[have] / norm[have, None]
    ref_imu = np.stack([quat_to_matrix(*row) for row in qn.tolist()])
    ref_sensor = ref_imu @ mount.sensor_from_imu.T
    out = np.full((q.shape[0], 4), np.nan)
    out[have] = _matrix_to_quat(ref_sensor)
    info["stored"] = "quat_w..quat_z: the sensor frame's orientation in the message's frame"
    return out, info


def _imu_ids(topics: Sequence[str]) -> list[str]:
    nums = [re.findall(r"\d+", t) for t in topics]
    ids = [n[-1] if n else "" for n in nums]
    if all(ids) and len(set(ids)) == len(ids):
        return ids
    return [str(i + 1) for i in range(len(topics))]


def _choose_imus(bag: BagTopics, named: Mapping[str, str] | None) -> dict[str, str]:
    if named:
        for imu_id, topic in named.items():
            if topic not in bag.types:
                have = ", ".join(bag.of_type(IMU_TYPE)) or "none"
                raise InputFormatError(
                    bag.path, None, f"--imu {imu_id}={topic}: no such topic (Imu topics: {have})"
                )
            if bag.types[topic] != IMU_TYPE:
                raise InputFormatError(
                    bag.path, None, f"{topic}: type {bag.types[topic]}, expected {IMU_TYPE}"
                )
        return dict(named)
    topics = bag.of_type(IMU_TYPE)
    if not topics:
        found = ", ".join(f"{t} ({m})" for t, m in sorted(bag.types.items())) or "no topics"
        raise InputFormatError(bag.path, None, f"no {IMU_TYPE} topic (found: {found})")
    return dict(zip(_imu_ids(topics), topics, strict=True))


def _choose_gnss(bag: BagTopics, named: str | None) -> str:
    if named is not None:
        if named not in bag.types:
            have = ", ".join(bag.of_type(NAVSATFIX_TYPE) + bag.of_type(SENTENCE_TYPE)) or "none"
            raise InputFormatError(
                bag.path, None, f"--gnss {named}: no such topic (GNSS topics: {have})"
            )
        if bag.types[named] not in (NAVSATFIX_TYPE, SENTENCE_TYPE):
            raise InputFormatError(
                bag.path,
                None,
                f"{named}: type {bag.types[named]}, expected {NAVSATFIX_TYPE} or {SENTENCE_TYPE}",
            )
        return named
    for kind in (NAVSATFIX_TYPE, SENTENCE_TYPE):
        topics = bag.of_type(kind)
        if len(topics) > 1:
            raise InputFormatError(
                bag.path, None, f"several {kind} topics ({', '.join(topics)}): name one with --gnss"
            )
        if topics:
            return topics[0]
    raise InputFormatError(
        bag.path,
        None,
        f"no GNSS topic ({NAVSATFIX_TYPE} or {SENTENCE_TYPE}): ingest needs the positions "
        "that sync aligns the IMU clock to and that windows takes the ground truth from",
    )


def _imu_export(
    bag: BagTopics,
    imu_id: str,
    imu: BagImu,
    mount: Mount,
    anchor_ns: int,
    min_hz: float,
) -> DotExport:
    topic = imu.topic
    _check_stamps(bag, topic, imu.header_ns, imu.log_ns)
    _check_finite(bag, topic, "linear_acceleration", imu.accel_mps2)
    _check_finite(bag, topic, "angular_velocity", imu.gyro_rps)
    _check_bound(
        bag, topic, "linear_acceleration", imu.accel_mps2, MAX_ACCEL_MPS2, "m/s^2", _RANGE_WHY
    )
    _check_bound(bag, topic, "angular_velocity", imu.gyro_rps, MAX_GYRO_RPS, "rad/s", _RANGE_WHY)
    t = imu.header_ns
    rate = median_rate_hz(t)
    n = t.size
    if n < 2 or rate < min_hz * (1 - 0.005):
        raise InputFormatError(
            bag.path,
            None,
            f"{topic}: IMU at {rate:.1f} Hz ({n} messages), expected at least {min_hz:g} Hz: "
            f"below {MIN_IMU_HZ:g} Hz the IMU holds nothing above {MIN_IMU_HZ / 2:g} Hz, half the "
            f"band of the {IMU_GRID_HZ} Hz 24-sample window (--min-imu-rate lowers the floor "
            "for a raw MCAP to sync, not for D-Net)",
        )
    accel = mount.apply(imu.accel_mps2)
    gyro = np.rad2deg(mount.apply(imu.gyro_rps))
    quat, qinfo = _sensor_orientation(bag, imu, mount)
    period = 1e9 / rate
    gaps = find_gaps(t, period)
    report = BagImuReport(rows_read=n)
    ros: dict[str, object] = {
        "topic": topic,
        "type": IMU_TYPE,
        "frame_ids": imu.frame_ids,
        "messages": n,
        "sample_time": SAMPLE_TIME,
        "log_minus_header_ns": _spread(imu.log_ns, t),
        "rate_hz": rate,
        "stamp_steps": {
            "period_ns": period,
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
        "orientation": qinfo,
    }
    if is_grid_rate(rate):
        grid_t = t
        values = np.column_stack([accel, gyro])
        source = np.arange(n, dtype=np.int64)
        ros["resampling"] = {"method": "none: 120 Hz passes through untouched"}
        for i, lost in zip(gaps.index.tolist(), gaps.lost.tolist(), strict=True):
            step = int(t[i + 1] - t[i])
            report.gaps.append(PacketGap(i + 2, i, lost, step // 1000))
    else:
        if gaps.size:
            i = int(gaps.index[0])
            raise InputFormatError(
                bag.path,
                None,
                f"{topic} message {i + 1}: a gap of {(t[i + 1] - t[i]) / 1e6:.1f} ms after "
                f"message {i} ({int(gaps.lost[0])} sample(s) lost at {rate:.1f} Hz; "
                f"{gaps.size} gap(s), {int(gaps.lost.sum())} sample(s) in all); an IMU "
                f"resampled to {IMU_GRID_HZ} Hz must be gap-free",
            )
        fc, half = resample_kernel(rate)
        grid_t = imu_grid(anchor_ns, int(t[0]), int(t[-1]), half)
        if grid_t.size < 2:
            raise InputFormatError(bag.path, None, f"{topic}: too short to resample ({n} messages)")
        values = resample_imu(t, np.column_stack([accel, gyro]), grid_t, rate)
        source = np.clip(np.searchsorted(t, grid_t), 0, n - 1)
        if quat is not None:
            quat = _nlerp(t, quat, grid_t)
        ros["resampling"] = {
            "method": "windowed-sinc interpolation at the 120 Hz grid times (Kaiser beta 6, "
            "+-48 periods of the slower rate), weights by the stamps' spacing, normalised",
            "cutoff_hz": fc,
            "half_width_ns": half,
            "anti_alias": rate > IMU_GRID_HZ,
            "grid_anchor_ns": anchor_ns,
        }
    report.rows_kept = int(grid_t.size)
    report.ros = ros
    cols: dict[str, object] = {
        "line": source + 1,
        "device_time_ns": grid_t.astype(np.int64),
        "packet_counter": np.arange(grid_t.size, dtype=np.int64)
        if not is_grid_rate(rate)
        else source,
        "sample_time_fine_us": grid_t // 1000,
    }
    for j, ax in enumerate("xyz"):
        cols[f"accel_{ax}_mps2"] = values[:, j]
    for j, ax in enumerate("xyz"):
        cols[f"gyro_{ax}_dps"] = values[:, 3 + j]
    headers = [
        "PacketCounter",
        "SampleTimeFine",
        "Acc_X",
        "Acc_Y",
        "Acc_Z",
        "Gyr_X",
        "Gyr_Y",
        "Gyr_Z",
    ]
    if quat is not None:
        for j, ax in enumerate("wxyz"):
            cols[f"quat_{ax}"] = quat[:, j]
        headers += ["Quat_W", "Quat_X", "Quat_Y", "Quat_Z"]
    start = dt.datetime.fromtimestamp(int(grid_t[0]) / 1e9, tz=dt.UTC)
    preamble = {
        "DeviceTag": f"ros2:{topic}",
        "Source": "rosbag2",
        "Topic": topic,
        "FrameId": ", ".join(imu.frame_ids),
        "OutputRate": f"{IMU_GRID_HZ}Hz",
        "SourceRate": f"{rate:.6g}Hz",
        "SampleTime": SAMPLE_TIME,
        "Mount": mount.spec,
        # The stamps are ROS time (UTC): the ingest timeline reads StartTime at UTC+00:00.
        "StartTime": start.strftime("%Y-%m-%d %H:%M:%S.%f"),
    }
    return DotExport(
        path=bag.files[0],  # the first storage file (the provenance lists them all)
        imu_id=imu_id,
        preamble=preamble,
        headers=headers,
        data=pl.DataFrame(cols),
        nominal_period_us=1e6 / IMU_GRID_HZ,
        report=report,
    )


def _nlerp(t: I64, q: F64, g: I64) -> F64:
    """(N, 4) unit quaternions at ``t`` -> (M, 4) at ``g``: sign-aligned normalised lerp."""
    j = np.clip(np.searchsorted(t, g), 1, t.size - 1)
    a, b = q[j - 1], q[j].copy()
    flip = (a * b).sum(axis=1) < 0
    b[flip] *= -1
    w = ((g - t[j - 1]) / (t[j] - t[j - 1]))[:, None]
    out = (1 - w) * a + w * b
    return np.asarray(out / np.linalg.norm(out, axis=1, keepdims=True), dtype=np.float64)


def _navsat_fixes(bag: BagTopics, fx: BagFixes) -> RtkFixes:
    topic = fx.topic
    n_all = fx.status.size
    keep = fx.status >= 0
    finite = (
        np.isfinite(fx.latitude_deg) & np.isfinite(fx.longitude_deg) & np.isfinite(fx.altitude_m)
    )
    dropped_nan = int((keep & ~finite).sum())
    keep &= finite
    off = keep & (
        (np.abs(fx.latitude_deg) > 90)
        | (np.abs(fx.longitude_deg) > 180)
        | (np.abs(fx.altitude_m) > MAX_ALTITUDE_M)
    )
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i}: latitude {fx.latitude_deg[i]:.9g}, longitude "
            f"{fx.longitude_deg[i]:.9g}, altitude {fx.altitude_m[i]:.6g} m, expected "
            f"|lat| <= 90, |lon| <= 180 and |alt| <= {MAX_ALTITUDE_M:g} m "
            f"(a damaged message; {int(off.sum())} message(s))",
        )
    idx = np.flatnonzero(keep)
    if idx.size < 2:
        raise InputFormatError(
            bag.path,
            None,
            f"{topic}: {idx.size} usable fix(es) of {n_all} (status -1/-2 or NaN position "
            "dropped); expected a GNSS track",
        )
    t = fx.header_ns[idx]
    _check_stamps(bag, topic, t, fx.log_ns[idx])
    rate = median_rate_hz(t)
    if rate < MIN_GNSS_HZ * 0.95:
        raise InputFormatError(
            bag.path,
            None,
            f"{topic}: GNSS at {rate:.2f} Hz, expected at least {MIN_GNSS_HZ:g} Hz: below it "
            "the 10 Hz ground truth would be interpolated over more than a second",
        )
    grid = grid_fixes(t, 1e9 / rate)
    lat = grid.values(fx.latitude_deg[idx])
    lon = grid.values(fx.longitude_deg[idx])
    alt = grid.values(fx.altitude_m[idx])
    cov = grid.values(fx.covariance[idx])
    status = fx.status[idx]
    ctype = fx.covariance_type[idx]
    src, par = grid.source, grid.partner
    q_src = np.array([_STATUS_QUALITY.get(int(s), FixQuality.SINGLE).value for s in status])
    worse = np.array([_RANK[str(q)] for q in q_src])
    pick = np.where(worse[src] <= worse[par], src, par)
    quality = q_src[pick]
    code = status[pick]
    cov_type = np.minimum(ctype[src], ctype[par])
    number = idx + 1  # 1-based message number in the topic
    text = [
        f"NavSatFix message {int(idx[s])} status {int(status[s])}"
        if m
        else f"interpolated between NavSatFix messages {int(idx[s])} and {int(idx[p])}"
        for s, p, m in zip(src.tolist(), par.tolist(), grid.measured.tolist(), strict=True)
    ]
    data = pl.DataFrame(
        {
            "utc_ns": grid.t_ns,
            "latitude_deg": lat,
            "longitude_deg": lon,
            "height_m": alt,
            "quality": quality.tolist(),
            "quality_code": code.astype(np.int64),
            "satellites": np.zeros(grid.t_ns.size, np.int64),
            "hdop": np.full(grid.t_ns.size, np.nan),
            "line": number[src].astype(np.int64),
            "text": text,
            "position_covariance": cov,
            "position_covariance_type": cov_type.astype(np.int64),
        },
        schema_overrides={"position_covariance": pl.Array(pl.Float64, 9)},
    )
    statuses = {str(s): int((fx.status == s).sum()) for s in sorted(set(fx.status.tolist()))}
    report = BagRtkReport(
        lines_read=n_all,
        epochs=int(grid.t_ns.size),
        no_fix_epochs=int((fx.status < 0).sum()),
        ros={
            "topic": topic,
            "type": NAVSATFIX_TYPE,
            "frame_ids": fx.frame_ids,
            "messages": n_all,
            "sample_time": SAMPLE_TIME,
            "log_minus_header_ns": _spread(fx.log_ns, fx.header_ns),
            "status_counts": statuses,
            "dropped_no_fix": int((fx.status == -1).sum()),
            "dropped_unknown_status": int((fx.status < -1).sum()),
            "dropped_nan_position": dropped_nan,
            "rate_hz": rate,
            "quality_map": "status 0 -> single, 1 (SBAS) -> dgps, 2 (GBAS) -> fixed",
            "grid": "passed through (on the 10 Hz grid)"
            if grid.passed_through
            else "10 Hz grid from the first fix: the fix within 5 ms, else linear "
            "interpolation of the two around it (at most 1.5 periods apart), else an outage",
            "interpolated_epochs": int((~grid.measured).sum()),
        },
        gnss_interpolated=bool((~grid.measured).any()),
        gnss_measured_utc_ns=grid.t_ns[grid.measured].tolist() if (~grid.measured).any() else [],
    )
    return RtkFixes(
        path=bag.files[0],  # the first storage file (the provenance lists them all)
        format="rosbag2 sensor_msgs/msg/NavSatFix",
        time_source=f"{SAMPLE_TIME} of {topic} (ROS time, UTC)",
        height_ref="ellipsoid",
        data=data,
        report=report,
    )


def _sentence_fixes(bag: BagTopics, topic: str, date: str | None) -> RtkFixes:
    from morpinet_data.ingest.rtk.nmea import read_nmea

    s = read_sentences(bag, topic)
    if date is None:
        date = dt.datetime.fromtimestamp(int(s.header_ns[0]) / 1e9, tz=dt.UTC).strftime("%Y-%m-%d")
    # Line i + 1 of the text is message i: errors and source lines name the message.
    text = ("\n".join(s.sentences) + "\n").encode("ascii", errors="replace")
    fixes = read_nmea(bag.path, text, date=date)
    report = BagRtkReport(**fixes.report.to_json())  # type: ignore[arg-type]
    report.ros = {
        "topic": topic,
        "type": SENTENCE_TYPE,
        "messages": len(s.sentences),
        "sample_time": "the sentences' own UTC (GGA time of day on the RMC/ZDA date)",
        "log_minus_header_ns": _spread(s.log_ns, s.header_ns),
        "source_line": "message index + 1",
        "date_for_gga_only": date,
    }
    return RtkFixes(
        path=bag.files[0],  # the first storage file (the provenance lists them all)
        format="rosbag2 nmea_msgs/msg/Sentence",
        time_source=fixes.time_source,
        height_ref=fixes.height_ref,
        data=fixes.data,
        report=report,
    )


def read_bag(
    path: Path,
    imu: Mapping[str, str] | None = None,
    gnss: str | None = None,
    mounts: Mapping[str, str | Mount] | None = None,
    date: str | None = None,
    min_imu_hz: float = MIN_IMU_HZ,
) -> BagRecording:
    """Read a rosbag2 recording into raw-contract exports and fixes (module docstring).

    Args:
        path: a rosbag2 folder or a bare ``.mcap`` / ``.db3``.
        imu: IMU id -> topic (default: every Imu topic).
        gnss: the GNSS topic (default: the one NavSatFix, else the one Sentence topic).
        mounts: IMU id -> mounting (:func:`parse_mount` text or a :class:`Mount`);
            default ``flu`` (REP-103).
        date: ``YYYY-MM-DD`` for GGA-only NMEA sentences (default: the stamps' date).
        min_imu_hz: the IMU rate floor (default :data:`~.resample.MIN_IMU_HZ`, what the
            24-sample window needs; lower it only for a raw MCAP to sync or inspect).

    Raises:
        InputFormatError: one line naming the bag, the topic and the message index.
    """
    path = Path(path)
    with open_bag(path) as bag:
        topics = _choose_imus(bag, imu)
        unknown = sorted(set(mounts or {}) - set(topics))
        if unknown:
            raise MorpinetError(
                f"--mount for IMU id(s) {', '.join(unknown)}, not in the bag's IMUs "
                f"({', '.join(topics)})",
                path=path,
            )
        mount_of: dict[str, Mount] = {}
        for i in topics:
            m = (mounts or {}).get(i, "flu")
            try:
                mount_of[i] = m if isinstance(m, Mount) else parse_mount(m)
            except ValueError as exc:
                raise MorpinetError(str(exc), path=path) from None
        gnss_topic = _choose_gnss(bag, gnss)
        decoded = {i: read_imu(bag, t) for i, t in topics.items()}
        anchor = min(int(d.header_ns[0]) for d in decoded.values())
        exports = [
            _imu_export(bag, i, d, mount_of[i], anchor, min_imu_hz) for i, d in decoded.items()
        ]
        if bag.types[gnss_topic] == NAVSATFIX_TYPE:
            fixes = _navsat_fixes(bag, read_fixes(bag, gnss_topic))
        else:
            fixes = _sentence_fixes(bag, gnss_topic, date)
        return BagRecording(path, bag.files, exports, fixes, dict(bag.types))
