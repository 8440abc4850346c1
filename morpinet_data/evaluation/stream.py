"""The streaming navigator: MoRPINet run as the robot runs it, one window at a time.

Input: a synced MCAP, consumed message by message in log-time order (the official
``mcap`` reader, chunk by chunk) as the robot would receive it: ``/imu/<ID>``
(``morpinet_msgs/msg/SyncedImu``, body frame, m/s^2 and rad/s, 120 Hz) and ``/rtk/ned``
(``morpinet.RtkNed``). Memory is bounded: per IMU a 24-sample window buffer, the
filter state and the running position; nothing grows with the recording.

Per IMU, exactly the batch protocol of :mod:`morpinet_data.evaluation.evaluate` with
``lookahead_windows = 0`` (causal heading), built from the same functions:

* heading: the Fusion AHRS of :func:`morpinet_data.nav.heading.fusion_ahrs`, stepped
  once per sample from the first sample (levelled from the first ``level_samples``
  samples, or settling from the start where the recording has a static period, as
  :func:`morpinet_data.evaluation.evaluate.static_block` says); ``psi`` of a window is the GT
  heading of the first window (the paper's initialisation, from ``/rtk/ned`` epochs
  ``k0`` and ``k0 + 2``) plus the mean yaw change over the window since the first
  window's start;
* distance: D-Net on the window (:func:`morpinet_data.evaluation.evaluate.predict_distances` with torch, or
  ONNX Runtime on the exported ``dnet.onnx``: the same float32 (1, 6, 24) input);
* position: :func:`morpinet_data.nav.dead_reckoning.dead_reckon` of the window's
  ``(d, psi)`` added to the running position (the batch cumulative sum, step by step).

Window schedule: the test windows of ``evaluate`` (0.2 s, stride 2 epochs, starting at
each usable segment of the motion span: ``sync_report`` spans and ``/rtk/ned``'s
``interpolated``); a window ``k`` is processed when epoch ``k + 2``'s ``/rtk/ned``
arrives, i.e. at the window's end. The recording's metadata (spans, NED origin) is
read from the summary first, as configuration.

Output (the results MCAP's schemas): ``/tf`` (enu -> ned), ``/morpinet/<ID>/pose``
(``foxglove.PoseInFrame`` in ``ned``), ``/morpinet/<ID>/fix`` (``foxglove.LocationFix``,
when the NED origin is known) and ``/navigate/<ID>`` (``morpinet.NavWindow``: distance,
heading, position, latency), written by the reference ``mcap`` streaming writer
(chunked, CRCs, summary), so output memory is bounded too
(:mod:`morpinet_data.evaluation.stream_output`).
"""

from __future__ import annotations

import json
import logging
import math
import resource
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from morpinet_data.core.atomic import atomic_output
from morpinet_data.core.modes import HeadingFilter
from morpinet_data.core.rates import SAMPLES_PER_EPOCH
from morpinet_data.dataset.pipeline import EvalConfig, WindowConfig
from morpinet_data.errors import InputFormatError, error_detail
from morpinet_data.evaluation.protocols import predict_distances, static_block
from morpinet_data.evaluation.stream_output import (
    NAV_WINDOW_SCHEMA,
    OUTPUT_CHUNK_BYTES,
    PoseStreamWriter,
)
from morpinet_data.mcap.foxglove import frame_transform
from morpinet_data.mcap.names import IMU_TOPIC_PREFIX, TOPIC_RTK_NED
from morpinet_data.mcap.reader import McapContents, read_mcap
from morpinet_data.mcap.synced import SYNCED_IMU_CHANNELS
from morpinet_data.nav.dead_reckoning import dead_reckon
from morpinet_data.nav.heading import (
    HONEST_FUSION,
    fusion_accel_g,
    fusion_ahrs,
    level_quaternion_ned,
)

__all__ = [
    "NAV_WINDOW_SCHEMA",
    "NavigateConfig",
    "NavigateResult",
    "dnet_predictor",
    "navigate",
]

