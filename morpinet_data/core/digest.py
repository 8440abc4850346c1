"""File hashes and provenance records: the one sha256 of every input the project names."""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["RECORDED_AS", "file_record", "sha256_file"]

RECORDED_AS: dict[str, str] = {}
"""Local path -> the name a provenance record gives it: an engine's scratch copy of an
object-store file is recorded as its URI (``s3://...``), not as a temporary path."""


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB blocks (the one hash of every provenance record)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_record(path: Path) -> dict[str, object]:
    """Name, size in bytes and sha256 of a source file, for provenance."""
    return {
        "path": RECORDED_AS.get(str(path), str(path)),
        "name": Path(path).name,
        "size_bytes": Path(path).stat().st_size,
        "sha256": sha256_file(path),
    }
