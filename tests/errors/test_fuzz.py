"""Property fuzzing of every reader on mutations of real files (hypothesis).

Inputs are small slices of real files: the sample RTK log (NMEA) and its RTKLIB
.pos form, the first rows of the sample's IMU 4 export, a raw MCAP the tools
wrote from those, the synced MCAP of a public gain crop, and the sample
pipeline. Each example applies a few mutations (bytes flipped, inserted,
deleted, truncated; lines dropped, repeated, swapped; one field replaced by an
odd value) and reads the result: the reader either succeeds or raises the
project's error type (:class:`~morpinet_data.errors.MorpinetError`), whose text
is one line naming the file. Anything else (a ``ValueError``, a polars or Arrow
error, a ``KeyError`` ...) fails the test.

150 examples per test (``FUZZ_EXAMPLES=N`` for a deeper run; see them counted
with ``--hypothesis-show-statistics``).
"""

from __future__ import annotations

import dataclasses
import gzip
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap_bytes import METADATA, json_from_cdr, mcap_records
from realfiles import SAMPLE, Real

from morpinet_data.cli.inspect import inspect_mcap
from morpinet_data.core.schema_files import schema_bytes
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.errors import MorpinetError
from morpinet_data.ingest.dot_csv import read_dot_csv
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.mcap.raw import read_raw
from morpinet_data.mcap.synced import read_synced
from morpinet_data.scale.raw_ingest import write_raw_mcap

ODD = [
    "",
    " ",
    "-",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "-999999",
    "9" * 30,
    "0",
    "-0",
    "0.5",
    "\u00e4",
    "\x00",
    ",",
    "*",
    "$",
    "%",
    "N",
    "S",
    "E",
    "W",
    "2024/13/45",
    "24:61:61",
    "true",
    "null",
    "[1, 2]",
    "{a: 1}",
    "'x",
    '"',
    ": :",
    "\t",
    "&a",
    "*a",
    "!!binary AAAA",
    "2024-02-30",
]

BYTE_OPS = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 2**31), st.integers(1, 255)),
    st.tuples(st.just("insert"), st.integers(0, 2**31), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("delete"), st.integers(0, 2**31), st.integers(1, 64)),
    st.tuples(st.just("truncate"), st.integers(0, 2**31), st.just(0)),
)
TEXT_OPS = st.one_of(
    BYTE_OPS,
    st.tuples(st.just("dropline"), st.integers(0, 2**31), st.just(0)),
    st.tuples(st.just("dupline"), st.integers(0, 2**31), st.just(0)),
    st.tuples(st.just("swaplines"), st.integers(0, 2**31), st.integers(0, 2**31)),
    st.tuples(
        st.just("field"), st.integers(0, 2**31), st.tuples(st.integers(0, 40), st.sampled_from(ODD))
    ),
)


def mutate(data: bytes, ops: list[tuple[str, int, Any]], sep: bytes = b",") -> bytes:
    """``data`` with the mutations applied in order (positions taken modulo the size)."""
    b = bytearray(data)
    for op, pos, arg in ops:
        n = max(len(b), 1)
        i = pos % n
        if op == "flip" and b:
            b[i] ^= arg
        elif op == "insert":
            b[i:i] = arg
        elif op == "delete":
            del b[i : i + arg]
        elif op == "truncate":
            del b[i:]
        else:
            lines = bytes(b).split(b"\n")
            k = pos % len(lines)
            if op == "dropline":
                del lines[k]
            elif op == "dupline":
                lines.insert(k, lines[k])
            elif op == "swaplines":
                j = arg % len(lines)
                lines[k], lines[j] = lines[j], lines[k]
            elif op == "field":
                idx, value = arg
                parts = lines[k].split(sep)
                parts[idx % len(parts)] = value.encode("utf-8")
                lines[k] = sep.join(parts)
            b = bytearray(b"\n".join(lines))
    return bytes(b)


def _one_line_error(exc: MorpinetError, path: Path) -> None:
    text = str(exc)
    assert "\n" not in text, text
    assert path.name in text, text


def _check(path: Path, read: Callable[[Path], object]) -> None:
    try:
        read(path)
    except MorpinetError as exc:
        _one_line_error(exc, path)


