"""Where a stage runs: the local process pool or Ray (``--engine local|ray``).

An :class:`Engine` maps one stage function over recordings; the stage does not
know which engine runs it. The unit of work is **one recording per task** on
both engines: every stage (import, ingest + sync, windows) needs the whole
recording at once (the clock fit, the window cleaning flags and the per-channel
statistics are per recording) and writes one file per recording, so a task maps
onto exactly one output and returns a small summary (a dict) to the driver,
which writes the dataset card once. Ray Data blocks would cut recordings into
message blocks that must be grouped back by recording (a shuffle) before any
stage could run; ``ray.data.read_mcap`` stays the tool for ad-hoc analytics of
the MCAP files (tests/test_ray.py reads our synced files with it).

* ``local``: ``jobs`` spawned worker processes (``concurrent.futures``), or the
  calling process when ``jobs == 1``: today's behaviour (Makefile ``JOBS``).
* ``ray``: one ``ray.remote`` task per recording, 1 CPU each. ``ray.init()``
  starts a local Ray with ``jobs`` CPUs unless ``RAY_ADDRESS`` (or ``address``)
  names a cluster, e.g. ``ray://head:10001`` or ``auto``.

Paths: a task's inputs and outputs may be local paths, ``file://`` URIs or any
URI ``pyarrow.fs`` opens (``s3://bucket/key``, ``gs://``, ``hdfs://``). With
:class:`Job`, the engine copies remote inputs into a per-task scratch folder,
hands the stage local paths, and uploads its outputs afterwards (a failed task
uploads nothing); local paths pass through untouched.

Ray is optional (``pip install 'morpinet-data[scale]'``): asking for it without
it raises one :class:`~morpinet_data.errors.MorpinetError` line.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

from morpinet_data.core.digest import RECORDED_AS
from morpinet_data.errors import InputFormatError, MorpinetError

__all__ = [
    "ENGINES",
    "Engine",
    "Job",
    "engine_for",
    "is_uri",
    "join_uri",
    "require_ray",
    "run_job",
    "uri_exists",
]

log = logging.getLogger(__name__)

ENGINES = ("local", "ray")
RAY_MISSING = "ray is not installed: pip install 'morpinet-data[scale]' (ray[data,train]==2.60.0)"

T = TypeVar("T")
R = TypeVar("R")


def require_ray() -> Any:
    """Import and return the ``ray`` module, or raise the one-line error."""
    try:
        import ray
    except ImportError:
        raise MorpinetError(RAY_MISSING) from None
    return ray


@dataclass(frozen=True)
class Engine:
    """Which engine maps a stage over recordings, and how wide.

    Attributes:
        kind: ``local`` or ``ray``.
        jobs: local worker processes; for a local Ray, its CPUs (ignored when
            connecting to a cluster: the cluster has its own).
        address: Ray cluster address; default ``$RAY_ADDRESS``, else a local Ray.
        cpus_per_task: Ray CPUs reserved per task.
    """

    kind: str = "local"
    jobs: int = 1
    address: str | None = None
    cpus_per_task: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ENGINES:
            raise MorpinetError(f"engine {self.kind!r}: expected one of {', '.join(ENGINES)}")
        if self.jobs < 1 or self.cpus_per_task <= 0:
            raise MorpinetError("engine: jobs and cpus_per_task must be positive")

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        progress: Callable[[R], None] | None = None,
    ) -> list[R]:
        """``[fn(x) for x in items]`` on this engine, in the order of ``items``.

        ``fn`` must be a module-level function (it is pickled to the workers);
        ``progress`` is called in the driver with each result as it completes.
        The first task error is raised in the driver, with its own type and message.
        """
        if not items:
            return []
        if self.kind == "ray":
            return _ray_map(self, fn, items, progress)
        if self.jobs == 1 or len(items) == 1:
            out = []
            for x in items:
                r = fn(x)
                out.append(r)
                if progress:
                    progress(r)
            return out
        import multiprocessing

        results: dict[int, R] = {}
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(self.jobs, len(items)), mp_context=ctx) as pool:
            futures = {pool.submit(fn, x): i for i, x in enumerate(items)}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                if progress:
                    progress(results[futures[fut]])
        return [results[i] for i in range(len(items))]


def init_ray(engine: Engine) -> Any:
    """``ray.init`` once per driver: the cluster at ``address``/``$RAY_ADDRESS``, else local."""
    ray = require_ray()
    if ray.is_initialized():
        return ray
    address = engine.address or os.environ.get("RAY_ADDRESS") or None
    if not logging.getLogger().isEnabledFor(logging.INFO):
        # Ray's own notices at start-up ("Token authentication is enabled ...") go to
        # the "ray" logger's handler: kept off stderr unless -v (the root logs INFO).
        logging.getLogger("ray").setLevel(logging.ERROR)
    kwargs: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "configure_logging": False,
    }
    if address is None:
        # A local Ray sized like the local pool; a small object store (results are dicts).
        kwargs.update(num_cpus=engine.jobs, object_store_memory=256 * 2**20)
    ray.init(address=address, **kwargs)
    return ray


def _in_driver_dir(cwd: str, fn: Callable[[T], R], x: T) -> R:
    """Run ``fn(x)`` from the driver's folder when this node has it (local Ray, a
    shared mount): relative paths mean the same as in the driver, and what the
    stage records (source paths in metadata) is byte for byte the local engine's."""
    if os.path.isdir(cwd) and os.getcwd() != cwd:
        os.chdir(cwd)
    return fn(x)