log = logging.getLogger(__name__)
Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class NavigateConfig:
    """Streaming settings: the evaluation's heading settings, causal, and the window layout."""

    eval: EvalConfig = field(default_factory=lambda: EvalConfig(lookahead_windows=0))
    windows: WindowConfig = field(default_factory=WindowConfig)

    def __post_init__(self) -> None:
        if self.eval.heading is not HeadingFilter.FUSION:
            raise ValueError("the streaming navigator runs the Fusion AHRS (heading=fusion)")
        if self.eval.lookahead_windows != 0:
            raise ValueError("a streaming navigator is causal: lookahead_windows must be 0")


@dataclass
class NavigateResult:
    """What one run did.

    Attributes:
        windows: IMU id -> number of windows navigated.
        positions_en_m: IMU id -> (n, 2) East, North (m) after each window, only with
            ``keep_positions`` (for checks; they are in the output file anyway).
        start_epoch: IMU id -> (n,) window start epochs, likewise.
        latency: per-window latency (D-Net + dead reckoning + output) histogram, us.
        sample_us_mean: mean per-sample cost of the heading filter and buffering, us.
        peak_rss_mb: the process's peak resident memory (ru_maxrss), MB.
        backend: ``onnxruntime`` or ``torch``.
        messages: input messages consumed.
        seconds: wall time of the run.
    """

    windows: dict[str, int]
    positions_en_m: dict[str, Array]
    start_epoch: dict[str, npt.NDArray[np.int64]]
    latency: LatencyHistogram
    sample_us_mean: float
    peak_rss_mb: float
    backend: str
    messages: int
    seconds: float

    def latency_summary(self) -> dict[str, float]:
        """p50, p99 and max of the per-window latency, us."""
        h = self.latency
        return {"p50_us": h.percentile(50), "p99_us": h.percentile(99), "max_us": h.max_us}


class LatencyHistogram:
    """Latencies in fixed log-spaced bins (0.1 us .. 10 s, 0.23 % wide): bounded memory.

    A percentile is the upper edge of the bin it falls in (at most 0.23 % high);
    the maximum is exact.
    """

    STEP = 0.001  # log10 bin width

    def __init__(self) -> None:
        self.counts = np.zeros(8000, dtype=np.int64)
        self.n = 0
        self.max_us = float("nan")

    def add(self, us: float) -> None:
        """Count one latency (us)."""
        i = int((math.log10(max(us, 0.1)) + 1.0) / self.STEP)
        self.counts[min(i, self.counts.size - 1)] += 1
        self.n += 1
        self.max_us = us if self.n == 1 else max(self.max_us, us)

    def percentile(self, q: float) -> float:
        """The ``q`` th percentile (us), NaN when empty."""
        if self.n == 0:
            return float("nan")
        i = int(np.searchsorted(np.cumsum(self.counts), math.ceil(q / 100 * self.n)))
        return min(10 ** ((i + 1) * self.STEP - 1.0), self.max_us)


