"""MCAP files: valid for the reference reader with CRCs, schema-valid, atomic, deterministic."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import polars as pl
import pytest
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, make_reader
from mcap.stream_reader import CRCValidationError
from mcap_bytes import DATA_END, mcap_records, replaced_in_metadata

from morpinet_data.core.schema_files import load_schema, schema_names
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.dot_csv import column_name, read_dot_csv
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.mcap.cdr import parse_flat_msg
from morpinet_data.mcap.contract import SCHEMA_DIR, SCHEMA_NAMES
from morpinet_data.mcap.payloads import json_payloads
from morpinet_data.mcap.reader import read_mcap, read_topic_frame
from morpinet_data.mcap.writer import ChannelStream, write_mcap
from morpinet_data.scale.raw_ingest import write_raw_mcap


@pytest.fixture(scope="module")
def raw_mcap(tmp_path_factory, export_g4, sample_dir) -> Path:
    out = tmp_path_factory.mktemp("raw") / "g.mcap"
    e5 = read_dot_csv(sample_dir / "raw_imu_g_5.csv.gz")
    write_raw_mcap(out, "g", [export_g4, e5], read_rtk_log(sample_dir / "rtk_g.nmea.gz"))
    return out


def test_reference_readers_validate_crcs(raw_mcap):
    with open(raw_mcap, "rb") as f:
        seeking = make_reader(f, validate_crcs=True)
        summary = seeking.get_summary()
        times = [m.log_time for _, _, m in seeking.iter_messages(log_time_order=False)]
    assert summary.statistics.message_count == len(times)
    assert times == sorted(times), "messages must be written merged in log-time order"
    with open(raw_mcap, "rb") as f:  # the non-seeking reader checks the data-section CRC too
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages()) == len(times)


def test_channels_metadata_and_counts(raw_mcap, export_g4):
    c = read_mcap(raw_mcap)
    assert set(c.topics) == {"/imu/4", "/imu/5", "/rtk/fix", "/rtk/status"}
    assert c.topics["/imu/4"][2] == export_g4.report.rows_kept
    assert c.topics["/rtk/fix"][0] == "foxglove.LocationFix"
    assert c.topics["/imu/4"][1]["clock"].startswith("dot_device")
    assert c.topics["/rtk/fix"][1]["clock"] == "utc"
    rec = c.metadata["recording"]
    files = json.loads(rec["source_files"])
    assert [f["name"] for f in files] == [
        "raw_imu_g_4.csv.gz",
        "raw_imu_g_5.csv.gz",
        "rtk_g.nmea.gz",
    ]
    assert all(len(f["sha256"]) == 64 and f["size_bytes"] > 0 for f in files)
    report = json.loads(c.metadata["ingest_report"]["imu/4"])
    assert report["dropped"]["startup_zero"] == 1


def test_messages_validate_against_schemas(raw_mcap):
    validators = {n: jsonschema.Draft202012Validator(load_schema(n)) for n in SCHEMA_NAMES}
    seen: dict[str, int] = {}
    with open(raw_mcap, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for i, (schema, _, msg) in enumerate(reader.iter_messages(log_time_order=False)):
            if i % 97 and seen.get(schema.name):  # a sample of every channel
                continue
            if schema.encoding == "ros2msg":
                # The IMU channels in CDR: each decoded message is a valid message of the
                # JSON contract (morpinet.RawImu: the same field names, types and units).
                assert schema.name == "morpinet_msgs/msg/RawImu"
                validators["morpinet.RawImu"].validate(
                    parse_flat_msg(schema.data.decode()).decode_one(msg.data)
                )
            else:
                assert json.loads(schema.data) == load_schema(schema.name)
                validators[schema.name].validate(json.loads(msg.data))
            seen[schema.name] = seen.get(schema.name, 0) + 1
    assert set(seen) == {"morpinet_msgs/msg/RawImu", "foxglove.LocationFix", "morpinet.RtkStatus"}


def test_metadata_records_validate(raw_mcap):
    meta = read_mcap(raw_mcap).metadata
    jsonschema.validate(meta["recording"], load_schema("metadata.recording"))
    jsonschema.validate(meta["ingest_report"], load_schema("metadata.ingest_report"))


def test_schema_files_match_the_code(export_g4):
    """Every field the reader can produce is declared in schemas/morpinet.RawImu.json."""
    props = load_schema("morpinet.RawImu")["properties"]
    dot_headers = [
        "PacketCounter",
        "SampleTimeFine",
        "Status",
        "ClipCountAcc",
        "ClipCountGyr",
        "Label",
        *(f"{fam}_{a}" for fam in ("Acc", "Gyr", "Mag", "Euler") for a in "XYZ"),
        *(f"{fam}_{a}" for fam in ("Quat", "dq", "iq") for a in "WXYZ"),
        *(f"FreeAcc_{a}" for a in "XYZENU"),
        *(f"dv[{i}]" for i in (1, 2, 3)),
        *(f"iv[{i}]" for i in (1, 2, 3)),
    ]
    assert not [h for h in dot_headers if column_name(h) not in props]
    for name in SCHEMA_NAMES:
        jsonschema.Draft202012Validator.check_schema(load_schema(name))
    assert sorted(p.stem for p in SCHEMA_DIR.glob("*.json")) == schema_names()
    assert [n for n in schema_names() if not n.startswith("record.")] == sorted(
        [*SCHEMA_NAMES, "metadata.recording", "metadata.ingest_report", "pipeline"]
    )


def test_raw_values_read_back_exactly(raw_mcap, export_g4):
    frame = read_topic_frame(raw_mcap, "/imu/4")
    # log_time is the coarse UTC of ingest: device time + the channel's stated offset.
    offset = int(read_mcap(raw_mcap).topics["/imu/4"][1]["log_time_offset_ns"])
    assert np.array_equal(
        frame["log_time_ns"].to_numpy() - offset, export_g4.data["device_time_ns"].to_numpy()
    )
    for col in ("accel_x_mps2", "gyro_z_dps", "sample_time_fine_us", "euler_y_deg"):
        assert np.array_equal(frame[col].to_numpy(), export_g4.data[col].to_numpy()), col


def test_failed_write_leaves_nothing(tmp_path):
    """A write that fails half-way (a payload that is not bytes) leaves no file behind."""
    out = tmp_path / "x.mcap"
    ch = ChannelStream("/a", "s", b"{}", np.arange(3, dtype=np.int64), [b"{}", "oops", b"{}"])  # type: ignore[list-item]
    with pytest.raises(TypeError):
        write_mcap(out, [ch])
    assert list(tmp_path.iterdir()) == []


def test_write_is_deterministic_and_times_are_merged(tmp_path):
    a = ChannelStream("/a", "s", b"{}", np.array([0, 10, 20]), [b'{"x":1}'] * 3)
    b = ChannelStream("/b", "s", b"{}", np.array([5, 10, 15]), [b'{"x":2}'] * 3)
    write_mcap(tmp_path / "1.mcap", [a, b], [("m", {"k": "v"})])
    write_mcap(tmp_path / "2.mcap", [a, b], [("m", {"k": "v"})])
    assert (tmp_path / "1.mcap").read_bytes() == (tmp_path / "2.mcap").read_bytes()
    with open(tmp_path / "1.mcap", "rb") as f:
        order = [
            (c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]
    assert order == [("/a", 0), ("/b", 5), ("/a", 10), ("/b", 10), ("/b", 15), ("/a", 20)]


def test_small_chunks_hold_every_message_in_merged_order(tmp_path, export_g4):
    """Chunks are framed one at a time from the channels' arrays: with chunks of a few
    messages, channels interleaved (ties included) and one channel empty, the
    reference reader (CRCs checked) gives every message once, in the stable merge."""
    rows = export_g4.data.head(900)
    payloads = list(json_payloads(rows))
    t_us = rows["sample_time_fine_us"].to_numpy().astype(np.int64)
    t_ns = (t_us - t_us[0]) * 1000
    # Three channels of real rows, every third row each; the first two on the same
    # log times (ties keep channel order), and a fourth channel with no messages.
    times = [t_ns[0::3], t_ns[0::3], t_ns[2::3]]
    chans = [ChannelStream(f"/imu/{k}", "s", b"{}", times[k], payloads[k::3]) for k in range(3)]
    chans.append(ChannelStream("/empty", "s", b"{}", np.zeros(0, np.int64), []))
    out = tmp_path / "small.mcap"
    write_mcap(out, chans, chunk_bytes=700)
    expected = sorted(
        (
            (int(c.log_time_ns[i]), k, i, c.payloads[i])
            for k, c in enumerate(chans)
            for i in range(len(c.payloads))
        ),
        key=lambda m: (m[0], m[1]),
    )
    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        got = [
            (m.log_time, c.topic, m.sequence, m.data)
            for _, c, m in reader.iter_messages(log_time_order=False)
        ]
        chunks = reader.get_summary().statistics.chunk_count
    assert got == [(t, f"/imu/{k}", i, p) for t, k, i, p in expected]
    assert chunks > 100  # a few messages per chunk: the chunk framing is what is tested
    for threads in (1, 3):  # compressed in the calling thread or in 3: the same bytes
        again = tmp_path / f"threads{threads}.mcap"
        write_mcap(again, chans, chunk_bytes=700, compress_threads=threads)
        assert again.read_bytes() == out.read_bytes(), threads
    # A fast zstd level (the synced files'): other frames, the same records read back.
    fast = tmp_path / "fast.mcap"
    write_mcap(fast, chans, chunk_bytes=700, zstd_level=-3)
    assert fast.read_bytes() != out.read_bytes()
    with open(fast, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        again_got = [
            (m.log_time, c.topic, m.sequence, m.data)
            for _, c, m in reader.iter_messages(log_time_order=False)
        ]
    assert again_got == got


def test_json_payloads_round_trip_floats_exactly():
    rng = np.random.default_rng(1)
    x = np.concatenate(
        [rng.normal(size=1000) * 10.0 ** rng.integers(-12, 12, 1000), [0.0, -0.0, 1e-300]]
    )
    frame = pl.DataFrame({"x": x, "i": np.arange(x.size), "s": ['a"b'] * x.size})
    back = [json.loads(p) for p in json_payloads(frame)]
    assert np.array_equal([r["x"] for r in back], x)
    assert back[0]["s"] == 'a"b'
    with pytest.raises(ValueError, match="NaN"):
        json_payloads(pl.DataFrame({"x": [1.0, float("nan")]}))


def test_json_payloads_write_a_null_as_null_in_every_column_type():
    """A null is JSON null whatever the column's type (a null boolean was once written false)."""
    frame = pl.DataFrame(
        {
            "b": pl.Series([True, None, False], dtype=pl.Boolean),
            "f": pl.Series([1.5, None, 2.0], dtype=pl.Float64),
            "i": pl.Series([None, 1, 2], dtype=pl.Int64),
            "s": pl.Series(["x", "y", None], dtype=pl.Utf8),
        }
    )
    back = [json.loads(p) for p in json_payloads(frame)]
    assert back == [
        {"b": True, "f": 1.5, "i": None, "s": "x"},
        {"b": None, "f": None, "i": 1, "s": "y"},
        {"b": False, "f": 2.0, "i": 2, "s": None},
    ]


