"""DOT CSV: non-finite values, non-UTF-8 bytes and PacketCounter wraps, on files mutated from real ones.

Every file is the real export raw_imu_g_4.csv (public dataset) or the first 600
measurement rows of the embedded sample's raw_imu_g_4 (``dot_rows``), changed at
test time as each test says.
"""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from morpinet_data.core.timebase import unwrap_u32
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.dot_csv import read_dot_csv, unwrap_packet_counter
from morpinet_data.synth.dot_csv import write_dot_csv


def _lines(tmp_path, dot_rows):
    p = tmp_path / "x_4.csv"
    write_dot_csv(p, dot_rows)
    return p, p.read_text().split("\n")


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "NaN", "infinity"])
def test_non_finite_value_names_file_line_and_field(tmp_path, dot_rows, text):
    p, lines = _lines(tmp_path, dot_rows)
    parts = lines[20].split(", ")
    parts[7] = text  # Acc_Z of file line 21
    lines[20] = ", ".join(parts)
    p.write_text("\n".join(lines))
    with pytest.raises(
        InputFormatError, match=rf"x_4.csv:21: non-finite value\(s\) Acc_Z='{text}'.*finite number"
    ):
        read_dot_csv(p)


def test_non_utf8_byte_names_file_and_line(tmp_path, raw_csv):
    raw = bytearray(raw_csv["4"].read_bytes())
    at = raw.index(b"\n", 1000) + 3  # inside the first field of some data line
    line = raw.count(b"\n", 0, at) + 1
    raw[at] = 0xE9  # Latin-1 e-acute: not UTF-8 on its own
    p = tmp_path / "raw_imu_g_4.csv"
    p.write_bytes(bytes(raw))
    with pytest.raises(InputFormatError, match=rf"raw_imu_g_4.csv:{line}: byte 0xe9 .*not UTF-8"):
        read_dot_csv(p)


def test_non_utf8_byte_in_the_preamble(tmp_path, raw_csv):
    raw = raw_csv["4"].read_bytes()
    p = tmp_path / "raw_imu_g_4.csv"
    p.write_bytes(b"DeviceTag:,DOT\xff4\n" + raw)
    with pytest.raises(InputFormatError, match=r"raw_imu_g_4.csv:1: byte 0xff .*not UTF-8"):
        read_dot_csv(p)


def test_utf8_text_in_a_label_is_accepted(tmp_path, dot_rows):
    rows = (
        dot_rows.head(50)
        .with_columns(pl.lit("bras gauche é").alias("Label"))
        .select("Label", *dot_rows.columns)
    )
    p = tmp_path / "l_4.csv"
    write_dot_csv(p, rows)
    assert read_dot_csv(p).data["label"][0] == "bras gauche é"


def _wrapped_counter(rows: pl.DataFrame, at: int) -> pl.DataFrame:
    """PacketCounter as a 16-bit counter that wraps between rows at - 1 and at."""
    start = (1 << 16) - rows["PacketCounter"][at]
    return rows.with_columns(((pl.col("PacketCounter") + start) % (1 << 16)).alias("PacketCounter"))


def test_16_bit_packet_counter_wrap_is_a_wrap_not_disorder(tmp_path, dot_rows):
    """A 16-bit PacketCounter wrap (after 65,536 samples) with rows out of order after it.

    Rows 300 and 301 are swapped: the repair must compare counters across the
    wrap (the counter goes 65535 -> 0 at row 200), not call the order ambiguous.
    """
    rows = _wrapped_counter(dot_rows, 200)
    p = tmp_path / "p_4.csv"
    write_dot_csv(p, pl.concat([rows[:300], rows[301:302], rows[300:301], rows[302:]]))
    e = read_dot_csv(p)
    assert e.report.reordered == 2
    assert e.report.gaps == []
    pc = e.data["packet_counter"].to_numpy()
    assert pc[199] == 65535 and pc[200] == 0  # kept as written
    t_us = unwrap_u32(e.data["sample_time_fine_us"].to_numpy())
    assert np.all(np.diff(unwrap_packet_counter(pc, t_us)) == 1)


def test_packet_counter_unwrap_width_from_the_data(raw_csv):
    """16 bits only when the data shows a 16-bit wrap; a 32-bit counter past 65,535 stays as is."""
    e = read_dot_csv(raw_csv["4"])
    pc = e.data["packet_counter"].to_numpy()
    t_us = unwrap_u32(e.data["sample_time_fine_us"].to_numpy())
    assert np.array_equal(unwrap_packet_counter(pc, t_us), pc)  # no wrap in g_4
    wrapped16 = (pc + 60_000) % (1 << 16)
    assert np.array_equal(unwrap_packet_counter(wrapped16, t_us), pc + 60_000)
    above16 = pc + 60_000  # a 32-bit counter: goes past 65,535 without wrapping
    assert np.array_equal(unwrap_packet_counter(above16, t_us), above16)
    wrapped32 = (pc + (1 << 32) - 1000) % (1 << 32)
    assert np.array_equal(unwrap_packet_counter(wrapped32, t_us), pc + (1 << 32) - 1000)
    # A gap across the 16-bit wrap: the counter step still agrees with the time step.
    gap = np.concatenate([np.arange(500), np.arange(503, 1000)])
    assert np.array_equal(unwrap_packet_counter(wrapped16[gap], t_us[gap]), (pc + 60_000)[gap])


def test_16_bit_wrap_over_the_whole_real_export(tmp_path, raw_csv):
    """raw_imu_g_4.csv with its PacketCounter run through a 16-bit wrap mid-file: same samples."""
    plain = read_dot_csv(raw_csv["4"])
    text = raw_csv["4"].read_text().split("\n")
    out = text[:2]
    for line in text[2:]:
        if not line:
            out.append(line)
            continue
        pc, rest = line.split(",", 1)
        out.append(f"{(int(pc) + 50_000) % (1 << 16)},{rest}")
    p = tmp_path / "raw_imu_g_4.csv"
    p.write_text("\n".join(out))
    e = read_dot_csv(p)
    assert e.data.drop("packet_counter").equals(plain.data.drop("packet_counter"))
    assert e.report.to_json() == plain.report.to_json()