def dnet_predictor(model_dir: Path, backend: str = "auto") -> tuple[Callable[[Array], float], str]:
    """A function (24, 6) window (body frame, m/s^2, rad/s) -> D-Net distance (m).

    ``backend``: ``onnx`` (ONNX Runtime on ``model_dir/dnet.onnx``), ``torch``
    (``weights.pt`` through :func:`morpinet_data.evaluation.evaluate.predict_distances`, the batch path),
    or ``auto``: ONNX when ``dnet.onnx`` exists and onnxruntime is installed.

    Raises:
        InputFormatError: the model files are missing or onnxruntime is unavailable.
    """
    onnx_path = Path(model_dir) / "dnet.onnx"
    if backend == "auto":
        try:
            import onnxruntime  # noqa: F401

            have_ort = True
        except ImportError:
            have_ort = False
        backend = "onnx" if onnx_path.is_file() and have_ort else "torch"
    if backend == "onnx":
        if not onnx_path.is_file():
            raise InputFormatError(
                onnx_path, None, "no dnet.onnx (run `morpinet-data export-onnx`)"
            )
        try:
            import onnxruntime as ort
        except ImportError:
            raise InputFormatError(onnx_path, None, "onnxruntime is not installed") from None
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        try:
            sess = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # ORT raises its own (pybind) types for a bad file
            raise InputFormatError(
                onnx_path, None, f"not a readable ONNX model ({error_detail(exc)})"
            ) from None
        inputs = sess.get_inputs()
        shape = list(inputs[0].shape) if len(inputs) == 1 else []
        if len(shape) != 3 or shape[1:] != [6, 24] or len(sess.get_outputs()) != 1:
            found = [list(i.shape) for i in inputs]
            raise InputFormatError(
                onnx_path,
                None,
                f"not a D-Net export: input(s) {found}, expected one (batch, 6, 24) and one output",
            )
        name = inputs[0].name

        def run_onnx(win: Array) -> float:
            x = np.ascontiguousarray(win.astype(np.float32).T[None])
            return float(np.float64(sess.run(None, {name: x})[0][0, 0]))

        return run_onnx, "onnxruntime"
    if backend != "torch":
        raise ValueError(f"backend {backend!r}: expected auto, onnx or torch")
    from morpinet_data.model.dnet import load_state_dict_file

    weights = Path(model_dir) / "weights.pt"
    if not weights.is_file():
        raise InputFormatError(
            Path(model_dir), None, "no weights.pt in the model folder (a folder from `train`)"
        )
    model = load_state_dict_file(weights)
    zero = np.zeros(1, dtype=np.int64)

    def run_torch(win: Array) -> float:
        return float(predict_distances(model, win, zero)[0])

    return run_torch, "torch"


class _Unwrap:
    """np.unwrap, one value at a time."""

    def __init__(self) -> None:
        self.prev: float | None = None
        self.correction = 0.0

    def __call__(self, p: float) -> float:
        if self.prev is not None:
            dd = p - self.prev
            ddmod = (dd + math.pi) % (2 * math.pi) - math.pi
            if ddmod == -math.pi and dd > 0:
                ddmod = math.pi
            if abs(dd) >= math.pi:
                self.correction += ddmod - dd
        self.prev = p
        return p + self.correction