@pytest.mark.parametrize("escapes", [True, False], ids=["with-escapes", "plain-only"])
def test_json_payloads_write_strings_as_json_dumps_does(sample_dir, escapes):
    """The RTK log's own sentences, with and without strings that need escapes (a column
    of plain strings is quoted in the frame's query, any other goes through json.dumps
    where it must): json.dumps's bytes, nulls as null."""
    from morpinet_data.ingest.rtk import read_rtk_log

    text = read_rtk_log(sample_dir / "rtk_g.nmea.gz").data["text"].to_list()[:200]
    plain = ["", None, " !#[]~"]  # the edges of the plain set, and a null
    odd = ['a"b', "back\\slash", "tab\there", "\u00fcn\u00ef", "\x7f", "\U0001f600", "\x01"]
    strings = [*text, *plain, *(odd if escapes else [])]
    got = [bytes(p) for p in json_payloads(pl.DataFrame({"s": strings}, schema={"s": pl.Utf8}))]
    assert got == [('{"s":' + json.dumps(v) + "}").encode() for v in strings]


def test_json_payloads_of_a_slice_whose_other_rows_need_escapes():
    """A slice shares its parent's string bytes: rows outside it that need escapes must
    not change its own (plain) rows' JSON."""
    frame = pl.DataFrame({"s": ['x"y', "ok", "tab\there", "plain"]}).slice(1, 1)
    assert [bytes(p) for p in json_payloads(frame)] == [b'{"s":"ok"}']


