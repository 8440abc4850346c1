"""NMEA and RTKLIB .pos readers, on logs rebuilt from the real ned_g.npy track.

Logs are written into tmp_path with the project's writers (write_nmea, write_pos)
from rebuild_rtk_track(ned_g) around a fixed WGS84 origin.
"""

from __future__ import annotations

import datetime as dt
import gzip
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from morpinet_data.core.frames import geodetic_to_ned
from morpinet_data.core.timebase import NS_PER_S
from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.ingest.rtk import FixQuality, read_rtk_log
from morpinet_data.ingest.rtk.nmea import nmea_checksums
from morpinet_data.synth.nmea import write_nmea
from morpinet_data.synth.pos import write_pos
from morpinet_data.synth.simulate import RebuildConfig, rebuild_rtk_track


@pytest.fixture(scope="module")
def track(ned_g):
    return rebuild_rtk_track(
        ned_g, RebuildConfig(static_before_s=5, static_after_s=5, float_span=(10.0, 2.0))
    )


def _nmea(path: Path, tr, **kw) -> Path:
    return tr.write_nmea(path, **kw)


def test_nmea_round_trip_recovers_the_published_track_mm(tmp_path, track, ned_g):
    fixes = read_rtk_log(_nmea(tmp_path / "g.nmea", track))
    d = fixes.data
    assert fixes.format == "nmea" and "RMC" in fixes.time_source
    assert np.array_equal(d["utc_ns"].to_numpy(), track.utc_ns)
    ned = geodetic_to_ned(
        d["latitude_deg"].to_numpy(),
        d["longitude_deg"].to_numpy(),
        d["height_m"].to_numpy(),
        RebuildConfig().origin,
    )
    pub = (track.published_epoch >= 0) & (track.gga_quality == 4)  # the float span has noise
    # 8 decimals of minutes and 4 of height: well under a millimetre.
    assert np.abs(ned[pub] - ned_g[track.published_epoch[pub]]).max() < 1e-3
    q = d["quality"].to_numpy()
    assert set(q) == {FixQuality.FIXED.value, FixQuality.FLOAT.value}
    assert (q == "float").sum() == 20
    assert d["line"][0] == 1 and d["text"][0].startswith("$GNGGA")


@pytest.mark.parametrize("talker", ["GP", "GN", "GL", "GA"])
def test_any_talker(tmp_path, track, talker):
    fixes = read_rtk_log(_nmea(tmp_path / "t.nmea", track, talker=talker))
    assert fixes.data.height == track.utc_ns.size


def test_bad_checksums_are_counted_and_skipped(tmp_path, track):
    p = _nmea(tmp_path / "c.nmea", track)
    lines = p.read_bytes().decode().split("\r\n")
    lines[0] = lines[0][:-2] + ("00" if not lines[0].endswith("00") else "11")  # GGA epoch 0
    lines[4] = lines[4].replace(",4,", ",5,", 1)  # GGA epoch 2: content changed, checksum stale
    lines[6] = lines[6].split("*")[0]  # GGA epoch 3 without checksum
    p.write_bytes("\r\n".join(lines).encode())
    fixes = read_rtk_log(p)
    assert fixes.report.bad_checksum == 3
    assert fixes.data.height == track.utc_ns.size - 3


