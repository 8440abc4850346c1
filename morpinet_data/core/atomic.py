"""Atomic file output with fault hygiene (the writers' atomic files, e.g. every MCAP's).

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
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from morpinet_data.errors import OutputError

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locks, no stale-file removal
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "OutputSet",
    "atomic_output",
    "check_output_paths",
    "make_parent_dirs",
    "output_set",
    "remove_stale_temporaries",
    "staged_outputs",
    "swap_in_folder",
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


@contextlib.contextmanager
def staged_outputs(folder: Path, last: Sequence[str] = ()) -> Iterator[Path]:
    """A hidden staging folder inside ``folder`` for a set of outputs written together.

    The caller writes every output of the set into the yielded folder (with
    :func:`atomic_output` or any writer); when the block ends without an exception,
    each file is renamed into ``folder`` (the names in ``last`` after the others, in
    that order: e.g. the file ``make`` takes for the target); on any exception the
    staging folder is removed and ``folder`` keeps what it had. Nothing of a failed
    set is left behind, and no reader sees a file of the set half-written.

    Raises:
        OutputError: ``folder`` or the staging folder cannot be created.
    """
    folder = Path(folder)
    make_parent_dirs(folder / "x")
    try:
        staging = Path(tempfile.mkdtemp(prefix=".staged.", suffix=".tmp", dir=folder))
    except OSError as exc:
        raise OutputError(folder, f"cannot create a folder in it ({exc.strerror})") from None
    try:
        yield staging
        names = sorted(n for n in os.listdir(staging) if n not in last)
        names += [n for n in last if (staging / n).exists()]
        # Moved in one by one, each previous file kept aside until all are in: a move
        # that fails (a folder in the way, ...) puts back what the earlier ones replaced.
        outs = OutputSet([])
        outs._stagings[folder] = staging
        outs._staged = {folder / n: staging / n for n in names}
        try:
            for name in names:
                outs.publish(folder / name)
            outs._commit()
        except BaseException:
            outs._undo()
            raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


class OutputSet:
    """Files in any folders written as one set: see :func:`output_set`."""

    def __init__(self, targets: Sequence[Path]) -> None:
        self._staged: dict[Path, Path] = {}
        self._stagings: dict[Path, Path] = {}
        self._published: list[tuple[Path, Path | None]] = []  # (target, backup of the old)
        for target in map(Path, targets):
            make_parent_dirs(target)
            folder = target.parent
            if folder not in self._stagings:
                try:
                    made = tempfile.mkdtemp(prefix=".staged.", suffix=".tmp", dir=folder)
                except OSError as exc:
                    raise OutputError(
                        target, f"cannot create a folder in {folder} ({exc.strerror})"
                    ) from None
                self._stagings[folder] = Path(made)
            self._staged[target] = self._stagings[folder] / target.name

    def path(self, target: Path) -> Path:
        """Where to write ``target`` (a hidden staging folder beside it)."""
        return self._staged[Path(target)]

    def publish(self, target: Path) -> None:
        """Rename ``target`` into place now (e.g. a later output records where it lies);
        undone, the previous file restored, if the set fails."""
        target = Path(target)
        staged = self._staged.pop(target)
        backup: Path | None = None
        if target.is_dir() and not target.is_symlink():
            raise OutputError(target, "is a folder, expected a file name; nothing was moved in")
        try:
            if target.exists():
                backup = target.parent / f".{target.name}.{os.urandom(4).hex()}.old"
                try:
                    os.link(target, backup)  # the old file stays in place until replaced
                except OSError:
                    os.replace(target, backup)
            os.replace(staged, target)
        except OSError as exc:
            if backup is not None and not target.exists():
                os.replace(backup, target)
            raise OutputError(target, f"cannot move the output in ({exc.strerror})") from None
        self._published.append((target, backup))

    def _commit(self) -> None:
        for target in list(self._staged):
            if self._staged[target].exists():
                self.publish(target)
        for _, backup in self._published:
            if backup is not None:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(backup)

    def _undo(self) -> None:
        for target, backup in reversed(self._published):
            with contextlib.suppress(OSError):
                if backup is not None:
                    os.replace(backup, target)
                else:
                    os.unlink(target)

    def _clean(self) -> None:
        for staging in self._stagings.values():
            shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def output_set(targets: Sequence[Path]) -> Iterator[OutputSet]:
    """Write several files, in any folders, as one set: all of them or none.

    Each target is written to ``outs.path(target)``, in a hidden staging folder
    beside it (with :func:`atomic_output` or any writer). When the block ends without
    an exception every written file is renamed into place; on any exception none is,
    and a target already published early (:meth:`OutputSet.publish`) gets its
    previous file back (or is removed). A reader never sees a half-written file.

    Raises:
        OutputError: a folder cannot be created or an output cannot be moved in.
    """
    outs = OutputSet(targets)
    try:
        try:
            yield outs
            outs._commit()
        except BaseException:
            outs._undo()
            raise
    finally:
        outs._clean()


def swap_in_folder(stage: Path, out: Path) -> None:
    """Replace the folder ``out`` (if any) by the finished folder ``stage``, its sibling:
    two renames, the old folder removed after (a reader sees the old or the new one)."""
    if out.exists():
        old = out.parent / f".{out.name}.old"
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out, old)
        os.replace(stage, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        os.replace(stage, out)