def _ray_map(
    engine: Engine,
    fn: Callable[[T], R],
    items: Sequence[T],
    progress: Callable[[R], None] | None,
) -> list[R]:
    ray = init_ray(engine)
    remote = ray.remote(num_cpus=engine.cpus_per_task, max_retries=0)(_in_driver_dir)
    cwd = os.getcwd()
    refs = [remote.remote(cwd, fn, x) for x in items]
    index = {ref: i for i, ref in enumerate(refs)}
    results: dict[int, R] = {}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            try:
                results[index[ref]] = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:
                for other in pending:
                    ray.cancel(other)
                cause = getattr(exc, "cause", None)
                if isinstance(cause, MorpinetError):
                    raise cause from None  # bad input: the stage's own one-line error
                raise
            if progress:
                progress(results[index[ref]])
    return [results[i] for i in range(len(items))]


# ---------------------------------------------------------------------------
# Paths and URIs (pyarrow.fs)


def is_uri(path: str | Path) -> bool:
    """True for ``scheme://...`` (``file://`` included), false for a plain path."""
    return "://" in str(path)


def join_uri(base: str | Path, *parts: str) -> str:
    """``base/part/...`` for a path or a URI (``s3://b/x`` + ``y`` -> ``s3://b/x/y``)."""
    return "/".join([str(base).rstrip("/"), *parts])


def _resolve(uri: str | Path) -> tuple[Any, str]:
    """(pyarrow filesystem, path inside it) of a local path or a URI."""
    from pyarrow import fs

    if not is_uri(uri):
        return fs.LocalFileSystem(), str(Path(uri).absolute())
    try:
        filesystem, path = fs.FileSystem.from_uri(str(uri))
    except (ValueError, OSError) as exc:
        raise MorpinetError(f"not a path or URI pyarrow.fs can open ({exc})", path=uri) from None
    return filesystem, str(path)


def uri_exists(uri: str | Path) -> bool:
    """Whether a path or URI names an existing file."""
    from pyarrow import fs

    filesystem, path = _resolve(uri)
    return bool(filesystem.get_file_info(path).type == fs.FileType.File)


def _local_path(uri: str | Path) -> Path | None:
    """The local path of a plain path or a ``file://`` URI; None for a remote URI."""
    if not is_uri(uri):
        return Path(uri)
    filesystem, path = _resolve(uri)
    from pyarrow import fs

    return Path(path) if isinstance(filesystem, fs.LocalFileSystem) else None


