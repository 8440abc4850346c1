"""The names the documentation cites exist: dotted ``morpinet_data`` names import, and the
repository files it names (``bench/growth.py``, ``foxglove/morpinet.layout.json``, ...) are
there. A module moved or renamed without its documentation shows here."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import fences

REPO = Path(__file__).resolve().parents[2]
_DOTTED = re.compile(r"\bmorpinet_data(?:\.[A-Za-z_]\w*)+")
_FILE = re.compile(
    r"`((?:morpinet_data|tests|bench|scripts|pipelines|foxglove|models|data|constraints|"
    r"\.ci)/[\w./-]*\w)`"
)
_GENERATED = {"docs/reference/cli.md"}


def _pages() -> list[tuple[str, str]]:
    out = []
    for p in fences.pages(REPO):
        rel = p.relative_to(REPO).as_posix()
        if rel not in _GENERATED:
            out.append((rel, p.read_text(encoding="utf-8")))
    return out


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_cited_python_names_import() -> None:
    missing = sorted(
        {
            f"{page}: {name}"
            for page, text in _pages()
            for name in _DOTTED.findall(text)
            if not _resolves(name)
        }
    )
    assert not missing, missing


def test_cited_repository_files_exist() -> None:
    missing = sorted(
        {
            f"{page}: {path}"
            for page, text in _pages()
            for path in _FILE.findall(text)
            if "<" not in path and not (REPO / path).exists()
        }
    )
    assert len({p for p, _ in _pages()}) > 5
    assert not missing, missing