class _ImuNavigator:
    """One IMU's causal state: filter, 24-sample window buffers, running position."""

    def __init__(self, cfg: NavigateConfig, settle_from_start: bool) -> None:
        self.cfg = cfg
        e = cfg.eval
        # As fusion_yaw_ccw: levelled from the first level_samples unless settling (or 0).
        self.level = None if settle_from_start or not e.level_samples else e.level_samples
        self.ahrs = fusion_ahrs(e.rate_hz, HONEST_FUSION)  # the honest protocol's filter
        self.accel_g = fusion_accel_g(HONEST_FUSION)
        self.started = self.level is None
        self.pending: list[tuple[Array, Array]] = []  # the first level_samples, until levelled
        n = cfg.windows.samples
        self.span = n // SAMPLES_PER_EPOCH
        self.win_samples = n
        # Ring buffers: the window plus two epochs of margin (a window is processed at
        # the /rtk/ned message of its end epoch, when the next epoch's samples may be in).
        self.buf_imu = np.zeros((n + 2 * SAMPLES_PER_EPOCH, 6))
        self.buf_yaw = np.zeros(n + 2 * SAMPLES_PER_EPOCH)
        self.count = 0  # samples received
        self.count_filtered = 0  # samples through the filter (lags by level_samples at start)
        self.origin_ned: Array | None = None  # NED (m) at the first window's start
        self.unwrap = _Unwrap()
        self.yaw0_cw: float | None = None
        self.ref_yaw: float | None = None  # yaw (ccw) at the first window's start
        self.psi0: float | None = None
        self.pos = np.zeros(2)
        self.windows = 0

    def _step(self, accel: Array, gyro: Array) -> None:
        self.ahrs.update_no_magnetometer(np.rad2deg(gyro), accel / self.accel_g)
        q = self.ahrs.get_quaternion()
        w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
        cw = self.unwrap(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        if self.yaw0_cw is None:
            self.yaw0_cw = cw
        i = self.count_filtered % self.buf_yaw.size
        self.buf_yaw[i] = -(cw - self.yaw0_cw)
        self.count_filtered += 1

    def sample(self, accel: Array, gyro: Array) -> None:
        """Take one IMU sample (body frame, m/s^2 and rad/s)."""
        n = self.buf_imu.shape[0]
        self.buf_imu[self.count % n, :3] = accel
        self.buf_imu[self.count % n, 3:] = gyro
        self.count += 1
        if self.started:
            self._step(accel, gyro)
            return
        self.pending.append((accel, gyro))
        assert self.level is not None
        if len(self.pending) == self.level:
            self.ahrs.set_quaternion(level_quaternion_ned(np.array([a for a, _ in self.pending])))
            self.ahrs.skip_startup()
            self.started = True
            for a, g in self.pending:
                self._step(a, g)
            self.pending = []

    def window(
        self, k: int, gt_heading_rad: float, predict: Callable[[Array], float]
    ) -> tuple[float, float]:
        """Navigate window ``k`` (samples ``12 k .. 12 k + n``, all received); (distance, psi)."""
        n, size = self.win_samples, self.buf_imu.shape[0]
        start = SAMPLES_PER_EPOCH * k
        if self.count < start + n or self.count_filtered < start + n:
            raise ValueError(f"window at epoch {k}: IMU samples missing (have {self.count})")
        if self.count > start + size or self.count_filtered > start + size:
            raise ValueError(f"window at epoch {k}: IMU samples ahead of /rtk/ned by over 2 epochs")
        order = np.arange(start, start + n) % size
        win = self.buf_imu[order]
        yaw = self.buf_yaw[order]
        if self.ref_yaw is None:
            self.ref_yaw = float(yaw[0])
            self.psi0 = gt_heading_rad
        assert self.psi0 is not None
        psi = self.psi0 + float(np.mean(yaw - self.ref_yaw))
        d = predict(win)
        step = dead_reckon(np.array([d]), np.array([psi]))[0]
        self.pos = self.pos + step
        self.windows += 1
        return d, psi


def _usable_spans(
    metadata: dict[str, dict[str, str]],
) -> tuple[list[tuple[int, int]], list[tuple[int, int]]] | None:
    report = metadata.get("sync_report")
    if not report:
        return None
    spans = json.loads(report.get("spans", "[]"))
    motion = [(s["start_epoch"], s["end_epoch"]) for s in spans if s["kind"] == "motion"]
    rejected = [(s["start_epoch"], s["end_epoch"]) for s in spans if s["kind"] == "rejected"]
    return motion, rejected


def _messages(path: Path, topics: set[str]) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log time ns, decoded message) of every message of ``topics``, in log-time
    order: JSON objects, and flat ROS 2 messages in CDR (the synced IMU channels) as
    field name -> value.

    Raises:
        InputFormatError: a corrupt chunk (CRC, compression), a JSON message that is not
            an object, or a CDR message that does not fit its channel's flat type.
    """
    import struct

    import zstandard
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from morpinet_data.mcap.cdr import FlatMessage
    from morpinet_data.mcap.reader import flat_type

    flat: dict[int, FlatMessage | None] = {}  # channel id -> its type (None: JSON)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        it = reader.iter_messages(topics=sorted(topics), log_time_order=True)
        while True:
            try:
                schema, channel, message = next(it)
            except StopIteration:
                return
            except (McapError, struct.error, zstandard.ZstdError, ValueError, EOFError) as exc:
                raise InputFormatError(path, None, f"corrupt MCAP ({exc})") from None
            try:
                if channel.id not in flat:
                    flat[channel.id] = flat_type(channel.message_encoding, schema)
                kind = flat[channel.id]
                msg = kind.decode_one(message.data) if kind else json.loads(message.data)
            except ValueError as exc:
                raise InputFormatError(path, None, f"{channel.topic}: {exc}") from None
            if not isinstance(msg, dict):
                raise InputFormatError(path, None, f"{channel.topic}: message is not a JSON object")
            yield channel.topic, message.log_time, msg


_NED_FIELDS = ("north_m", "east_m", "down_m", "epoch", "interpolated")


def _synced_inputs(path: Path, contents: McapContents) -> tuple[list[str], dict[str, Any] | None]:
    """The ``/imu/<ID>`` topics of a synced MCAP and its geodetic NED origin (None: unknown).

    Raises:
        InputFormatError: not a synced MCAP, or no IMU or ``/rtk/ned`` channel.
    """
    rec = contents.metadata.get("recording", {})
    if rec.get("contract") != "synced":
        raise InputFormatError(
            path, None, f"not a synced MCAP (recording.contract={rec.get('contract')!r})"
        )
    imu_topics = sorted(t for t in contents.topics if t.startswith(IMU_TOPIC_PREFIX))
    if not imu_topics or TOPIC_RTK_NED not in contents.topics:
        raise InputFormatError(path, None, "needs /imu/<ID> and /rtk/ned channels")
    origin = json.loads(rec.get("ned_origin", "null"))
    has_geo = isinstance(origin, dict) and "latitude_deg" in origin
    return imu_topics, origin if has_geo else None


@dataclass
class _Schedule:
    """Which ``/rtk/ned`` epochs end a test window: the batch schedule, decided causally."""

    spans: tuple[list[tuple[int, int]], list[tuple[int, int]]] | None  # (motion, rejected)
    stride: int  # epochs between window starts
    span: int  # epochs per window
    ned: dict[int, Array] = field(default_factory=dict)  # the last span + 1 epochs' NED (m)
    seg_start: int | None = None  # first epoch of the usable segment under way

    def at_epoch(self, epoch: int, ned_m: Array, interpolated: bool) -> tuple[int, float] | None:
        """Take epoch ``epoch``'s NED (m); (start epoch, GT heading rad) of the window it ends."""
        self.ned[epoch] = ned_m
        self.ned.pop(epoch - self.span - 1, None)
        ok = not interpolated
        if self.spans is not None:
            motion, rejected = self.spans
            ok = ok and any(a <= epoch < b for a, b in motion)
            ok = ok and not any(a <= epoch < b for a, b in rejected)
        if not ok:
            self.seg_start = None
            return None
        if self.seg_start is None:
            self.seg_start = epoch
        k = epoch - self.span
        if k < self.seg_start or (k - self.seg_start) % self.stride:
            return None
        d_gt = self.ned[k + self.span][:2] - self.ned[k][:2]
        return k, float(np.mod(np.arctan2(d_gt[0], d_gt[1]), 2 * np.pi))


