"""DOT CSV reader on the real exports, on variants written from real rows, and on bad input.

Variant files are derived from the first 600 measurement rows of raw_imu_g_4.csv
(embedded sample) and written into tmp_path with ``write_dot_csv``.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.ingest.dot_csv import (
    column_name,
    imu_id_from_path,
    read_dot_csv,
)
from morpinet_data.ingest.dot_csv_rows import _has_blank_line
from morpinet_data.synth.dot_csv import write_dot_csv

APP_PREAMBLE = {
    "DeviceTag": "DOT_4",
    "FirmwareVersion": "2.4.0",
    "AppVersion": "2023.6.0",
    "SyncStatus": "Synced",
    "OutputRate": "120Hz",
    "FilterProfile": "General",
    "Measurement Mode": "Custom Mode 5",
    "StartTime": "2024-06-01 11:58:44",
}


def test_real_export_g4(raw_csv):
    e = read_dot_csv(raw_csv["4"])
    assert e.imu_id == "4"
    n_lines = raw_csv["4"].read_bytes().count(b"\n")
    assert e.report.rows_read == n_lines - 2  # sep line and header
    assert e.report.dropped_startup_zero == 1
    assert e.report.rows_kept == e.report.rows_read - 1
    assert e.report.gaps == []
    assert e.data["line"][0] == 4  # line 3 is the all-zero start-up row
    assert np.all(np.diff(e.data["device_time_ns"].to_numpy()) == 8_333_000)
    assert e.nominal_period_us == pytest.approx(8333, abs=1)
    # Values are exactly the file's decimal text, parsed as float64.
    first = raw_csv["4"].read_text().splitlines()[3].split(",")
    assert e.data["accel_x_mps2"][0] == float(first[5])
    assert e.data["gyro_z_dps"][0] == float(first[10])


def test_gzip_is_read_transparently(raw_csv, export_g4):
    plain = read_dot_csv(raw_csv["4"])
    assert plain.data.equals(export_g4.data)


def test_imu_ids_from_names():
    assert imu_id_from_path(Path("raw_imu_g_4.csv")) == "4"
    assert imu_id_from_path(Path("x/raw_imu_g_12.csv.gz")) == "12"
    with pytest.raises(MorpinetError, match="ID=PATH"):
        imu_id_from_path(Path("imu.csv"))


def test_column_names_carry_units():
    assert column_name("Acc_X") == "accel_x_mps2"
    assert column_name("Gyr_Z") == "gyro_z_dps"
    assert column_name("FreeAcc_E") == "free_accel_e_mps2"
    assert column_name("dv[2]") == "dv_y_mps"
    assert column_name("Quat_W") == "quat_w"
    assert column_name("Mag_Y") == "mag_y_au"
    assert column_name("SampleTimeFine") == "sample_time_fine_us"


@pytest.mark.parametrize("sep_line", [True, False])
@pytest.mark.parametrize("row_separator", [", ", ","])
@pytest.mark.parametrize("trailing_comma", [True, False])
@pytest.mark.parametrize("preamble", [None, APP_PREAMBLE])
def test_layout_variants_parse_identically(
    tmp_path, dot_rows, sep_line, row_separator, trailing_comma, preamble
):
    p = tmp_path / "v_4.csv"
    write_dot_csv(
        p,
        dot_rows,
        preamble=preamble,
        sep_line=sep_line,
        row_separator=row_separator,
        trailing_comma=trailing_comma,
        pad_preamble=3,
    )
    e = read_dot_csv(p)
    assert e.report.rows_kept == dot_rows.height
    assert np.array_equal(e.data["accel_y_mps2"].to_numpy(), dot_rows["Acc_Y"].to_numpy())
    if preamble:
        assert e.preamble["DeviceTag"] == "DOT_4"
        assert e.sync_status == "Synced"
        assert e.preamble["Measurement Mode"] == "Custom Mode 5"


def test_sdk_columns_and_label(tmp_path, dot_rows):
    n = dot_rows.height
    rng = np.random.default_rng(0)
    extra = pl.DataFrame(
        {
            "Label": ["walk"] * n,
            **{f"Quat_{a}": rng.normal(size=n) for a in "WXYZ"},
            **{f"FreeAcc_{a}": rng.normal(size=n) for a in "ENU"},
            **{f"dv[{i}]": rng.normal(size=n) for i in (1, 2, 3)},
            **{f"Mag_{a}": rng.normal(size=n) for a in "XYZ"},
            "Status": np.zeros(n, dtype=np.int64),
            "ClipCountAcc": np.zeros(n, dtype=np.int64),
        }
    )
    frame = pl.concat([extra.select("Label"), dot_rows, extra.drop("Label")], how="horizontal")
    p = tmp_path / "sdk_4.csv"
    write_dot_csv(p, frame, preamble={"DeviceTag": "D4"})
    e = read_dot_csv(p)
    assert e.data["label"][0] == "walk"
    for name in (
        "quat_w",
        "free_accel_u_mps2",
        "dv_z_mps",
        "mag_x_au",
        "status",
        "clip_count_accel",
    ):
        assert name in e.data.columns
    assert np.array_equal(e.data["dv_x_mps"].to_numpy(), frame["dv[1]"].to_numpy())


def test_missing_acc_gyr_names_found_columns(tmp_path, dot_rows):
    p = tmp_path / "x_1.csv"
    write_dot_csv(p, dot_rows.drop("Gyr_X", "Gyr_Y", "Gyr_Z"))
    with pytest.raises(
        InputFormatError,
        match=r"x_1.csv:2: missing required column\(s\) Gyr_X, Gyr_Y, Gyr_Z; found: PacketCounter",
    ):
        read_dot_csv(p)


def _write(tmp_path: Path, dot_rows: pl.DataFrame) -> tuple[Path, list[str]]:
    p = tmp_path / "r_4.csv"
    write_dot_csv(p, dot_rows)
    return p, p.read_text().split("\n")


def test_non_numeric_field_names_file_line_and_field(tmp_path, dot_rows):
    p, lines = _write(tmp_path, dot_rows)
    parts = lines[9].split(", ")
    parts[6] = "abc"
    lines[9] = ", ".join(parts)
    p.write_text("\n".join(lines))
    with pytest.raises(InputFormatError, match=r"r_4.csv:10: non-numeric field\(s\) Acc_Y='abc'"):
        read_dot_csv(p)


def test_wrong_field_count_is_an_error(tmp_path, dot_rows):
    p, lines = _write(tmp_path, dot_rows)
    lines[20] = lines[20].replace(", ", ", 1.0, ", 1)
    p.write_text("\n".join(lines))
    with pytest.raises(InputFormatError, match=r"r_4.csv:21: expected 11 fields .* found 12"):
        read_dot_csv(p)


def test_blank_line_inside_data_is_an_error(tmp_path, dot_rows):
    p, lines = _write(tmp_path, dot_rows)
    lines.insert(30, "")
    p.write_text("\n".join(lines))
    with pytest.raises(InputFormatError, match=r"r_4.csv:31: expected 11 fields"):
        read_dot_csv(p)


def test_blank_line_search_matches_bytes_find_at_every_block_edge(raw_csv):
    """``_has_blank_line`` compares in blocks: a blank line on either side of each edge,
    or across one, is found, exactly as ``b"\\n\\n" in`` the span finds it."""
    raw = raw_csv["4"].read_bytes()[:700]  # the real export's preamble and first rows
    block = 64
    for start, end in [(0, len(raw)), (7, len(raw) - 5), (100, 101), (100, 100)]:
        assert _has_blank_line(raw, start, end, block) is (b"\n\n" in raw[start:end])
    for i in range(1, len(raw) - 1):  # a newline inserted before byte i
        variant = raw[:i] + b"\n" + raw[i:]
        for start, end in [(0, len(variant)), (i, len(variant)), (0, i + 1), (i - 1, i + 1)]:
            got = _has_blank_line(variant, start, end, block)
            assert got is (b"\n\n" in variant[start:end]), (i, start, end)


def test_blank_line_past_the_first_block_of_a_whole_export_is_an_error(tmp_path, raw_csv):
    raw = raw_csv["4"].read_bytes()
    at = raw.index(b"\n", 1 << 18) + 1  # the first line that starts after 256 KiB
    p = tmp_path / "r_4.csv"
    p.write_bytes(raw[:at] + b"\n" + raw[at:])
    line = raw[:at].count(b"\n") + 1
    with pytest.raises(InputFormatError, match=rf"r_4.csv:{line}: expected 11 fields"):
        read_dot_csv(p)


@pytest.mark.parametrize(("sep", "name"), [(";", "semicolons"), ("\t", "tabs")])
def test_export_saved_with_another_separator_is_named(tmp_path, dot_rows, sep, name):
    """A spreadsheet re-save in a semicolon locale (or a tab export) of the real rows."""
    p, lines = _write(tmp_path, dot_rows)
    header = next(i for i, ln in enumerate(lines) if ln.startswith("PacketCounter"))
    text = "\n".join(ln.replace(", ", sep).replace(",", sep) for ln in lines)
    p.write_text(text)  # (its "sep=," line becomes "sep=;" too)
    with pytest.raises(InputFormatError, match=rf"r_4.csv:{header + 1}: .* separated by {name}"):
        read_dot_csv(p)


def test_truncated_final_line_is_dropped_and_counted(tmp_path, dot_rows):
    p, _ = _write(tmp_path, dot_rows)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) - 40])  # cut the last row mid-number
    e = read_dot_csv(p)
    assert e.report.dropped_truncated_final == 1
    assert e.report.rows_kept == dot_rows.height - 1
    assert "truncated" in e.report.warnings[0]


def test_truncated_final_line_in_gzip(tmp_path, dot_rows):
    p, _ = _write(tmp_path, dot_rows)
    data = p.read_bytes()
    gz = tmp_path / "r_4.csv.gz"
    gz.write_bytes(gzip.compress(data[: len(data) - 7]))
    e = read_dot_csv(gz)
    assert e.report.dropped_truncated_final == 1


def test_packet_gap_is_reported_not_filled(tmp_path, dot_rows):
    p = tmp_path / "g_4.csv"
    write_dot_csv(p, pl.concat([dot_rows[:100], dot_rows[103:]]))
    e = read_dot_csv(p)
    assert e.report.rows_kept == dot_rows.height - 3
    [gap] = e.report.gaps
    assert gap.missing == 3
    assert gap.after_packet == dot_rows["PacketCounter"][99]
    assert gap.line == 103  # 1-based: sep, header, then 100 rows before it


def test_sample_time_fine_wrap_is_unwrapped(tmp_path, dot_rows):
    shifted = dot_rows.with_columns(
        (pl.col("SampleTimeFine") - dot_rows["SampleTimeFine"][300] + 2**32 - 4000) % 2**32
    )
    p = tmp_path / "w_4.csv"
    write_dot_csv(p, shifted)
    e = read_dot_csv(p)
    assert np.all(np.diff(e.data["device_time_ns"].to_numpy()) == 8_333_000)
    assert e.report.gaps == []


def test_exact_duplicate_rows_are_dropped_as_a_recorded_repair(tmp_path, dot_rows):
    p = tmp_path / "d_4.csv"
    write_dot_csv(p, pl.concat([dot_rows[:50], dot_rows[49:52], dot_rows[52:]]))
    e = read_dot_csv(p)
    assert e.report.dropped_duplicates == 1
    assert e.report.rows_kept == dot_rows.height
    assert "duplicate" in e.report.repairs[0]


def test_conflicting_duplicate_packet_is_an_error(tmp_path, dot_rows):
    bad = dot_rows[50:51].with_columns(pl.col("Acc_X") + 1.0)
    p = tmp_path / "c_4.csv"
    write_dot_csv(p, pl.concat([dot_rows[:51], bad, dot_rows[51:]]))
    with pytest.raises(InputFormatError, match="appears twice with different values"):
        read_dot_csv(p)


def test_swapped_rows_are_reordered_as_a_recorded_repair(tmp_path, dot_rows):
    p = tmp_path / "o_4.csv"
    write_dot_csv(p, pl.concat([dot_rows[:10], dot_rows[11:12], dot_rows[10:11], dot_rows[12:]]))
    e = read_dot_csv(p)
    assert e.report.reordered == 2
    assert np.all(np.diff(e.data["packet_counter"].to_numpy()) == 1)


def test_inconsistent_order_is_an_error(tmp_path, dot_rows):
    # PacketCounter says one order, SampleTimeFine the other: no repair applies.
    swapped = dot_rows.with_columns(
        pl.when(pl.int_range(pl.len()) == 10)
        .then(pl.col("PacketCounter").shift(-1))
        .when(pl.int_range(pl.len()) == 11)
        .then(pl.col("PacketCounter").shift(1))
        .otherwise(pl.col("PacketCounter"))
        .alias("PacketCounter")
    )
    p = tmp_path / "i_4.csv"
    write_dot_csv(p, pl.concat([swapped[:10], swapped[11:12], swapped[10:11], swapped[12:]]))
    with pytest.raises(InputFormatError, match="out of order"):
        read_dot_csv(p)


def test_no_header_and_empty_file(tmp_path):
    p = tmp_path / "e_1.csv"
    p.write_text("sep=,\n")
    with pytest.raises(InputFormatError, match="no header line"):
        read_dot_csv(p)
    p.write_text("PacketCounter,SampleTimeFine,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z\n")
    with pytest.raises(InputFormatError, match="no data rows"):
        read_dot_csv(p)
    # The header as the file's last bytes, without its newline (found by tests/errors/test_fuzz)
    p.write_text("sep=,\nPacketCounter,SampleTimeFine,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z,")
    with pytest.raises(InputFormatError, match="no data rows"):
        read_dot_csv(p)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_fuzzed_bytes_give_a_domain_error_or_a_parse(tmp_path, dot_rows, data):
    p, _ = _write(tmp_path, dot_rows[:30])
    raw = bytearray(p.read_bytes())
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.sampled_from(b"0123456789,. -e\nxA\x00"))
    cut = data.draw(st.integers(len(raw) // 2, len(raw)))
    p.write_bytes(bytes(raw[:cut]))
    try:
        e = read_dot_csv(p)
    except MorpinetError:
        return
    assert e.report.rows_kept <= 30
    assert e.data["device_time_ns"].is_sorted()


def _outcome(path: Path):
    """What read_dot_csv gives: (rows, report) or the error's one-line text."""
    try:
        e = read_dot_csv(path)
    except MorpinetError as exc:
        return ("error", str(exc))
    return ("ok", e.data, e.report.to_json(), e.headers)


