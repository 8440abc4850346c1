"""Domain errors of morpinet-data: one exception family.

Every error the CLI turns into a one-line ``error: ...`` derives from
:class:`MorpinetError`. An error carries the file it is about (``path``) and, where
one exists, the 1-based ``line`` and ``col`` in that file and the ``field`` (a
column, a YAML key path such as ``training.lr``). Its text is
``FILE[:LINE[:COL]]: [FIELD: ]what was found, what was expected``, so a researcher
can fix the input without reading a traceback.

Older call sites raise ``MorpinetError("FILE: message")`` with the file already in
the message; that form keeps working (``path`` is then ``None`` and the message is
used as it is). :func:`reading` turns any failure of a third-party parser on one
input file into an :class:`InputFormatError` naming that file.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import re
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar, cast

__all__ = [
    "InputFormatError",
    "MorpinetError",
    "OutputError",
    "PipelineError",
    "SchemaError",
    "error_detail",
    "need_file",
    "reading",
    "reads_file",
]


def _where(path: str | None, line: int | None, col: int | None) -> str:
    if path is None:
        return ""
    out = path
    if line is not None:
        out += f":{line}"
        if col is not None:
            out += f":{col}"
    return out


class MorpinetError(Exception):
    """Base of every error that is the input's fault, not the program's.

    Args:
        message: what was found and what was expected.
        path: the file the error is about (``None``: the message names it, or the
            CLI names the verb's main input).
        line, col: 1-based position in that file, where one exists.
        field: the column or key path (``training.lr``), where one exists.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        col: int | None = None,
        field: str | None = None,
    ) -> None:
        self.reason = message
        self.path = str(path) if path is not None else None
        self.line = line
        self.col = col
        self.field = field
        super().__init__(self._text())

    def _text(self) -> str:
        body = f"{self.field}: {self.reason}" if self.field else self.reason
        where = _where(self.path, self.line, self.col)
        return f"{where}: {body}" if where else body

    def with_path(self, path: str | Path) -> MorpinetError:
        """This error with ``path`` as its file when it names none (same type)."""
        if self.path is None and not self.reason.startswith(str(path)):
            self.path = str(path)
            self.args = (self._text(),)
        return self

    def __str__(self) -> str:
        return self._text()

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across worker processes
        return (
            _rebuild,
            (type(self), self.reason, self.path, self.line, self.col, self.field),
        )


def _rebuild(
    cls: type[MorpinetError],
    reason: str,
    path: str | None,
    line: int | None,
    col: int | None,
    field: str | None,
) -> MorpinetError:
    exc = cls.__new__(cls)
    MorpinetError.__init__(exc, reason, path=path, line=line, col=col, field=field)
    return exc


class InputFormatError(MorpinetError):
    """A file does not follow the format it claims to be in.

    Args:
        path: the offending file.
        line: 1-based line number in that file, or ``None`` when the problem is the
            whole file (missing columns, no data).
        message: what was found and what was expected.
        col, field: the column number / name, where one exists.
    """

    def __init__(
        self,
        path: str | Path,
        line: int | None,
        message: str,
        *,
        col: int | None = None,
        field: str | None = None,
    ) -> None:
        super().__init__(message, path=path, line=line, col=col, field=field)


class OutputError(MorpinetError):
    """An output cannot be written (no space, file-size limit, not a folder)."""

    def __init__(self, path: str | Path, message: str) -> None:
        super().__init__(message, path=path)


class SchemaError(MorpinetError):
    """A record does not match its JSON Schema or the MCAP contract.

    ``problems`` holds every mismatch of the record, not only the first.
    """

    def __init__(self, what: str, problems: list[str]) -> None:
        self.what = what
        self.problems = problems
        super().__init__("; ".join(problems), path=what)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.what, self.problems))


