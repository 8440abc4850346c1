"""GREIS framing that text cannot fool, and one fix per epoch, on real receiver captures.

Built from the real captures of ``../shared/datasets/receiver-logs``: the Javad stream
greis-binary.jps (44 fixes, checked against gpsd's decoding in greis_truth.json) with
real NMEA sentences of trimble_rtk.nmea interleaved at message boundaries, as a receiver
logging both on one port writes them, and with epochs repeated or forged.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from morpinet_data.cli.app import app
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.ingest.rtk.greis import greis_checksum, read_greis
from morpinet_data.ingest.rtk.greis.framing import frame_messages
from morpinet_data.ingest.rtk.nmea import nmea_checksums

LOGS = Path(__file__).resolve().parents[3] / "shared" / "datasets" / "receiver-logs"
VALUES = ["utc_ns", "latitude_deg", "longitude_deg", "height_m", "quality_code", "satellites"]


@pytest.fixture(scope="module")
def jps() -> bytes:
    path = LOGS / "greis-binary.jps"
    if not path.is_file():
        pytest.skip(f"real receiver captures not found at {LOGS}")
    return path.read_bytes()


@pytest.fixture(scope="module")
def sentences() -> list[bytes]:
    """The real NMEA sentences of the Trimble capture, each with its CR LF."""
    path = LOGS / "trimble_rtk.nmea"
    if not path.is_file():
        pytest.skip(f"real receiver captures not found at {LOGS}")
    text = path.read_bytes()
    return [ln.rstrip(b"\r") + b"\r\n" for ln in text.split(b"\n") if ln.startswith(b"$")]


def _messages(raw: bytes) -> list[tuple[int, bytes, int]]:
    """(offset, id, total length) of every framed message of a real capture."""
    fr = frame_messages(np.frombuffer(raw, np.uint8), None)
    return [
        (s, raw[s : s + 2], 5 + n)
        for s, n in zip(fr.start.tolist(), fr.length.tolist(), strict=True)
    ]


def _interleave(raw: bytes, lines: list[bytes], every: int, phase: int) -> tuple[bytes, int]:
    """``raw`` with one NMEA sentence before every ``every``-th message (from ``phase``)."""
    out, prev, k = bytearray(), 0, 0
    for i, (start, _, _) in enumerate(_messages(raw)):
        if i % every == phase:
            out += raw[prev:start] + lines[k % len(lines)]
            prev, k = start, k + 1
    return bytes(out + raw[prev:]), k


def _truth(name: str) -> pl.DataFrame:
    rows = json.loads((LOGS / "greis_truth.json").read_text())[name]
    ms = np.array([np.datetime64(r["time"].rstrip("Z"), "ms") for r in rows])
    return pl.DataFrame(
        {
            "utc_ns": ms.astype("datetime64[ns]").astype(np.int64),
            "lat": [r["lat"] for r in rows],
            "lon": [r["lon"] for r in rows],
            "alt": [r["altHAE"] for r in rows],
        }
    )


def _sealed(message: bytes) -> bytes:
    """A binary message (header, body and a checksum byte) with its checksum set."""
    return message[:-1] + bytes([greis_checksum(message[:-1])])


@pytest.mark.parametrize(("every", "phase"), [(1, 0), (2, 0), (5, 2), (11, 1)])
def test_interleaved_nmea_is_skipped_text_and_every_fix_is_kept(
    tmp_path, jps, sentences, every, phase
):
    """Real NMEA between real messages: the same 44 fixes as gpsd decodes from the clean
    capture, every sentence counted as text (its bytes skipped), nothing framed out of
    the text's digits (longitudes like ``09345.0342`` read as id ``09``, length 0x345)."""
    clean = read_rtk_log(LOGS / "greis-binary.jps")
    mixed, inserted = _interleave(jps, sentences, every, phase)
    p = tmp_path / "mixed.jps"
    p.write_bytes(mixed)
    fixes = read_rtk_log(p)
    assert fixes.format == "greis"
    assert fixes.data.select(VALUES).equals(clean.data.select(VALUES))
    truth = _truth("greis-binary").join(fixes.data, on="utc_ns", how="inner")
    assert truth.height == 44 == fixes.data.height
    assert (truth["lat"] - truth["latitude_deg"]).abs().max() < 1e-8  # type: ignore[operator]
    assert (truth["lon"] - truth["longitude_deg"]).abs().max() < 1e-8  # type: ignore[operator]
    assert (truth["alt"] - truth["height_m"]).abs().max() < 1e-3  # type: ignore[operator]
    r = fixes.report
    assert r.lines_read == clean.report.lines_read  # the same messages, no more
    used = [sentences[k % len(sentences)] for k in range(inserted)]
    kinds: dict[str, int] = {}
    for line in used:
        address = line[1 : line.index(b",")].decode()
        kinds[address] = kinds.get(address, 0) + 1
    assert r.text_sentences == kinds
    assert r.skipped_bytes == sum(len(s.rstrip(b"\r\n")) for s in used)
    assert (r.bad_checksum, r.resync_gaps, r.first_gap_offset) == (0, 0, None)
    assert r.unknown_messages == {} and r.wrong_length == {}


