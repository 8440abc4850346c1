"""The fenced code blocks of the documentation, as the doc-block tests run them.

A fenced block (three or more backticks, at any indentation) whose info string starts
with ``bash``, ``sh``, ``shell``, ``console`` or ``python`` is a command block: the
tests run it. An HTML comment on the nearest non-blank line before the fence changes
that:

* ``<!-- docs: skip (reason) -->``: not run; the reason is required (an S3 bucket, a
  ROS install, the test suite itself);
* ``<!-- docs: slow -->``: run only by ``make test-docs-slow`` (the public dataset's
  paper pipeline: minutes);
* ``<!-- docs: long -->``: run only by ``make test-docs-long`` (full training, the
  benchmarks: tens of minutes on 2 cores);
* ``<!-- docs: file PATH -->``: any block: its text is written to ``PATH`` in the
  page's working folder when the page reaches it (a pipeline a later command reads).

A page whose commands need an optional extra says so once, on a line of its own:
``<!-- docs: page needs MODULE [MODULE ...] -->`` (e.g. ``rosbags``); its blocks skip,
naming the module, where it is not installed (``make test-min`` has no extras).

In a ``console`` block only the lines after a ``$ `` prompt are commands (a line ending
in a backslash continues on the next); the rest is output.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path

RUN_LANGS = {"bash", "sh", "shell", "console", "python"}
_FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<ticks>`{3,})(?P<info>[^`]*)$")
_MARK = re.compile(r"^\s*<!--\s*docs:\s*(?P<body>.*?)\s*-->\s*$")
_SKIP = re.compile(r"^skip\s*\((?P<reason>[^)]+)\)$")
_FILE = re.compile(r"^file\s+(?P<path>\S+)$")
_NEEDS = re.compile(r"^\s*<!--\s*docs:\s*page needs\s+(?P<mods>[\w. ]+?)\s*-->\s*$", re.M)


class FenceError(ValueError):
    """A page's fences or markers cannot be read (unclosed fence, unknown marker)."""


@dataclass(frozen=True)
class Block:
    """One fenced block of a page: where it is, what it is, and how the tests treat it.

    ``mode``: ``run`` (a command block of the fast group), ``slow``, ``long``, ``skip`` or
    ``file`` (written to ``path``); ``other`` for blocks that are not commands (text,
    YAML, tables of output) and carry no marker.
    """

    page: str
    line: int
    lang: str
    code: str
    mode: str
    reason: str = ""
    path: str = ""
    needs: tuple[str, ...] = ()  # modules the page's commands import (its page needs marker)

    @property
    def id(self) -> str:
        return f"{self.page}:{self.line}"

    def script(self) -> str:
        """The text to run: a console block's commands without prompts or output."""
        if self.lang != "console":
            return self.code
        out: list[str] = []
        cont = False
        for line in self.code.splitlines():
            if cont:
                out.append(line)
            elif line.startswith("$ "):
                out.append(line[2:])
            else:
                continue
            cont = line.rstrip().endswith("\\")
        return "\n".join(out) + "\n"


def _marker(lines: list[str], fence_index: int, where: str) -> tuple[str, str, str]:
    """(mode, reason, path) from the comment on the nearest non-blank line above a fence."""
    i = fence_index - 1
    while i >= 0 and not lines[i].strip():
        i -= 1
    m = _MARK.match(lines[i]) if i >= 0 else None
    if m is None or m.group("body").startswith("page needs"):
        return "", "", ""
    body = m.group("body")
    for group in ("slow", "long"):
        if body == group or body.startswith(f"{group} "):
            return group, body[len(group) :].strip(" ()"), ""
    if s := _SKIP.match(body):
        return "skip", s.group("reason").strip(), ""
    if f := _FILE.match(body):
        return "file", "", f.group("path")
    raise FenceError(
        f"{where}:{i + 1}: unknown docs marker {body!r}, expected 'skip (reason)', "
        "'slow', 'long' or 'file PATH'"
    )


def parse(text: str, page: str) -> list[Block]:
    """Every fenced block of a Markdown text, in order; ``page`` names it in ids and errors."""
    lines = text.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if m is None:
            i += 1
            continue
        indent, ticks = m.group("indent"), m.group("ticks")
        lang = (m.group("info").strip().split() or [""])[0].lower()
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines) and not re.match(rf"^[ \t]*{ticks}`*\s*$", lines[i]):
            line = lines[i]
            body.append(line[len(indent) :] if line.startswith(indent) else line.lstrip())
            i += 1
        if i == len(lines):
            raise FenceError(f"{page}:{start + 1}: fence not closed")
        i += 1
        mode, reason, path = _marker(lines, start, page)
        if not mode:
            mode = "run" if lang in RUN_LANGS else "other"
        elif mode in ("slow", "long", "skip") and lang not in RUN_LANGS:
            raise FenceError(f"{page}:{start + 1}: a '{mode}' marker on a {lang or 'plain'} block")
        blocks.append(Block(page, start + 1, lang, "\n".join(body) + "\n", mode, reason, path))
    return blocks


def pages(repo: Path) -> list[Path]:
    """The documentation whose blocks the tests run: README.md and every page of docs/."""
    return [repo / "README.md", *sorted((repo / "docs").rglob("*.md"))]


def page_needs(text: str) -> tuple[str, ...]:
    """The modules a page's ``page needs`` markers name, in order."""
    return tuple(mod for m in _NEEDS.finditer(text) for mod in m.group("mods").split())


def all_blocks(repo: Path) -> list[Block]:
    out: list[Block] = []
    for p in pages(repo):
        text = p.read_text(encoding="utf-8")
        needs = page_needs(text)
        out += [replace(b, needs=needs) for b in parse(text, p.relative_to(repo).as_posix())]
    return out