@pytest.fixture(scope="module")
def small(real: Real, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Small real files: 300 IMU rows, 120 NMEA lines (60 epochs), their raw MCAP..."""
    d = tmp_path_factory.mktemp("fuzz")
    csv = d / "imu_4.csv"
    lines = real.small_csv.read_text().splitlines(keepends=True)
    csv.write_text("".join(lines[:302]))
    nmea = d / "rtk.nmea"
    nmea.write_text("\n".join(real.nmea_lines[:120]) + "\n")
    pos = d / "rtk.pos"
    pl_ = real.pos.read_text().splitlines()
    head = [ln for ln in pl_ if ln.startswith("%")]
    pos.write_text("\n".join(head + [ln for ln in pl_ if not ln.startswith("%")][:60]) + "\n")
    raw = d / "raw.mcap"
    write_raw_mcap(raw, "g", [read_dot_csv(csv)], read_rtk_log(nmea))
    out = {"csv": csv, "nmea": nmea, "pos": pos, "raw": raw}
    if real.mini_build is not None:
        out["synced"] = real.mini_build / "mcap" / "synced" / "published" / "morpi_train_j.mcap"
    pipe = (SAMPLE.parent.parent / "pipelines" / "sample.yaml").read_text()
    (d / "pipelines").mkdir()
    out["pipeline"] = d / "pipelines" / "sample.yaml"
    out["pipeline"].write_text(pipe.replace("data/sample/", f"{SAMPLE}/"))
    return out


FUZZ = settings(
    max_examples=int(os.environ.get("FUZZ_EXAMPLES", "150")),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _case(tmp: Path, src: Path, ops: list[tuple[str, int, Any]], name: str, sep: bytes) -> Path:
    p = tmp / name
    p.write_bytes(mutate(src.read_bytes(), ops, sep))
    return p


@FUZZ
@given(ops=st.lists(TEXT_OPS, min_size=1, max_size=6))
def test_nmea_reader(small: dict[str, Path], tmp_path: Path, ops: list[Any]) -> None:
    p = _case(tmp_path, small["nmea"], ops, "rtk.nmea", b",")

    def read(path: Path) -> None:
        fixes = read_rtk_log(path)
        d = fixes.data
        assert d["utc_ns"].is_sorted() and not d["utc_ns"].is_duplicated().any()
        assert (d["latitude_deg"].abs() <= 90).all() and (d["longitude_deg"].abs() <= 180).all()

    _check(p, read)
    _check(p, lambda q: read_rtk_log(q, date="2024-06-01"))


@FUZZ
@given(ops=st.lists(TEXT_OPS, min_size=1, max_size=6))
def test_pos_reader(small: dict[str, Path], tmp_path: Path, ops: list[Any]) -> None:
    p = _case(tmp_path, small["pos"], ops, "rtk.pos", b" ")

    def read(path: Path) -> None:
        d = read_rtk_log(path).data
        assert d["utc_ns"].is_sorted() and not d["utc_ns"].is_duplicated().any()
        assert (d["height_m"].abs() <= 10000).all()

    _check(p, read)


@FUZZ
@given(ops=st.lists(TEXT_OPS, min_size=1, max_size=6), gz=st.booleans())
def test_dot_csv_reader(small: dict[str, Path], tmp_path: Path, ops: list[Any], gz: bool) -> None:
    p = _case(tmp_path, small["csv"], ops, "imu_4.csv", b",")
    if gz:
        q = tmp_path / "imu_4.csv.gz"
        q.write_bytes(
            gzip.compress(p.read_bytes(), mtime=0)[: None if ops[0][0] != "truncate" else -9]
        )
        p = q
    _check(p, read_dot_csv)


@FUZZ
@given(ops=st.lists(BYTE_OPS, min_size=1, max_size=4))
def test_raw_mcap_readers(small: dict[str, Path], tmp_path: Path, ops: list[Any]) -> None:
    p = _case(tmp_path, small["raw"], ops, "raw.mcap", b",")
    _check(p, read_raw)
    _check(p, inspect_mcap)


@FUZZ
@given(ops=st.lists(BYTE_OPS, min_size=1, max_size=4))
def test_synced_mcap_reader(small: dict[str, Path], tmp_path: Path, ops: list[Any]) -> None:
    if "synced" not in small:
        pytest.skip("public MoRPINet dataset not found")
    p = _case(tmp_path, small["synced"], ops, "synced.mcap", b",")
    _check(p, read_synced)


def _same(a: Any, b: Any) -> bool:
    """Deep equality of what a reader returns (dataclasses but their ``path``, arrays with
    their dtype, NaN equal to NaN, containers, anything else by ``==``)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(
            _same(getattr(a, f.name), getattr(b, f.name))
            for f in dataclasses.fields(a)
            if f.name != "path"
        )
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
        )
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    return bool(a == b)