def test_gga_without_date_needs_date(tmp_path, track):
    p = _nmea(tmp_path / "n.nmea", track, with_rmc=False)
    with pytest.raises(InputFormatError, match="pass --date"):
        read_rtk_log(p)
    day = dt.datetime.fromtimestamp(int(track.utc_ns[0]) // NS_PER_S, tz=dt.UTC).date()
    fixes = read_rtk_log(p, date=day.isoformat())
    assert np.array_equal(fixes.data["utc_ns"].to_numpy(), track.utc_ns)


def test_midnight_roll_over(tmp_path, ned_g):
    midnight = int(dt.datetime(2024, 6, 2, tzinfo=dt.UTC).timestamp()) * NS_PER_S
    tr = rebuild_rtk_track(
        ned_g[:50],
        RebuildConfig(t0_utc_ns=midnight - 2 * NS_PER_S, static_before_s=0, static_after_s=0),
    )
    for with_rmc, date in ((True, None), (False, "2024-06-01")):
        fixes = read_rtk_log(_nmea(tmp_path / "m.nmea", tr, with_rmc=with_rmc), date=date)
        assert np.array_equal(fixes.data["utc_ns"].to_numpy(), tr.utc_ns)


def test_zda_dates_gga(tmp_path, track):
    p = _nmea(tmp_path / "z.nmea", track, with_rmc=False)
    t0 = int(track.utc_ns[0])
    day = dt.datetime.fromtimestamp(t0 // NS_PER_S, tz=dt.UTC)
    body = f"GPZDA,{day:%H%M%S}.00,{day:%d},{day:%m},{day:%Y},00,00"
    cs = int(nmea_checksums([body.encode()])[0])
    p.write_text(f"${body}*{cs:02X}\r\n" + p.read_text())
    fixes = read_rtk_log(p)
    assert "ZDA" in fixes.time_source
    assert np.array_equal(fixes.data["utc_ns"].to_numpy(), track.utc_ns)


def _zda_for(rmc: str, day: str | None = None) -> str:
    """The ZDA sentence of an RMC sentence's time and date (its day replaced by ``day``)."""
    f = rmc[1 : rmc.index("*")].split(",")
    d = f[9]
    body = f"GPZDA,{f[1]},{day or d[0:2]},{d[2:4]},20{d[4:6]},00,00"
    return f"${body}*{int(nmea_checksums([body.encode()])[0]):02X}"


def test_rmc_and_zda_date_one_log_together(tmp_path, track):
    # Every third RMC sentence replaced by the ZDA of its epoch: both kinds date the GGAs
    # (the nearest in the log), and a bad ZDA date among them is named at its line.
    written = _nmea(tmp_path / "rz.nmea", track).read_bytes().decode().split("\r\n")
    rmc = [i for i, ln in enumerate(written) if ln[3:6] == "RMC"]
    lines = list(written)
    for i in rmc[::3]:
        lines[i] = _zda_for(written[i])
    p = tmp_path / "mixed.nmea"
    p.write_text("\r\n".join(lines))
    fixes = read_rtk_log(p)
    assert "ZDA" in fixes.time_source
    assert np.array_equal(fixes.data["utc_ns"].to_numpy(), track.utc_ns)
    lines[rmc[30]] = _zda_for(written[rmc[30]], day="32")
    p.write_text("\r\n".join(lines))
    with pytest.raises(InputFormatError, match="ZDA date") as err:
        read_rtk_log(p)
    assert err.value.line == rmc[30] + 1


def test_no_fix_epochs_are_counted(tmp_path, track):
    q = track.gga_quality.copy()
    q[5] = 0
    p = tmp_path / "q.nmea"
    write_nmea(
        p,
        track.utc_ns,
        track.latitude_deg,
        track.longitude_deg,
        track.height_m,
        q,
        track.satellites,
    )
    lines = p.read_bytes().decode().split("\r\n")
    parts = lines[10].split(",")
    parts[2:6] = ["", "", "", ""]
    body = ",".join(parts).split("*")[0][1:]
    lines[10] = f"${body}*{int(nmea_checksums([body.encode()])[0]):02X}"
    p.write_bytes("\r\n".join(lines).encode())
    fixes = read_rtk_log(p)
    assert fixes.report.no_fix_epochs == 1
    assert fixes.data.height == track.utc_ns.size - 1


@pytest.mark.parametrize(
    ("system", "form"), [("GPST", "calendar"), ("UTC", "calendar"), ("GPST", "week_tow")]
)
def test_pos_time_systems_and_forms(tmp_path, track, system, form):
    p = tmp_path / "g.pos"
    q = np.where(track.gga_quality == 4, 1, 2)
    write_pos(
        p,
        track.utc_ns,
        track.latitude_deg,
        track.longitude_deg,
        track.height_m,
        q,
        track.satellites,
        time_system=system,
        time_form=form,
    )
    fixes = read_rtk_log(p)
    assert fixes.format == "rtklib_pos"
    assert ("18 s" in fixes.time_source) == (system == "GPST")
    assert np.array_equal(fixes.data["utc_ns"].to_numpy(), track.utc_ns)
    assert np.abs(fixes.data["latitude_deg"].to_numpy() - track.latitude_deg).max() < 1e-9
    assert (fixes.data["quality"].to_numpy() == "float").sum() == 20


def test_pos_gpst_is_18_s_ahead_of_utc(tmp_path, track):
    p = tmp_path / "g.pos"
    write_pos(
        p,
        track.utc_ns[:3],
        track.latitude_deg[:3],
        track.longitude_deg[:3],
        track.height_m[:3],
        np.ones(3, int),
        track.satellites[:3],
        time_system="GPST",
    )
    first = next(ln for ln in p.read_text().splitlines() if not ln.startswith("%"))
    stamp = dt.datetime.strptime(first[:23], "%Y/%m/%d %H:%M:%S.%f").replace(tzinfo=dt.UTC)
    assert int(stamp.timestamp()) * NS_PER_S - track.utc_ns[0] == 18 * NS_PER_S


def test_pos_ecef_is_refused(tmp_path):
    p = tmp_path / "x.pos"
    p.write_text(
        "%  GPST                      x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns\n"
        "2024/06/01 09:00:18.000   4433469.9   3112714.3   3375411.3   1  12\n"
    )
    with pytest.raises(InputFormatError, match="ECEF"):
        read_rtk_log(p)


def test_pos_bad_q_and_bad_field(tmp_path, track):
    p = tmp_path / "b.pos"
    write_pos(
        p,
        track.utc_ns[:5],
        track.latitude_deg[:5],
        track.longitude_deg[:5],
        track.height_m[:5],
        np.array([1, 1, 9, 1, 1]),
        track.satellites[:5],
    )
    with pytest.raises(InputFormatError, match=r"b.pos:6: Q=9"):
        read_rtk_log(p)
    text = p.read_text().replace("   9  ", "   1  ")
    lines = text.splitlines()
    lines[4] = lines[4].replace(lines[4].split()[2], "abc", 1)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFormatError, match=r"b.pos:5: unreadable field\(s\) latitude_deg"):
        read_rtk_log(p)


def test_pos_cut_off_inside_its_last_line(tmp_path, track):
    """A .pos file (the rebuilt track) cut inside its last solution line's position:
    that line is dropped with a warning; the same short line ended by a newline, or
    anywhere but last, stays an error naming it."""
    full = tmp_path / "g.pos"
    track.write_pos(full)
    text = full.read_text()
    lines = text.splitlines()
    last = lines[-1]
    cut = "\n".join(lines[:-1]) + "\n" + last[: last.index(".", 30) + 3]  # inside latitude
    p = tmp_path / "cut.pos"
    p.write_text(cut)
    fixes = read_rtk_log(p)
    assert fixes.data.height == track.utc_ns.size - 1
    assert fixes.report.warnings == [f"line {len(lines)}: truncated final line dropped"]
    p.write_text(cut + "\n")
    with pytest.raises(InputFormatError, match=rf"cut.pos:{len(lines)}: expected at least"):
        read_rtk_log(p)
    p.write_text("\n".join([*lines[:-2], last[:40], lines[-2]]))
    with pytest.raises(InputFormatError, match=rf"cut.pos:{len(lines) - 1}: expected at least"):
        read_rtk_log(p)


def test_gzip_and_unknown_format(tmp_path, track):
    p = _nmea(tmp_path / "g.nmea", track)
    gz = tmp_path / "g.nmea.gz"
    gz.write_bytes(gzip.compress(p.read_bytes()))
    assert read_rtk_log(gz).data.height == track.utc_ns.size
    junk = tmp_path / "j.txt"
    junk.write_text("hello\nworld\n")
    with pytest.raises(InputFormatError, match="not an RTK log"):
        read_rtk_log(junk)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_fuzzed_nmea_gives_a_domain_error_or_a_parse(tmp_path, ned_g, data):
    tr = rebuild_rtk_track(ned_g[:20], RebuildConfig(static_before_s=0, static_after_s=0))
    p = _nmea(tmp_path / "f.nmea", tr)
    raw = bytearray(p.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.sampled_from(b"0123456789,.*$-\r\nNSEWGA"))
    p.write_bytes(bytes(raw))
    try:
        fixes = read_rtk_log(p)
    except MorpinetError:
        return
    assert fixes.data["utc_ns"].is_sorted()
    assert fixes.data.height <= 20


@pytest.mark.parametrize("year", ["9999", "3000", "1900"])
def test_pos_date_outside_gnss_years_is_one_error(tmp_path, track, year):
    """A date beyond the ns range (year > 2262) once made polars panic in the reader;
    any year outside 1980..2200 is refused with the line, like any unreadable field."""
    p = tmp_path / "y.pos"
    write_pos(
        p,
        track.utc_ns[:5],
        track.latitude_deg[:5],
        track.longitude_deg[:5],
        track.height_m[:5],
        np.ones(5, dtype=int),
        track.satellites[:5],
    )
    lines = p.read_text().splitlines()
    lines[5] = year + lines[5][4:]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFormatError, match=r"y.pos:6: .*date"):
        read_rtk_log(p)