def test_a_standard_id_with_a_length_it_cannot_have_is_never_decoded(tmp_path, jps):
    """A checked [PV] 18 bytes longer than its layout, put first in an epoch with another
    epoch's position: counted and skipped; the epoch keeps its own [PV]."""
    msgs = _messages(jps)
    pvs = [(o, n) for o, i, n in msgs if i == b"PV"]
    o10, (o30, n30) = pvs[10][0], pvs[30]
    body = jps[o30 + 5 : o30 + n30 - 1] + bytes(18)
    forged = _sealed(b"PV%03X" % (len(body) + 1) + body + b"\0")
    rt = max(o for o, i, _ in msgs if i == b"~~" and o < o10)  # the epoch's [~~]
    at = rt + next(n for o, _, n in msgs if o == rt)  # right after [~~]
    p = tmp_path / "forged.jps"
    p.write_bytes(jps[:at] + forged + jps[at:])
    fixes = read_rtk_log(p)
    clean = read_rtk_log(LOGS / "greis-binary.jps")
    assert fixes.data.select(VALUES).equals(clean.data.select(VALUES))
    r = fixes.report
    assert r.wrong_length == {"PV": 1} and r.unknown_messages == {}
    assert (r.bad_checksum, r.resync_gaps, r.skipped_bytes) == (0, 0, 0)


def _epoch(raw: bytes, k: int) -> tuple[int, int]:
    """Byte span of epoch ``k`` (its [~~] to the end of its [::] and separator)."""
    msgs = _messages(raw)
    rts = [o for o, i, _ in msgs if i == b"~~"]
    end = next(o + n for o, i, n in msgs if i == b"::" and o > rts[k])
    return rts[k], end + (raw[end : end + 2] == b"\r\n") * 2


def test_an_epoch_written_twice_alike_is_dropped_as_the_text_readers_drop_it(tmp_path, jps):
    a, b = _epoch(jps, 20)
    p = tmp_path / "twice.jps"
    p.write_bytes(jps[:b] + jps[a:b] + jps[b:])
    fixes = read_rtk_log(p)
    clean = read_rtk_log(LOGS / "greis-binary.jps")
    assert fixes.data.select(VALUES).equals(clean.data.select(VALUES))
    assert fixes.report.duplicate_epochs == 1
    warning = "dropped 1 repeated GREIS fix(s) (the same epoch written twice with identical values)"
    assert warning in fixes.report.warnings


def test_two_different_fixes_for_one_epoch_are_an_error_naming_both_offsets(
    tmp_path, jps, sample_dir
):
    """The epoch repeated with its [PV] x moved by 10 m: one error line naming the file
    and both [PV] offsets, as the NMEA and .pos readers name both lines."""
    a, b = _epoch(jps, 20)
    copy = bytearray(jps[a:b])
    pv = copy.index(b"PV02E")
    x = np.frombuffer(bytes(copy[pv + 5 : pv + 13]), "<f8")[0] + 10.0
    copy[pv + 5 : pv + 13] = np.float64(x).tobytes()
    copy[pv : pv + 51] = _sealed(bytes(copy[pv : pv + 51]))
    p = tmp_path / "conflict.jps"
    p.write_bytes(jps[:b] + bytes(copy) + jps[b:])
    first = a + jps[a:b].index(b"PV02E")
    expected = (
        f"{p}: byte {b + pv}: a second, different GREIS fix for the epoch of byte {first}; "
        "expected one fix per epoch"
    )
    with pytest.raises(InputFormatError) as err:
        read_rtk_log(p)
    assert str(err.value) == expected
    out = tmp_path / "o.mcap"
    imu = sample_dir / "raw_imu_g_4.csv.gz"
    r = CliRunner().invoke(app, ["ingest", "--imu", str(imu), "--rtk", str(p), "--out", str(out)])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 1 and lines == [f"error: {expected}"] and not out.exists()


def test_the_rule_is_the_nmea_readers_rule(tmp_path, sentences):
    """The same repeat and conflict in the Trimble capture: the same words, lines for bytes."""
    gga = [i for i, s in enumerate(sentences) if s[3:6] == b"GGA"]
    i = gga[30]
    p = tmp_path / "twice.nmea"
    p.write_bytes(b"".join([*sentences[: i + 1], sentences[i], *sentences[i + 1 :]]))
    fixes = read_rtk_log(p)
    warning = "dropped 1 repeated GGA fix(s) (the same epoch written twice with identical values)"
    assert warning in fixes.report.warnings
    fields = sentences[i][1 : sentences[i].index(b"*")].split(b",")
    fields[9] = b"%.3f" % (float(fields[9]) + 1.0)  # the altitude, 1 m higher
    body = b",".join(fields)
    moved = b"$" + body + b"*%02X\r\n" % nmea_checksums([body])[0]
    p.write_bytes(b"".join([*sentences[: i + 1], moved, *sentences[i + 1 :]]))
    with pytest.raises(InputFormatError, match=rf"twice.nmea:{i + 2}: a second, different GGA fix"):
        read_rtk_log(p)


def test_framing_of_real_captures_is_unchanged_by_the_known_id_rule():
    """Every message of the four real GREIS captures has a standard id and a plausible
    length: all are framed, no byte skipped."""
    for name in ("greis-binary", "greis-raw-2m", "greis-reset", "greis-test2"):
        raw = (LOGS / f"{name}.jps").read_bytes()
        if name == "greis-test2":  # gpsd's synthetic fixes lie 2,000 km up: no position
            with pytest.raises(InputFormatError, match="off the Earth's surface"):
                read_greis(LOGS / f"{name}.jps", raw)
            continue
        r = read_greis(LOGS / f"{name}.jps", raw).report
        assert (r.skipped_bytes, r.bad_checksum, r.resync_gaps) == (0, 0, 0), name
        assert r.unknown_messages == {} and r.wrong_length == {} and r.text_sentences == {}
