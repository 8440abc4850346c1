"""Atomic file output with fault hygiene (behind :func:`morpinet_data.mcap.io.atomic_output`).

A target ``DIR/NAME`` is written to a hidden sibling ``DIR/.NAME.<random>.tmp`` and
renamed over ``DIR/NAME`` only when the writer finished: a reader never sees a
partial file. The writer holds an exclusive ``flock`` on its temporary file from
creation to rename, so:

* a temporary file nobody holds a lock on is stale (its writer was killed, e.g.
  SIGKILL or power loss): the next write of the same target removes it;
* two concurrent writers of one target never remove each other's file (each
  checks, once locked, that its file is still linked, and starts over if not).

A failed write (an exception, a full disk, a file-size limit) removes its
temporary file; ``OSError`` s of the write itself become an
:class:`~morpinet_data.errors.OutputError` naming the target.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from morpinet_data.errors import OutputError

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locks, no stale-file removal
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "atomic_output",
    "check_output_paths",
    "make_parent_dirs",
    "remove_stale_temporaries",
    "temporaries_of",
]


def temporaries_of(path: Path) -> list[Path]:
    """Hidden temporary siblings of ``path`` (``.NAME.*.tmp``), live or stale."""
    path = Path(path)
    prefix = f".{path.name}."
    try:
        names = os.listdir(path.parent)
    except OSError:
        return []
    return sorted(
        path.parent / n
        for n in names
        if n.startswith(prefix) and n.endswith(".tmp") and len(n) > len(prefix) + 4
    )


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Remove the temporary siblings of ``path`` whose writer is gone; return them."""
    removed: list[Path] = []
    if fcntl is None:  # pragma: no cover
        return removed
    for tmp in temporaries_of(path):
        try:
            fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        except OSError:
            continue  # gone meanwhile, or not ours to open
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # a live writer holds it (or no flock here: cannot tell, keep it)
            with contextlib.suppress(FileNotFoundError):
                if os.fstat(fd).st_nlink > 0:
                    os.unlink(tmp)
                    removed.append(tmp)
        finally:
            os.close(fd)
    return removed


def _locked_temporary(path: Path) -> tuple[int, str]:
    """A new temporary sibling of ``path``, created and exclusively locked."""
    while True:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        if fcntl is None:  # pragma: no cover
            return fd, tmp
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:  # a filesystem without flock: write unlocked (never removed as stale)
            return fd, tmp
        if os.fstat(fd).st_nlink > 0:
            return fd, tmp
        os.close(fd)  # a cleaner took it for stale before we locked it: start over


def make_parent_dirs(path: Path) -> None:
    """Create the folders above ``path``; a regular file in the way is an OutputError."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next(
            (p for p in [path.parent, *path.parent.parents] if p.exists() and not p.is_dir()),
            path.parent,
        )
        raise OutputError(
            path, f"cannot create the output folder: {blocker} is a file, expected a folder"
        ) from None
    except OSError as exc:
        raise OutputError(
            path, f"cannot create the output folder {path.parent} ({exc.strerror})"
        ) from None


def check_output_paths(*paths: Path | None, folder: bool = False) -> None:
    """Refuse outputs that cannot be written, before any work or any other output.

    Each path (``None``: skipped) must not be a folder (with ``folder``: must not
    be a file) and no file may stand where a folder above it must be. Nothing is
    created.

    Raises:
        OutputError: naming the first such path.
    """
    for path in paths:
        if path is None:
            continue
        path = Path(path)
        above = next((p for p in path.parents if p.exists()), None)
        if above is not None and not above.is_dir():
            raise OutputError(
                path, f"cannot create the output folder: {above} is a file, expected a folder"
            )
        if folder and path.exists() and not path.is_dir():
            raise OutputError(path, "is a file, expected a folder (or a new name)")
        if not folder and path.is_dir():
            raise OutputError(path, "is a folder, expected a file name")


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[io.BufferedWriter]:
    """Open a locked temporary sibling of ``path``; rename it over ``path`` on success.

    Stale temporary files of ``path`` (killed writers) are removed first. On any
    exception the temporary file is removed and ``path`` is left untouched; an
    ``OSError`` of the write (no space, file-size limit) is raised as
    :class:`~morpinet_data.errors.OutputError`.
    """
    path = Path(path)
    make_parent_dirs(path)
    if path.is_dir():
        raise OutputError(path, "is a folder, expected a file name")
    remove_stale_temporaries(path)
    try:
        fd, tmp = _locked_temporary(path)
    except OSError as exc:
        raise OutputError(path, f"cannot create a file in {path.parent} ({exc.strerror})") from None
    try:
        try:
            with os.fdopen(fd, "wb", closefd=False) as f:
                yield f
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
        finally:
            os.close(fd)  # releases the lock, after the rename
    except OSError as exc:
        if exc.filename is not None and str(exc.filename) not in (tmp, str(path)):
            raise  # about another file (an input read while writing)
        reason = exc.strerror or str(exc)
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            reason = f"{reason}: the disk is full, expected room for the output"
        elif exc.errno == errno.EFBIG:
            reason = f"{reason}: over the file-size limit"
        raise OutputError(path, f"cannot write ({reason}); nothing was written") from None
