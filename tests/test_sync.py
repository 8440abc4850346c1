"""Sync from raw files alone, checked against the publisher's slice of trajectory g.

Inputs: the real raw exports raw_imu_g_4/5 (embedded sample) and RTK logs rebuilt
from the real ned_g.npy with rebuild_rtk_track + write_nmea / write_pos /
write_greis into tmp_path, in variants (padding, a 1.5 s outage, a 2 s float span,
30 ppm clock drift applied to SampleTimeFine, GPST .pos, Javad GREIS .jps). The truth is computed here from the
files: the raw row where IMU_g_4.npy begins is the row of ned_g[0]'s epoch, which
the rebuilt log puts at RebuildConfig.t0_utc_ns.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from morpinet_data.core.frames import sensor_to_body
from morpinet_data.ingest.dot_csv import DotExport, column_name, read_dot_csv
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.mcap.raw import read_raw
from morpinet_data.mcap.synced import read_synced
from morpinet_data.scale.raw_ingest import write_raw_mcap
from morpinet_data.sync.align import SyncConfig, SyncError, synchronize, write_sync_result
from morpinet_data.synth.dot_csv import write_dot_csv
from morpinet_data.synth.simulate import RebuildConfig, rebuild_rtk_track

T0 = RebuildConfig().t0_utc_ns
TOLERANCE_SAMPLES = 6  # 50 ms, the bound (aim: 2)


@pytest.fixture(scope="module")
def exports(sample_dir) -> dict[str, DotExport]:
    return {i: read_dot_csv(sample_dir / f"raw_imu_g_{i}.csv.gz") for i in ("4", "5")}


@pytest.fixture(scope="module")
def truth(data_root, exports) -> dict[str, int]:
    """PacketCounter of the raw row where the publisher's IMU_g_<i>.npy begins."""
    out = {}
    for i, e in exports.items():
        pub = np.load(data_root / "dataset" / "syncdata" / "imu" / f"IMU_g_{i}.npy")
        acc = sensor_to_body(
            e.data.select("accel_x_mps2", "accel_y_mps2", "accel_z_mps2").to_numpy()
        )
        # The publisher's arrays are the CSV text parsed by a parser that is not
        # correctly rounded (errors up to ~1e-15 m/s^2); ours is exact. See _parse_equal.
        hit = np.flatnonzero(np.isclose(acc, pub[0, :3], rtol=0, atol=1e-13).all(axis=1))
        hit = [h for h in hit if _parse_equal(acc[h : h + 24], pub[:24, :3])]
        assert len(hit) == 1
        out[i] = int(e.data["packet_counter"][int(hit[0])])
    return out


def _parse_equal(a: np.ndarray, b: np.ndarray) -> bool:
    """The same decimal text: equal within the publisher's float-parsing error.

    Measured on g_4: |ours - published| <= 7.2e-15 (deg/s) and 1.8e-15 (m/s^2);
    the tolerance 1e-13 * max(1, |x|) is still 1e9 times finer than the IMU's
    resolution, so no other sample can match by chance.
    """
    return bool(np.all(np.abs(a - b) <= 1e-13 * np.maximum(1.0, np.abs(b))))


def _log(tmp: Path, ned: np.ndarray, cfg: RebuildConfig, kind: str = "nmea") -> Path:
    tr = rebuild_rtk_track(ned, cfg)
    if kind == "greis":
        return tr.write_greis(tmp / "rtk.jps")
    return (
        tr.write_nmea(tmp / "rtk.nmea") if kind == "nmea" else tr.write_pos(tmp / "rtk.pos", "GPST")
    )


def _drifted(tmp: Path, e: DotExport, ppm: float) -> DotExport:
    """The same export with its SampleTimeFine clock running ``ppm`` fast (rewritten CSV)."""
    frame = e.data.rename({column_name(h): h for h in e.headers}).select(e.headers)
    stf = frame["SampleTimeFine"].to_numpy().astype(np.int64)
    scaled = stf[0] + np.rint((stf - stf[0]) * (1 + ppm * 1e-6)).astype(np.int64)
    p = tmp / f"drift_{e.imu_id}.csv"
    write_dot_csv(p, frame.with_columns(pl.Series("SampleTimeFine", scaled % 2**32)))
    return read_dot_csv(p)