def _metadata_bytes(data: bytes) -> list[int]:
    """File offsets of every byte of the file's Metadata records."""
    return [
        i
        for op, pos, length in mcap_records(data)
        if op == METADATA
        for i in range(pos, pos + 9 + length)
    ]


@settings(FUZZ, max_examples=max(FUZZ.max_examples // 2, 1))
@given(at=st.integers(0, 2**31), bits=st.integers(1, 255), in_metadata=st.booleans())
def test_mcap_readers_never_return_changed_contents(
    small: dict[str, Path], tmp_path: Path, at: int, bits: int, in_metadata: bool
) -> None:
    """One changed byte of a raw or a synced MCAP (some bits flipped; half the time in a
    metadata record, which has no CRC of its own): the reader refuses the file with one
    line naming it, or returns exactly what the intact file gives (a damaged message
    index is read through). A change that comes back silently fails."""
    for key, read in (("raw", read_raw), ("synced", read_synced)):
        if key not in small:
            continue
        src = small[key].read_bytes()
        where = _metadata_bytes(src) if in_metadata else range(len(src))
        b = bytearray(src)
        b[where[at % len(where)]] ^= bits
        p = tmp_path / f"{key}.mcap"
        p.write_bytes(bytes(b))
        try:
            got = read(p)
        except MorpinetError as exc:
            _one_line_error(exc, p)
            continue
        assert _same(got, read(small[key])), (key, where[at % len(where)], bits)


ODD_JSON: list[Any] = [None, "x", "", [], {}, 1e308, -1, 2**70, True, float("nan"), 0.5]
PAYLOAD_OPS = st.lists(
    st.tuples(
        st.sampled_from(["drop", "set", "meta_drop", "meta_set", "time", "json"]),
        st.integers(0, 2**31),
        st.integers(0, 2**31),
        st.sampled_from(range(len(ODD_JSON))),
    ),
    min_size=1,
    max_size=4,
)


def _rewrite(src: Path, dst: Path, ops: list[tuple[str, int, int, int]]) -> None:
    """``src`` rewritten by the reference MCAP writer with its payloads and metadata
    mutated (a file from another tool that claims our contract). ``json``: its CDR
    channels written as JSON (with the v1 JSON Schema) from there on; a CDR message's
    ``drop`` cuts bytes off its end, ``set`` writes an odd float64 (NaN, infinities,
    huge) or breaks its CDR header."""
    import contextlib
    import json
    import struct

    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        meta = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        msgs = [(ch.id, m.log_time, m.publish_time, m.data) for _s, ch, m in reader.iter_messages()]
    msgs = [list(m) for m in msgs]
    cdr = {
        cid: summary.schemas[ch.schema_id].data
        for cid, ch in summary.channels.items()
        if ch.message_encoding == "cdr"
    }
    as_json = False
    for op, a, b, v in ops:
        if op == "json":
            for m in msgs if not as_json else []:
                # (a message damaged by an op before keeps its bytes, as they are)
                with contextlib.suppress(ValueError):
                    if m[0] in cdr:
                        m[3] = json_from_cdr(cdr[m[0]], m[3])
            as_json = True
            continue
        if op in ("drop", "set", "time"):
            m = msgs[a % len(msgs)]
            if op == "time":
                # (1 s earlier at most down to 0: a message timed twice may be at 0
                # already, and MCAP log times are unsigned)
                m[1] = [0, 2**63 - 1, max(m[1] - 10**9, 0), m[1] + 1][b % 4]
                continue
            if m[0] in cdr and not as_json:
                data = bytearray(m[3])
                if op == "drop":
                    m[3] = bytes(data[: max(len(data) - 1 - b % 8, 0)])
                elif b % 7 == 0:
                    data[1] ^= 0x01  # 00 00 00 00: big-endian CDR
                    m[3] = bytes(data)
                else:
                    at = 4 + 8 * (b % max((len(data) - 4) // 8, 1))
                    odd = [float("nan"), float("inf"), -float("inf"), 1e308, -0.0][v % 5]
                    data[at : at + 8] = struct.pack("<d", odd)
                    m[3] = bytes(data[: len(m[3])])
                continue
            try:
                obj = json.loads(m[3])
            except ValueError:  # a CDR message damaged before a json op: not JSON
                continue
            if not obj:
                continue
            key = sorted(obj)[b % len(obj)]
            if op == "drop":
                del obj[key]
            else:
                obj[key] = ODD_JSON[v]
            m[3] = json.dumps(obj).encode()
        else:
            name, rec = meta[a % len(meta)]
            if not rec:
                continue
            key = sorted(rec)[b % len(rec)]
            if op == "meta_drop":
                del rec[key]
            else:
                rec[key] = ["", "{", "[1, 2]", "null", "x"][v % 5]
    msgs.sort(key=lambda m: m[1])
    with open(dst, "wb") as g:
        w = Writer(g)
        w.start(profile="", library="another tool")
        sids = {
            sid: w.register_schema(x.name, x.encoding, x.data) for sid, x in summary.schemas.items()
        }
        v1 = w.register_schema("morpinet.RawImu", "jsonschema", schema_bytes("morpinet.RawImu"))
        cids = {
            cid: w.register_channel(
                ch.topic,
                "json" if as_json and cid in cdr else ch.message_encoding,
                v1 if as_json and cid in cdr else sids.get(ch.schema_id, 0),
                ch.metadata,
            )
            for cid, ch in summary.channels.items()
        }
        for name, rec in meta:
            w.add_metadata(name, rec)
        for cid, log, pub, data in msgs:
            w.add_message(cids[cid], log, data, pub)
        w.finish()


@settings(FUZZ, max_examples=max(FUZZ.max_examples // 2, 1))
@given(ops=PAYLOAD_OPS)
def test_raw_mcap_reader_on_foreign_payloads(
    small: dict[str, Path], tmp_path: Path, ops: list[Any]
) -> None:
    p = tmp_path / "foreign.mcap"
    _rewrite(small["raw"], p, ops)
    _check(p, read_raw)
    _check(p, inspect_mcap)


YAML_OPS = st.one_of(
    TEXT_OPS,
    st.tuples(st.just("field"), st.integers(0, 2**31), st.tuples(st.just(1), st.sampled_from(ODD))),
)


@FUZZ
@given(ops=st.lists(YAML_OPS, min_size=1, max_size=5), sources=st.booleans())
def test_pipeline_loader(
    small: dict[str, Path], tmp_path: Path, ops: list[Any], sources: bool
) -> None:
    (tmp_path / "pipelines").mkdir(exist_ok=True)
    p = tmp_path / "pipelines" / "sample.yaml"
    p.write_bytes(mutate(small["pipeline"].read_bytes(), ops, b":"))
    try:
        pipe = load_pipeline(p, check_sources=sources)
    except MorpinetError as exc:
        _one_line_error(exc, p)
        return
    assert pipe.windows.samples == 24
    assert pipe.training_config is not None and pipe.evaluation_config is not None
    assert all(isinstance(getattr(pipe.cleaning, k), bool) for k in ("drop_first_window",))


def test_mutate_is_deterministic() -> None:
    """The mutation helper itself: same ops, same bytes; a field op changes one field."""
    src = b"$GNGGA,1,2,3\n$GNRMC,4,5\n"
    ops = [("field", 0, (2, "x")), ("dupline", 1, 0)]
    assert mutate(src, ops) == mutate(src, ops) == b"$GNGGA,1,x,3\n$GNRMC,4,5\n$GNRMC,4,5\n"
