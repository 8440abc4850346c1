"""Javad GREIS (.jps) reader, on logs rebuilt from the real ned_g.npy track.

Every log is written into tmp_path with the project's writer (write_greis, via
RebuiltTrack.write_greis) from rebuild_rtk_track(ned_g) around the fixed WGS84
origin, then mutated at test time (bytes inserted, cut, flipped, messages added or
removed) to build each damaged case. The checksum rule is also checked against a
header string written by real Javad software ("MF009JP010109F").
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from morpinet_data.cli.app import app
from morpinet_data.core.frames import geodetic_to_ned
from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.ingest.rtk.greis import (
    GreisIngestReport,
    greis_checksum,
    looks_like_greis,
    read_greis,
)
from morpinet_data.ingest.rtk.greis.framing import frame_messages
from morpinet_data.synth.simulate import RebuildConfig, rebuild_rtk_track

ORIGIN = RebuildConfig().origin


@pytest.fixture(scope="module")
def track(ned_g):
    return rebuild_rtk_track(
        ned_g, RebuildConfig(static_before_s=5, static_after_s=5, float_span=(10.0, 2.0))
    )


@pytest.fixture()
def jps(tmp_path, track) -> Path:
    return track.write_greis(tmp_path / "g.jps")


def _messages(raw: bytes) -> list[tuple[int, bytes, int]]:
    """(offset, id, total length) of every message of a clean log written by write_greis."""
    out, p = [], 0
    while p < len(raw):
        if raw[p] in b"\r\n":
            p += 1
            continue
        size = 5 + int(raw[p + 2 : p + 5], 16)
        out.append((p, raw[p : p + 2], size))
        p += size
    return out


def _with_checksum(msg: bytes) -> bytes:
    """A binary message (header + body without checksum) sealed with its checksum."""
    return msg + bytes([greis_checksum(msg)])


def test_checksum_matches_a_real_javad_header_and_the_writer(jps):
    # "MF009JP010109F" is the [MF] header of .jps files written by Javad tools: the last
    # two hex digits are the GREIS checksum of everything before them.
    assert greis_checksum(b"MF009JP01010") == 0x9F
    raw = jps.read_bytes()
    binary = [(o, i, n) for o, i, n in _messages(raw) if i not in (b"JP", b"MF")]
    assert len(binary) == 1 + 7 * 529  # [UO], then 7 messages per epoch
    for o, _, n in binary:
        assert greis_checksum(raw[o : o + n - 1]) == raw[o + n - 1]


def test_round_trip_recovers_the_published_track_mm(jps, track, ned_g):
    fixes = read_rtk_log(jps)
    d = fixes.data
    assert fixes.format == "greis" and fixes.height_ref == "ellipsoid"
    assert "[GT]" in fixes.time_source and "18 s from [UO]" in fixes.time_source
    assert np.array_equal(d["utc_ns"].to_numpy(), track.utc_ns)
    ned = geodetic_to_ned(
        d["latitude_deg"].to_numpy(),
        d["longitude_deg"].to_numpy(),
        d["height_m"].to_numpy(),
        ORIGIN,
    )
    pub = (track.published_epoch >= 0) & (track.gga_quality == 4)
    assert np.abs(ned[pub] - ned_g[track.published_epoch[pub]]).max() < 1e-3
    q = d["quality"].to_numpy()
    assert (q == "float").sum() == 20 and (q == "fixed").sum() == track.utc_ns.size - 20
    assert set(d["quality_code"].to_list()) == {3, 4}
    # [SG] sigmas: 1 cm horizontal RMS (fixed) -> 7.07 mm per axis, 2 cm vertical.
    fixed = q == "fixed"
    assert np.allclose(d["sigma_east_m"].to_numpy()[fixed], 0.01 / np.sqrt(2), rtol=1e-6)
    assert np.allclose(d["sigma_up_m"].to_numpy()[~fixed], 0.25, rtol=1e-6)
    assert np.allclose(d["hdop"].to_numpy(), 0.7, rtol=1e-6)
    raw = jps.read_bytes()
    offsets = d["offset"].to_numpy()
    assert all(raw[o : o + 2] == b"PV" for o in offsets[:50])
    assert d["text"][0] == f"[PV] @{offsets[0]} len 46 solType 4"
    r = fixes.report
    assert (r.bad_checksum, r.skipped_bytes, r.resync_gaps, r.truncated_final_message) == (
        0,
        0,
        0,
        None,
    )
    assert r.unknown_messages == {} and r.discontinuities == []
    assert r.leap_seconds["source"].startswith("[UO]")


def test_pg_only_and_no_sigma_messages(tmp_path, track):
    """Without [SG], sigmas come from the [PV] SEP; [PG] alone still gives the position."""
    p = track.write_greis(tmp_path / "a.jps", with_sg=False, with_dp=False)
    d = read_rtk_log(p).data
    sep = np.sqrt((0.01**2 + 0.02**2) / 3.0)  # what the writer stores as SEP / 1.5382
    fixed = d["quality"].to_numpy() == "fixed"
    assert np.allclose(d["sigma_north_m"].to_numpy()[fixed], sep, rtol=1e-5)
    assert np.isnan(d["hdop"].to_numpy()).all()
    raw = p.read_bytes()
    kept = b"".join(
        raw[o : o + n] + b"\n" for o, i, n in _messages(raw) if i != b"PV"
    )  # drop every [PV]: [PG] (radians) is used
    q = tmp_path / "pg.jps"
    q.write_bytes(kept)
    e = read_rtk_log(q).data
    assert e.height == track.utc_ns.size
    assert np.abs(e["latitude_deg"].to_numpy() - track.latitude_deg).max() < 1e-10
    assert np.abs(e["height_m"].to_numpy() - track.height_m).max() < 1e-6


def test_garbage_between_messages_is_skipped_and_counted(tmp_path, jps, track):
    raw = jps.read_bytes()
    msgs = _messages(raw)
    at = msgs[500][0]
    junk = raw[msgs[900][0] + 7 : msgs[900][0] + 7 + 37]  # bytes from inside real bodies
    junk = junk.replace(b"\n", b"x").replace(b"\r", b"x")
    p = tmp_path / "junk.jps"
    p.write_bytes(raw[:at] + junk + raw[at:])
    fixes = read_rtk_log(p)
    r = fixes.report
    assert fixes.data.height == track.utc_ns.size
    assert r.skipped_bytes == len(junk) and r.resync_gaps == 1 and r.first_gap_offset == at
    assert r.bad_checksum == 0


def test_flipped_byte_costs_one_message(tmp_path, jps, track):
    raw = bytearray(jps.read_bytes())
    pvs = [(o, n) for o, i, n in _messages(bytes(raw)) if i == b"PV"]
    o = pvs[100][0]
    raw[o + 12] ^= 0x10  # inside x: the checksum no longer matches
    o2, n2 = pvs[200]
    raw[o2 + n2 - 1] ^= 0xFF  # the checksum byte itself
    p = tmp_path / "flip.jps"
    p.write_bytes(bytes(raw))
    fixes = read_rtk_log(p)
    r = fixes.report
    assert r.bad_checksum == 2 and r.bad_checksum_offsets == [o, o2]
    assert r.skipped_bytes == 0 and r.resync_gaps == 0
    # The two epochs keep their fix from [PG] (same position, within float32 sigma).
    d = fixes.data
    assert d.height == track.utc_ns.size
    assert d["text"][100].startswith("[PG]") and d["text"][200].startswith("[PG]")
    assert np.abs(d["latitude_deg"].to_numpy() - track.latitude_deg).max() < 1e-10
    # Without [PG] in the log the two epochs are lost, nothing else.
    q = tmp_path / "nopg.jps"
    track.write_greis(q, with_pg=False)
    raw = bytearray(q.read_bytes())
    pvs = [(o, n) for o, i, n in _messages(bytes(raw)) if i == b"PV"]
    raw[pvs[100][0] + 12] ^= 0x10
    raw[pvs[200][0] + pvs[200][1] - 1] ^= 0xFF
    q.write_bytes(bytes(raw))
    fixes = read_rtk_log(q)
    assert fixes.report.bad_checksum == 2
    lost = set(track.utc_ns.tolist()) - set(fixes.data["utc_ns"].to_list())
    assert lost == {int(track.utc_ns[100]), int(track.utc_ns[200])}


def test_corrupt_length_field_resynchronises(tmp_path, jps, track):
    raw = bytearray(jps.read_bytes())
    pvs = [(o, n) for o, i, n in _messages(bytes(raw)) if i == b"PV"]
    o, n = pvs[300]
    raw[o + 3] = ord("F")  # length 0x02E -> 0x0FE: runs over the next messages
    p = tmp_path / "len.jps"
    p.write_bytes(bytes(raw))
    fixes = read_rtk_log(p)
    r = fixes.report
    assert (r.resync_gaps, r.first_gap_offset, r.skipped_bytes) == (1, o, n)
    assert fixes.data.height == track.utc_ns.size  # the next message, [PG], gives the fix
    assert fixes.data["text"][300].startswith("[PG]")


def test_truncated_final_message(tmp_path, jps, track):
    raw = jps.read_bytes()
    last_pv = [o for o, i, _ in _messages(raw) if i == b"PV"][-1]
    p = tmp_path / "cut.jps"
    p.write_bytes(raw[: last_pv + 20])
    fixes = read_rtk_log(p)
    assert fixes.report.truncated_final_message == last_pv
    assert fixes.data.height == track.utc_ns.size - 1
    p.write_bytes(raw[: last_pv + 3])  # cut inside the 5 header bytes
    assert read_rtk_log(p).report.truncated_final_message == last_pv


def test_unknown_and_text_messages_interleave(tmp_path, jps, track):
    raw = jps.read_bytes()
    msgs = _messages(raw)
    unknown = _with_checksum(b"Zz004" + b"abc")
    body = b'rcv/ver/main="3.7.2 Oct,11,2017",@'
    pm = b"PM%03X" % (len(body) + 2) + body
    pm += b"%02X" % greis_checksum(pm)
    nmea = (
        b"$GPGGA,090000.00,3206.79800000,N,03448.26400000,E,4,14,0.7,40.0,M,0.0,M,1.0,0001*5C\r\n"
    )
    at1, at2 = msgs[40][0], msgs[41][0]
    p = tmp_path / "mix.jps"
    p.write_bytes(raw[:at1] + unknown + b"\r\n" + pm + b"\n" + raw[at1:at2] + nmea + raw[at2:])
    fixes = read_rtk_log(p)
    r = fixes.report
    assert fixes.data.height == track.utc_ns.size
    assert r.unknown_messages == {"Zz": 1}
    assert r.skipped_bytes == len(nmea.strip()) and r.bad_checksum == 0


def test_no_position_is_one_error_with_byte_offset(tmp_path, jps):
    raw = jps.read_bytes()
    msgs = _messages(raw)
    out = bytearray()
    for o, i, n in msgs:
        m = bytearray(raw[o : o + n])
        if i in (b"PV", b"PG", b"SG", b"DP"):
            m[n - 2] = 0  # solution type 0: no solution
            m[n - 1] = greis_checksum(bytes(m[: n - 1]))
        out += m + b"\n"
    p = tmp_path / "nofix.jps"
    p.write_bytes(bytes(out))
    first_pv = next(o for o, i, _ in _messages(bytes(out)) if i == b"PV")
    with pytest.raises(
        InputFormatError, match=rf"nofix.jps: byte {first_pv}: no position in the log"
    ):
        read_rtk_log(p)
    no_pv = b"".join(raw[o : o + n] + b"\n" for o, i, n in msgs if i not in (b"PV", b"PG"))
    p.write_bytes(no_pv)
    with pytest.raises(InputFormatError, match=r"nofix.jps: byte 0: no \[PV\] or \[PG\]"):
        read_rtk_log(p)


def test_cli_no_position_is_one_line_and_no_file(tmp_path, jps, sample_dir):
    raw = jps.read_bytes()
    p = tmp_path / "empty.jps"
    p.write_bytes(
        b"".join(raw[o : o + n] + b"\n" for o, i, n in _messages(raw) if i != b"PV" and i != b"PG")
    )
    out = tmp_path / "o.mcap"
    r = CliRunner().invoke(
        app,
        [
            "ingest",
            "--imu",
            str(sample_dir / "raw_imu_g_4.csv.gz"),
            "--rtk",
            str(p),
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {p}: byte 0: no [PV] or [PG]")
    assert not out.exists()


def test_gzip_and_detection_by_content(tmp_path, jps, track):
    gz = tmp_path / "log.bin"  # no telling name: the content decides
    gz.write_bytes(gzip.compress(jps.read_bytes()))
    fixes = read_rtk_log(gz)
    assert fixes.format == "greis" and fixes.data.height == track.utc_ns.size
    assert looks_like_greis(jps.read_bytes())
    assert not looks_like_greis(track.write_nmea(tmp_path / "g.nmea").read_bytes())
    assert read_rtk_log(tmp_path / "g.nmea").format == "nmea"


def test_framing_for_the_sniff_is_the_framing_of_the_read(tmp_path, jps, track):
    """``looks_like_greis`` frames without accounting the gaps: the same messages as
    the reader's framing, on a clean log, a damaged one and an NMEA head."""
    raw = bytearray(jps.read_bytes())
    msgs = _messages(bytes(raw))
    raw[msgs[40][0] + 12] ^= 0x10  # a failed check
    damaged = bytes(raw[: msgs[60][0]]) + b"garbage!" + bytes(raw[msgs[60][0] :])
    nmea = track.write_nmea(tmp_path / "g.nmea").read_bytes()
    skipped = []
    for data in (jps.read_bytes(), damaged, damaged[:16384], nmea[:16384]):
        d = np.frombuffer(data, dtype=np.uint8)
        report = GreisIngestReport()
        with_report, without = frame_messages(d, report), frame_messages(d, None)
        for name in ("start", "length", "code"):
            assert np.array_equal(getattr(with_report, name), getattr(without, name)), name
        skipped.append(report.skipped_bytes)
    # (16 KiB end inside a message: its bytes are skipped too)
    assert skipped[0] == 0 and skipped[1] == len(b"garbage!") <= skipped[2]
    assert skipped[3] > 0  # an NMEA head is no message: all skipped


