"""The message accounting of one GREIS log."""

from __future__ import annotations

from dataclasses import dataclass, field

from morpinet_data.ingest.rtk.fixes import RtkIngestReport

__all__ = ["GreisIngestReport"]


@dataclass
class GreisIngestReport(RtkIngestReport):
    """Message accounting of one GREIS log (``lines_read`` counts messages).

    Attributes:
        bytes_read: size of the (decompressed) log.
        skipped_bytes: bytes in no message that passed its check (separators excluded,
            interleaved text included).
        resync_gaps: places where reading re-synchronised after damage (text aside).
        first_gap_offset: byte offset of the first damaged byte skipped, or None.
        bad_checksum_offsets: byte offsets of the first checksum failures (max 20).
        truncated_final_message: the log ends inside a message (offset), or None.
        unknown_messages: id -> count of checked messages between two messages whose
            id is not a standard GREIS message: skipped, never framed.
        wrong_length: id -> count of checked messages between two messages with a
            standard id but a length that id cannot have: skipped, never framed.
        text_sentences: NMEA address (e.g. ``GNGGA``) -> count of NMEA sentences
            (``$...*hh``) interleaved with the messages: skipped as text.
        broken_epochs: ``[::]`` whose time differs from its epoch's ``[~~]``.
        duplicate_epochs: fixes dropped because an earlier one has the same time and values.
        out_of_range: ``[PV]``/``[PG]`` positions not near the Earth's surface, dropped.
        leap_seconds: GPS - UTC used (``gps_minus_utc_s``), and where it came from (``source``).
        discontinuities: time jumps, restarted headers and replies, with byte offsets.
    """

    bytes_read: int = 0
    skipped_bytes: int = 0
    resync_gaps: int = 0
    first_gap_offset: int | None = None
    bad_checksum_offsets: list[int] = field(default_factory=list)
    truncated_final_message: int | None = None
    unknown_messages: dict[str, int] = field(default_factory=dict)
    wrong_length: dict[str, int] = field(default_factory=dict)
    text_sentences: dict[str, int] = field(default_factory=dict)
    broken_epochs: int = 0
    duplicate_epochs: int = 0
    out_of_range: int = 0
    leap_seconds: dict[str, object] = field(default_factory=dict)
    discontinuities: list[dict[str, object]] = field(default_factory=list)

    def damaged(self, offset: int) -> None:
        """Note the start of a damaged stretch at byte ``offset`` (one re-synchronisation)."""
        self.resync_gaps += 1
        if self.first_gap_offset is None:
            self.first_gap_offset = offset
