"""One timeline per raw MCAP: the IMU device clock placed on a coarse UTC at ingest.

Real data: the embedded sample's exports (raw_imu_g_4/5, no StartTime in their
preamble, like every export of the public dataset) and its RTK log; StartTime
variants are the same exports with a preamble field added at test time
(``dataclasses.replace``), the value computed here from the files' own spans.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import replace

import numpy as np
import pytest

from morpinet_data.ingest.dot_csv import read_dot_csv
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.ingest.timeline import ImuClock, estimate_imu_timeline
from morpinet_data.mcap.raw import read_raw
from morpinet_data.mcap.reader import read_mcap
from morpinet_data.scale.raw_ingest import write_raw_mcap

FIVE_MIN_NS = 300 * 10**9


@pytest.fixture(scope="module")
def inputs(sample_dir):
    exports = [read_dot_csv(sample_dir / f"raw_imu_g_{i}.csv.gz") for i in ("4", "5")]
    return exports, read_rtk_log(sample_dir / "rtk_g.nmea.gz")


def _spans(exports, fixes):
    imu = [(int(e.data["device_time_ns"][0]), int(e.data["device_time_ns"][-1])) for e in exports]
    utc = fixes.data["utc_ns"]
    return imu, (int(utc[0]), int(utc[-1]))


def _local_start(export, utc_first_ns: int, zone_h: float) -> str:
    t = dt.datetime.fromtimestamp(utc_first_ns / 1e9, tz=dt.UTC) + dt.timedelta(hours=zone_h)
    return t.strftime("%Y-%m-%d %H:%M:%S")


def test_sample_raw_file_spans_its_recording(tmp_path, inputs):
    exports, fixes = inputs
    out = tmp_path / "g.mcap"
    write_raw_mcap(out, "g", exports, fixes)
    c = read_mcap(out)
    imu, (r0, r1) = _spans(exports, fixes)
    recording_ns = max(r1 - r0, *(b - a for a, b in imu))
    span = c.end_ns - c.start_ns
    assert span <= recording_ns + FIVE_MIN_NS
    # No StartTime in the public exports: the documented fallback, centred on the RTK span.
    meta = c.topics["/imu/4"][1]
    assert meta["log_time_method"] == "centred"
    assert "no StartTime" in meta["log_time_note"]
    # IMUs 4 and 5 share one device clock: one offset keeps their relative timing.
    assert meta["log_time_offset_ns"] == c.topics["/imu/5"][1]["log_time_offset_ns"]
    # The exact device time comes back from the file (sync reads it).
    raw = read_raw(out)
    for e in exports:
        assert np.array_equal(
            raw.imus[e.imu_id].device_time_ns, e.data["device_time_ns"].to_numpy()
        )
    print(f"raw sample span {span / 1e9:.2f} s, recording {recording_ns / 1e9:.2f} s")


@pytest.mark.parametrize("zone_h", [3.0, -5.0, 5.75])
def test_start_time_picks_the_zone_that_fits(inputs, zone_h):
    exports, fixes = inputs
    imu, (r0, r1) = _spans(exports, fixes)
    # The IMU's first sample placed 3 s after the RTK log's first fix, written as local time.
    first_utc = r0 + 3 * 10**9
    e4 = replace(exports[0], preamble={"StartTime": _local_start(exports[0], first_utc, zone_h)})
    clocks = [ImuClock("4", imu[0][0], imu[0][1], e4.preamble)]
    tl = estimate_imu_timeline(clocks, r0, r1)["4"]
    assert tl.method == "start_time"
    assert tl.zone_offset_s == round(zone_h * 3600)
    assert abs(imu[0][0] + tl.offset_ns - first_utc) < 10**9  # StartTime has 1 s resolution
    assert r0 <= imu[0][0] + tl.offset_ns and imu[0][1] + tl.offset_ns <= r1 + 10**9


def test_start_time_without_overlap_falls_back_to_centred(tmp_path, inputs):
    exports, fixes = inputs
    pre = {"StartTime": "2023-01-05 10:00:00"}  # another year: no zone overlaps the RTK log
    dated = [replace(e, preamble=pre) for e in exports]
    out = tmp_path / "g.mcap"
    write_raw_mcap(out, "g", dated, fixes)
    c = read_mcap(out)
    meta = c.topics["/imu/4"][1]
    assert meta["log_time_method"] == "centred"
    assert "no zone offset" in meta["log_time_note"]
    imu, (r0, r1) = _spans(exports, fixes)
    assert c.end_ns - c.start_ns <= max(r1 - r0, imu[0][1] - imu[0][0]) + FIVE_MIN_NS


def test_unreadable_start_time_is_said(inputs):
    exports, fixes = inputs
    imu, (r0, r1) = _spans(exports, fixes)
    tl = estimate_imu_timeline([ImuClock("4", *imu[0], {"StartTime": "yesterday"})], r0, r1)["4"]
    assert tl.method == "centred" and "unreadable DOT StartTime 'yesterday'" in tl.note
    mid_imu = (imu[0][0] + imu[0][1]) // 2 + tl.offset_ns
    assert abs(mid_imu - (r0 + r1) // 2) <= 1


def test_separate_device_clocks_get_separate_offsets(inputs):
    exports, fixes = inputs
    imu, (r0, r1) = _spans(exports, fixes)
    far = 10**13  # a second sensor whose clock starts 10^4 s later: another device clock
    clocks = [ImuClock("4", *imu[0], {}), ImuClock("9", imu[1][0] + far, imu[1][1] + far, {})]
    tl = estimate_imu_timeline(clocks, r0, r1)
    assert tl["4"].offset_ns - tl["9"].offset_ns == pytest.approx(far, abs=10**9)
