"""The CLI's error boundary: every failure becomes exit 1 and one stderr line.

The line is ``error: FILE[:LINE[:COL]]: what was found, what was expected``:

* a :class:`~morpinet_data.errors.MorpinetError` prints its own text; when it
  names no file, the verb's main input (the raw MCAP of ``sync``, the pipeline of
  ``train``/``evaluate``, ...) is put in front;
* an ``OSError`` prints the file it is about and the system's reason (a full disk,
  a file-size limit, a parent that is a regular file);
* anything else is a bug: ``error: FILE: internal error, please report (TYPE:
  detail); run with --debug ...``, still one line.

``--debug`` (before or after the verb) or ``MORPINET_DEBUG=1`` also prints the
traceback, for bug reports. Usage errors stay click's (exit 2); Ctrl-C exits 130.
Nothing here holds state: the debug switch lives in the click context.
"""

from __future__ import annotations

import contextlib
import errno
import importlib
import os
import re
import sys
import traceback
from collections.abc import Iterator
from typing import Any

import typer
from typer.core import TyperGroup

from morpinet_data.errors import MorpinetError, PipelineError

__all__ = [
    "ENV_DEBUG",
    "BoundaryGroup",
    "debug_from_env",
    "error_line",
    "error_lines",
    "guard",
    "primary_input",
]

ENV_DEBUG = "MORPINET_DEBUG"
_META_DEBUG = "morpinet_data.debug"  # click context meta: --debug given after the verb
_HINT = f"run with --debug (or {ENV_DEBUG}=1) for the traceback"
# Parameters naming a verb's main input, most specific first.
_PRIMARY = ("raw", "pipeline", "file", "model_dir", "weights", "root", "rtk", "out_path")
_WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS}


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _names_a_file(text: str) -> bool:
    """Whether ``text`` starts with a file name (``PATH: ...`` or ``PATH:LINE: ...``)."""
    head = text.split(": ", 1)[0]
    head = re.sub(r"(:\d+)+$", "", head)
    if not head or head.startswith("-") or any(c.isspace() for c in head):
        return False
    return "/" in head or bool(re.search(r"\.[A-Za-z][A-Za-z0-9]{0,7}(\.gz)?$", head))


def _is_cli_control(exc: BaseException) -> bool:
    """typer/click exits, aborts and usage errors: theirs to print (exit 0/1/2)."""
    if isinstance(exc, SystemExit | typer.Exit | typer.Abort):
        return True
    return type(exc).__module__.split(".")[0] in ("click", "typer")


def _current_context() -> Any:
    """The running click context: typer's own click copy (typer >= 0.2x) or click's."""
    try:
        mod = importlib.import_module("typer._click.globals")
    except ImportError:
        mod = importlib.import_module("click")
    return mod.get_current_context(silent=True)


def primary_input(ctx: Any) -> str | None:
    """The main input file of the verb running in click context ``ctx`` (or ``None``)."""
    while ctx is not None:
        for name in _PRIMARY:
            value = ctx.params.get(name)
            if isinstance(value, list | tuple):
                value = value[0] if value else None
            if value is not None and str(value):
                return str(value)
        ctx = ctx.parent
    return None


def debug_from_env() -> bool:
    """Whether ``MORPINET_DEBUG`` asks for tracebacks (1, true, yes or on)."""
    return os.environ.get(ENV_DEBUG, "").strip().lower() in ("1", "true", "yes", "on")


def _debug_on(ctx: Any) -> bool:
    if debug_from_env():
        return True
    if ctx is not None and ctx.meta.get(_META_DEBUG):
        return True
    while ctx is not None:
        if ctx.params.get("debug"):
            return True
        ctx = ctx.parent
    return False


def error_line(exc: BaseException, primary: str | None = None) -> str:
    """The one line (without ``error: ``) that describes ``exc`` to the user."""
    if isinstance(exc, MorpinetError):
        text = _one_line(str(exc))
        if exc.path is None and primary and not _names_a_file(text):
            text = f"{primary}: {text}"
        return text
    if isinstance(exc, OSError):
        name = exc.filename if exc.filename is not None else primary
        reason = exc.strerror or _one_line(str(exc)) or type(exc).__name__
        if exc.errno in _WRITE_ERRNOS:
            reason = f"cannot write: {reason}"
        if exc.filename2 is not None:
            reason = f"{reason} ({exc.filename2})"
        return f"{name}: {reason}" if name else reason
    where = f"{primary}: " if primary else ""
    if isinstance(exc, MemoryError):
        return f"{where}out of memory (the input is larger than this machine can hold)"
    detail = _one_line(str(exc))[:200]
    detail = f"{type(exc).__name__}: {detail}" if detail else type(exc).__name__
    return f"{where}internal error, please report ({detail}); {_HINT}"


def error_lines(exc: BaseException, primary: str | None = None) -> list[str]:
    """The lines to print: one, or one per problem of a pipeline."""
    if isinstance(exc, PipelineError) and len(exc.problems) > 1:
        return [_one_line(line) for line in exc.lines()]
    return [error_line(exc, primary)]


@contextlib.contextmanager
def guard(ctx: Any = None) -> Iterator[None]:
    """Turn every failure inside into one ``error:`` line on stderr and exit 1.

    ``ctx`` is the running verb's click context (default: the current one): it
    names the main input and holds the ``--debug`` switch. typer's and click's
    own exits and usage errors pass through; Ctrl-C exits 130.
    """
    if ctx is None:
        ctx = _current_context()
    try:
        yield
    except KeyboardInterrupt:
        typer.echo("error: interrupted", err=True)
        raise typer.Exit(130) from None
    except BaseException as exc:
        if _is_cli_control(exc):
            raise
        if _debug_on(ctx):
            traceback.print_exception(exc, file=sys.stderr)
        for line in error_lines(exc, primary_input(ctx)):
            typer.echo(f"error: {line}", err=True)
        raise typer.Exit(1) from None


class BoundaryGroup(TyperGroup):
    """The app's command group: every verb runs inside :func:`guard`.

    ``_domain_errors`` in the CLI guards the verb's body with its own context (it
    knows the verb's main input); this catches whatever happens outside it.
    """

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        """Accept ``--debug`` after the verb too (``morpinet-data sync X --debug``)."""
        cut = args.index("--") if "--" in args else len(args)
        if "--debug" in args[1:cut]:
            ctx.meta[_META_DEBUG] = True
            args = [a for i, a in enumerate(args) if i == 0 or i >= cut or a != "--debug"]
        result: list[str] = super().parse_args(ctx, args)
        return result

    def invoke(self, ctx: Any) -> Any:
        with guard(ctx):
            return super().invoke(ctx)
