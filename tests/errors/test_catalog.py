"""The bad-input catalog: every verb, real files mutated at test time.

Each case copies real files (the sample, the public dataset's gain crops, and
files the tools wrote from them: raw and synced MCAP, a dataset, a model; see
realfiles.py) into its own folder, breaks one thing, runs the CLI in-process and
asserts: exit status 1, exactly one stderr line, starting ``error:``, naming the
file (and the line or field where one exists), no traceback, and no file left
behind: the case folder holds exactly the files it held before the run (no
output, no hidden temporary file).
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap_bytes import CHUNK, json_from_cdr, mcap_records, replaced_in_metadata
from realfiles import Real, files_under, run_cli, set_field

from morpinet_data.core.schema_files import schema_bytes

VERBS = (
    "ingest",
    "sync",
    "import-published",
    "plan",
    "windows",
    "train",
    "evaluate",
    "export-onnx",
    "inspect",
    "navigate",
    "ingest-sync",
    "export-bag",
)


@dataclass
class Case:
    args: list[object]
    needles: list[str] = field(default_factory=list)  # in the error line
    code: int = 1


@dataclass
class Ctx:
    d: Path  # the case's own folder
    real: Real

    def need_public(self) -> None:
        if self.real.mini_build is None:
            pytest.skip("public MoRPINet dataset not found")


CASES: dict[str, tuple[str, Callable[[Ctx], Case]]] = {}


def case(verb: str, name: str) -> Callable[[Callable[[Ctx], Case]], Callable[[Ctx], Case]]:
    def deco(fn: Callable[[Ctx], Case]) -> Callable[[Ctx], Case]:
        CASES[f"{verb}:{name}"] = (verb, fn)
        return fn

    return deco


# --------------------------------------------------------------------------- helpers


def _gga(c: Ctx) -> list[int]:
    return [i for i, ln in enumerate(c.real.nmea_lines) if ln[3:6] == "GGA"]


def _nmea(c: Ctx, lines: list[str], name: str = "rtk.nmea") -> Path:
    p = c.d / name
    p.write_text("\n".join(lines) + "\n")
    return p


def _ingest_rtk(c: Ctx, rtk: Path, *extra: object) -> list[object]:
    return ["ingest", "--imu", c.real.small_csv, "--rtk", rtk, "--out", c.d / "out.mcap", *extra]


def _import_one(root: Path, recording: str, out: Path) -> list[object]:
    return ["import-published", "--root", root, "--recording", recording, "--out", out]


def _gga_field(c: Ctx, k: int, index: int, value: str) -> tuple[Path, int]:
    """The log with field ``index`` of GGA number ``k`` replaced; (file, its 1-based line)."""
    lines = list(c.real.nmea_lines)
    i = _gga(c)[k]
    lines[i] = set_field(lines[i], index, value)
    return _nmea(c, lines), i + 1


def _csv_lines(c: Ctx) -> list[str]:
    return c.real.small_csv.read_text().splitlines(keepends=True)


def _pos_lines(c: Ctx) -> list[str]:
    return c.real.pos.read_text().splitlines()


def _pos(c: Ctx, lines: list[str]) -> Path:
    p = c.d / "rtk.pos"
    p.write_text("\n".join(lines) + "\n")
    return p


def _first_pos_data(lines: list[str]) -> int:
    return next(i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("%"))


def _pipeline(c: Ctx, src: Path, edit: Callable[[str], str], name: str = "p.yaml") -> Path:
    (c.d / "pipelines").mkdir(exist_ok=True)
    p = c.d / "pipelines" / name
    text = src.read_text()
    new = edit(text)
    assert new != text, "the mutation changed nothing"
    p.write_bytes(new.encode("utf-8", "surrogateescape"))
    return p


def _sample_pipeline(c: Ctx, edit: Callable[[str], str]) -> Path:
    from realfiles import REPO

    src = (REPO / "pipelines" / "sample.yaml").read_text()
    src = src.replace("data/sample/", f"{REPO}/data/sample/")
    (c.d / "orig.yaml").write_text(src)
    return _pipeline(c, c.d / "orig.yaml", edit)


def _mini(c: Ctx, edit: Callable[[str], str] | None = None) -> Path:
    c.need_public()
    assert c.real.mini_pipeline is not None
    if edit is None:
        (c.d / "pipelines").mkdir(exist_ok=True)
        p = c.d / "pipelines" / "mini.yaml"
        shutil.copy(c.real.mini_pipeline, p)
        return p
    return _pipeline(c, c.real.mini_pipeline, edit, "mini.yaml")


def _mini_build(c: Ctx) -> Path:
    """A copy of the mini pipeline's build folder (synced MCAPs, dataset, model)."""
    c.need_public()
    assert c.real.mini_build is not None
    dst = c.d / "build"
    shutil.copytree(c.real.mini_build, dst)
    return dst


def _model(c: Ctx) -> Path:
    return _mini_build(c) / "models" / "mini"


