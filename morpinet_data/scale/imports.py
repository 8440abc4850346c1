"""Importing several published trajectories: which need it, then the imports run on an
engine, in threads or in turn.

What the API's ``import_published`` runs once it has checked its options: each job is
(dataset root, trajectory, synced MCAP), done by
:func:`~morpinet_data.dataset.handoff.import_published_job`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from morpinet_data.dataset.handoff import import_published_job
from morpinet_data.ingest.published import load_published, synced_is_current
from morpinet_data.scale.engine import Engine

__all__ = ["ImportPlan", "plan_imports", "run_imports"]

ImportJob = tuple[str, str, str]
"""(dataset root, trajectory name, synced MCAP path)."""


@dataclass
class ImportPlan:
    """The imports to run, the trajectories left as they are, and the arrays read.

    Attributes:
        todo: one job per trajectory to (re)write.
        size: trajectory -> bytes of its published arrays (the largest run first).
        skipped: trajectories whose synced MCAP is newer than their arrays.
        arrays: ``(what, path)`` of every published array read (for ``check_distinct``).
    """

    todo: list[ImportJob] = field(default_factory=list)
    size: dict[str, int] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    arrays: list[tuple[str, Path]] = field(default_factory=list)


def plan_imports(root: Path, targets: Sequence[tuple[str, Path]], skip_current: bool) -> ImportPlan:
    """The plan for ``targets`` (trajectory, synced MCAP): each trajectory's shapes are
    checked before any work; ``skip_current``: leave those newer than their arrays."""
    plan = ImportPlan()
    for name, target in targets:
        traj = load_published(root, name, check_values=False)  # shapes, before any work
        plan.size[name] = sum(p.stat().st_size for p in traj.files)
        plan.arrays.extend((f"the published array of {name}", p) for p in traj.files)
        if skip_current and synced_is_current(traj.files, target):
            plan.skipped.append(name)
            continue
        plan.todo.append((str(root), name, str(target)))
    return plan


def run_imports(
    plan: ImportPlan, jobs: int, engine: Engine | None, tick: Callable[[int, int, str], None]
) -> list[str]:
    """Run the plan's imports; the trajectories imported, in the order they finished.

    ``engine``: one task per trajectory there (largest first); else ``jobs`` threads
    when there are several, else one after the other. ``tick(done, total, text)``
    after each.
    """
    todo, size = plan.todo, plan.size
    done: list[str] = []
    if engine is not None:

        def one_done(name: str) -> None:
            done.append(name)
            tick(len(done), len(todo), f"imported {name}")

        engine.map(import_published_job, sorted(todo, key=lambda t: -size[t[1]]), one_done)
    elif jobs > 1 and len(todo) > 1:
        # Threads, not processes: the import's work (polars encoding, Arrow gathers,
        # zstd, CRCs, hashing) runs without the GIL, and a spawned worker would spend
        # more CPU importing the package than it saves. Each worker compresses its own
        # chunks: the workers already fill the cores.
        todo.sort(key=lambda t: -size[t[1]])  # largest first: workers finish together
        one = partial(import_published_job, compress_threads=1)
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            for name in pool.map(one, todo):
                done.append(name)
                tick(len(done), len(todo), f"imported {name}")
    else:
        for job in todo:
            import_published_job(job)
            done.append(job[1])
            tick(len(done), len(todo), f"imported {job[1]}")
    return done