def test_not_an_mcap_is_a_domain_error(tmp_path):
    p = tmp_path / "bad.mcap"
    p.write_bytes(b"not mcap at all")
    with pytest.raises(InputFormatError, match=r"bad\.mcap: not a valid MCAP"):
        read_mcap(p)


def _reference_mcap(p: Path, n: int, topics: list[str], **writer: Any) -> Path:
    """``n`` JSON messages per topic from the reference writer (``writer``: its options):
    topic k's message i at 10 i + 5 k ns, ``{"x": i * 0.5}`` on the first, ``{"x": -i}`` after."""
    from mcap.writer import Writer

    with open(p, "wb") as f:
        w = Writer(f, **writer)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        ids = [w.register_channel(t, "json", sid) for t in topics]
        for i in range(n):
            for k, cid in enumerate(ids):
                x = i * 0.5 if k == 0 else -i
                w.add_message(cid, i * 10 + 5 * k, json.dumps({"x": x}).encode(), i * 10 + 5 * k)
        w.finish()
    return p


def test_reader_handles_files_without_message_indexes(tmp_path):
    """A file from the reference writer with chunk indexes only is read by walking records."""
    from mcap.writer import IndexType

    p = _reference_mcap(
        tmp_path / "noindex.mcap", 50, ["/a", "/b"], index_types=IndexType.CHUNK, chunk_size=200
    )
    frames = read_topic_frame(p, "/a"), read_topic_frame(p, "/b")
    assert frames[0]["x"].to_list() == [i * 0.5 for i in range(50)]
    assert frames[1]["log_time_ns"].to_list() == [i * 10 + 5 for i in range(50)]


