"""What a dataset build reads, checked distinct from the folder it writes, before any work."""

from __future__ import annotations

from pathlib import Path

from morpinet_data.core.paths_guard import check_distinct
from morpinet_data.dataset.pipeline import Pipeline
from morpinet_data.dataset.windows import synced_mcap_path

__all__ = ["check_build_paths"]


def check_build_paths(
    pipe: Pipeline, build: Path, target: Path, out_given: bool, import_published: bool
) -> None:
    """The dataset folder ``target`` neither is nor holds the pipeline, a synced MCAP it
    windows or (``import_published``) the dataset root; ``out_given``: the folder is
    ``--out``'s (else the build's), as the error names it."""
    check_distinct(
        [("the pipeline", pipe.path)]
        + [
            (f"the synced MCAP of {r.name!r}", synced_mcap_path(r, Path(build)))
            for r in pipe.available()
        ]
        + ([("the dataset root", pipe.data_root)] if import_published else []),
        [],
        folders=[("--out" if out_given else "the dataset folder", target)],
    )
