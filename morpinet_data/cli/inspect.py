"""Summaries of MCAP files for people and machines (``morpinet-data inspect``)."""

from __future__ import annotations

import json
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader

from morpinet_data.errors import InputFormatError, reads_file
from morpinet_data.mcap.reader import read_mcap

__all__ = ["inspect_mcap"]


def _decode(value: str) -> Any:
    if value[:1] in "[{":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    return value


@reads_file("MCAP file")
def inspect_mcap(path: Path) -> dict[str, Any]:
    """Channels, message counts, rates, time spans, gaps and metadata of ``path``.

    A gap is a step between consecutive messages of a channel longer than 1.5
    times that channel's median step. Times are ns on each channel's clock.
    Chunk CRCs are validated while reading.
    """
    path = Path(path)
    contents = read_mcap(path)
    times: dict[str, list[int]] = defaultdict(list)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            for _, channel, msg in reader.iter_messages(log_time_order=False):
                times[channel.topic].append(msg.log_time)
    except (McapError, struct.error, zstandard.ZstdError) as exc:
        raise InputFormatError(path, None, f"corrupt MCAP ({exc})") from None
    channels: dict[str, Any] = {}
    for topic, (schema, meta, count) in sorted(contents.topics.items()):
        t = np.sort(np.asarray(times.get(topic, []), dtype=np.int64))
        info: dict[str, Any] = {"schema": schema, "messages": count, "metadata": meta}
        if t.size >= 2:
            step = np.diff(t)
            med = float(np.median(step))
            gap_idx = np.flatnonzero(step > 1.5 * med)
            info.update(
                start_ns=int(t[0]),
                end_ns=int(t[-1]),
                duration_s=(t[-1] - t[0]) / 1e9,
                rate_hz=(t.size - 1) / ((t[-1] - t[0]) / 1e9) if t[-1] > t[0] else None,
                median_step_ns=med,
                gaps=[
                    {"after_ns": int(t[i]), "duration_s": float(step[i]) / 1e9}
                    for i in gap_idx[:100].tolist()
                ],
                gap_count=int(gap_idx.size),
            )
        channels[topic] = info
    return {
        "file": str(path),
        "size_bytes": path.stat().st_size,
        "library": contents.library,
        "message_count": sum(c["messages"] for c in channels.values()),
        "channels": channels,
        "metadata": {
            name: {k: _decode(v) for k, v in rec.items()} for name, rec in contents.metadata.items()
        },
    }
