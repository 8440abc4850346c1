"""The synced IMU channels as flat ROS 2 messages in CDR (morpinet_data.mcap.cdr).

Checked against an independent implementation: the ``mcap-ros2-support`` package
(the MCAP project's ROS 2 decoder and encoder for Python; the dev extra, absent from
``make test-min``, whose mcap floor it does not accept) decodes what we write and
serializes the same bytes for the same values. Real data: the public dataset's
trajectory g imported into tmp_path; the v1 (JSON) synced file and the damaged files
are written from it at test time; the raw IMU exports are the embedded sample's g_4
(its first 600 rows with the SDK's other columns added, written at test time).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader

from morpinet_data.core.schema_files import msg_bytes
from morpinet_data.dataset.handoff import published_arrays, write_published_mcap
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.dot_csv import read_dot_csv
from morpinet_data.ingest.published import load_published
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.mcap.cdr import CDR_LE_HEADER, decode_flat, encode_flat, parse_flat_msg
from morpinet_data.mcap.contract import SCHEMA_SYNCED_IMU
from morpinet_data.mcap.payloads import json_payloads
from morpinet_data.mcap.raw import encode_export, encode_fixes, raw_imu_msg, read_raw
from morpinet_data.mcap.reader import read_mcap, read_topic_frame
from morpinet_data.mcap.synced import (
    SYNCED_IMU_CHANNELS,
    read_synced,
    synced_imu_type,
)
from morpinet_data.mcap.synced import synced_channels as _synced_channels
from morpinet_data.mcap.writer import ChannelStream, write_mcap
from morpinet_data.scale.raw_ingest import write_encoded_raw_mcap
from morpinet_data.synth.dot_csv import write_dot_csv

SAMPLE = Path(__file__).parent.parent / "data" / "sample"
MIXED = """# every primitive, in an order that needs padding
uint8 flag
float64 x   # 7 bytes of padding before it
int16 small
bool ok
int32 count
float32 ratio
uint64 big
int8 tiny
int64 signed
byte raw
char letter
uint16 port
uint32 id
int32 LIMIT=5
string NAME="constant, not serialized"
"""


@pytest.fixture(scope="module")
def ros2():
    """mcap-ros2-support: its dynamic encoder/decoder module and decoder factory."""
    dynamic = pytest.importorskip("mcap_ros2._dynamic")
    return dynamic, pytest.importorskip("mcap_ros2.decoder").DecoderFactory


@pytest.fixture(scope="module")
def g_traj(data_root):
    return load_published(data_root, "g")


@pytest.fixture(scope="module")
def g_mcap(tmp_path_factory, g_traj):
    path = tmp_path_factory.mktemp("cdr") / "g.mcap"
    write_published_mcap(path, g_traj)
    return path


def test_the_layout_is_what_the_reference_encoder_writes(ros2):
    """Field offsets and padding (every ROS 2 primitive) byte for byte as mcap-ros2-support
    serializes the same values, and decoded back by it."""
    msg = parse_flat_msg(MIXED)
    assert [n for n, _ in msg.fields][:3] == ["flag", "x", "small"]
    assert "LIMIT" not in msg.names and "NAME" not in msg.names
    rng = np.random.default_rng(7)
    n = 50
    values = {
        "flag": rng.integers(0, 256, n),
        "x": rng.normal(size=n),
        "small": rng.integers(-(2**15), 2**15, n),
        "ok": rng.integers(0, 2, n).astype(bool),
        "count": rng.integers(-(2**31), 2**31, n),
        "ratio": rng.normal(size=n).astype(np.float32),
        "big": rng.integers(0, 2**63, n, dtype=np.uint64) * 2 + 1,
        "tiny": rng.integers(-128, 128, n),
        "signed": rng.integers(-(2**62), 2**62, n),
        "raw": rng.integers(0, 256, n),
        "letter": rng.integers(0, 128, n),
        "port": rng.integers(0, 2**16, n),
        "id": rng.integers(0, 2**32, n),
    }
    ours = encode_flat(msg, values).tobytes()
    size = msg.dtype.itemsize
    assert len(ours) == n * size
    dynamic, _ = ros2
    encode = dynamic.serialize_dynamic("test_msgs/msg/Mixed", MIXED)["test_msgs/msg/Mixed"]
    decode = dynamic.generate_dynamic("test_msgs/msg/Mixed", MIXED)["test_msgs/msg/Mixed"]
    for i in range(n):
        row = {k: v[i].item() for k, v in values.items()}
        ref = encode(row)
        assert ours[i * size : (i + 1) * size] == ref, i
        back = decode(ref)
        assert all(getattr(back, k) == pytest.approx(row[k], rel=0, abs=0) for k in row)
    again = decode_flat(msg, ours)
    for k, v in values.items():
        np.testing.assert_array_equal(again[k], v, err_msg=k)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("string name\n", "field 'name' has type 'string'"),
        ("float64[3] v\n", "field 'v' has type 'float64[3]'"),
        ("geometry_msgs/Vector3 v\n", "field 'v' has type 'geometry_msgs/Vector3'"),
        ("float64 x\nfloat64 x\n", "line 2: field 'x' defined twice"),
        ("float64 Bad\n", "line 1: bad field name 'Bad'"),
        ("float64\n", "line 1: expected 'TYPE NAME'"),
        ("# only a comment\n", "no field defined"),
    ],
)
def test_a_definition_that_is_not_flat_is_refused(text, expected):
    with pytest.raises(ValueError, match=None) as err:
        parse_flat_msg(text)
    assert expected in str(err.value)


def test_the_synced_mcap_decodes_with_the_reference_decoder(ros2, g_mcap, g_traj):
    """Every /imu/<ID> message of an import, decoded by mcap-ros2-support: the published
    arrays (accel as published, gyro deg/s -> rad/s), packet_counter = the .npy row."""
    contents = read_mcap(g_mcap)
    assert contents.metadata["recording"]["schema_version"] == "2"
    factory = ros2[1]()
    got: dict[str, list[list[float]]] = {}
    counters: dict[str, list[int]] = {}
    with open(g_mcap, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages():
            if not channel.topic.startswith("/imu/"):
                continue
            assert (channel.message_encoding, schema.encoding) == ("cdr", "ros2msg")
            assert schema.name == SCHEMA_SYNCED_IMU == "morpinet_msgs/msg/SyncedImu"
            assert schema.data == msg_bytes(SCHEMA_SYNCED_IMU)
            assert message.data[:4] == CDR_LE_HEADER and len(message.data) == 60
            m = factory.decoder_for("cdr", schema)(message.data)
            imu = channel.topic[len("/imu/") :]
            got.setdefault(imu, []).append([getattr(m, c) for c in SYNCED_IMU_CHANNELS])
            counters.setdefault(imu, []).append(m.packet_counter)
    assert sorted(got) == sorted(g_traj.imu)
    for imu, a in g_traj.imu.items():
        want = np.column_stack([a[:, :3], np.deg2rad(a[:, 3:])])
        np.testing.assert_array_equal(np.array(got[imu]), want)
        np.testing.assert_array_equal(counters[imu], np.arange(a.shape[0]))


def test_a_v1_json_synced_file_reads_the_same(tmp_path, g_mcap, g_traj):
    """Synced MCAPs written before the CDR change (JSON /imu messages with the v1 JSON
    Schema) still read, to the same arrays."""
    epoch_ns, imus = published_arrays(g_traj)
    channels = []
    for ch in _synced_channels(imus, epoch_ns, g_traj.ned_m, "unknown"):
        if ch.topic.startswith("/imu/"):
            counter, body = imus[ch.topic[len("/imu/") :]]
            frame = {"packet_counter": counter}
            frame.update({c: body[:, i] for i, c in enumerate(SYNCED_IMU_CHANNELS)})
            ch = ChannelStream(
                ch.topic,
                "morpinet.SyncedImu",
                b'{"type":"object"}',
                ch.log_time_ns,
                json_payloads(pl.DataFrame(frame)),
                ch.metadata,
            )
        channels.append(ch)
    meta = read_mcap(g_mcap).metadata
    old = tmp_path / "g_v1.mcap"
    write_mcap(old, channels, [(k, v) for k, v in meta.items()])
    with open(old, "rb") as f:
        encodings = {c.message_encoding for c in make_reader(f).get_summary().channels.values()}
    assert encodings == {"json"}
    a, b = read_synced(old), read_synced(g_mcap)
    for imu in b.imu:
        np.testing.assert_array_equal(a.imu[imu], b.imu[imu])
        np.testing.assert_array_equal(a.imu_time_ns[imu], b.imu_time_ns[imu])
        np.testing.assert_array_equal(a.source_index[imu], b.source_index[imu])
    np.testing.assert_array_equal(a.ned_m, b.ned_m)


def _rewritten(tmp_path, g_mcap, g_traj, change) -> object:
    """g's synced MCAP written again with its first IMU channel passed through ``change``."""
    epoch_ns, imus = published_arrays(g_traj)
    channels = _synced_channels(imus, epoch_ns, g_traj.ned_m, "unknown")
    first = next(i for i, c in enumerate(channels) if c.topic.startswith("/imu/"))
    channels[first] = change(channels[first])
    out = tmp_path / "bad.mcap"
    write_mcap(out, channels, list(read_mcap(g_mcap).metadata.items()))
    return out


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("short", "a message of 59 bytes; the flat ROS 2 type 'morpinet_msgs/msg/SyncedImu'"),
        ("big endian", "encapsulation header 00 00 00 00, expected 00 01 00 00"),
        ("string field", "field 'note' has type 'string'"),
        ("renamed field", "field 'accel_x_mps2' (no such field), expected Float64"),
        ("protobuf", "message encoding 'protobuf', expected 'json' or 'cdr'"),
    ],
)
def test_a_damaged_cdr_channel_is_one_error_naming_the_file(
    tmp_path, g_mcap, g_traj, case, expected
):
    def change(ch: ChannelStream) -> ChannelStream:
        data = [bytes(p) for p in ch.payloads]
        if case == "short":
            data[5] = data[5][:59]
            return replace(ch, payloads=data)
        if case == "big endian":
            data[7] = b"\x00\x00" + data[7][2:]
            return replace(ch, payloads=data)
        text = ch.schema.decode()
        if case == "string field":
            text += "string note\n"
        elif case == "renamed field":
            text = text.replace("accel_x_mps2", "accel_fwd_mps2")
        enc = "protobuf" if case == "protobuf" else ch.message_encoding
        return replace(ch, schema=text.encode(), message_encoding=enc)

    bad = _rewritten(tmp_path, g_mcap, g_traj, change)
    with pytest.raises(InputFormatError) as err:
        read_synced(bad)
    text = str(err.value)
    assert text.startswith(f"{bad}: ") and "\n" not in text
    assert expected in text, text


