"""The binary layout of the MCAP records this package frames and parses itself.

Every record is an opcode byte and a little-endian uint64 length (:data:`RECORD_HEAD`,
9 bytes), then that many bytes of fields. The writer frames message, chunk and message
index records in bulk with these layouts; the reader locates and checks them with the same.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = [
    "CHUNK_HEAD",
    "DATA_END_HEAD",
    "FOOTER_FIELDS",
    "FOOTER_HEAD",
    "FOOTER_PREFIX",
    "INDEX_FIELDS",
    "INDEX_HEAD",
    "MAGIC",
    "MESSAGE_CHANNEL",
    "MESSAGE_FIELDS",
    "MESSAGE_HEAD",
    "MESSAGE_PREFIX",
    "MIN_MCAP_BYTES",
    "RECORD_HEAD",
    "UINT32",
    "UINT64",
    "ZSTD_FIELD",
]

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEAD = struct.Struct("<BQ")  # every record: opcode, length of the fields after it
UINT32 = struct.Struct("<I")  # a string's or a map's byte length
UINT64 = struct.Struct("<Q")  # a byte array's length (a chunk's records)
# A Message record up to its payload, packed (31 bytes): opcode, length, channel id,
# sequence, log time, publish time.
MESSAGE_HEAD = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)
MESSAGE_FIELDS = (
    MESSAGE_HEAD.itemsize - RECORD_HEAD.size
)  # 22: a message's length is this + payload
# The fields of a Message record before its publish time (packed, 23 bytes).
MESSAGE_PREFIX = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8")]
)
MESSAGE_CHANNEL = struct.Struct("<H")  # a message record's channel id, after its record head
# A Chunk record up to its compression string: opcode, length, start, end, uncompressed
# size, CRC of the uncompressed records.
CHUNK_HEAD = struct.Struct("<BQQQQI")
ZSTD_FIELD = UINT32.pack(4) + b"zstd"  # a Chunk record's compression string
# A Message Index record up to its (log time, offset) pairs: opcode, length, channel id,
# byte length of the pairs.
INDEX_HEAD = struct.Struct("<BQHI")
INDEX_FIELDS = INDEX_HEAD.size - RECORD_HEAD.size  # 6: the record's length is this + pairs
FOOTER_HEAD = struct.Struct("<BQQQI")  # opcode, length (20), summary start, offsets start, CRC
FOOTER_PREFIX = struct.Struct("<BQQQ")  # the Footer up to its CRC (which the summary CRC covers)
FOOTER_FIELDS = FOOTER_HEAD.size - RECORD_HEAD.size  # 20
DATA_END_HEAD = struct.Struct("<BQI")  # opcode, length (4), data section CRC
# The smallest MCAP file: magic, an empty Header record, a Footer record, magic.
MIN_MCAP_BYTES = 2 * len(MAGIC) + (RECORD_HEAD.size + 4 + 4) + FOOTER_HEAD.size