def _download(uri: str, target: Path) -> None:
    filesystem, path = _resolve(uri)
    try:
        with filesystem.open_input_stream(path) as src, open(target, "wb") as dst:
            shutil.copyfileobj(src, dst, 1 << 20)
    except (OSError, FileNotFoundError) as exc:
        raise MorpinetError(f"cannot read ({exc})", path=uri) from None


def _upload(source: Path, uri: str) -> None:
    filesystem, path = _resolve(uri)
    parent = path.rsplit("/", 1)[0]
    try:
        filesystem.create_dir(parent, recursive=True)
        with open(source, "rb") as src, filesystem.open_output_stream(path) as dst:
            shutil.copyfileobj(src, dst, 1 << 20)
    except OSError as exc:
        raise MorpinetError(f"cannot write ({exc})", path=uri) from None


def _remove(uri: str) -> None:
    """Delete an uploaded file, best effort (the upload of its set failed)."""
    filesystem, path = _resolve(uri)
    try:
        filesystem.delete_file(path)
    except OSError:
        log.warning("%s: could not remove after a failed upload", uri)


@dataclass(frozen=True)
class Job(Generic[T]):
    """One task whose files the engine places: ``stage(args, paths)``.

    Attributes:
        args: the stage's own arguments (picklable).
        inputs: name -> path or URI of a file the stage reads.
        outputs: name -> path or URI of a file the stage writes.
    """

    args: T
    inputs: Mapping[str, str] = field(default_factory=dict)
    outputs: Mapping[str, str] = field(default_factory=dict)


@contextmanager
def _placed(job: Job[Any]) -> Iterator[dict[str, Path]]:
    """Local paths for every input and output of ``job``; uploads outputs on success."""
    scratch: Path | None = None
    paths: dict[str, Path] = {}
    uploads: list[tuple[Path, str]] = []
    try:
        for kind, mapping in (("in", job.inputs), ("out", job.outputs)):
            for name, uri in mapping.items():
                local = _local_path(uri)
                if local is None:
                    if scratch is None:
                        scratch = Path(tempfile.mkdtemp(prefix="morpinet-task-"))
                    local = scratch / kind / name / Path(str(uri).rsplit("/", 1)[-1])
                    local.parent.mkdir(parents=True)
                    RECORDED_AS[str(local)] = str(uri)  # provenance names the URI
                    if kind == "in":
                        _download(str(uri), local)
                    else:
                        uploads.append((local, str(uri)))
                elif kind == "out":
                    local.parent.mkdir(parents=True, exist_ok=True)
                paths[name] = local
        try:
            yield paths
        except InputFormatError as exc:  # name the URI, not the scratch copy
            uri_of = {str(paths[n]): u for n, u in job.inputs.items()}
            if exc.path in uri_of:
                raise InputFormatError(uri_of[exc.path], exc.line, exc.reason) from None
            raise
        done: list[str] = []
        try:
            for local, uri in uploads:
                if local.exists():
                    _upload(local, uri)
                    done.append(uri)
        except BaseException:  # the task's outputs are one set: none of a failed upload
            for uri in done:
                _remove(uri)
            raise
    finally:
        if scratch is not None:
            for copy in [k for k in RECORDED_AS if k.startswith(f"{scratch}/")]:
                del RECORDED_AS[copy]
            shutil.rmtree(scratch, ignore_errors=True)


def run_job(stage: Callable[[T, Mapping[str, Path]], R], job: Job[T]) -> R:
    """Run ``stage(job.args, local_paths)`` with inputs fetched and outputs published."""
    with _placed(job) as paths:
        return stage(job.args, paths)


def engine_for(kind: str, jobs: int) -> Engine | None:
    """``--engine KIND`` of ``jobs`` workers: ``None`` for the default local path, else
    the engine (ray: checked installed before any work)."""
    if kind not in ENGINES:
        raise MorpinetError(f"--engine {kind!r}: expected {' or '.join(ENGINES)}")
    if kind == "local":
        return None
    require_ray()  # before any work
    return Engine(kind, jobs)