class PipelineError(MorpinetError):
    """A pipeline definition is invalid; ``problems`` lists all of them.

    Each problem reads ``[LINE:COL: ]FIELD: what was found, what was expected``;
    :meth:`lines` gives one ``FILE:LINE:COL: ...`` text per problem (the CLI prints
    one ``error:`` line each), ``str()`` joins them with ``; ``.
    """

    def __init__(self, path: str | Path, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("; ".join(problems), path=path)

    def lines(self) -> list[str]:
        """One ``FILE[:LINE:COL]: ...`` text per problem."""
        out = []
        for p in self.problems:
            sep = ":" if re.match(r"\d+:\d+: ", p) else ": "
            out.append(f"{self.path}{sep}{p}")
        return out

    def _text(self) -> str:
        return "; ".join(self.lines())

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.path, self.problems))


def error_detail(exc: BaseException, last_line: bool = False) -> str:
    """A third-party exception's message cut to one informative line (<= 160 chars).

    The first sentence of its first line (or, with ``last_line``, of its last
    non-empty line: torch lists the mismatches after a header), else its type.
    """
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    text = lines[-1] if last_line else lines[0]
    m = re.match(r"(.+?[^.\s]{2})\.\s+[A-Z]", text)  # first sentence
    text = m.group(1) if m else text.rstrip(".")
    return text if len(text) <= 160 else text[:157] + "..."


# Failures of third-party parsers on a corrupt file: converted by ``reading``. Not
# MemoryError/KeyboardInterrupt/SystemExit, and not our own errors.
_PARSER_FAILURES: tuple[type[BaseException], ...] = (Exception,)


@contextlib.contextmanager
def reading(path: str | Path, what: str) -> Iterator[None]:
    """Turn any failure while parsing ``path`` into an :class:`InputFormatError`.

    Our own errors pass through (given ``path`` when they name no file); a
    ``MemoryError`` passes through; anything else a parser raises on a corrupt or
    foreign file (``ValueError``, ``KeyError``, ``struct.error``, Arrow, polars,
    pickle and MCAP errors) becomes ``PATH: not a readable WHAT (TYPE: detail)``.
    An ``OSError`` naming another file passes through unchanged.
    """
    try:
        yield
    except MorpinetError as exc:
        raise exc.with_path(path) from None
    except MemoryError:
        raise
    except OSError as exc:
        if exc.filename is not None and str(exc.filename) != str(path):
            raise
        detail = exc.strerror or error_detail(exc)
        raise InputFormatError(path, None, f"cannot read the {what} ({detail})") from exc
    except _PARSER_FAILURES as exc:
        raise InputFormatError(
            path,
            None,
            f"not a readable {what} ({type(exc).__name__}: {error_detail(exc)})",
        ) from exc


_F = TypeVar("_F", bound=Callable[..., Any])


def reads_file(what: str) -> Callable[[_F], _F]:
    """Decorator: failures of ``fn(path, ...)`` are :func:`reading` errors of ``path``."""

    def deco(fn: _F) -> _F:
        @functools.wraps(fn)
        def wrapper(path: str | Path, *args: Any, **kwargs: Any) -> Any:
            with reading(path, what):
                return fn(path, *args, **kwargs)

        return cast(_F, wrapper)

    return deco


def need_file(path: str | Path, what: str) -> None:
    """Refuse an input that is not an existing regular file, in one line naming it.

    Raises:
        MorpinetError: ``path`` is a directory, another kind of file (a device, a
            FIFO, a socket), or does not exist (``what``: what the file should be,
            e.g. ``"raw MCAP"``).
    """
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except OSError as exc:
        if exc.errno not in _MISSING_ERRNOS:  # as Path.is_file: other errors propagate
            raise
        raise MorpinetError(f"{what} not found", path=p) from None
    if stat.S_ISDIR(mode):
        raise MorpinetError(f"is a directory, expected a file ({what})", path=p)
    if not stat.S_ISREG(mode):
        raise MorpinetError(f"is {_file_kind(mode)}, expected a regular file ({what})", path=p)


# What Path.is_file and Path.is_dir take for "no such file" (pathlib's ignored errnos).
_MISSING_ERRNOS = (errno.ENOENT, errno.ENOTDIR, errno.EBADF, errno.ELOOP)


def _file_kind(mode: int) -> str:
    """What a file of ``mode`` (``st_mode``) is that is neither regular nor a directory."""
    kinds = (
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    )
    return next((name for test, name in kinds if test(mode)), "not a regular file")
