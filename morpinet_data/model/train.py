"""D-Net training on a dataset's training split (``morpinet-data train``).

The paper's hyper-parameters are the defaults (L1 loss, Adam 0.0025,
ReduceLROnPlateau factor 0.5 / patience 20 / min 1e-6 on the training loss,
batch 2048, 300 epochs, seed 210); a pipeline's ``training:`` section overrides
them. Two validation modes:

* ``paper``: a random 90/10 split of the training windows, as published (it
  leaks: overlapping windows of the same recording land on both sides);
* ``by-recording``: held-out training recordings (``val_recordings``): the honest
  default for model selection. The test split is never read here.

Deterministic on the CPU: shuffling depends only on (seed, epoch), the dropout
masks only on the seed (the model's own generator), torch runs with
deterministic algorithms and ``threads`` intra-op threads, so the same seed,
``batch_split`` and thread count give the same weights. With ``numerics: pinned``
(the default) on every x86-64 CPU model: torch's kernels are pinned to one
instruction-set-independent path (:mod:`morpinet_data.model.numerics`); where this
process already runs other kernels, training runs in a child process started with the
pinned environment (:mod:`morpinet_data.model.child`). ``native``: torch's kernels for
this CPU (faster; the weights depend on the CPU model). ``model.json`` records the path.
One intra-op thread by default: on cores shared with other work, intra-op threads wait
at their barriers on a preempted peer, where one thread only shares the core.
The cores are used by ``batch_split`` instead (2 by default): each batch in that many
fixed parts, each part's gradient on its own thread, summed in part order, so the
weights depend on the number of parts, never on the number of cores or on timing (a
busy or 1-core machine runs the parts one after the other: the same bits).
``batch_split: 1`` is one backward over the whole batch. Validation runs in fixed
blocks of 2048 windows on the same threads (:func:`validation_errors`).

With ``checkpoint_dir``, every epoch writes ``curve.csv`` (the curve so far) and
``checkpoint.pt`` (model, optimizer, scheduler, best state, curve and the torch RNG
state, the dropout generator's included; with ``checkpoint.json`` describing it), each
atomically (:mod:`morpinet_data.model.checkpoint`). ``resume=True`` continues from
it: the same final weights, byte for byte, as a run that was never interrupted (the
RNG stream, batch order and arithmetic are the same).
"""

from __future__ import annotations

import functools
import io
import itertools
import json
import logging
import operator
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from morpinet_data import __version__
from morpinet_data.core.atomic import atomic_output, make_parent_dirs
from morpinet_data.core.memory import keep_freed_memory
from morpinet_data.errors import MorpinetError, reading
from morpinet_data.model.checkpoint import Checkpoints, RunState, cloned_state, write_curve_csv
from morpinet_data.model.config import TrainConfig  # re-exported: its home before
from morpinet_data.model.result import TrainResult  # re-exported: its home before
from morpinet_data.paths import (
    CHECKPOINT,
    CHECKPOINT_META,
    CURVE_CSV,
    CURVE_PNG,
    MODEL_CARD,
    WEIGHTS,
)
from morpinet_data.records import ModelCard

if TYPE_CHECKING:
    from concurrent.futures import ThreadPoolExecutor

    import torch

    from morpinet_data.dataset.loading import SplitTensors
    from morpinet_data.model.dnet import DNet

__all__ = ["TrainConfig", "TrainResult", "train_dnet"]

T = TypeVar("T")
R = TypeVar("R")

log = logging.getLogger(__name__)


def optimizer_and_scheduler(
    model: torch.nn.Module, cfg: TrainConfig
) -> tuple[torch.optim.Adam, torch.optim.lr_scheduler.ReduceLROnPlateau]:
    """Adam at ``cfg.lr`` and ReduceLROnPlateau on the training loss, for ``model``'s
    parameters: the one recipe of local and Ray training (``train_ray``)."""
    import torch

    # The single-tensor update, named: torch takes it on the CPU anyway, and no heuristic
    # of a later torch may move it to the foreach or fused kernels (other arithmetic).
    # Pinned: the same update with bias corrections that take no libm pow (PinnedAdam).
    opt: torch.optim.Adam
    if cfg.numerics == "pinned":
        from morpinet_data.model.adam import PinnedAdam

        opt = PinnedAdam(model.parameters(), lr=cfg.lr)
    else:
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, foreach=False, fused=False)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt,
        mode="min",
        factor=cfg.scheduler_factor,
        patience=cfg.scheduler_patience,
        min_lr=cfg.min_lr,
    )
    return opt, sched