def _sync(tmp: Path, exports: list[DotExport], rtk: Path, cfg: SyncConfig | None = None):
    raw = tmp / "raw.mcap"
    write_raw_mcap(raw, "g", exports, read_rtk_log(rtk))
    rec = read_raw(raw)
    return rec, synchronize(rec, cfg)


def _landing(result, imu_id: str) -> int:
    """PacketCounter of the first sample of the epoch at T0 (ned_g[0])."""
    k = int(np.flatnonzero(result.epoch_ns == T0)[0])
    return int(result.imu[imu_id][0][12 * k])


VARIANTS = {
    "sample": (RebuildConfig(), "nmea", 0.0),
    "short_padding": (RebuildConfig(static_before_s=30, static_after_s=10, seed=3), "nmea", 0.0),
    "outage_1.5s": (RebuildConfig(outage=(12.0, 1.5)), "nmea", 0.0),
    "float_2s": (RebuildConfig(float_span=(20.0, 2.0)), "nmea", 0.0),
    "drift_30ppm": (RebuildConfig(), "nmea", 30.0),
    "gpst_pos": (RebuildConfig(seed=11), "pos", 0.0),
    "greis_jps": (RebuildConfig(seed=13), "greis", 0.0),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_epoch_of_ned_g0_lands_on_the_publishers_row(tmp_path, variant, exports, truth, ned_g):
    cfg, kind, ppm = VARIANTS[variant]
    ex = [exports["4"], exports["5"]]
    if ppm:
        ex = [_drifted(tmp_path, e, ppm) for e in ex]
    _, result = _sync(tmp_path, ex, _log(tmp_path, ned_g, cfg, kind))
    err4 = _landing(result, "4") - truth["4"]
    print(
        f"\n{variant}: IMU 4 lands {err4:+d} samples from the publisher's row; "
        f"lead l = {result.clocks['4'].lever_m:.3f} m, correlation {result.clocks['4'].correlation:.3f}"
    )
    assert abs(err4) <= TOLERANCE_SAMPLES
    if kind == "greis":  # the native receiver log: within 2 samples, as NMEA and .pos
        assert abs(err4) <= 2
    # IMU 5 is aligned by SampleTimeFine: 4 rows away from the publisher's row-based slice...
    err5 = _landing(result, "5") - truth["5"]
    assert err5 - err4 == 4
    # ...and the signals agree with SampleTimeFine, not with the publisher's rows.
    assert abs(result.report["inter_imu"]["5"]["lag_samples_vs_ref"]) < 0.5
    kinds = {s.kind for s in result.spans}
    assert {"static", "motion"} <= kinds
    if variant == "outage_1.5s":
        rej = [s for s in result.spans if "outage" in s.reason]
        assert [s.end_epoch - s.start_epoch for s in rej] == [15]
        assert result.interpolated.sum() == 15
    if variant == "float_2s":
        rej = [s for s in result.spans if "float" in s.reason]
        assert [s.end_epoch - s.start_epoch for s in rej] == [20]


def test_motion_samples_equal_the_published_slice(tmp_path, exports, truth, ned_g, data_root):
    rec, result = _sync(
        tmp_path, [exports["4"], exports["5"]], _log(tmp_path, ned_g, RebuildConfig())
    )
    out = tmp_path / "synced.mcap"
    write_sync_result(out, rec, result)
    synced = read_synced(out)
    for i in ("4", "5"):
        pub = np.load(data_root / "dataset" / "syncdata" / "imu" / f"IMU_g_{i}.npy")
        pub = np.column_stack([pub[:, :3], np.deg2rad(pub[:, 3:])])
        src = synced.source_index[i]
        motion = next(s for s in result.spans if s.kind == "motion")
        sel = np.zeros(src.size, bool)
        sel[12 * motion.start_epoch : 12 * motion.end_epoch] = True
        row = src - truth[i]
        sel &= (row >= 0) & (row < pub.shape[0])
        assert sel.sum() > 4000
        assert _parse_equal(synced.imu[i][sel], pub[row[sel]])
    assert synced.metadata["recording"]["contract"] == "synced"
    assert "sync_report" in synced.metadata
    # The NED track is the published one, about the motion-span origin (mm: rebuild precision).
    k0 = int(np.flatnonzero(synced.epoch_ns == T0)[0])
    m = ned_g.shape[0]
    track = synced.ned_m[k0 : k0 + m] - synced.ned_m[k0]
    assert np.abs(track[:, :2] - ned_g[:, :2]).max() < 0.005


def test_clock_model_is_reported(tmp_path, exports, ned_g):
    _, result = _sync(
        tmp_path, [exports["4"], exports["5"]], _log(tmp_path, ned_g, RebuildConfig())
    )
    c = result.clocks["4"]
    assert 0.03 < c.lever_m < 0.2  # the lead of course over heading
    assert c.lag_without_lead_ms > 60  # a plain yaw-rate fit lands well over 60 ms late
    assert c.correlation > 0.8 and c.confidence > 0.6
    assert not c.drift_observable and c.drift_ppm == 0.0  # 45 s of motion: drift not observable
    assert c.drift_blocks == 0 and c.drift_residual_ms is None
    assert result.report["imu_alignment"].startswith("shared SampleTimeFine")
    assert result.report["grid_policy"]["worst_misalignment_ms"]["4"] <= 8.34 / 2 + 0.01


def _crop(tmp: Path, e: DotExport, rows: slice, name: str, **kw) -> DotExport:
    frame = e.data.rename({column_name(h): h for h in e.headers}).select(e.headers)[rows]
    p = tmp / f"{name}_{e.imu_id}.csv"
    write_dot_csv(p, frame, **kw)
    return read_dot_csv(p)


def test_no_static_period_warns_and_still_syncs(tmp_path, exports, truth, ned_g):
    start = truth["4"] + 100  # the export begins while already moving, ends before it stops
    ex = [_crop(tmp_path, e, slice(start, truth["4"] + 4900), "moving") for e in exports.values()]
    _, result = _sync(tmp_path, ex, _log(tmp_path, ned_g, RebuildConfig()))
    assert any("no static period (" in w for w in result.report["warnings"])
    assert not [s for s in result.spans if s.kind == "static"]
    k = int(np.flatnonzero(result.epoch_ns == T0 + 1_000_000_000)[0])  # 1 s in: inside the export
    err = int(result.imu["4"][0][12 * k]) - (truth["4"] + 120)
    print(f"\nno static period: IMU 4 lands {err:+d} samples from the publisher's row")
    assert abs(err) <= TOLERANCE_SAMPLES


def test_no_motion_in_rtk_is_an_error(tmp_path, exports, ned_g):
    static = np.zeros_like(ned_g)
    with pytest.raises(SyncError, match="no motion in the RTK log"):
        _sync(tmp_path, [exports["4"]], _log(tmp_path, static, RebuildConfig()))


def test_no_motion_in_imu_is_an_error(tmp_path, exports, ned_g):
    ex = [_crop(tmp_path, exports["4"], slice(0, 8000), "still")]
    with pytest.raises(SyncError, match="imu 4: no motion at all"):
        _sync(tmp_path, ex, _log(tmp_path, ned_g, RebuildConfig()))


def test_rtk_from_another_day_is_refused(tmp_path, exports, ned_g):
    ex = [
        _crop(
            tmp_path,
            exports["4"],
            slice(None),
            "dated",
            preamble={"DeviceTag": "D4", "StartTime": "2023-01-05 10:00:00"},
        )
    ]
    with pytest.raises(SyncError, match="no RTK fixes in the IMU's time span"):
        _sync(tmp_path, ex, _log(tmp_path, ned_g, RebuildConfig()))


def test_imus_from_different_sessions(tmp_path, exports, ned_g):
    e5 = exports["5"]
    frame = e5.data.rename({column_name(h): h for h in e5.headers}).select(e5.headers)
    shifted = frame.with_columns((pl.col("SampleTimeFine") + 900_000_000) % 2**32)
    p = tmp_path / "other_5.csv"
    write_dot_csv(p, shifted)
    with pytest.raises(SyncError, match="IMUs from different sessions"):
        _sync(tmp_path, [exports["4"], read_dot_csv(p)], _log(tmp_path, ned_g, RebuildConfig()))


def test_wrong_trajectory_rtk_is_refused_unless_forced(tmp_path, exports, data_root):
    ned_d = np.load(data_root / "dataset" / "syncdata" / "rtk" / "ned_d.npy")
    log = _log(tmp_path, ned_d, RebuildConfig())
    with pytest.raises(SyncError, match="confidence"):
        _sync(tmp_path, [exports["4"]], log, SyncConfig(min_confidence=0.7))
    _, result = _sync(
        tmp_path, [exports["4"]], log, replace(SyncConfig(min_confidence=0.7), force=True)
    )
    assert result.clocks["4"].confidence < 0.7


def test_per_sensor_alignment_agrees_with_the_shared_clock(tmp_path, exports, truth, ned_g):
    """IMU 5 aligned from its own signals lands where SampleTimeFine puts it, not on the publisher's row."""
    log = _log(tmp_path, ned_g, RebuildConfig())
    _, result = _sync(tmp_path, [exports["4"], exports["5"]], log, SyncConfig(per_sensor=True))
    assert result.report["imu_alignment"].startswith("per sensor")
    err4 = _landing(result, "4") - truth["4"]
    err5 = _landing(result, "5") - truth["5"]
    assert abs(err4) <= TOLERANCE_SAMPLES and err5 - err4 == 4


def _long_raw(tmp: Path, copies: int, ppm: float) -> tuple[Path, float]:
    """The sample's g_4 export and RTK log repeated ``copies`` times (bench/growth.py),
    SampleTimeFine running ``ppm`` fast about its first sample, as a raw MCAP: (its
    path, the recording's minutes)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    import growth

    sample = Path(__file__).resolve().parents[1] / "data" / "sample"
    work = tmp / f"x{copies}_{ppm:+.0f}"
    dot, log, minutes = growth.long_recording(
        sample / "raw_imu_g_4.csv.gz", sample / "rtk_g.nmea.gz", copies, work, drift_ppm=ppm
    )
    raw = work / "raw.mcap"
    write_raw_mcap(raw, f"x{copies}", [read_dot_csv(dot, "4")], read_rtk_log(log))
    return raw, minutes


@pytest.mark.parametrize("ppm", [40.0, -25.0])
def test_clock_drift_of_a_long_recording_is_recovered(tmp_path, ppm):
    """12 min: the sample's g_4 export and RTK log repeated 4x (bench/growth.py), its
    SampleTimeFine running ``ppm`` fast; the clock model must give it back (-ppm: UTC
    runs slow against such a clock). The former two-halves fit gave -62 for +40."""
    raw, minutes = _long_raw(tmp_path, 4, ppm)
    clock = synchronize(read_raw(raw), SyncConfig()).clocks["4"]
    assert minutes > 12 and clock.drift_observable
    assert abs(clock.drift_ppm + ppm) < 3.0, clock.drift_ppm
    # one block per copy's motion, all on the fitted line
    assert clock.drift_blocks == 4 and clock.drift_residual_ms is not None
    assert clock.drift_residual_ms < 1.0


@pytest.mark.parametrize("ppm", [-190.0, 100.0])
def test_a_strongly_drifting_clock_of_a_49_min_recording_lands_every_sample(tmp_path, ppm):
    """16 copies (49 min), the clock ``ppm`` off: at the ends the offset is 0.3-0.5 s
    away from the middle's, so the whole motion's single-offset fit is a compromise.
    The truth is the 1x recording's clock (no drift) through the generator's stretch:
    a sample at device time t was recorded at unstretched t0 + (t - t0) / (1 + ppm).
    The former search (each block within ``drift_max_ppm`` of that compromise, and the
    compromise taken as the middle's offset) was 171 ms off for -190 and 31 ms for +100."""
    ref = synchronize(read_raw(_long_raw(tmp_path, 1, 0.0)[0])).clocks["4"]
    rec = read_raw(_long_raw(tmp_path, 16, ppm)[0])
    clock = synchronize(rec).clocks["4"]
    assert clock.drift_observable and clock.drift_blocks == 16  # one per copy's drive
    assert abs(clock.drift_ppm + ppm) < 3.0, clock.drift_ppm
    dev = rec.imus["4"].device_time_ns[::120]
    t0 = int(rec.imus["4"].device_time_ns[0])
    unstretched = t0 + np.rint((dev - t0) / (1.0 + ppm * 1e-6)).astype(np.int64)
    err_ms = (clock.to_utc_ns(dev) - ref.to_utc_ns(unstretched)) / 1e6
    assert np.abs(err_ms).max() < 4.0, (err_ms.min(), err_ms.max())  # half a 120 Hz sample
