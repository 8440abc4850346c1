"""The head of a Movella DOT CSV export: preamble, header line and column names.

Layout and units: see :mod:`morpinet_data.ingest.dot_csv`.
"""

from __future__ import annotations

import re
from pathlib import Path

from morpinet_data.errors import InputFormatError

__all__ = ["ACC_GYR", "REQUIRED", "column_name"]

REQUIRED = ("PacketCounter", "SampleTimeFine", "Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z")
ACC_GYR = ("Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z")
_INT_COLUMNS = {"PacketCounter", "SampleTimeFine", "Status", "ClipCountAcc", "ClipCountGyr"}
_HEADER_KEYS = {"PacketCounter", "SampleTimeFine"}
# DOT column family -> (our prefix, unit suffix). Axes X/Y/Z, E/N/U, W, or 1..3.
_FAMILIES: dict[str, tuple[str, str]] = {
    "Acc": ("accel", "_mps2"),
    "Gyr": ("gyro", "_dps"),
    "FreeAcc": ("free_accel", "_mps2"),
    "Euler": ("euler", "_deg"),
    "Quat": ("quat", ""),
    "Mag": ("mag", "_au"),
    "dq": ("dq", ""),
    "iq": ("iq", ""),
    "dv": ("dv", "_mps"),
    "iv": ("iv", "_mps"),
}
_SIMPLE = {
    "PacketCounter": "packet_counter",
    "SampleTimeFine": "sample_time_fine_us",
    "Status": "status",
    "ClipCountAcc": "clip_count_accel",
    "ClipCountGyr": "clip_count_gyro",
    "Label": "label",
}
_AXIS = {
    "X": "x",
    "Y": "y",
    "Z": "z",
    "W": "w",
    "E": "e",
    "N": "n",
    "U": "u",
    "1": "x",
    "2": "y",
    "3": "z",
}
_FAMILY_RE = re.compile(r"^(?P<fam>[A-Za-z]+)(?:_(?P<a>[A-Za-z0-9])|\[(?P<b>[0-9])\])$")


def column_name(dot_header: str) -> str:
    """The unit-suffixed message field name of one DOT CSV header.

    ``Acc_X`` -> ``accel_x_mps2``, ``Gyr_Z`` -> ``gyro_z_dps``, ``dv[2]`` -> ``dv_y_mps``,
    ``Quat_W`` -> ``quat_w`` (dimensionless); an unknown header is lower-cased with
    non-alphanumerics replaced by ``_`` (unit unknown, kept verbatim).
    """
    if dot_header in _SIMPLE:
        return _SIMPLE[dot_header]
    m = _FAMILY_RE.match(dot_header)
    if m and m["fam"] in _FAMILIES:
        axis = m["a"] or m["b"]
        if axis in _AXIS:
            prefix, unit = _FAMILIES[m["fam"]]
            return f"{prefix}_{_AXIS[axis]}{unit}"
    return re.sub(r"[^0-9a-z]+", "_", dot_header.lower()).strip("_") or "unnamed"


def _fields(line: str, sep: str = ",") -> list[str]:
    parts = [p.strip() for p in line.split(sep)]
    while parts and parts[-1] == "":
        parts.pop()
    return parts


def _split_preamble(text_head: str, path: Path) -> tuple[dict[str, str], list[str], int]:
    """Preamble pairs, header names, and the 0-based line index of the header."""
    preamble: dict[str, str] = {}
    for i, raw_line in enumerate(text_head.splitlines()):
        line = raw_line.strip().lstrip("\ufeff")
        if not line.replace(",", "").strip():
            continue
        if i == 0 and line.lower().startswith("sep="):
            continue
        parts = _fields(line)
        names = set(parts)
        if names & _HEADER_KEYS:
            return preamble, parts, i
        _refuse_other_separator(line, i + 1, path)
        key = parts[0]
        if key.endswith(":"):
            preamble[key[:-1].strip()] = ",".join(parts[1:]).strip()
        else:
            preamble.setdefault("Notes", "")
            preamble["Notes"] = (preamble["Notes"] + " " + line).strip()
    raise InputFormatError(
        path, None, "no header line found (expected a line with PacketCounter and SampleTimeFine)"
    )


def _refuse_other_separator(line: str, line_no: int, path: Path) -> None:
    """A header written with another separator (a re-save in a spreadsheet with a
    semicolon locale, a tab export) is named as such, not as "no header"."""
    for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
        if set(_fields(line, sep)) & _HEADER_KEYS:
            raise InputFormatError(
                path,
                line_no,
                f"the header's fields are separated by {name}; expected the comma-separated "
                "Movella DOT export (PacketCounter,SampleTimeFine,...)",
            )


def _check_utf8(raw: bytes, path: Path) -> None:
    """Raise ``FILE:LINE`` at the first byte that is not UTF-8 (ASCII files: one C scan)."""
    if raw.isascii():
        return
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise InputFormatError(
            path,
            line,
            f"byte 0x{raw[exc.start]:02x} at column {col} is not UTF-8 (expected UTF-8 text)",
        ) from None