def _mutate_bytes(src: Path, dst: Path, how: str) -> Path:
    b = bytearray(src.read_bytes())
    n = len(b)
    if how == "truncate":
        b = b[: n // 2]
    elif how == "random":
        b = bytearray(np.random.default_rng(8).integers(0, 256, n, dtype=np.uint8).tobytes())
    elif how == "empty":
        b = bytearray()
    elif how == "flip_middle":  # inside the compressed records of a chunk (not an index)
        chunks = [(pos, ln) for op, pos, ln in mcap_records(bytes(b)) if op == CHUNK]
        pos, ln = min(chunks, key=lambda c: abs(c[0] - n // 3))
        start = pos + 9 + ln // 2  # the middle of its body: past the fixed fields
        for i in range(start, min(start + 400, pos + 9 + ln), 3):
            b[i] ^= 0x55
    elif how == "tail":
        b = b[: n - 17]
    elif how == "deflate":  # a gzip file's first deflate block header (after a 10-byte header)
        assert b[:2] == b"\x1f\x8b" and not b[3] & 0x08, "a gzip file without a file name"
        b[12:16] = b"\xff" * 4
    else:  # pragma: no cover
        raise ValueError(how)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(bytes(b))
    return dst


def _corrupt_record(src: Path, dst: Path, opcode: int, value: int = 0xFF) -> Path:
    b = bytearray(src.read_bytes())
    _op, pos, ln = next(r for r in mcap_records(bytes(b)) if r[0] == opcode)
    for i in range(pos + 9 + 8, pos + 9 + min(ln, 256)):
        b[i] = value
    dst.write_bytes(bytes(b))
    return dst


def _metadata_changed(src: Path, dst: Path, old: bytes, new: bytes) -> Path:
    """``src`` with :func:`replaced_in_metadata` written to ``dst``."""
    dst.write_bytes(replaced_in_metadata(src.read_bytes(), old, new))
    return dst


def _rewritten_raw_mcap(
    c: Ctx,
    imu_schema: Callable[[Any], tuple[str, str, bytes, str]],
    imu_message: Callable[[Any, bytes], bytes],
) -> Path:
    """The raw MCAP rewritten by the reference writer (a file from another tool that
    claims the raw contract): each ``/imu/`` channel takes ``imu_schema(its schema)``
    (schema name, schema encoding, schema data, message encoding) and each of its
    messages ``imu_message(its schema, its data)``; the rest as it was."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    out = c.d / "foreign.mcap"
    with open(c.real.raw_mcap, "rb") as f, open(out, "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        w = Writer(g)
        w.start(profile="", library="another tool")
        sids = {
            sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()
        }
        imu_sids: dict[tuple[str, str, bytes], int] = {}
        cids: dict[int, int] = {}
        for cid, ch in summary.channels.items():
            enc, sid = ch.message_encoding, sids.get(ch.schema_id, 0)
            if ch.topic.startswith("/imu/"):
                name, s_enc, data, enc = imu_schema(summary.schemas[ch.schema_id])
                if (name, s_enc, data) not in imu_sids:
                    imu_sids[(name, s_enc, data)] = w.register_schema(name, s_enc, data)
                sid = imu_sids[(name, s_enc, data)]
            cids[cid] = w.register_channel(ch.topic, enc, sid, ch.metadata)
        for rec in reader.iter_metadata():
            w.add_metadata(rec.name, rec.metadata)
        for schema, ch, msg in reader.iter_messages():
            data = imu_message(schema, msg.data) if ch.topic.startswith("/imu/") else msg.data
            w.add_message(cids[ch.id], msg.log_time, data, msg.publish_time, msg.sequence)
        w.finish()
    return out


def _foreign_raw_mcap(c: Ctx, drop: str) -> Path:
    """The raw MCAP rewritten by another tool with field ``drop`` removed from every IMU
    message, its IMU channels as JSON (the v1 contract, with its JSON Schema)."""
    v1 = ("morpinet.RawImu", "jsonschema", schema_bytes("morpinet.RawImu"), "json")

    def schema(s: Any) -> tuple[str, str, bytes, str]:
        return v1 if s.encoding == "ros2msg" else (s.name, s.encoding, s.data, "json")

    def message(s: Any, data: bytes) -> bytes:
        obj = json.loads(json_from_cdr(s.data, data) if s.encoding == "ros2msg" else data)
        obj.pop(drop, None)
        return json.dumps(obj).encode()

    return _rewritten_raw_mcap(c, schema, message)


# --------------------------------------------------------------------------- ingest


@case("ingest", "imu file missing")
def _(c: Ctx) -> Case:
    return Case(
        ["ingest", "--imu", c.d / "nope_4.csv", "--rtk", c.real.pos, "--out", c.d / "o.mcap"],
        ["nope_4.csv"],
    )


@case("ingest", "imu export a named pipe")
def _(c: Ctx) -> Case:
    os.mkfifo(c.d / "fifo_4.csv")  # never opened: refused before any read
    return Case(
        ["ingest", "--imu", c.d / "fifo_4.csv", "--rtk", c.real.pos, "--out", c.d / "o.mcap"],
        ["fifo_4.csv", "is a FIFO (named pipe), expected a regular file (IMU export)"],
    )


@case("ingest", "rtk file missing")
def _(c: Ctx) -> Case:
    return Case(_ingest_rtk(c, c.d / "nope.nmea"), ["nope.nmea"])


@case("ingest", "out without .mcap")
def _(c: Ctx) -> Case:
    args = _ingest_rtk(c, c.real.pos)
    args[-1] = c.d / "out.txt"
    return Case(args, ["out.txt", ".mcap"])


@case("ingest", "out is a folder")
def _(c: Ctx) -> Case:
    (c.d / "dir.mcap").mkdir()
    args = _ingest_rtk(c, c.real.pos)
    args[-1] = c.d / "dir.mcap"
    return Case(args, ["dir.mcap", "directory"])


@case("ingest", "out under a regular file")
def _(c: Ctx) -> Case:
    (c.d / "afile").write_text("x")
    args = _ingest_rtk(c, c.real.pos)
    args[-1] = c.d / "afile" / "o.mcap"
    return Case(args, ["afile"])


@case("ingest", "date month 13")
def _(c: Ctx) -> Case:
    lines = [ln for ln in c.real.nmea_lines if ln[3:6] == "GGA"]
    return Case([*_ingest_rtk(c, _nmea(c, lines)), "--date", "2024-13-45"], ["rtk.nmea", "--date"])


@case("ingest", "date feb 30")
def _(c: Ctx) -> Case:
    lines = [ln for ln in c.real.nmea_lines if ln[3:6] == "GGA"]
    return Case([*_ingest_rtk(c, _nmea(c, lines)), "--date", "2023-02-30"], ["rtk.nmea", "--date"])


@case("ingest", "date not iso")
def _(c: Ctx) -> Case:
    return Case([*_ingest_rtk(c, c.real.pos), "--date", "01/06/2024"], ["rtk_g.pos", "--date"])


@case("ingest", "gga only without date")
def _(c: Ctx) -> Case:
    lines = [ln for ln in c.real.nmea_lines if ln[3:6] == "GGA"]
    return Case(_ingest_rtk(c, _nmea(c, lines)), ["rtk.nmea", "--date"])


# One field of one GGA sentence replaced: (case, GGA number, field, value, what the
# error must name besides its file:line).
_GGA_FIELD_CASES = [
    ("gga latitude 95", 50, 2, "9500.00000000", ("latitude",)),
    ("gga longitude 200", 60, 4, "20000.00000000", ("longitude",)),
    ("gga latitude minutes 75", 70, 2, "3275.00000000", ("minutes",)),
    ("gga hemisphere Q", 80, 3, "Q", ("hemisphere",)),
    ("gga altitude 99999 m", 90, 9, "99999.0", ("altitude",)),
    ("gga time 25 h", 100, 1, "250000.00", ("time",)),
    ("gga quality 12", 110, 6, "12", ("quality",)),
    ("gga time unreadable", 120, 1, "ab0000.00", ()),
]


def _gga_field_case(
    k: int, index: int, value: str, words: tuple[str, ...]
) -> Callable[[Ctx], Case]:
    def make(c: Ctx) -> Case:
        p, line = _gga_field(c, k, index, value)
        return Case(_ingest_rtk(c, p), [f"rtk.nmea:{line}:", *words])

    return make


for _name, _k, _index, _value, _words in _GGA_FIELD_CASES:
    case("ingest", _name)(_gga_field_case(_k, _index, _value, _words))


@case("ingest", "rmc date 45 13")
def _(c: Ctx) -> Case:
    lines = list(c.real.nmea_lines)
    i = next(i for i, ln in enumerate(lines) if ln[3:6] == "RMC")
    lines[i] = set_field(lines[i], 9, "451324")
    return Case(_ingest_rtk(c, _nmea(c, lines)), [f"rtk.nmea:{i + 1}:", "date"])


@case("ingest", "two different fixes for one epoch")
def _(c: Ctx) -> Case:
    lines = list(c.real.nmea_lines)
    i = _gga(c)[200]
    lines.insert(i + 1, set_field(lines[i], 9, "45.0"))
    return Case(_ingest_rtk(c, _nmea(c, lines)), [f"rtk.nmea:{i + 2}:", "epoch"])


@case("ingest", "rtk log empty")
def _(c: Ctx) -> Case:
    (c.d / "rtk.nmea").write_bytes(b"")
    return Case(_ingest_rtk(c, c.d / "rtk.nmea"), ["rtk.nmea", "empty file (0 bytes)"])


@case("ingest", "rtk greis log empty")
def _(c: Ctx) -> Case:
    (c.d / "rtk.jps").write_bytes(b"")
    return Case(_ingest_rtk(c, c.d / "rtk.jps"), ["rtk.jps", "empty file (0 bytes)"])


@case("ingest", "rtk log random bytes")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.pos, c.d / "rtk.log", "random")
    return Case(_ingest_rtk(c, p), ["rtk.log"])


@case("ingest", "rtk log every checksum wrong")
def _(c: Ctx) -> Case:
    lines = [ln[:-2] + ("00" if ln[-2:] != "00" else "11") for ln in c.real.nmea_lines]
    first = next(i for i, ln in enumerate(lines) if ln[3:7] == "GGA,") + 1
    return Case(
        _ingest_rtk(c, _nmea(c, lines)),
        ["rtk.nmea", "GGA", f"checksum, the first on line {first}"],
    )


@case("ingest", "rtk log gzip of blank lines")
def _(c: Ctx) -> Case:
    p = c.d / "rtk.nmea.gz"
    p.write_bytes(gzip.compress(b"\r\n\n  \n"))
    return Case(_ingest_rtk(c, p), ["rtk.nmea.gz", "empty file (6 bytes, blank lines only once"])


@case("ingest", "rtk gzip truncated")
def _(c: Ctx) -> Case:
    from realfiles import SAMPLE

    p = _mutate_bytes(SAMPLE / "rtk_g.nmea.gz", c.d / "rtk_g.nmea.gz", "truncate")
    return Case(_ingest_rtk(c, p), ["rtk_g.nmea.gz"])


@case("ingest", "pos latitude 95")
def _(c: Ctx) -> Case:
    lines = _pos_lines(c)
    i = _first_pos_data(lines) + 30
    t = lines[i].split()
    t[2] = "95.000000000"
    lines[i] = "  ".join(t)
    return Case(_ingest_rtk(c, _pos(c, lines)), [f"rtk.pos:{i + 1}:", "latitude"])


@case("ingest", "pos height -5000 m")
def _(c: Ctx) -> Case:
    lines = _pos_lines(c)
    i = _first_pos_data(lines) + 40
    t = lines[i].split()
    t[4] = "-5000.0000"
    lines[i] = "  ".join(t)
    return Case(_ingest_rtk(c, _pos(c, lines)), [f"rtk.pos:{i + 1}:", "height"])


@case("ingest", "pos date 2024/13/45")
def _(c: Ctx) -> Case:
    lines = _pos_lines(c)
    i = _first_pos_data(lines) + 10
    t = lines[i].split()
    t[0] = "2024/13/45"
    lines[i] = "  ".join(t)
    return Case(_ingest_rtk(c, _pos(c, lines)), [f"rtk.pos:{i + 1}:"])


@case("ingest", "pos Q 9")
def _(c: Ctx) -> Case:
    lines = _pos_lines(c)
    i = _first_pos_data(lines) + 5
    t = lines[i].split()
    t[5] = "9"
    lines[i] = "  ".join(t)
    return Case(_ingest_rtk(c, _pos(c, lines)), [f"rtk.pos:{i + 1}:", "Q=9"])


@case("ingest", "pos ecef header")
def _(c: Ctx) -> Case:
    lines = _pos_lines(c)
    h = max(i for i, ln in enumerate(lines) if ln.startswith("%") and "latitude" in ln)
    lines[h] = lines[h].replace("latitude(deg)", "x-ecef(m)").replace("longitude(deg)", "y-ecef(m)")
    return Case(_ingest_rtk(c, _pos(c, lines)), [f"rtk.pos:{h + 1}:", "ECEF"])


@case("ingest", "pos two solutions one epoch")
def _(c: Ctx) -> Case:
    lines = _pos_lines(c)
    i = _first_pos_data(lines) + 20
    t = lines[i].split()
    t[4] = f"{float(t[4]) + 3:.4f}"
    lines.insert(i + 1, "  ".join(t))
    return Case(_ingest_rtk(c, _pos(c, lines)), [f"rtk.pos:{i + 2}:", "epoch"])


@case("ingest", "pos short line")
def _(c: Ctx) -> Case:
    lines = _pos_lines(c)
    i = _first_pos_data(lines) + 15
    lines[i] = " ".join(lines[i].split()[:4])
    return Case(_ingest_rtk(c, _pos(c, lines)), [f"rtk.pos:{i + 1}:"])


@case("ingest", "same export twice")
def _(c: Ctx) -> Case:
    args = _ingest_rtk(c, c.real.pos)
    return Case([*args[:3], "--imu", c.real.small_csv, *args[3:]], ["raw_imu_g_4.csv", "IMU id"])


@case("ingest", "csv empty")
def _(c: Ctx) -> Case:
    (c.d / "imu_4.csv").write_bytes(b"")
    return Case(
        ["ingest", "--imu", c.d / "imu_4.csv", "--rtk", c.real.pos, "--out", c.d / "o.mcap"],
        ["imu_4.csv"],
    )


@case("ingest", "csv random bytes")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.small_csv, c.d / "imu_4.csv", "random")
    return Case(["ingest", "--imu", p, "--rtk", c.real.pos, "--out", c.d / "o.mcap"], ["imu_4.csv"])


@case("ingest", "csv header only")
def _(c: Ctx) -> Case:
    p = c.d / "imu_4.csv"
    p.write_text("".join(_csv_lines(c)[:2]))
    return Case(["ingest", "--imu", p, "--rtk", c.real.pos, "--out", c.d / "o.mcap"], ["imu_4.csv"])


@case("ingest", "csv header without its newline")
def _(c: Ctx) -> Case:
    p = c.d / "imu_4.csv"
    p.write_text("".join(_csv_lines(c)[:2]).rstrip("\n"))
    return Case(["ingest", "--imu", p, "--rtk", c.real.pos, "--out", c.d / "o.mcap"], ["imu_4.csv"])


@case("ingest", "csv gyro column missing")
def _(c: Ctx) -> Case:
    lines = _csv_lines(c)
    lines[1] = lines[1].replace("Gyr_Z", "Temperature")
    p = c.d / "imu_4.csv"
    p.write_text("".join(lines))
    return Case(["ingest", "--imu", p, "--rtk", c.real.pos, "--out", c.d / "o.mcap"], ["imu_4.csv"])


@case("ingest", "csv gzip truncated")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.csv4, c.d / "raw_imu_g_4.csv.gz", "truncate")
    return Case(
        ["ingest", "--imu", p, "--rtk", c.real.pos, "--out", c.d / "o.mcap"], ["raw_imu_g_4"]
    )


@case("ingest", "csv gzip with damaged deflate data")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.csv4, c.d / "raw_imu_g_4.csv.gz", "deflate")
    return Case(
        ["ingest", "--imu", p, "--rtk", c.real.pos, "--out", c.d / "o.mcap"],
        ["raw_imu_g_4.csv.gz", "broken gzip stream"],
    )


@case("ingest", "rtk gzip with damaged deflate data")
def _(c: Ctx) -> Case:
    from realfiles import SAMPLE

    p = _mutate_bytes(SAMPLE / "rtk_g.nmea.gz", c.d / "rtk_g.nmea.gz", "deflate")
    return Case(_ingest_rtk(c, p), ["rtk_g.nmea.gz", "broken gzip stream"])


@case("ingest", "imu export is a folder")
def _(c: Ctx) -> Case:
    (c.d / "exports_4").mkdir()
    return Case(
        ["ingest", "--imu", c.d / "exports_4", "--rtk", c.real.pos, "--out", c.d / "o.mcap"],
        ["exports_4", "is a directory"],
    )


@case("ingest", "csv text in a number field")
def _(c: Ctx) -> Case:
    lines = _csv_lines(c)
    lines[500] = lines[500].replace(",", ", abc,", 1).replace(", abc, ", ", abc", 1)
    f = lines[500].split(",")
    f[5] = " abc"
    lines[500] = ",".join(f)
    p = c.d / "imu_4.csv"
    p.write_text("".join(lines))
    return Case(
        ["ingest", "--imu", p, "--rtk", c.real.pos, "--out", c.d / "o.mcap"], ["imu_4.csv:501"]
    )


# --------------------------------------------------------------------------- sync


@case("sync", "raw mcap missing")
def _(c: Ctx) -> Case:
    return Case(["sync", c.d / "nope.mcap", "--out", c.d / "s.mcap"], ["nope.mcap"])


@case("sync", "raw mcap a character device")
def _(c: Ctx) -> Case:
    return Case(
        ["sync", "/dev/null", "--out", c.d / "s.mcap"],
        ["/dev/null", "is a character device, expected a regular file (raw MCAP)"],
    )


@case("sync", "raw mcap random bytes")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.raw_mcap, c.d / "g.mcap", "random")
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["g.mcap"])


@case("sync", "raw mcap truncated")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.raw_mcap, c.d / "g.mcap", "truncate")
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["g.mcap", "truncated"])


@case("sync", "raw mcap chunk crc")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.raw_mcap, c.d / "g.mcap", "flip_middle")
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["g.mcap"])


@case("sync", "raw mcap chunk index corrupt")
def _(c: Ctx) -> Case:
    p = _corrupt_record(c.real.raw_mcap, c.d / "g.mcap", 0x08, 0x7F)
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["g.mcap"])


@case("sync", "raw mcap statistics corrupt")
def _(c: Ctx) -> Case:
    p = _corrupt_record(c.real.raw_mcap, c.d / "g.mcap", 0x0B, 0x01)
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["g.mcap"])


@case("sync", "raw mcap metadata value changed")
def _(c: Ctx) -> Case:
    p = _metadata_changed(c.real.raw_mcap, c.d / "g.mcap", b'"gyro": "deg/s"', b'"gyro": "rad/s"')
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["g.mcap", "data section CRC mismatch"])


@case("sync", "raw mcap footer cut")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.raw_mcap, c.d / "g.mcap", "tail")
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["g.mcap"])


@case("sync", "synced mcap given")
def _(c: Ctx) -> Case:
    p = c.d / "s_in.mcap"
    shutil.copy(c.real.synced_mcap, p)
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["s_in.mcap"])


@case("sync", "foreign mcap without packet_counter")
def _(c: Ctx) -> Case:
    p = _foreign_raw_mcap(c, "packet_counter")
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["foreign.mcap", "packet_counter"])


@case("sync", "foreign cdr mcap without packet_counter")
def _(c: Ctx) -> Case:
    """The IMU channels as CDR of a flat type without packet_counter (its .msg says so)."""
    from morpinet_data.mcap.cdr import FlatMessage, encode_flat, parse_flat_msg

    def no_counter(text: bytes) -> bytes:
        lines = [ln for ln in text.decode().splitlines() if "packet_counter" not in ln]
        return ("\n".join(lines) + "\n").encode()

    types: dict[bytes, tuple[FlatMessage, FlatMessage]] = {}  # schema data -> (old, new)

    def message(s: Any, data: bytes) -> bytes:
        if s.data not in types:
            types[s.data] = (
                parse_flat_msg(s.data.decode()),
                parse_flat_msg(no_counter(s.data).decode()),
            )
        old, new = types[s.data]
        row = old.decode_one(data)
        return encode_flat(new, {k: [v] for k, v in row.items()}).tobytes()  # type: ignore[arg-type]

    out = _rewritten_raw_mcap(c, lambda s: (s.name, s.encoding, no_counter(s.data), "cdr"), message)
    return Case(["sync", out, "--out", c.d / "s.mcap"], ["foreign.mcap", "packet_counter"])


@case("sync", "foreign mcap without gyro")
def _(c: Ctx) -> Case:
    p = _foreign_raw_mcap(c, "gyro_x_dps")
    return Case(["sync", p, "--out", c.d / "s.mcap"], ["foreign.mcap"])


@case("sync", "report not json")
def _(c: Ctx) -> Case:
    return Case(
        ["sync", c.real.raw_mcap, "--out", c.d / "s.mcap", "--report", c.d / "r.txt"], ["r.txt"]
    )


@case("sync", "plot not png")
def _(c: Ctx) -> Case:
    return Case(
        ["sync", c.real.raw_mcap, "--out", c.d / "s.mcap", "--plot", c.d / "p.jpg"], ["p.jpg"]
    )


@case("sync", "out not mcap")
def _(c: Ctx) -> Case:
    return Case(["sync", c.real.raw_mcap, "--out", c.d / "s.bin"], ["s.bin"])


def _ingest_full(c: Ctx, rtk: Path, csv5: Path | None = None) -> Path:
    raw = c.d / "raw.mcap"
    r = run_cli(
        "ingest",
        "--imu",
        c.real.csv4,
        "--imu",
        f"5={csv5 or c.real.csv5}",
        "--rtk",
        rtk,
        "--out",
        raw,
    )
    assert r.exit_code == 0, r.stderr
    return raw


@case("sync", "no fixed epochs (all float)")
def _(c: Ctx) -> Case:
    lines = [set_field(ln, 6, "5") if ln[3:6] == "GGA" else ln for ln in c.real.nmea_lines]
    raw = _ingest_full(c, _nmea(c, lines))
    return Case(["sync", raw, "--out", c.d / "s.mcap"], ["raw.mcap", "no fixed RTK epochs"])


@case("sync", "rtk never moves")
def _(c: Ctx) -> Case:
    first = next(ln for ln in c.real.nmea_lines if ln[3:6] == "GGA").split(",")
    lines = []
    for ln in c.real.nmea_lines:
        if ln[3:6] in ("GGA", "RMC"):
            k = (2, 4) if ln[3:6] == "GGA" else (3, 5)
            ln = set_field(set_field(ln, k[0], first[2]), k[1], first[4])
        lines.append(ln)
    raw = _ingest_full(c, _nmea(c, lines))
    return Case(["sync", raw, "--out", c.d / "s.mcap"], ["raw.mcap", "no motion"])


@case("sync", "shared clock but imu 5 moves otherwise")
def _(c: Ctx) -> Case:
    lines = gzip.decompress(c.real.csv5.read_bytes()).decode().splitlines(keepends=True)
    head, rows = lines[:2], lines[2:]
    cols = head[1].split(",")
    g = [cols.index(n) for n in ("Gyr_X", "Gyr_Y", "Gyr_Z")]
    split = [r.split(",") for r in rows]
    gyro = [[f[k] for k in g] if len(f) == len(cols) else None for f in split]
    n = len(split)
    out = []
    for i, f in enumerate(split):  # the gyro of the row half a recording away
        other = gyro[(i + n // 2) % n]
        if other is not None and len(f) == len(cols):
            for k, v in zip(g, other, strict=True):
                f[k] = v
        out.append(",".join(f))
    p = c.d / "raw_imu_g_5.csv"
    p.write_text("".join(head + out))
    raw = _ingest_full(c, c.real.pos, p)
    return Case(["sync", raw, "--out", c.d / "s.mcap"], ["raw.mcap", "imu 5", "correlate"])


@case("sync", "out under a regular file")
def _(c: Ctx) -> Case:
    (c.d / "afile").write_text("x")
    return Case(["sync", c.real.raw_mcap, "--out", c.d / "afile" / "s.mcap"], ["afile"])


@case("sync", "report is a folder")
def _(c: Ctx) -> Case:
    (c.d / "r.json").mkdir()
    return Case(
        ["sync", c.real.raw_mcap, "--out", c.d / "s.mcap", "--report", c.d / "r.json"], ["r.json"]
    )


@case("sync", "plot under a regular file")
def _(c: Ctx) -> Case:
    (c.d / "afile").write_text("x")
    return Case(
        ["sync", c.real.raw_mcap, "--out", c.d / "s.mcap", "--plot", c.d / "afile" / "p.png"],
        ["afile"],
    )


# --------------------------------------------------------------------------- import-published


def _root_copy(c: Ctx) -> Path:
    """The public dataset as symlinks, so one file can be replaced."""
    c.need_public()
    assert c.real.data_root is not None
    src = c.real.data_root / "dataset" / "syncdata"
    dst = c.d / "root" / "dataset" / "syncdata"
    for sub in ("rtk", "imu", "morpi_train/rtk", "morpi_train/imu"):
        (dst / sub).mkdir(parents=True)
        for f in (src / sub).iterdir():
            os.symlink(f, dst / sub / f.name)
    return c.d / "root"


def _replace(link: Path, how: str) -> Path:
    real = link.resolve()
    link.unlink()
    return _mutate_bytes(real, link, how)


@case("import-published", "root missing")
def _(c: Ctx) -> Case:
    return Case(
        _import_one(c.d / "nope", "g", c.d / "g.mcap"),
        ["nope"],
    )


@case("import-published", "root not the dataset")
def _(c: Ctx) -> Case:
    (c.d / "other" / "dataset").mkdir(parents=True)
    return Case(
        _import_one(c.d / "other", "g", c.d / "g.mcap"),
        ["other: not the public MoRPINet dataset"],
    )


@case("import-published", "trajectory a has no imu files")
def _(c: Ctx) -> Case:
    root = _root_copy(c)
    return Case(
        _import_one(root, "a", c.d / "a.mcap"),
        ["IMU_a"],
    )


@case("import-published", "unknown trajectory")
def _(c: Ctx) -> Case:
    root = _root_copy(c)
    return Case(
        _import_one(root, "zz", c.d / "z.mcap"),
        ["ned_zz.npy"],
    )


@case("import-published", "imu npy truncated")
def _(c: Ctx) -> Case:
    root = _root_copy(c)
    _replace(root / "dataset/syncdata/morpi_train/imu/IMU_j.npy", "truncate")
    return Case(
        _import_one(root, "morpi_train/j", c.d / "j.mcap"),
        ["IMU_j.npy"],
    )


@case("import-published", "imu npy header damaged")
def _(c: Ctx) -> Case:
    """Byte 10 of the header (its dict literal) set to a quote: numpy's header parser
    raised tokenize.TokenError (an internal error) before the reader caught it."""
    root = _root_copy(c)
    link = root / "dataset/syncdata/morpi_train/imu/IMU_j.npy"
    b = bytearray(link.read_bytes())
    b[10] = ord("'")
    link.unlink()  # a symlink into the shared dataset: replaced, never written through
    link.write_bytes(bytes(b))
    return Case(_import_one(root, "morpi_train/j", c.d / "j.mcap"), ["IMU_j.npy", "header"])


@case("import-published", "rtk npy empty")
def _(c: Ctx) -> Case:
    root = _root_copy(c)
    link = root / "dataset/syncdata/morpi_train/rtk/ned_k.npy"
    link.unlink()  # a symlink into the shared dataset: replaced, never written through
    link.write_bytes(b"")
    return Case(_import_one(root, "morpi_train/k", c.d / "k.mcap"), ["ned_k.npy", "not a readable"])


@case("import-published", "rtk npy random bytes")
def _(c: Ctx) -> Case:
    root = _root_copy(c)
    _replace(root / "dataset/syncdata/morpi_train/rtk/ned_k.npy", "random")
    return Case(
        _import_one(root, "morpi_train/k", c.d / "k.mcap"),
        ["ned_k.npy"],
    )


@case("import-published", "imu npy wrong length")
def _(c: Ctx) -> Case:
    root = _root_copy(c)
    p = root / "dataset/syncdata/morpi_train/imu/IMU_j.npy"
    a = np.load(p.resolve())
    p.unlink()
    np.save(p, a[: len(a) // 2 + 5])
    return Case(
        _import_one(root, "morpi_train/j", c.d / "j.mcap"),
        ["IMU_j.npy"],
    )


@case("import-published", "imu npy with nan")
def _(c: Ctx) -> Case:
    root = _root_copy(c)
    p = root / "dataset/syncdata/morpi_train/imu/IMU_j.npy"
    a = np.load(p.resolve()).astype(np.float64)
    a.reshape(-1)[1000] = np.nan
    p.unlink()
    np.save(p, a)
    return Case(
        _import_one(root, "morpi_train/j", c.d / "j.mcap"),
        ["IMU_j.npy"],
    )


@case("import-published", "out not mcap")
def _(c: Ctx) -> Case:
    root = _root_copy(c)
    return Case(
        _import_one(root, "morpi_train/j", c.d / "j.x"),
        ["j.x"],
    )


# --------------------------------------------------------------------------- plan


def _pipe_case(verb: str, name: str, edit: Callable[[str], str], needles: list[str]) -> None:
    """A sample-pipeline mutation, run by ``verb`` (needles: position and field)."""

    def build(c: Ctx) -> Case:
        p = _sample_pipeline(c, edit)
        args: list[object]
        if verb == "plan":
            args = ["plan", p]
        elif verb == "windows":
            args = ["windows", p, "--build", c.d / "build"]
        elif verb == "train":
            args = ["train", p, "--build", c.d / "build"]
        else:
            c.need_public()
            assert c.real.mini_build is not None
            args = [
                "evaluate",
                p,
                "--model",
                c.real.mini_build / "models" / "mini",
                "--build",
                c.d / "build",
            ]
        return Case(args, ["p.yaml", *needles])

    CASES[f"{verb}:pipeline {name}"] = (verb, build)


_pipe_case("plan", "yaml unclosed flow", lambda t: t.replace('"5": ', '"5": ['), [":12:"])
_pipe_case("plan", "yaml tab indent", lambda t: t.replace("  - name: g", "\t- name: g"), [":9:"])
_pipe_case(
    "plan", "yaml bad indent", lambda t: t.replace("    source: raw", "      source: raw"), [":10:"]
)
_pipe_case("plan", "unknown top key", lambda t: t + "colour: red\n", ["colour"])
_pipe_case("plan", "unknown split", lambda t: t.replace("split: test", "split: testing"), ["split"])
_pipe_case(
    "plan", "unknown source", lambda t: t.replace("source: raw", "source: cloud"), ["source"]
)
_pipe_case(
    "plan",
    "missing rtk file",
    lambda t: t.replace("rtk_g.nmea.gz", "rtk_zz.nmea.gz"),
    ["rtk_zz.nmea.gz"],
)
_pipe_case(
    "plan", "name with space", lambda t: t.replace("name: sample", "name: my sample"), ["name"]
)
_pipe_case(
    "plan",
    "schema_version 2",
    lambda t: t.replace("schema_version: 1", "schema_version: 2"),
    ["schema_version"],
)
_pipe_case(
    "plan",
    "date 2024-13-45",
    lambda t: t.replace("    rtk: data", "    date: '2024-13-45'\n    rtk: data").replace(
        "    rtk: /", "    date: '2024-13-45'\n    rtk: /"
    ),
    ["date"],
)
_pipe_case("plan", "not utf-8", lambda t: t.replace("Raw trajectory", "Raw traj\udcffectory"), [])
_pipe_case("plan", "top level a list", lambda t: "- " + t.replace("\n", "\n  "), ["mapping"])
_pipe_case(
    "plan",
    "duplicate key",
    lambda t: t.replace("name: sample\n", "name: sample\nname: other\n"),
    ["name", "twice"],
)
_pipe_case(
    "windows",
    "samples 24.0",
    lambda t: t.replace("samples: 24", "samples: 24.0"),
    ["windows.samples", ":15:"],
)
_pipe_case(
    "windows", "samples 36", lambda t: t.replace("samples: 24", "samples: 36"), ["windows.samples"]
)
_pipe_case(
    "windows",
    "drop_first_window 'no'",
    lambda t: t.replace("drop_first_window: true", 'drop_first_window: "no"'),
    ["cleaning.drop_first_window", ":19:"],
)
_pipe_case(
    "windows",
    "negative threshold",
    lambda t: t.replace("max_distance_m: 0.5", "max_distance_m: -0.5"),
    ["cleaning.max_distance_m"],
)
_pipe_case(
    "windows",
    "stride 0",
    lambda t: t.replace("test_stride_epochs: 2", "test_stride_epochs: 0"),
    ["windows.test_stride_epochs"],
)
_pipe_case(
    "windows",
    "optional 'yes'",
    lambda t: t.replace("    source: raw", "    source: raw\n    optional: 'yes'"),
    ["optional"],
)
_pipe_case(
    "train",
    "lr fast",
    lambda t: t + "training:\n  lr: fast\n",
    ["training.lr", ":30:"],
)
_pipe_case("train", "epochs ten", lambda t: t + "training:\n  epochs: ten\n", ["training.epochs"])
_pipe_case(
    "train", "min_lr 1e-6 text", lambda t: t + "training:\n  min_lr: 1e-6\n", ["training.min_lr"]
)
_pipe_case(
    "train",
    "validation sideways",
    lambda t: t + "training:\n  validation: sideways\n",
    ["training.validation"],
)
_pipe_case("train", "unknown key", lambda t: t + "training:\n  momentum: 0.9\n", ["momentum"])
_pipe_case(
    "train", "batch 0", lambda t: t + "training:\n  batch_size: 0\n", ["training.batch_size"]
)
_pipe_case("train", "training a list", lambda t: t + "training: [1, 2]\n", ["training"])
_pipe_case(
    "evaluate",
    "morpi_gain 0.86",
    lambda t: t.replace("morpi_gain: {A: 0.861113, G: 2.421027}", "morpi_gain: 0.86"),
    ["evaluation.morpi_gain"],
)
_pipe_case(
    "evaluate",
    "heading north",
    lambda t: t.replace("heading: fusion", "heading: north"),
    ["evaluation.heading"],
)
_pipe_case(
    "evaluate",
    "lookahead 2",
    lambda t: t.replace("lookahead_windows: 1", "lookahead_windows: 2"),
    ["evaluation.lookahead_windows"],
)
_pipe_case(
    "evaluate",
    "gain negative",
    lambda t: t.replace("A: 0.861113", "A: -1"),
    ["evaluation.morpi_gain.A"],
)


@case("plan", "pipeline missing")
def _(c: Ctx) -> Case:
    return Case(["plan", c.d / "nope.yaml"], ["nope.yaml"])


@case("plan", "pipeline empty")
def _(c: Ctx) -> Case:
    (c.d / "e.yaml").write_text("")
    return Case(["plan", c.d / "e.yaml"], ["e.yaml"])


@case("plan", "published source without data root")
def _(c: Ctx) -> Case:
    return Case(["plan", _mini(c)], ["mini.yaml", "--data"])


# --------------------------------------------------------------------------- windows


@case("windows", "synced mcap missing")
def _(c: Ctx) -> Case:
    p = _mini(c)
    return Case(
        ["windows", p, "--data", c.real.data_root, "--build", c.d / "b"], ["morpi_train_j.mcap"]
    )


@case("windows", "synced mcap of a raw recording missing")
def _(c: Ctx) -> Case:
    from realfiles import SAMPLE

    p = c.d / "own.yaml"  # a user's pipeline of their own raw recording (the sample's files)
    p.write_text(
        "name: own\nrecordings:\n  - {name: g, source: raw, split: test, "
        f"imu: {{'4': {SAMPLE / 'raw_imu_g_4.csv.gz'}}}, rtk: {SAMPLE / 'rtk_g.nmea.gz'}}}\n"
    )
    raw, synced = c.d / "b" / "mcap" / "raw" / "g.mcap", c.d / "b" / "mcap" / "synced" / "g.mcap"
    return Case(
        ["windows", p, "--build", c.d / "b"],
        [f"{synced}: synced MCAP of recording 'g' not found", f"sync {raw} --out {synced}"],
    )


@case("windows", "--import-published: imu npy truncated")
def _(c: Ctx) -> Case:
    p = _mini(c)
    root = _root_copy(c)
    _replace(root / "dataset/syncdata/morpi_train/imu/IMU_j.npy", "truncate")
    args = ["windows", p, "--data", root, "--build", c.d / "b", "--import-published"]
    return Case(args, ["IMU_j.npy"])


def _mini_to_window_again(c: Ctx) -> tuple[Path, Path]:
    """The mini pipeline and a copy of its build without its dataset (windows runs again)."""
    p, b = _mini(c), _mini_build(c)
    shutil.rmtree(b / "datasets")
    return p, b


@case("windows", "synced mcap corrupt")
def _(c: Ctx) -> Case:
    p, b = _mini_to_window_again(c)
    mc = b / "mcap" / "synced" / "published" / "morpi_train_k.mcap"
    _mutate_bytes(mc, mc, "flip_middle")
    return Case(["windows", p, "--data", c.real.data_root, "--build", b], ["morpi_train_k.mcap"])


@case("windows", "synced mcap metadata value changed")
def _(c: Ctx) -> Case:
    """Its hand-off no longer names its hash: the MCAP is read, and its CRC refuses it."""
    p, b = _mini_to_window_again(c)
    mc = b / "mcap" / "synced" / "published" / "morpi_train_k.mcap"
    _metadata_changed(mc, mc, b'"accel": "m/s^2"', b'"accel": "m/s^3"')
    return Case(
        ["windows", p, "--data", c.real.data_root, "--build", b],
        ["morpi_train_k.mcap", "data section CRC mismatch"],
    )


@case("windows", "synced mcap is a raw one")
def _(c: Ctx) -> Case:
    p, b = _mini_to_window_again(c)
    shutil.copy(c.real.raw_mcap, b / "mcap" / "synced" / "published" / "morpi_train_j.mcap")
    return Case(["windows", p, "--data", c.real.data_root, "--build", b], ["morpi_train_j.mcap"])


@case("windows", "out under a regular file")
def _(c: Ctx) -> Case:
    p, b = _mini_to_window_again(c)
    (c.d / "afile").write_text("x")
    return Case(
        [
            "windows",
            p,
            "--data",
            c.real.data_root,
            "--build",
            b,
            "--out",
            c.d / "afile" / "ds",
        ],
        ["afile"],
    )


@case("windows", "out is a file")
def _(c: Ctx) -> Case:
    p, b = _mini_to_window_again(c)
    (c.d / "ds").write_text("my notes")
    return Case(
        ["windows", p, "--data", c.real.data_root, "--build", b, "--out", c.d / "ds"], ["ds"]
    )


@case("windows", "pipeline missing")
def _(c: Ctx) -> Case:
    return Case(["windows", c.d / "nope.yaml"], ["nope.yaml"])


# --------------------------------------------------------------------------- train


def _train_args(c: Ctx, b: Path, *extra: object) -> list[object]:
    return ["train", _mini(c), "--build", b, "--out", c.d / "model", *extra]


@case("train", "no dataset")
def _(c: Ctx) -> Case:
    return Case(_train_args(c, c.d / "empty_build"), ["dataset.json"])


@case("train", "parquet truncated")
def _(c: Ctx) -> Case:
    b = _mini_build(c)
    f = b / "datasets/mini/windows/morpi_train_j.parquet"
    _mutate_bytes(f, f, "truncate")
    return Case(_train_args(c, b), ["morpi_train_j.parquet"])


@case("train", "parquet random bytes")
def _(c: Ctx) -> Case:
    b = _mini_build(c)
    f = b / "datasets/mini/windows/morpi_train_j.parquet"
    _mutate_bytes(f, f, "random")
    return Case(_train_args(c, b), ["morpi_train_j.parquet"])


@case("train", "parquet of another schema")
def _(c: Ctx) -> Case:
    import pyarrow as pa
    import pyarrow.parquet as pq

    b = _mini_build(c)
    f = b / "datasets/mini/windows/morpi_train_j.parquet"
    t = pq.read_table(f).drop_columns(["dist_m"])
    pq.write_table(t.append_column("dist_m", pa.array(["x"] * t.num_rows)), f)
    return Case(_train_args(c, b), ["morpi_train_j.parquet"])


@case("train", "dataset.json not json")
def _(c: Ctx) -> Case:
    b = _mini_build(c)
    f = b / "datasets/mini/dataset.json"
    f.write_text(f.read_text()[:100])
    return Case(_train_args(c, b), ["dataset.json"])


@case("train", "validation option bad")
def _(c: Ctx) -> Case:
    b = _mini_build(c)
    return Case(_train_args(c, b, "--validation", "sideways"), ["--validation"])


@case("train", "by-recording validation recording absent")
def _(c: Ctx) -> Case:
    b = _mini_build(c)
    p = _mini(c, lambda t: t.replace("validation: paper", "validation: by-recording"))
    return Case(["train", p, "--build", b, "--out", c.d / "model"], ["mini.yaml", "o"])


@case("train", "out under a regular file")
def _(c: Ctx) -> Case:
    b = _mini_build(c)
    (c.d / "afile").write_text("x")
    return Case(["train", _mini(c), "--build", b, "--out", c.d / "afile" / "m"], ["afile"])


# --------------------------------------------------------------------------- evaluate


def _eval_args(c: Ctx, *model: object) -> list[object]:
    b = c.real.mini_build
    return [
        "evaluate",
        _mini(c),
        *model,
        "--data",
        c.real.data_root,
        "--build",
        b,
        "--out",
        c.d / "rep",
    ]


@case("evaluate", "weights random bytes")
def _(c: Ctx) -> Case:
    m = _model(c)
    _mutate_bytes(m / "weights.pt", m / "weights.pt", "random")
    return Case(_eval_args(c, "--model", m), ["weights.pt"])


@case("evaluate", "weights truncated")
def _(c: Ctx) -> Case:
    m = _model(c)
    _mutate_bytes(m / "weights.pt", m / "weights.pt", "truncate")
    return Case(_eval_args(c, "--model", m), ["weights.pt"])


@case("evaluate", "weights of another network")
def _(c: Ctx) -> Case:
    import torch

    m = _model(c)
    sd = torch.load(m / "weights.pt", weights_only=True)
    sd["fc1.weight"] = sd["fc1.weight"][:, :100]
    torch.save(sd, m / "weights.pt")
    return Case(_eval_args(c, "--model", m), ["weights.pt"])


@case("evaluate", "weights a tensor, not a state_dict")
def _(c: Ctx) -> Case:
    import torch

    m = _model(c)
    sd = torch.load(m / "weights.pt", weights_only=True)
    torch.save(sd["fc1.weight"], m / "weights.pt")
    return Case(_eval_args(c, "--model", m), ["weights.pt"])


@case("evaluate", "model.json not json")
def _(c: Ctx) -> Case:
    m = _model(c)
    (m / "model.json").write_text((m / "model.json").read_text()[:50])
    return Case(_eval_args(c, "--model", m), ["model.json"])


@case("evaluate", "model.json a list")
def _(c: Ctx) -> Case:
    m = _model(c)
    (m / "model.json").write_text("[1, 2, 3]\n")
    return Case(_eval_args(c, "--model", m), ["model.json"])


@case("evaluate", "model.json dataset a string")
def _(c: Ctx) -> Case:
    m = _model(c)
    card = json.loads((m / "model.json").read_text())
    card["dataset"] = "mini"
    (m / "model.json").write_text(json.dumps(card))
    return Case(_eval_args(c, "--model", m), ["model.json", "dataset"])


@case("evaluate", "weights file missing")
def _(c: Ctx) -> Case:
    m = _model(c)
    (m / "weights.pt").unlink()
    return Case(_eval_args(c, "--model", m), ["weights.pt"])


@case("evaluate", "heading option bad")
def _(c: Ctx) -> Case:
    m = _model(c)
    return Case([*_eval_args(c, "--model", m), "--heading", "north"], ["--heading"])


@case("evaluate", "published weights truncated")
def _(c: Ctx) -> Case:
    c.need_public()
    assert c.real.data_root is not None
    w = _mutate_bytes(
        c.real.data_root / "weights" / "Dnet_weights.pth", c.d / "Dnet_weights.pth", "truncate"
    )
    return Case(_eval_args(c, "--weights", w), ["Dnet_weights.pth"])


@case("evaluate", "test recording's synced mcap corrupt")
def _(c: Ctx) -> Case:
    c.need_public()
    b = _mini_build(c)
    mc = b / "mcap" / "synced" / "published" / "morpi_train_k.mcap"
    _mutate_bytes(mc, mc, "truncate")
    args = _eval_args(c, "--model", b / "models" / "mini")
    args[args.index("--build") + 1] = b
    return Case(args, ["morpi_train_k.mcap"])


# --------------------------------------------------------------------------- export-onnx


@case("export-onnx", "weights random bytes")
def _(c: Ctx) -> Case:
    m = _model(c)
    _mutate_bytes(m / "weights.pt", m / "weights.pt", "random")
    return Case(["export-onnx", "--model", m, "--out", c.d / "d.onnx"], ["weights.pt"])


@case("export-onnx", "weights empty")
def _(c: Ctx) -> Case:
    m = _model(c)
    _mutate_bytes(m / "weights.pt", m / "weights.pt", "empty")
    return Case(["export-onnx", "--model", m, "--out", c.d / "d.onnx"], ["weights.pt"])


@case("export-onnx", "model.json not json")
def _(c: Ctx) -> Case:
    m = _model(c)
    (m / "model.json").write_bytes(b"\xff\xfe{")
    return Case(["export-onnx", "--model", m, "--out", c.d / "d.onnx"], ["model.json"])


@case("export-onnx", "out not onnx")
def _(c: Ctx) -> Case:
    m = _model(c)
    return Case(["export-onnx", "--model", m, "--out", c.d / "d.pt"], ["d.pt"])


@case("export-onnx", "weights missing")
def _(c: Ctx) -> Case:
    return Case(
        ["export-onnx", "--weights", c.d / "nope.pth", "--out", c.d / "d.onnx"], ["nope.pth"]
    )


@case("export-onnx", "out under a regular file")
def _(c: Ctx) -> Case:
    m = _model(c)
    (c.d / "afile").write_text("x")
    return Case(["export-onnx", "--model", m, "--out", c.d / "afile" / "d.onnx"], ["afile"])


# --------------------------------------------------------------------------- inspect


def _inspect(c: Ctx, how: str, src: Path | None = None, needle: str = "x.mcap") -> Case:
    p = _mutate_bytes(src or c.real.raw_mcap, c.d / "x.mcap", how)
    return Case(["inspect", p], ["x.mcap", needle])


@case("inspect", "random bytes")
def _(c: Ctx) -> Case:
    return _inspect(c, "random")


@case("inspect", "empty")
def _(c: Ctx) -> Case:
    return _inspect(c, "empty", needle="empty file (0 bytes)")


@case("inspect", "truncated")
def _(c: Ctx) -> Case:
    return _inspect(c, "truncate", needle="truncated")


@case("inspect", "chunk crc")
def _(c: Ctx) -> Case:
    return _inspect(c, "flip_middle")


@case("inspect", "synced truncated")
def _(c: Ctx) -> Case:
    return _inspect(c, "truncate", c.real.synced_mcap, "truncated")


@case("inspect", "footer cut")
def _(c: Ctx) -> Case:
    return _inspect(c, "tail")


@case("inspect", "chunk index corrupt")
def _(c: Ctx) -> Case:
    return Case(
        ["inspect", _corrupt_record(c.real.raw_mcap, c.d / "x.mcap", 0x08, 0x7F)], ["x.mcap"]
    )


@case("inspect", "metadata value changed")
def _(c: Ctx) -> Case:
    p = _metadata_changed(c.real.raw_mcap, c.d / "x.mcap", b'"gyro": "deg/s"', b'"gyro": "rad/s"')
    return Case(["inspect", p], ["x.mcap", "data section CRC mismatch"])


@case("inspect", "a folder")
def _(c: Ctx) -> Case:
    (c.d / "recordings").mkdir()
    return Case(["inspect", c.d / "recordings"], ["recordings", "is a directory"])


@case("inspect", "a csv file")
def _(c: Ctx) -> Case:
    p = c.d / "x.mcap"
    shutil.copy(c.real.small_csv, p)
    return Case(["inspect", p], ["x.mcap"])


@case("inspect", "missing")
def _(c: Ctx) -> Case:
    return Case(["inspect", c.d / "nope.mcap"], ["nope.mcap"])


def _navigate(c: Ctx, synced: Path, model: Path | None = None, out: str = "n.mcap") -> list[object]:
    from realfiles import REPO

    m = model if model is not None else REPO / "models" / "paper"
    return ["navigate", synced, "--model", m, "--out", c.d / out]


@case("navigate", "raw mcap given")
def _(c: Ctx) -> Case:
    return Case(_navigate(c, c.real.raw_mcap), ["g.mcap", "not a synced MCAP"])


@case("navigate", "model folder without weights")
def _(c: Ctx) -> Case:
    (c.d / "model").mkdir()
    return Case(
        _navigate(c, c.real.synced_mcap, c.d / "model"),
        ["model", "no weights.pt in the model folder"],
    )


@case("navigate", "out not mcap")
def _(c: Ctx) -> Case:
    return Case(_navigate(c, c.real.synced_mcap, out="n.txt"), ["n.txt", "must end in .mcap"])


@case("navigate", "synced mcap truncated")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.synced_mcap, c.d / "s.mcap", "truncate")
    return Case(_navigate(c, p), ["s.mcap", "truncated"])


def _model_copy(c: Ctx) -> Path:
    import shutil

    from realfiles import REPO

    return Path(shutil.copytree(REPO / "models" / "paper", c.d / "model"))


@case("navigate", "dnet.onnx damaged")
def _(c: Ctx) -> Case:
    pytest.importorskip("onnxruntime")
    m = _model_copy(c)
    (m / "dnet.onnx").write_bytes((m / "dnet.onnx").read_bytes()[:1000])
    return Case(_navigate(c, c.real.synced_mcap, m), ["dnet.onnx", "not a readable ONNX"])


@case("navigate", "dnet.onnx of another model")
def _(c: Ctx) -> Case:
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    h = onnx.helper
    x = h.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1, 3])
    y = h.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1, 3])
    graph = h.make_graph([h.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    m = _model_copy(c)
    onnx.save(h.make_model(graph, opset_imports=[h.make_opsetid("", 13)]), m / "dnet.onnx")
    return Case(_navigate(c, c.real.synced_mcap, m), ["dnet.onnx", "not a D-Net export"])


def _export_bag(c: Ctx, source: Path, *extra: object) -> list[object]:
    pytest.importorskip("rosbags")
    return ["export-bag", source, "--out", c.d / "bag", *extra]


@case("export-bag", "raw mcap given")
def _(c: Ctx) -> Case:
    return Case(_export_bag(c, c.real.raw_mcap), ["g.mcap", "neither a synced MCAP nor a results"])


@case("export-bag", "synced mcap truncated")
def _(c: Ctx) -> Case:
    p = _mutate_bytes(c.real.synced_mcap, c.d / "s.mcap", "truncate")
    return Case(_export_bag(c, p), ["s.mcap"])


@case("export-bag", "out is a folder of other files")
def _(c: Ctx) -> Case:
    (c.d / "bag").mkdir()
    (c.d / "bag" / "notes.txt").write_text("field notes\n")
    return Case(_export_bag(c, c.real.synced_mcap), ["bag", "not a rosbag2 folder"])


def _manifest(c: Ctx, text: bytes) -> list[object]:
    (c.d / "m.yaml").write_bytes(text)
    return ["ingest-sync", c.d / "m.yaml", "--out-dir", c.d / "out"]


_SAMPLE_REC = "recordings:\n  - name: g\n    imu: {{4: {imu}}}\n    rtk: {rtk}\n"


def _sample_manifest(extra: str = "") -> bytes:
    from realfiles import SAMPLE

    rec = _SAMPLE_REC.format(imu=SAMPLE / "raw_imu_g_4.csv.gz", rtk=SAMPLE / "rtk_g.nmea.gz")
    return (rec + extra).encode()


@case("ingest-sync", "manifest missing")
def _(c: Ctx) -> Case:
    return Case(["ingest-sync", c.d / "nope.yaml", "--out-dir", c.d / "out"], ["nope.yaml"])


@case("ingest-sync", "manifest not utf-8")
def _(c: Ctx) -> Case:
    return Case(_manifest(c, b"recordings:\n  - name: g\xff\n"), ["m.yaml:2:", "UTF-8"])


@case("ingest-sync", "manifest date out of range")
def _(c: Ctx) -> Case:
    args = _manifest(c, _sample_manifest("    date: 2024-13-45\n"))
    return Case(
        args, ["m.yaml:5:11: recordings[0].date: found '2024-13-45'", "month must be in 1..12"]
    )


@case("ingest-sync", "manifest key given twice")
def _(c: Ctx) -> Case:
    return Case(_manifest(c, _sample_manifest("recordings: []\n")), ["key given twice"])


@case("ingest-sync", "manifest imu file missing")
def _(c: Ctx) -> Case:
    text = _sample_manifest().replace(b"raw_imu_g_4.csv.gz", b"nope_4.csv")
    return Case(_manifest(c, text), ["m.yaml", "nope_4.csv", "file not found"])


# --------------------------------------------------------------------------- an output is an input

_SAME = "is the same file as"


@case("ingest-sync", "names x/y and x_y write one file")
def _(c: Ctx) -> Case:
    text = _sample_manifest().replace(b"name: g", b"name: x/y") + _sample_manifest()[12:].replace(
        b"name: g", b"name: x_y"
    )
    return Case(
        _manifest(c, text), ["m.yaml:5:5: recordings[1]: name 'x_y' and recordings[0] 'x/y'"]
    )


@case("ingest", "out is a hard link of an export")
def _(c: Ctx) -> Case:
    csv = shutil.copy(c.real.small_csv, c.d / "raw_imu_g_4.csv")
    os.link(csv, c.d / "out.mcap")
    args = ["ingest", "--imu", csv, "--rtk", c.real.pos, "--out", c.d / "out.mcap"]
    return Case(args, ["out.mcap: --out", f"{_SAME} the IMU export", "(a hard link of it)"])


@case("ingest", "duplicate imu id before a broken rtk log")
def _(c: Ctx) -> Case:
    rtk = _nmea(c, ["$GPGGA,garbage"])
    args = ["ingest", "--imu", c.real.csv4, "--imu", f"4={c.real.csv5}", "--rtk", rtk]
    return Case([*args, "--out", c.d / "out.mcap"], ["raw_imu_g_5.csv.gz", "same IMU id '4'"])


@case("sync", "out is the raw mcap")
def _(c: Ctx) -> Case:
    raw = shutil.copy(c.real.raw_mcap, c.d / "R.mcap")
    return Case(["sync", raw, "--out", raw], ["R.mcap: --out", f"{_SAME} the raw MCAP"])


@case("sync", "out is a symbolic link to the raw mcap")
def _(c: Ctx) -> Case:
    raw = shutil.copy(c.real.raw_mcap, c.d / "R.mcap")
    (c.d / "L.mcap").symlink_to(raw)
    return Case(
        ["sync", raw, "--out", c.d / "L.mcap"], ["L.mcap: --out", "(a symbolic link to it)"]
    )


@case("sync", "report and plot are one file")
def _(c: Ctx) -> Case:
    (c.d / "x.json").write_text("{}\n")
    os.link(c.d / "x.json", c.d / "x.png")
    args = ["sync", c.real.raw_mcap, "--out", c.d / "s.mcap", "--report", c.d / "x.json"]
    return Case([*args, "--plot", c.d / "x.png"], ["x.json: --report and --plot", "are one file"])


@case("navigate", "out is the synced mcap")
def _(c: Ctx) -> Case:
    synced = shutil.copy(c.real.synced_mcap, c.d / "n.mcap")
    return Case(_navigate(c, synced), ["n.mcap: --out", f"{_SAME} the synced MCAP"])


@case("windows", "out replaces the folder of the synced mcaps")
def _(c: Ctx) -> Case:
    p = _sample_pipeline(c, lambda t: t.replace("name: sample", "name: s2"))
    (c.d / "build" / "mcap" / "synced").mkdir(parents=True)
    shutil.copy(c.real.synced_mcap, c.d / "build" / "mcap" / "synced" / "g.mcap")
    args = ["windows", p, "--build", c.d / "build", "--out", c.d / "build" / "mcap"]
    return Case(args, ["mcap: --out would replace the folder holding the synced MCAP of 'g'"])


@case("windows", "pipeline date that is no day")
def _(c: Ctx) -> Case:
    p = _sample_pipeline(
        c, lambda t: t.replace("    split: test\n", "    split: test\n    date: 2024-02-30\n", 1)
    )
    return Case(["windows", p], ["p.yaml:", "recordings[0].date: found '2024-02-30'", "real date"])


@case("evaluate", "out is the folder of the synced mcaps")
def _(c: Ctx) -> Case:
    from realfiles import REPO

    p = _sample_pipeline(c, lambda t: t.replace("name: sample", "name: s2"))
    synced = c.d / "build" / "mcap" / "synced"
    synced.mkdir(parents=True)
    shutil.copy(c.real.synced_mcap, synced / "g.mcap")
    args = ["evaluate", p, "--model", REPO / "models" / "paper", "--build", c.d / "build"]
    return Case(
        [*args, "--out", synced], ["g.mcap: the results MCAP of 'g'", f"{_SAME} the synced MCAP"]
    )


@case("export-onnx", "out is a hard link of the weights")
def _(c: Ctx) -> Case:
    from realfiles import REPO

    w = shutil.copy(REPO / "models" / "paper" / "weights.pt", c.d / "w.pth")
    os.link(w, c.d / "w.onnx")
    args = ["export-onnx", "--weights", w, "--out", c.d / "w.onnx"]
    return Case(args, ["w.onnx: --out", f"{_SAME} the weights", "(a hard link of it)"])


@case("export-bag", "out holds the source")
def _(c: Ctx) -> Case:
    pytest.importorskip("rosbags")
    (c.d / "bag").mkdir()
    (c.d / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    src = shutil.copy(c.real.synced_mcap, c.d / "bag" / "s.mcap")
    return Case(["export-bag", src, "--out", c.d / "bag"], ["bag: --out would replace the folder"])


@case("import-published", "out is a hard link of an array")
def _(c: Ctx) -> Case:
    c.need_public()
    assert c.real.data_root is not None
    root = _root_copy(c)
    array = root / "dataset/syncdata/morpi_train/imu/IMU_j.npy"
    real = array.resolve()
    array.unlink()  # a copy of its own (a hard link to the shared file is not made)
    shutil.copy(real, array)
    os.link(array, c.d / "j.mcap")
    return Case(_import_one(root, "morpi_train/j", c.d / "j.mcap"), ["j.mcap: --out", _SAME])


# --------------------------------------------------------------------------- the tests


def test_the_catalog_covers_every_verb() -> None:
    """Every command of the CLI has cases (VERBS is checked against the app itself)."""
    import typer

    from morpinet_data.cli.app import app

    commands = set(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
    assert set(VERBS) == commands
    verbs = {v for v, _ in CASES.values()}
    assert verbs == set(VERBS)
    assert len(CASES) >= 80


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_is_one_line_and_leaves_nothing(name: str, tmp_path: Path, real: Real) -> None:
    verb, build = CASES[name]
    c = build(Ctx(tmp_path, real))
    assert c.args[0] == verb
    before = files_under(tmp_path)
    r = run_cli(*c.args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    if os.environ.get("CATALOG_SHOW"):
        print(f"\n[{name}] {r.stderr.strip()}")
    assert r.exit_code == c.code, (r.stderr, r.exception)
    assert "Traceback" not in r.output and "internal error" not in r.stderr, r.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    where = lines[0][len("error: ") :].split(": ", 1)[0]
    assert not lines[0].startswith(f"error: {where}: {where}"), lines[0]  # named once
    for needle in c.needles:
        assert needle in lines[0], (needle, lines[0])
    assert files_under(tmp_path) == before, files_under(tmp_path) - before


def test_sync_reads_through_a_corrupt_message_index(real: Real, tmp_path: Path) -> None:
    """A message index overwritten (0xFF) is not bad input: the chunks it indexes are
    whole (their CRCs hold), so the reader walks them, as the reference reader does, and
    sync gives the same synced recording as from the intact file (every array and the
    sync report; only the input's recorded sha256 differs). Until the reader checked what
    the index locates, this ended in an error, or for some bytes a crash."""
    from morpinet_data.mcap.synced import read_synced

    p = _corrupt_record(real.raw_mcap, tmp_path / "g.mcap", 0x07)
    assert p.read_bytes() != real.raw_mcap.read_bytes()
    r = run_cli("sync", p, "--out", tmp_path / "s.mcap")
    assert r.exit_code == 0, r.stderr
    ours, ref = read_synced(tmp_path / "s.mcap"), read_synced(real.synced_mcap)
    np.testing.assert_array_equal(ours.epoch_ns, ref.epoch_ns)
    np.testing.assert_array_equal(ours.ned_m, ref.ned_m)
    assert ours.imu.keys() == ref.imu.keys()
    for i in ref.imu:
        np.testing.assert_array_equal(ours.imu[i], ref.imu[i])
        np.testing.assert_array_equal(ours.imu_time_ns[i], ref.imu_time_ns[i])
    assert ours.metadata.keys() == ref.metadata.keys()
    assert ours.metadata["sync_report"] == ref.metadata["sync_report"]
