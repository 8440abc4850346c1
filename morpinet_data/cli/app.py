"""``morpinet-data``: the command line.

Argument parsing, progress and printing live here, no logic: every verb calls one
function of :mod:`morpinet_data.api`. Exit codes: 0 ok; 1 a domain error (bad input),
printed as one line ``error: ...`` with no traceback and no output file left behind;
2 a usage error (typer/click). ``-v``/``-q`` may stand anywhere on the line.

This module holds the typer app, its global options and :func:`main`; the verbs are
in the stage modules beside it (:mod:`~morpinet_data.cli.ingest`,
:mod:`~morpinet_data.cli.sync`, :mod:`~morpinet_data.cli.dataset`,
:mod:`~morpinet_data.cli.model`, :mod:`~morpinet_data.cli.evaluate`,
:mod:`~morpinet_data.cli.files`, :mod:`~morpinet_data.cli.scale`), registered here in
the order ``--help`` lists them.
"""

from __future__ import annotations

import gc
import logging
import os
from collections.abc import Callable
from typing import Annotated

import typer

from morpinet_data import __version__
from morpinet_data.cli.boundary import BoundaryGroup
from morpinet_data.cli.common import err, out
from morpinet_data.cli.dataset import plan, windows
from morpinet_data.cli.evaluate import evaluate, navigate
from morpinet_data.cli.files import export_bag, inspect
from morpinet_data.cli.ingest import import_published, ingest
from morpinet_data.cli.model import export_onnx, train
from morpinet_data.cli.scale import ingest_sync
from morpinet_data.cli.sync import sync

__all__ = ["app", "main"]

# Before torch loads: OpenMP threads that wait sleep instead of spinning, so a
# multi-threaded torch run does not steal the core its peer needs on a busy machine.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# Before numpy loads: its OpenBLAS runs on one thread. Every numpy product here is a
# dot of vectors or a small matrix; with more, OpenBLAS's idle threads spin after each
# call (3% of the dataset build's CPU on 2 cores, beside its worker threads). The sums
# are the same bits either way (the paper dataset.json is identical with 1, 2, 4, 8).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

_GLOBAL_FLAGS = ("-v", "--verbose", "-q", "--quiet")


class _AnywhereFlags(BoundaryGroup):
    """Moves ``-v``/``-q`` (anywhere before ``--``) in front of the verb, where the root reads them."""

    def parse_args(self, ctx: typer.Context, args: list[str]) -> list[str]:  # type: ignore[override]
        cut = args.index("--") if "--" in args else len(args)
        head, tail = args[:cut], args[cut:]
        flags = [a for a in head if a in _GLOBAL_FLAGS]
        rest = [a for a in head if a not in _GLOBAL_FLAGS]
        return super().parse_args(ctx, [*flags, *rest, *tail])


app = typer.Typer(
    name="morpinet-data",
    cls=_AnywhereFlags,
    help=(
        "Field recordings of a snake-driving robot (Movella DOT IMUs + RTK GNSS) to "
        "Foxglove-viewable MCAP, Parquet training sets and MoRPINet navigation results."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain click help: flags without a type column
)


def _version(value: bool) -> None:
    if value:
        out.print(f"morpinet-data {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
    verbose: Annotated[
        bool,
        typer.Option(
            "--verbose", "-v", help="Log warnings and details to stderr (anywhere on the line)."
        ),
    ] = False,
    quiet: Annotated[
        bool,
        typer.Option(
            "--quiet", "-q", help="No progress and no summaries; errors and warnings only."
        ),
    ] = False,
    debug: Annotated[
        bool,
        typer.Option(
            "--debug", help="On an error, also print the traceback (or MORPINET_DEBUG=1)."
        ),
    ] = False,
) -> None:
    if verbose and quiet:  # a usage error (exit 2), as every other bad combination of flags
        raise typer.BadParameter("give at most one of them", param_hint="-v/--verbose, -q/--quiet")
    err.quiet = quiet
    logging.basicConfig(
        level=logging.INFO if verbose else logging.ERROR,
        format="%(levelname)s %(name)s: %(message)s",
    )


# The verbs in the order of the pipeline, as ``--help`` and docs/reference/cli.md list them.
_VERBS: tuple[tuple[str, Callable[..., None]], ...] = (
    ("ingest", ingest),
    ("export-bag", export_bag),
    ("import-published", import_published),
    ("windows", windows),
    ("plan", plan),
    ("sync", sync),
    ("train", train),
    ("evaluate", evaluate),
    ("navigate", navigate),
    ("export-onnx", export_onnx),
    ("inspect", inspect),
    ("ingest-sync", ingest_sync),
)
for _name, _verb in _VERBS:
    app.command(_name)(_verb)


def main() -> None:
    """Console-script entry point.

    The command ends in ``SystemExit`` (click's standalone mode): the process is about
    to end, and what is left are the interpreter's and the libraries' objects (~70 k:
    modules, functions, types). They are frozen (``gc.freeze``), so the collector's
    passes over them while the interpreter shuts down are skipped: its exit 0.24 ->
    0.06 s per CLI process (each make rule is one). atexit handlers, stream flushing
    and the freeing of every object no cycle holds still run.
    """
    try:
        app()
    except SystemExit:
        gc.freeze()
        raise


if __name__ == "__main__":
    main()
