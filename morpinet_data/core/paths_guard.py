"""No output of a run replaces one of its inputs, and no two outputs are one file.

Every verb calls :func:`check_distinct` before any work, with what it reads and what it
writes, each named as the user gave it (``--out``, ``the raw MCAP``, ...). Two places
are one file when they resolve to the same path (symbolic links followed), or, for
files that exist, when they have the same ``(st_dev, st_ino)`` (a hard link, a
case-insensitive or bind-mounted alias). A folder the run replaces as a whole
(``windows --out``, ``export-bag --out``) must not be or hold an input; a file the
run writes must not lie inside a folder it reads as a whole (a rosbag2 folder).
Object-store URIs (``s3://bucket/key``) are compared as text, normalised (scheme in
lower case, ``.`` and repeated ``/`` removed); ``file://`` URIs are local paths.

:func:`need_output` refuses an output path of the wrong kind (suffix, a folder).

Nothing here writes, and the only system calls are ``realpath`` and ``stat``.
"""

from __future__ import annotations

import os
import posixpath
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from morpinet_data.errors import MorpinetError

__all__ = ["Place", "check_distinct", "need_output", "place"]

Named = tuple[str, "str | os.PathLike[str] | None"]
"""``(what, path)``: what the path is to the run (``--out``, ``the raw MCAP``) and where."""


@dataclass(frozen=True)
class Place:
    """Where a path or URI points: a canonical text and, for an existing file, its inode.

    Attributes:
        given: the path or URI as the caller gave it.
        key: the resolved absolute path, or the normalised URI.
        inode: ``(st_dev, st_ino)`` of an existing local file or folder, else ``None``.
        link: whether ``given`` itself is a symbolic link.
    """

    given: str
    key: str
    inode: tuple[int, int] | None = None
    link: bool = False

    def same(self, other: Place) -> bool:
        """Whether the two name one file (same resolved path or same inode)."""
        return self.key == other.key or (self.inode is not None and self.inode == other.inode)

    def inside(self, folder: Place) -> bool:
        """Whether this lies strictly below ``folder`` (by resolved path)."""
        return self.key.startswith(folder.key.rstrip("/") + "/")

    def how(self, other: Place) -> str:
        """Why the two are one file, in words (for the error line)."""
        if self.key != other.key:
            return " (a hard link of it)"
        if self.link or other.link:
            return " (a symbolic link to it)"
        return ""


def place(path: str | os.PathLike[str]) -> Place:
    """The :class:`Place` of a local path, a ``file://`` URI or another URI."""
    given = os.fspath(path)
    text = given
    if "://" in given:
        parts = urlsplit(given)
        scheme = parts.scheme.lower()
        if scheme != "file":
            body = posixpath.normpath("/" + parts.path.lstrip("/")) if parts.path else ""
            return Place(given, f"{scheme}://{parts.netloc}{body.rstrip('/')}")
        text = parts.path
    absolute = os.path.abspath(text)
    key = os.path.realpath(absolute)
    try:
        st = os.stat(key)
        inode: tuple[int, int] | None = (st.st_dev, st.st_ino)
    except OSError:
        inode = None
    return Place(given, key, inode, os.path.islink(absolute))


def _places(items: Iterable[Named]) -> list[tuple[str, Place]]:
    return [(what, place(p)) for what, p in items if p is not None and str(p)]


def check_distinct(
    inputs: Iterable[Named],
    outputs: Iterable[Named],
    folders: Iterable[Named] = (),
    trees: Iterable[Named] = (),
) -> None:
    """Refuse a run whose outputs replace its inputs or each other, before any work.

    Args:
        inputs: the files the run reads.
        outputs: the files the run writes.
        folders: the folders the run replaces as a whole (its outputs too).
        trees: folders the run reads as a whole (every file in them is an input).

    Raises:
        MorpinetError: one line naming both places, e.g. ``R.mcap: --out is the same
            file as the raw MCAP R.mcap ...``.
    """
    ins, outs, dirs = _places(inputs), _places(outputs), _places(folders)
    reads = _places(trees)
    for what, out in outs:
        for in_what, src in ins:
            if out.same(src):
                raise MorpinetError(
                    f"{what} is the same file as {in_what} {src.given}{out.how(src)}; an "
                    "output never replaces an input of the same run: expected a new name",
                    path=out.given,
                )
        for in_what, tree in reads:
            if out.same(tree) or out.inside(tree):
                raise MorpinetError(
                    f"{what} lies in {in_what} {tree.given}, which the run reads as a whole; "
                    "expected a name outside it",
                    path=out.given,
                )
    for what, folder in dirs:
        for in_what, src in [*ins, *reads]:
            if folder.same(src) or src.inside(folder):
                raise MorpinetError(
                    f"{what} would replace the folder holding {in_what} {src.given}; an "
                    "output never replaces an input of the same run: expected a new name",
                    path=folder.given,
                )
    every = [*outs, *dirs]
    for i, (what, a) in enumerate(every):
        for other_what, b in every[i + 1 :]:
            if a.same(b) or a.inside(b) or b.inside(a):
                raise MorpinetError(
                    f"{what} and {other_what} {b.given} are one file{a.how(b)}; expected "
                    "a name of its own for each output",
                    path=a.given,
                )


def need_output(path: str | Path, suffix: str) -> None:
    """Refuse an output file that does not end in ``suffix`` or is a folder.

    Raises:
        MorpinetError: naming ``path``.
    """
    if Path(path).suffix != suffix:
        raise MorpinetError(f"output must end in {suffix}", path=path)
    if Path(path).is_dir():
        raise MorpinetError("is a directory", path=path)