def test_the_shipped_definition_is_the_reader_s_type():
    msg = synced_imu_type()
    assert msg.names == ["packet_counter", *SYNCED_IMU_CHANNELS]
    assert dict(msg.fields)["packet_counter"] == "int64"
    assert msg.dtype.itemsize == 4 + 8 * 7


def _sdk_export(tmp_path, dot_rows, label: bool, name: str):
    """dot_rows (the sample's g_4) with the SDK's other columns, written and read back."""
    n = dot_rows.height
    rng = np.random.default_rng(0)
    extra = {
        **{f"Quat_{a}": rng.normal(size=n) for a in "WXYZ"},
        **{f"FreeAcc_{a}": rng.normal(size=n) for a in "ENU"},
        **{f"dv[{i}]": rng.normal(size=n) for i in (1, 2, 3)},
        "Status": np.zeros(n, dtype=np.int64),
        "ClipCountAcc": np.arange(n, dtype=np.int64) % 3,
    }
    frame = pl.concat([dot_rows, pl.DataFrame(extra)], how="horizontal")
    if label:
        frame = pl.concat([pl.DataFrame({"Label": ["walk"] * n}), frame], how="horizontal")
    path = tmp_path / name
    write_dot_csv(path, frame)
    return read_dot_csv(path)


def test_raw_imu_channels_are_cdr_of_the_export_s_columns(tmp_path, dot_rows, export_g4):
    """A numeric export's raw messages: a flat ROS 2 type of exactly its columns (names and
    types as the reader gives them), in CDR; one with a text column (Label) stays JSON.
    Both read back to the export's arrays; the CDR messages hold every column exactly."""
    sdk = _sdk_export(tmp_path, dot_rows, label=False, name="sdk_4.csv")
    labelled = _sdk_export(tmp_path, dot_rows, label=True, name="lab_5.csv")
    enc = {e.imu_id: encode_export(e) for e in (sdk, labelled)}
    assert enc["5"].msg_text is None  # the Label column: JSON
    text = enc["4"].msg_text
    assert text is not None
    msg = parse_flat_msg(text.decode())
    columns = sdk.data.drop("line", "device_time_ns")
    assert msg.names == columns.columns
    assert dict(msg.fields)["packet_counter"] == "int64"
    assert dict(msg.fields)["quat_w"] == "float64"
    fixes = read_rtk_log(SAMPLE / "rtk_g.nmea.gz")
    out = tmp_path / "raw.mcap"
    write_encoded_raw_mcap(out, "x", [enc["4"], enc["5"]], encode_fixes(fixes))
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    kinds = {
        c.topic: (c.message_encoding, summary.schemas[c.schema_id].name)
        for c in summary.channels.values()
        if c.topic.startswith("/imu/")
    }
    assert kinds == {
        "/imu/4": ("cdr", "morpinet_msgs/msg/RawImu"),
        "/imu/5": ("json", "morpinet.RawImu"),
    }
    for imu, e in (("4", sdk), ("5", labelled)):
        frame = read_topic_frame(out, f"/imu/{imu}")
        want = e.data.drop("line", "device_time_ns")
        assert frame.drop("log_time_ns").equals(want), imu
    raw = read_raw(out)
    np.testing.assert_array_equal(
        raw.imus["4"].accel_mps2,
        sdk.data.select("accel_x_mps2", "accel_y_mps2", "accel_z_mps2").to_numpy(),
    )
    np.testing.assert_array_equal(
        raw.imus["4"].device_time_ns, sdk.data["device_time_ns"].to_numpy()
    )


def test_a_column_name_ros_2_cannot_hold_keeps_json(export_g4):
    """A header the reader lower-cases into a name that is not a ROS 2 field name (a digit
    first, a double underscore): that export's messages stay JSON."""
    for bad in ("9axis", "odd__name"):
        cols = export_g4.data.drop("line", "device_time_ns").with_columns(pl.lit(1.0).alias(bad))
        assert raw_imu_msg(cols) is None, bad
    assert raw_imu_msg(export_g4.data.drop("line", "device_time_ns")) is not None