def test_leap_table_fallback_and_10_bit_weeks(tmp_path, track):
    p = track.write_greis(tmp_path / "old.jps", with_uo=False, week_modulo_1024=True)
    fixes = read_rtk_log(p)
    assert np.array_equal(fixes.data["utc_ns"].to_numpy(), track.utc_ns)
    assert "project's leap table" in fixes.time_source and "modulo 1024" in fixes.time_source
    assert fixes.report.leap_seconds["source"].startswith("the project's leap-second table")
    assert any("no [UO]" in w for w in fixes.report.warnings)


def test_receiver_reset_keeps_both_sides_and_reports_it(tmp_path, jps, track):
    """A restart mid-log: 15 s without epochs, a reply [RE] and a new [JP]/[MF] header."""
    raw = jps.read_bytes()
    msgs = _messages(raw)
    rts = [o for o, i, _ in msgs if i == b"~~"]
    a, b = rts[200], rts[350]
    header = raw[: rts[0]]
    reply = b"RE00A%DM%reset\n"
    p = tmp_path / "reset.jps"
    p.write_bytes(raw[:a] + reply + header + raw[b:])
    fixes = read_rtk_log(p)
    t = fixes.data["utc_ns"].to_numpy()
    assert np.array_equal(t, np.concatenate([track.utc_ns[:200], track.utc_ns[350:]]))
    kinds = [x["kind"] for x in fixes.report.discontinuities]
    assert kinds == ["time gap", "restarted log ([JP])", "receiver reply [RE]"]
    gap = fixes.report.discontinuities[0]
    assert gap["jump_s"] == pytest.approx(15.1) and gap["byte_offset"] > a
    assert fixes.report.discontinuities[2]["text"] == "%DM%reset"
    assert fixes.report.skipped_bytes == 0


