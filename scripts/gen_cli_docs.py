"""Write docs/reference/cli.md: the ``--help`` of ``morpinet-data`` and of every verb.

The text is what ``morpinet-data [VERB] --help`` prints on an 80-column terminal
(``COLUMNS=80``), taken from the typer app itself (``morpinet_data.cli.app:app``), so
the reference cannot drift from the code: ``tests/docs/test_cli_reference.py`` checks
that the committed page equals a fresh generation.

Usage: ``python scripts/gen_cli_docs.py [--out docs/reference/cli.md] [--check]``
(``--check``: exit 1 if the page is stale, writing nothing).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import typer

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "reference" / "cli.md"
PROG = "morpinet-data"
WIDTH = 78  # click's help width on an 80-column terminal (COLUMNS=80: 80 - 2)

HEADER = f"""\
# Command-line reference

Generated from the typer app (typer {typer.__version__}) by `scripts/gen_cli_docs.py`; do not edit by hand
(`make docs` does not regenerate it: run the script after changing a verb, and
`tests/docs/test_cli_reference.py` fails until you do). Every verb also answers
`{PROG} VERB --help`; `python -m morpinet_data` is the same command.

Exit status: 0 done; 1 bad input, one line `error: FILE[:LINE[:COL]]: ...` on
stderr and no output file left behind; 2 a usage error.
"""


def _help(cmd: Any, name: str, parent: Any) -> str:
    """``cmd --help`` as click prints it (typer's vendored click: its own Context class)."""
    ctx = cmd.context_class(cmd, info_name=name, parent=parent, terminal_width=WIDTH)
    return str(cmd.get_help(ctx))


def commands() -> list[tuple[str, str]]:
    """(command line, help text) of the root and of each verb, in the app's order."""
    from morpinet_data.cli.app import app

    root = typer.main.get_command(app)
    root_ctx = root.context_class(root, info_name=PROG, terminal_width=WIDTH)
    out = [(PROG, _help(root, PROG, None))]
    if hasattr(root, "list_commands"):
        for name in root.list_commands(root_ctx):
            sub = root.get_command(root_ctx, name)
            if sub is not None and not sub.hidden:
                out.append((f"{PROG} {name}", _help(sub, name, root_ctx)))
    return out


def render() -> str:
    """The whole page."""
    parts = [HEADER]
    for line, text in commands():
        parts.append(f"\n## `{line}`\n\n```text\n{text.rstrip()}\n```\n")
    return "".join(parts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--check", action="store_true", help="exit 1 if the page is stale")
    args = ap.parse_args()
    text = render()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        if current != text:
            sys.stderr.write(f"{args.out} is stale: run python scripts/gen_cli_docs.py\n")
            return 1
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    sys.stdout.write(f"{args.out}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