def _same_outcome(a, b) -> bool:
    if a[0] != b[0]:
        return False
    if a[0] == "error":
        return a[1] == b[1]
    return a[1].equals(b[1]) and a[2] == b[2] and a[3] == b[3]


def _both_paths(path: Path, monkeypatch):
    """:func:`_outcome` of ``path`` as read (the strict parse where it applies) and
    with the strict parse switched off (the line checks alone)."""
    import morpinet_data.ingest.dot_csv as dot

    fast = _outcome(path)
    with monkeypatch.context() as m:
        m.setattr(dot, "_parse_regular", lambda raw, start, headers: None)
        checked = _outcome(path)
    return fast, checked


def test_regular_fast_path_equals_the_line_checks_on_mutated_exports(
    tmp_path, dot_rows, monkeypatch
):
    """The strict parse of a regular export (no line-by-line scan) gives exactly what the
    line-by-line checks give: the same rows and report, or the same error, on 400
    byte-level mutations of an export of 600 real rows (bytes cut, doubled, replaced by
    a comma, newline, space, tab, letter or digit; lines cut off, dropped or joined).
    A tab in a line's trailing pad once took the strict parse and passed, while the
    checks counted one field more."""
    import morpinet_data.ingest.dot_csv as dot

    for trailing in (True, False):
        base = tmp_path / f"base_{trailing}.csv"
        write_dot_csv(base, dot_rows, trailing_comma=trailing)
        raw = base.read_bytes()
        body_at = raw.index(b"\n", raw.index(b"PacketCounter")) + 1
        rng = np.random.default_rng(20261215 + trailing)
        mid = len(raw) // 2  # a tab in the pad of a line inside (not the first or last)
        tab_pad = raw[:mid] + raw[mid:].replace(b", \n", b",\t\n", 1)
        cases = [raw, raw + b"\n\n", raw.rstrip(b"\n"), raw[: len(raw) - 7], raw[: body_at + 40]]
        cases.append(tab_pad)
        for _ in range(200):
            b = bytearray(raw)
            for _ in range(int(rng.integers(1, 4))):
                at = int(rng.integers(body_at, len(b)))
                op = int(rng.integers(0, 5))
                if op == 0:
                    del b[at : at + int(rng.integers(1, 40))]
                elif op == 1:
                    b[at:at] = b[at : at + int(rng.integers(1, 40))]
                else:
                    b[at : at + 1] = [b",", b"\n", b" ", b"x", b"7", b", ,", b"\t"][
                        int(rng.integers(0, 7))
                    ]
            cases.append(bytes(b))
        fast_taken = 0
        for k, data in enumerate(cases):
            f = tmp_path / f"m_{trailing}_{k}.csv"
            f.write_bytes(data)
            fast, checked = _both_paths(f, monkeypatch)
            assert _same_outcome(fast, checked), (k, fast[:2], checked[:2])
            start = data.index(b"\n", data.index(b"PacketCounter")) + 1
            fast_taken += dot._parse_regular(data, start, list(dot_rows.columns)) is not None
        # both paths ran: the strict parse on the regular cases, the checks on the others
        assert 5 < fast_taken < len(cases) - 5


@pytest.mark.parametrize(
    "preamble",
    [
        b"",
        b"\n",
        b"\n\n",
        b"  \n",
        b"\t\n",
        b'Note,"a, b"\n',
        b"# a comment,1\n",
        b"\n \n\n",
    ],
    ids=["none", "blank", "two blank", "spaces", "tab", "quoted", "comment", "mixed blank"],
)
def test_regular_fast_path_equals_the_line_checks_under_any_preamble(
    tmp_path, dot_rows, monkeypatch, preamble
):
    """The strict parse leaves the preamble's lines to polars' ``skip_rows``, which
    polars 1.3 (the declared minimum) counts differently for blank and whitespace-only
    lines: with such lines before ``sep=,`` it lost the first row and numbered the rest
    one line early. The strict parse and the line checks must agree for any preamble."""
    base = tmp_path / "base.csv"
    write_dot_csv(base, dot_rows, trailing_comma=True)
    f = tmp_path / "pre_4.csv"
    f.write_bytes(preamble + base.read_bytes())
    fast, checked = _both_paths(f, monkeypatch)
    assert fast[0] == "ok" and _same_outcome(fast, checked), (fast[:2], checked[:2])