@dataclass
class _Tally:
    """What a run counts: messages, the filter's per-sample cost, window latencies, tracks."""

    keep_positions: bool
    messages: int = 0
    samples: int = 0
    sample_ns: int = 0
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    positions: dict[str, list[Array]] = field(default_factory=dict)
    starts: dict[str, list[int]] = field(default_factory=dict)


def _check_fields(path: Path, topic: str, msg: dict[str, Any]) -> None:
    """Raise InputFormatError naming the fields a message of ``topic`` lacks."""
    missing = [
        k for k in (_NED_FIELDS if topic == TOPIC_RTK_NED else SYNCED_IMU_CHANNELS) if k not in msg
    ]
    if missing:
        raise InputFormatError(path, None, f"{topic}: message without {', '.join(missing)}")


def _window_step(
    path: Path,
    i: str,
    nav: _ImuNavigator,
    due: tuple[int, float],
    ned_start: Array,
    log_time: int,
    predict: Callable[[Array], float],
    output: PoseStreamWriter,
    tally: _Tally,
) -> None:
    """Navigate IMU ``i``'s window ``due`` = (start epoch, GT heading) and write its messages."""
    k, gt_heading = due
    t_one = time.perf_counter_ns()
    try:
        d, psi = nav.window(k, gt_heading, predict)
    except ValueError as exc:
        raise InputFormatError(path, None, f"/imu/{i}: {exc}") from None
    east, north = float(nav.pos[0]), float(nav.pos[1])
    if nav.origin_ned is None:
        nav.origin_ned = ned_start.copy()
    o = nav.origin_ned
    output.position(i, log_time, np.array([north + o[0], east + o[1], o[2]]), psi)
    lat_us = (time.perf_counter_ns() - t_one) / 1e3
    body = {
        "window": nav.windows - 1,
        "start_epoch": k,
        "distance_m": d,
        "heading_rad": psi,
        "east_m": east,
        "north_m": north,
        "latency_us": lat_us,
    }
    output.add(output.win[i], log_time, json.dumps(body).encode())
    tally.latency.add(lat_us)
    if tally.keep_positions:
        tally.positions.setdefault(i, []).append(nav.pos.copy())
        tally.starts.setdefault(i, []).append(k)