class _BatchParts:
    """One training step's gradient from fixed parts of the batch, in parallel threads.

    Part ``k`` of ``s`` is rows ``[k b // s, (k + 1) b // s)`` of a batch of ``b``. The
    batch's dropout draws are made once, in the order of an undivided step
    (:meth:`DNet.draw_noise`), and each part makes its own rows' masks from them
    (:meth:`DNet.masks_for`: the same values). Each part's L1 sum over ``b`` is
    differentiated on its own (``autograd.grad``, no shared ``.grad`` buffers) and the
    gradients are summed in part order. So the result depends on the number of parts,
    never on threads, cores or timing (a 1-core machine runs the parts one after the
    other: the same bits).
    """

    def __init__(self, model: DNet, parts: int) -> None:
        from concurrent.futures import ThreadPoolExecutor

        from morpinet_data.core.cpus import usable_cpus

        self.model = model
        self.parts = parts
        self.params = [p for p in model.parameters() if p.requires_grad]
        workers = usable_cpus(parts)
        self.pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None

    def _part(self, job: tuple[Any, ...]) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        import torch
        from torch.nn import functional

        xb, yb, noise, rows, part = job
        out = self.model(xb, self.model.masks_for(noise, rows, part)).squeeze(1)
        loss = functional.l1_loss(out, yb, reduction="sum") / rows
        return loss.detach(), torch.autograd.grad(loss, self.params)

    def step(self, xb: torch.Tensor, yb: torch.Tensor) -> float:
        """Set every parameter's ``.grad`` for the batch ``(xb, yb)``; its mean L1 (m)."""
        rows = int(xb.shape[0])
        noise = self.model.draw_noise(rows)  # in order, here; each part makes its masks
        cuts = [k * rows // self.parts for k in range(self.parts + 1)]
        jobs = [
            (xb[a:b], yb[a:b], noise, rows, (a, b)) for a, b in itertools.pairwise(cuts) if b > a
        ]
        done = _in_order(self.pool, self._part, jobs)
        # Summed in part order (left to right), whatever thread finished first.
        for p, *grads in zip(self.params, *(g for _, g in done), strict=True):
            p.grad = functools.reduce(operator.add, grads)
        return float(functools.reduce(operator.add, (loss for loss, _ in done)))

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()


def _split_indices(
    n: int, recordings: np.ndarray, cfg: TrainConfig
) -> tuple[np.ndarray, np.ndarray]:
    if cfg.validation == "paper":
        rng = np.random.default_rng(cfg.seed)
        perm = rng.permutation(n)
        n_val = round(cfg.val_fraction * n)
        return np.sort(perm[n_val:]), np.sort(perm[:n_val])
    val = np.isin(recordings, list(cfg.val_recordings))
    if not val.any():
        raise MorpinetError(
            f"by-recording validation: none of {list(cfg.val_recordings)} is in the training split "
            f"({', '.join(sorted(set(recordings.tolist())))}); name training recordings in "
            "training.val_recordings, or use --validation paper (a random training.val_fraction "
            "of the windows, 0.1 by default)"
        )
    return np.flatnonzero(~val), np.flatnonzero(val)


# Validation windows per block. A multiple of every power-of-two row grouping of a
# BLAS kernel up to 2048 rows, so each window's product is computed as in one pass over
# the whole split (measured bit for bit on the reference machine: the same curve).
VAL_BLOCK_ROWS = 2048


def validation_errors(
    model: DNet,
    x: torch.Tensor,
    y: torch.Tensor,
    pool: ThreadPoolExecutor | None = None,
) -> torch.Tensor:
    """``model(x) - y`` (m, (N,)) without gradients, in blocks of :data:`VAL_BLOCK_ROWS`
    windows, on ``pool``'s threads when given, concatenated in order: the same values
    for any number of threads. ``model`` must be in eval mode (no dropout)."""
    import torch

    def block(a: int) -> torch.Tensor:
        with torch.no_grad():  # per thread: grad mode is thread-local
            out: torch.Tensor = model(x[a : a + VAL_BLOCK_ROWS]).squeeze(1)
            return out - y[a : a + VAL_BLOCK_ROWS]

    parts = _in_order(pool, block, range(0, int(x.shape[0]), VAL_BLOCK_ROWS))
    return torch.cat(parts) if parts else torch.zeros(0)


def _in_order(pool: ThreadPoolExecutor | None, fn: Callable[[T], R], items: Iterable[T]) -> list[R]:
    """``fn`` of each item, in the items' order: on ``pool``'s threads, or here without one."""
    return list(pool.map(fn, items)) if pool is not None else [fn(i) for i in items]


def deterministic_torch(threads: int) -> None:
    """Set torch up for reproducible CPU training: ``threads`` intra-op threads and
    deterministic algorithms, without their NaN-filling of every new tensor (each
    kernel writes all of its output, so the fill changes only the time: ~10% of a
    step). Process-wide torch settings, as ``torch.set_num_threads`` is; the whole
    numerical path (the kernels too): :func:`morpinet_data.model.numerics.apply`."""
    from morpinet_data.model.numerics import deterministic

    deterministic(threads)


@dataclass(frozen=True)
class _TrainingData:
    """The training split's windows and its train/validation partition.

    ``split``: every clean training window (:func:`~morpinet_data.dataset.loading.load_split`);
    ``tr_idx``, ``va_idx``: its training and validation rows (numpy); ``tr_rows``: the
    training rows as an int64 tensor, batches are gathered from ``split`` by it (no copy
    of the training windows); ``x_va``, ``y_va``: the validation windows and distances (m).
    """

    split: SplitTensors
    tr_idx: np.ndarray
    va_idx: np.ndarray
    tr_rows: torch.Tensor
    x_va: torch.Tensor
    y_va: torch.Tensor

    @classmethod
    def load(cls, dataset_dir: Path, cfg: TrainConfig) -> _TrainingData:
        import torch

        from morpinet_data.dataset.loading import load_split

        data = load_split(dataset_dir, "train")
        tr_idx, va_idx = _split_indices(int(data.x.shape[0]), data.recording, cfg)
        # Batches are gathered from the loaded rows by their training index (no copy of
        # the training split: the same batches).
        tr_rows = torch.from_numpy(np.asarray(tr_idx, np.int64))
        return cls(data, tr_idx, va_idx, tr_rows, data.x[va_idx], data.dist_m[va_idx])


@keep_freed_memory()
def train_dnet(
    dataset_dir: Path,
    cfg: TrainConfig,
    progress: Callable[[int, dict[str, float]], None] | None = None,
    init_state: dict[str, Any] | None = None,
    checkpoint_dir: Path | None = None,
    resume: bool = False,
) -> TrainResult:
    """Train D-Net on ``dataset_dir``'s clean training windows (see the module docstring).

    Args:
        checkpoint_dir: write ``curve.csv`` and ``checkpoint.pt`` here after every epoch.
        resume: continue from ``checkpoint_dir``'s checkpoint when there is one.

    Raises:
        MorpinetError: no such validation recording, or a checkpoint of another run.
    """
    from morpinet_data.model import numerics

    try:
        path = numerics.apply(cfg.numerics, cfg.threads)
    except numerics.NumericsError:
        from morpinet_data.model.child import IN_CHILD, train_in_child

        if IN_CHILD:
            raise
        log.info("torch in this process runs other kernels: training in a pinned child process")
        return train_in_child(dataset_dir, cfg, progress, init_state, checkpoint_dir, resume)
    import torch

    from morpinet_data.model.dnet import DNet

    torch.manual_seed(cfg.seed)
    data = _TrainingData.load(dataset_dir, cfg)
    model = DNet()
    model.seed_dropout(cfg.seed)
    if init_state is not None:
        model.load_state_dict(init_state)
    opt, sched = optimizer_and_scheduler(model, cfg)
    run = RunState(curve=[], best=(float("inf"), 0, cloned_state(model)))
    t0 = time.perf_counter()
    ck = None if checkpoint_dir is None else Checkpoints.open(checkpoint_dir, dataset_dir, cfg)
    if ck is not None and resume:
        ck.resume(cfg, model, opt, sched, run)
    # Each batch in cfg.batch_split fixed parts, each part's gradient on its own thread
    # (1 torch thread each), summed in part order: the same bits on any number of cores.
    parts = _BatchParts(model, cfg.batch_split) if cfg.batch_split > 1 else None
    try:
        for epoch in range(run.start, cfg.epochs):
            train_loss = _train_epoch(model, opt, data, cfg, epoch, parts)
            sched.step(train_loss)
            row = _epoch_row(model, data, epoch, train_loss, opt, parts.pool if parts else None)
            run.record(row, model)
            if ck is not None:
                ck.save(model, opt, sched, run, epoch + 1, run.spent_s + time.perf_counter() - t0)
            if progress:
                progress(epoch + 1, row)
    finally:
        if parts is not None:
            parts.close()
    return _selected_result(model, data, run, cfg, path.to_record(), t0)


def _train_epoch(
    model: DNet,
    opt: torch.optim.Adam,
    data: _TrainingData,
    cfg: TrainConfig,
    epoch: int,
    parts: _BatchParts | None,
) -> float:
    """One pass over the training windows in the order of (seed, epoch), one optimizer
    step per batch; the epoch's mean L1 (m)."""
    import torch
    from torch.nn import functional

    model.train()
    n = int(data.tr_rows.shape[0])
    gen = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
    perm = torch.randperm(n, generator=gen)
    total = 0.0
    for i in range(0, n, cfg.batch_size):
        idx = perm[i : i + cfg.batch_size]
        opt.zero_grad(set_to_none=True)
        # index_select: the same rows as x[rows], copied without advanced indexing
        rows = torch.index_select(data.tr_rows, 0, idx)
        xb = torch.index_select(data.split.x, 0, rows)
        yb = torch.index_select(data.split.dist_m, 0, rows)
        if parts is None:
            loss = functional.l1_loss(model(xb).squeeze(1), yb)
            loss.backward()  # type: ignore[no-untyped-call]
            batch_l1 = float(loss.detach())
        else:
            batch_l1 = parts.step(xb, yb)
        opt.step()
        total += batch_l1 * idx.numel()
    return total / n


def _epoch_row(
    model: DNet,
    data: _TrainingData,
    epoch: int,
    train_loss: float,
    opt: torch.optim.Adam,
    pool: ThreadPoolExecutor | None,
) -> dict[str, float]:
    """The curve row of the 0-based ``epoch``: its training L1 and the validation L1 and
    RMSE (m) of the model now (put in eval mode), and the learning rate for the next."""
    model.eval()
    err = validation_errors(model, data.x_va, data.y_va, pool)
    return {
        "epoch": epoch + 1,
        "train_l1_m": train_loss,
        "val_l1_m": float(err.abs().mean()),
        "val_rmse_m": float(err.pow(2).mean().sqrt()),
        "lr": float(opt.param_groups[0]["lr"]),
    }


def _selected_result(
    model: DNet,
    data: _TrainingData,
    run: RunState,
    cfg: TrainConfig,
    numerics: dict[str, Any],
    t0: float,
) -> TrainResult:
    """The result with the selected weights in ``model`` (:func:`select_epoch`) and their
    validation; ``t0``: when this process's training began (``time.perf_counter``)."""
    chosen = select_epoch(model, run.best, cfg)
    curve = run.curve
    if 1 <= chosen <= len(curve):  # the selected weights' validation, as measured at that epoch
        val_l1, val_rmse = curve[chosen - 1]["val_l1_m"], curve[chosen - 1]["val_rmse_m"]
    else:  # no epoch improved on the initial weights (selected): validate those
        err = validation_errors(model, data.x_va, data.y_va)
        val_l1, val_rmse = float(err.abs().mean()), float(err.pow(2).mean().sqrt())
    return TrainResult(
        model=model,
        curve=curve,
        best_epoch=chosen,
        val_metrics={"val_l1_m": val_l1, "val_rmse_m": val_rmse, "epoch": chosen},
        seconds=run.spent_s + time.perf_counter() - t0,
        windows={"train": int(data.tr_idx.size), "val": int(data.va_idx.size)},
        resumed_from=run.start,
        numerics=numerics,
    )


def select_epoch(model: DNet, best: tuple[float, int, dict[str, Any]], cfg: TrainConfig) -> int:
    """Put the selected weights into ``model`` (eval mode) and return their epoch (1-based).

    ``best`` is (validation L1, epoch, state_dict) of the best epoch so far; with
    ``cfg.select`` other than ``best_val`` the last epoch's weights stay.
    """
    if cfg.select == "best_val":
        model.load_state_dict(best[2])
        chosen = best[1]
    else:
        chosen = cfg.epochs
    model.eval()
    return chosen


def save_model(
    result: TrainResult,
    cfg: TrainConfig,
    dataset_dir: Path,
    out: Path,
    engine: dict[str, Any] | None = None,
) -> ModelCard:
    """Write ``weights.pt`` (a bare state_dict, loadable like the published one),
    ``model.json`` (a :class:`~morpinet_data.records.ModelCard`), ``curve.csv`` and
    ``curve.png`` into ``out``; then remove the training checkpoint there, if any.
    ``engine``: how it was trained when not in this process (Ray Train), in the card."""
    import torch

    from morpinet_data.core.digest import sha256_file
    from morpinet_data.records import DatasetCard

    out = Path(out)
    card_path = Path(dataset_dir) / "dataset.json"
    with reading(card_path, "dataset card (JSON)"):  # before any output is written
        card = DatasetCard.read(card_path)
    make_parent_dirs(out / WEIGHTS)
    with atomic_output(out / WEIGHTS) as f:
        torch.save(result.model.state_dict(), f)
    meta = ModelCard(
        schema_version="1",
        tool="morpinet-data",
        tool_version=__version__,
        architecture={
            "name": "D-Net",
            "layers": "Conv1d(6,7,k=2)+ReLU -> flatten 161 -> dropout 0.1 || "
            "flatten input 144 -> Linear 305x512 -> dropout 0.5 -> LayerNorm -> ReLU -> "
            "Linear 512x32 -> dropout 0.5 -> LayerNorm -> ReLU -> Linear 32x1",
            "input": "(B, 6, 24) float32: accel m/s^2, gyro rad/s, body frame, uncalibrated",
            "output": "(B, 1) distance over the window, m",
            "parameters": int(sum(p.numel() for p in result.model.parameters())),
        },
        hyper_parameters=json.loads(
            json.dumps(
                {
                    **asdict(cfg),
                    "loss": "L1",
                    "optimizer": "Adam",
                    "scheduler": "ReduceLROnPlateau on train loss",
                }
            )
        ),
        seed=cfg.seed,
        dataset={
            "pipeline": card.pipeline,
            "dataset_json_sha256": sha256_file(card_path),
            "windows": dict(result.windows),
        },
        # How evaluate runs this model unless told otherwise: the heading filter's input
        # calibration (each IMU's gyro z bias estimated on the pipeline's train split).
        evaluation={"gyro_bias": "training"},
        selected_epoch=result.best_epoch,
        validation=result.val_metrics,
        training_seconds=round(result.seconds, 1),
        weights_sha256=sha256_file(out / WEIGHTS),
        curve=[{k: round(v, 6) for k, v in r.items()} for r in result.curve],
        engine=engine,
        numerics=json.loads(json.dumps(result.numerics)) if result.numerics else None,
    )
    meta.write(out / MODEL_CARD)
    write_curve_csv(result.curve, out / CURVE_CSV)
    _plot_curve(result.curve, result.best_epoch, out / CURVE_PNG)
    for name in (CHECKPOINT, CHECKPOINT_META):
        (out / name).unlink(missing_ok=True)
    return meta


def _plot_curve(curve: list[dict[str, float]], best: int, path: Path) -> None:

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e = [r["epoch"] for r in curve]
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    ax.plot(e, [r["train_l1_m"] for r in curve], label="train L1")
    ax.plot(e, [r["val_l1_m"] for r in curve], label="validation L1")
    ax.axvline(best, color="k", lw=0.6, ls="--", label=f"selected epoch {best}")
    ax.set(xlabel="epoch", ylabel="L1 (m per window)", yscale="log", title="D-Net training")
    ax.legend()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    with atomic_output(path) as f:
        f.write(buf.getvalue())
