"""Where the records of an MCAP file lie, to aim a mutation at one (tests only).

Importable from every test module: pytest puts ``tests/`` on ``sys.path`` for
``tests/conftest.py``.
"""

from __future__ import annotations

import struct

__all__ = [
    "CHUNK",
    "DATA_END",
    "FOOTER",
    "METADATA",
    "json_from_cdr",
    "mcap_records",
    "replaced_in_metadata",
]

CHUNK, METADATA, DATA_END, FOOTER = 0x06, 0x0C, 0x0F, 0x02  # opcodes (MCAP spec)


def mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, file offset, body length) of each top-level record after the leading
    magic, up to and with the Footer (or as far as whole record heads go)."""
    pos, out = 8, []
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        out.append((op, pos, length))
        if op == FOOTER:
            break
        pos += 9 + length
    return out


def replaced_in_metadata(data: bytes, old: bytes, new: bytes) -> bytes:
    """``data`` with ``old`` replaced by ``new`` (the same length) inside its first Metadata
    record: a well-formed record whose value changed (no CRC of its own covers it)."""
    _, pos, length = next(r for r in mcap_records(data) if r[0] == METADATA)
    at = data.index(old, pos, pos + 9 + length)
    return data[:at] + new + data[at + len(old) :]


def json_from_cdr(msg_text: bytes, data: bytes) -> bytes:
    """One CDR message of a flat ROS 2 type (``msg_text``: its ``.msg``) as the JSON object
    another tool would write for it: the same field names and values."""
    import json

    from morpinet_data.mcap.cdr import parse_flat_msg

    return json.dumps(parse_flat_msg(msg_text.decode()).decode_one(data)).encode()