def navigate(
    synced_path: Path,
    out: Path,
    predict: Callable[[Array], float],
    backend: str,
    cfg: NavigateConfig | None = None,
    keep_positions: bool = False,
) -> NavigateResult:
    """Run the streaming navigator over ``synced_path`` and write ``out`` atomically.

    Raises:
        InputFormatError: not a synced MCAP, or IMU samples missing for a window.
    """
    from mcap.writer import CompressionType, Writer

    cfg = cfg or NavigateConfig()
    t_start = time.perf_counter()
    synced_path = Path(synced_path)
    contents = read_mcap(synced_path)
    imu_topics, origin = _synced_inputs(synced_path, contents)
    settle = static_block(contents.metadata, cfg.eval.ins_static_s) is not None
    schedule = _Schedule(
        _usable_spans(contents.metadata), cfg.windows.stride_for("test"), cfg.windows.epochs
    )
    ids = [t[len(IMU_TOPIC_PREFIX) :] for t in imu_topics]
    navs = {i: _ImuNavigator(cfg, settle) for i in ids}
    tally = _Tally(keep_positions)
    started = False
    with atomic_output(Path(out)) as f:
        # Chunks of 256 KiB: the writer's buffer (and so the output's memory) stays that size.
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=OUTPUT_CHUNK_BYTES)
        w.start(profile="", library="morpinet-data navigate")
        output = PoseStreamWriter(w, ids, origin)
        for topic, log_time, msg in _messages(synced_path, {*imu_topics, TOPIC_RTK_NED}):
            tally.messages += 1
            _check_fields(synced_path, topic, msg)
            if topic != TOPIC_RTK_NED:
                a = time.perf_counter_ns()
                v = np.array([msg[k] for k in SYNCED_IMU_CHANNELS], dtype=np.float64)
                navs[topic[len(IMU_TOPIC_PREFIX) :]].sample(v[:3], v[3:])
                tally.sample_ns += time.perf_counter_ns() - a
                tally.samples += 1
                continue
            epoch = int(msg["epoch"])
            if not started:
                started = True
                output.add(output.tf, log_time, frame_transform(log_time))
            ned = np.array([msg["north_m"], msg["east_m"], msg["down_m"]], dtype=np.float64)
            due = schedule.at_epoch(epoch, ned, bool(msg["interpolated"]))
            if due is None:
                continue
            for i in ids:
                ned_start = schedule.ned[due[0]]
                _window_step(
                    synced_path, i, navs[i], due, ned_start, log_time, predict, output, tally
                )
        w.finish()  # type: ignore[no-untyped-call]
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return NavigateResult(
        windows={i: navs[i].windows for i in ids},
        positions_en_m={i: np.array(tally.positions.get(i, [])).reshape(-1, 2) for i in ids},
        start_epoch={i: np.array(tally.starts.get(i, []), dtype=np.int64) for i in ids},
        latency=tally.latency,
        sample_us_mean=tally.sample_ns / 1e3 / max(tally.samples, 1),
        peak_rss_mb=peak_kb / 1024,
        backend=backend,
        messages=tally.messages,
        seconds=time.perf_counter() - t_start,
    )