def _index_entries(path: Path) -> list[tuple[int, int]]:
    """(file offset of the entry's chunk-offset field, chunk length) of every message-index
    entry: each index record is opcode, length, channel (u2), byte count (u4), then
    (log time u8, offset u8) pairs."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    data = path.read_bytes()
    out = []
    for ci in summary.chunk_indexes:
        for off in ci.message_index_offsets.values():
            n = int.from_bytes(data[off + 11 : off + 15], "little") // 16
            out += [(off + 15 + 16 * k + 8, ci.chunk_length) for k in range(n)]
    return out


def test_corrupt_message_indexes_fall_back_to_the_chunks_records(raw_mcap, tmp_path):
    """The message indexes are outside the chunks (no CRC covers them): an entry pointing
    past the chunk, into the middle of a record, at a record of another channel, or at a
    message already indexed is caught, and the chunk is walked instead (the same frames).
    Found by a deep fuzz run: such an entry crashed the reader (a segfault in Arrow's take)."""
    topics = ["/imu/4", "/imu/5", "/rtk/fix"]
    clean = {t: read_topic_frame(raw_mcap, t) for t in topics}
    data = raw_mcap.read_bytes()
    entries = _index_entries(raw_mcap)
    rng = np.random.default_rng(7)
    picks = rng.choice(len(entries), size=12, replace=False)
    offsets = [int.from_bytes(data[e : e + 8], "little") for e, _ in entries]
    for k, i in enumerate(picks):
        field, chunk_len = entries[i]
        bad = [
            chunk_len + 1000,  # past the chunk
            offsets[i] + 3,  # inside its own record
            2**63 + 5,  # negative as int64
            offsets[(i + 1) % len(offsets)],  # another record (or the same one twice)
        ][k % 4]
        p = tmp_path / f"idx{k}.mcap"
        p.write_bytes(data[:field] + bad.to_bytes(8, "little") + data[field + 8 :])
        for t in topics:
            assert read_topic_frame(p, t).equals(clean[t]), (k, t)


def test_corrupt_records_in_a_chunk_without_crc_are_one_error(tmp_path):
    """A chunk without a CRC (0: not computed, as MCAP allows) whose first message's
    length field is damaged: one InputFormatError naming the file and the chunk, never
    a crash (uncompressed chunks from the reference writer, so the record is patched
    in place)."""
    from mcap.writer import CompressionType

    p = _reference_mcap(
        tmp_path / "crc0.mcap", 40, ["/a"], compression=CompressionType.NONE, chunk_size=400
    )
    assert [r["x"] for r in read_topic_frame(p, "/a").to_dicts()] == [i * 0.5 for i in range(40)]
    with open(p, "rb") as f:
        chunk = min(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    data = bytearray(p.read_bytes())
    start = chunk.chunk_start_offset
    crc_at = start + 1 + 8 + 8 + 8 + 8  # opcode, length, start time, end time, size
    records_at = crc_at + 4 + 4 + 8  # crc, compression "" (its u4 length), records length
    while data[records_at] != 0x05:  # past the schema and channel records: a message
        records_at += 9 + int.from_bytes(data[records_at + 1 : records_at + 9], "little")
    data[crc_at : crc_at + 4] = bytes(4)
    data[records_at + 1 : records_at + 9] = (2**40).to_bytes(8, "little")
    p.write_bytes(bytes(data))
    with pytest.raises(InputFormatError, match=rf"crc0\.mcap.*chunk at offset {start}"):
        read_topic_frame(p, "/a")


def test_a_changed_metadata_byte_is_refused(raw_mcap, tmp_path):
    """Metadata records have no CRC of their own; the data section's CRC (DataEnd) is what
    catches a changed byte in one. Read without that check, the raw gyro unit would
    come back changed as if written; with it, one error naming the file, as the
    reference stream reader refuses the same file."""
    bad = tmp_path / "units.mcap"
    bad.write_bytes(
        replaced_in_metadata(raw_mcap.read_bytes(), b'"gyro": "deg/s"', b'"gyro": "rad/s"')
    )
    units = json.loads(read_mcap(bad, check_data=False).metadata["recording"]["units"])
    assert units["gyro"] == "rad/s"  # what would pass silently
    with pytest.raises(InputFormatError, match=r"units\.mcap: data section CRC mismatch"):
        read_mcap(bad)
    with open(bad, "rb") as f, pytest.raises(CRCValidationError):
        for _ in NonSeekingReader(f, validate_crcs=True).iter_messages():
            pass
    assert json.loads(read_mcap(raw_mcap).metadata["recording"]["units"])["gyro"] == "deg/s"


def test_a_damaged_message_index_alone_is_read_through_but_not_with_more(raw_mcap, tmp_path):
    """A damaged message index breaks the data section's CRC too, but rebuilt from its
    chunk's records the CRC holds: the file is read (the reader checks what an index
    locates). The same damage plus one changed metadata byte is refused."""
    data = raw_mcap.read_bytes()
    _, pos, _ = next(r for r in mcap_records(data) if r[0] == Opcode.MESSAGE_INDEX)
    start = pos + 9 + 6 + 8  # past the prefix, channel id and byte count, and a log time
    index_hit = data[:start] + b"\xff" * 8 + data[start + 8 :]
    (tmp_path / "index.mcap").write_bytes(index_hit)
    assert read_mcap(tmp_path / "index.mcap").metadata == read_mcap(raw_mcap).metadata
    both = replaced_in_metadata(index_hit, b'"gyro": "deg/s"', b'"gyro": "rad/s"')
    (tmp_path / "both.mcap").write_bytes(both)
    with pytest.raises(InputFormatError, match=r"both\.mcap: data section CRC mismatch"):
        read_mcap(tmp_path / "both.mcap")


def test_the_data_section_crc_is_taken_as_the_reference_writer_takes_it(tmp_path):
    """The reference writer's data section CRC (``enable_data_crcs``) holds for this
    reader, and a changed byte of its Header record (the library string) is refused; a CRC of 0
    (none computed, that writer's default) leaves nothing to check."""
    p = _reference_mcap(tmp_path / "crc.mcap", 30, ["/a"], enable_data_crcs=True)
    data = p.read_bytes()
    _, end, _ = next(r for r in mcap_records(data) if r[0] == DATA_END)
    assert data[end + 9 : end + 13] != bytes(4)
    assert read_mcap(p).topics["/a"][2] == 30
    _, at, length = mcap_records(data)[0]  # the Header: its last byte is the library's
    at += 9 + length - 1
    bad = tmp_path / "header.mcap"
    bad.write_bytes(data[:at] + bytes([data[at] ^ 1]) + data[at + 1 :])
    with pytest.raises(InputFormatError, match=r"header\.mcap: data section CRC mismatch"):
        read_mcap(bad)
    q = _reference_mcap(tmp_path / "nocrc.mcap", 30, ["/a"])
    data = q.read_bytes()
    _, end, _ = next(r for r in mcap_records(data) if r[0] == DATA_END)
    assert data[end + 9 : end + 13] == bytes(4)
    assert read_mcap(q).topics["/a"][2] == 30


def test_a_damaged_lz4_chunk_is_one_error(tmp_path):
    """Chunks of other writers may be lz4-compressed: a damaged frame is one error naming
    the file and the chunk (the lz4 binding raises a bare RuntimeError)."""
    from mcap.writer import CompressionType

    p = _reference_mcap(tmp_path / "lz4.mcap", 40, ["/a"], compression=CompressionType.LZ4)
    assert read_topic_frame(p, "/a").height == 40
    with open(p, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    data = bytearray(p.read_bytes())
    frame_at = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size
    data[frame_at + 4] ^= 0xFF  # the frame descriptor's flags, after its magic
    p.write_bytes(bytes(data))
    with pytest.raises(InputFormatError, match=r"lz4\.mcap.*chunk at offset.*lz4 frame"):
        read_topic_frame(p, "/a")
