"""What the verb modules share: the consoles, progress on stderr and the common options.

Nothing here imports a stage: each verb imports :mod:`morpinet_data.api` inside its
function, so ``morpinet-data --help`` and a verb's ``--help`` stay fast.
"""

from __future__ import annotations

import logging
import re
import time
from pathlib import Path
from types import TracebackType
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

__all__ = [
    "BuildOpt",
    "DataOpt",
    "EngineOpt",
    "PipelineArg",
    "Reporter",
    "err",
    "jobs_option",
    "note",
    "out",
    "parse_pairs",
    "print_line",
    "warn",
]

PipelineArg = Annotated[
    Path, typer.Argument(help="A pipeline definition, e.g. pipelines/paper.yaml.")
]
DataOpt = Annotated[
    Path | None,
    typer.Option(
        "--data", help="The public dataset root that published sources and $DATA/ paths use."
    ),
]
BuildOpt = Annotated[
    Path, typer.Option("--build", help="The build folder (mcap/, datasets/, models/).")
]
EngineOpt = Annotated[
    str,
    typer.Option(
        "--engine",
        envvar="MORPINET_ENGINE",
        help="local (--jobs workers on this machine) or ray (one Ray task per recording; "
        "RAY_ADDRESS names a cluster, else a local Ray of --jobs CPUs). Needs the scale extra.",
    ),
]


def jobs_option(help_text: str) -> Any:
    """The ``--jobs/-j`` option (at least 1) with its verb's own help."""
    return typer.Option("--jobs", "-j", min=1, help=help_text)


# soft_wrap: a line is never broken at the console's width (80 columns when piped): a
# path on stdout is read by scripts, and a warning or error stays one line.
err = Console(stderr=True, soft_wrap=True)  # progress and summaries (silenced by -q)
_errors = Console(stderr=True, soft_wrap=True)  # errors and warnings (always)
out = Console(soft_wrap=True)


def note(text: str) -> None:
    """A summary line on stderr (none with ``-q``)."""
    err.print(text, markup=False, highlight=False)


def warn(text: str) -> None:
    """``warning: TEXT`` on stderr, also with ``-q``."""
    _errors.print(f"warning: {text}", markup=False, highlight=False)


def print_line(value: object) -> None:
    """One line on stdout as it is (a written path: what scripts read)."""
    out.print(str(value), markup=False, highlight=False)


def parse_pairs(specs: list[str] | None, option: str) -> dict[str, str]:
    """``ID=VALUE`` options as a dict (a usage error for any other form)."""
    pairs: dict[str, str] = {}
    for spec in specs or []:
        m = re.fullmatch(r"([A-Za-z0-9]+)=(.+)", spec)
        if not m:
            raise typer.BadParameter(f"{spec!r}: expected ID=VALUE", param_hint=option)
        pairs[m.group(1)] = m.group(2)
    return pairs


def _hms(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Reporter:
    """Progress on stderr: a bar with ETA on a terminal; otherwise one line every
    ``every`` steps (and at the last) with elapsed time and ETA, for long work
    (``lines``: training) or with -v (per file); nothing with -q."""

    def __init__(self, label: str, every: int = 1, lines: bool = False) -> None:
        self.label, self.every = label, max(1, every)
        self.lines = lines or logging.getLogger().isEnabledFor(logging.INFO)
        self.t0 = time.perf_counter()
        self.first: int | None = None
        self.bar: Progress | None = None
        self.task = TaskID(0)

    def __enter__(self) -> Reporter:
        if err.is_terminal and not err.quiet:
            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=err,
                transient=True,
            )
            self.bar.__enter__()
            self.task = self.bar.add_task(self.label, total=None)
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.bar is not None:
            self.bar.__exit__(et, ev, tb)

    def __call__(self, done: int, total: int, text: str) -> None:
        if self.bar is not None:
            self.bar.update(
                self.task, completed=done, total=total, description=f"{self.label}: {text}"
            )
            return
        if err.quiet or not self.lines:
            return
        if self.first is None:
            self.first, self.t0 = done, time.perf_counter()
        if done == self.first or (done % self.every and done != total):
            return
        elapsed = time.perf_counter() - self.t0
        rate = elapsed / (done - self.first)
        pct = f" ({100 * done / total:.0f}%)" if total else ""
        note(
            f"{self.label}: {done}/{total}{pct}, elapsed {_hms(elapsed)}, "
            f"ETA {_hms(rate * (total - done))}: {text}"
        )
