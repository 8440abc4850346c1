"""docs/reference/cli.md is the CLI's own ``--help``, regenerated from the typer app."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[2]


def _gen() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "gen_cli_docs", REPO / "scripts" / "gen_cli_docs.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_cli_reference_is_fresh() -> None:
    """After a change of any verb or option: python scripts/gen_cli_docs.py. The page is
    typer's rendering, which changes between typer versions: under another typer than the
    one that wrote it (make test-min's floors) only the test below, of the live text,
    applies."""
    import re

    import pytest
    import typer

    committed = (REPO / "docs" / "reference" / "cli.md").read_text(encoding="utf-8")
    written_with = re.search(r"\(typer (?P<v>[^)]+)\)", committed)
    assert written_with is not None, "the page names the typer version that wrote it"
    if written_with.group("v") != typer.__version__:
        pytest.skip(f"written with typer {written_with.group('v')}, this is {typer.__version__}")
    assert committed == _gen().render(), "stale: run python scripts/gen_cli_docs.py"


def test_reference_text_is_what_help_prints() -> None:
    """The generated sections equal ``morpinet-data [VERB] --help`` on an 80-column terminal."""
    sections = dict(_gen().commands())
    verbs = [line.split()[1] for line in sections if " " in line]
    assert {"ingest", "sync", "windows", "train", "evaluate"} <= set(verbs)
    cli = Path(sys.executable).with_name("morpinet-data")
    env = {**os.environ, "COLUMNS": "80"}
    for args in ([], ["sync"], ["evaluate"]):
        got = subprocess.run(
            [str(cli), *args, "--help"], capture_output=True, text=True, env=env, check=True
        ).stdout
        assert got.rstrip("\n") == sections[" ".join(["morpinet-data", *args])].rstrip("\n"), args