def test_receiver_time_dates_epochs_without_gps_time(tmp_path, jps, track):
    raw = jps.read_bytes()
    msgs = _messages(raw)
    gts = {o for o, i, _ in msgs if i == b"GT"}
    keep_first = sorted(gts)[:5]
    p = tmp_path / "rt.jps"
    p.write_bytes(
        b"".join(raw[o : o + n] + b"\n" for o, i, n in msgs if i != b"GT" or o in keep_first)
    )
    fixes = read_rtk_log(p)
    assert np.array_equal(fixes.data["utc_ns"].to_numpy(), track.utc_ns)
    assert "[~~] receiver time" in fixes.time_source


def test_raw_mcap_status_offsets(tmp_path, jps, sample_dir):
    import jsonschema
    from mcap.reader import make_reader

    from morpinet_data.ingest.dot_csv import read_dot_csv
    from morpinet_data.scale.raw_ingest import write_raw_mcap

    fixes = read_rtk_log(jps)
    out = tmp_path / "g.mcap"
    write_raw_mcap(out, "g", [read_dot_csv(sample_dir / "raw_imu_g_4.csv.gz")], fixes)
    schema = json.loads(
        (Path(__file__).parents[2] / "schemas" / "morpinet.RtkStatus.json").read_text()
    )
    with out.open("rb") as f:
        status = [
            (m.log_time, json.loads(m.data))
            for _, c, m in make_reader(f).iter_messages(topics=["/rtk/status"])
        ]
    assert [t for t, _ in status] == fixes.data["utc_ns"].to_list()
    raw = jps.read_bytes()
    for _, s in status[:200]:
        jsonschema.validate(s, schema)
        assert raw[s["source_offset"] : s["source_offset"] + 2] == b"PV"
    assert status[0][1]["quality_code"] == 4 and status[0][1]["hdop"] == pytest.approx(0.7)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_fuzzed_greis_gives_a_domain_error_or_a_parse(tmp_path, ned_g, data):
    """Random byte changes: a domain error, or fixes that are written epochs at their time.

    The 8-bit checksum always catches one changed byte in a message, but two can cancel
    (1 in 256), so at most one wrong fix per two changed bytes may pass.
    """
    tr = rebuild_rtk_track(ned_g[:20], RebuildConfig(static_before_s=0, static_after_s=0))
    p = tr.write_greis(tmp_path / "f.jps")
    base = p.read_bytes()
    raw = bytearray(base)
    for _ in range(data.draw(st.integers(1, 12))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    changed = sum(a != b for a, b in zip(raw, base, strict=True))
    try:
        fixes = read_greis(p, bytes(raw))
    except MorpinetError:
        return
    t = fixes.data["utc_ns"].to_numpy()
    assert np.all(np.diff(t) > 0) and fixes.data.height <= 20
    k = np.searchsorted(tr.utc_ns, t).clip(0, 19)
    good = np.isin(t, tr.utc_ns)
    good &= np.abs(fixes.data["latitude_deg"].to_numpy() - tr.latitude_deg[k]) < 1e-9
    assert 2 * int((~good).sum()) <= changed


def test_receiver_date_dates_a_log_without_gps_time(tmp_path, jps, track):
    """[~~] receiver time (GPS scale, [RD] base 0) on the [RD] date when no [GT] exists."""
    import struct

    raw = jps.read_bytes()
    rd = _with_checksum(b"RD006" + struct.pack("<HBBB", 2024, 6, 1, 0))
    out = bytearray()
    for o, i, n in _messages(raw):
        if i == b"GT":
            out += rd + b"\n"  # the date where the GPS time was
        else:
            out += raw[o : o + n] + b"\n"
    p = tmp_path / "rd.jps"
    p.write_bytes(bytes(out))
    fixes = read_rtk_log(p)
    assert np.array_equal(fixes.data["utc_ns"].to_numpy(), track.utc_ns)
    assert "[~~] receiver time" in fixes.time_source
