"""D-Net training on Ray Train (``morpinet-data train --engine ray --workers N``).

Data-parallel training with ``ray.train.torch.TorchTrainer``: N CPU workers,
DDP over gloo, the same model, data, validation split, optimizer, scheduler and
selection as :func:`morpinet_data.model.train.train_dnet`, and the same outputs
(:func:`morpinet_data.model.train.save_model`: ``weights.pt``, ``model.json``,
``curve.png``; ``model.json`` gains an ``engine`` record).

How one step matches local training: every worker draws the same permutation
of the training windows for an epoch (it depends only on the seed and the
epoch, as locally); worker ``r`` of ``N`` takes rows ``r, r + N, ...`` of each
global batch of ``batch_size`` windows and scales its L1 *sum* by
``N / batch``, so DDP's gradient average is exactly the global batch's mean
gradient. The training loss (for the scheduler) and the validation errors are
summed over the workers with ``all_reduce``, so every worker steps the same
learning rate and keeps the same best epoch. The dropout masks are the local
run's too: every worker draws the whole global batch's masks from the model's
generator (seeded as locally) and keeps its own rows (``DNet.dropout_rows``). So
what differs from local training is float summation order only: the run is the
local one up to float rounding for any N, and for a given N and seed bit-for-bit
reproducible. Each worker sets the training config's numerical path
(:func:`morpinet_data.model.numerics.apply`) before its first operation.
"""

from __future__ import annotations

import json
import logging
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from morpinet_data.errors import MorpinetError
from morpinet_data.model.train import TrainConfig, TrainResult
from morpinet_data.records import ModelCard
from morpinet_data.scale.engine import Engine, init_ray, require_ray

if TYPE_CHECKING:
    import torch

    from morpinet_data.model.dnet import DNet

__all__ = ["engine_record", "save_ray_model", "train_dnet_ray"]

log = logging.getLogger(__name__)

_WEIGHTS, _RESULT = "weights.pt", "result.json"


def _worker_loop(config: dict[str, Any]) -> None:  # pragma: no cover - runs in Ray workers
    """``train_loop_per_worker``: one DDP worker (see the module docstring)."""
    import ray.train
    import torch
    from ray.train.torch import prepare_model

    from morpinet_data.model import numerics
    from morpinet_data.model.dnet import DNet
    from morpinet_data.model.train import optimizer_and_scheduler, select_epoch

    cfg = TrainConfig(**{**config["cfg"], "val_recordings": tuple(config["cfg"]["val_recordings"])})
    ctx = ray.train.get_context()
    rank, world = ctx.get_world_rank(), ctx.get_world_size()
    # A worker is a fresh process: the pinned path can be set here, before any operation.
    path = numerics.apply(cfg.numerics, config["threads"])
    torch.manual_seed(cfg.seed)  # the same initial weights as local training
    data = _WorkerData.load(Path(config["dataset_dir"]), cfg, rank, world)
    net = DNet()
    if config.get("init_state") is not None:
        net.load_state_dict(config["init_state"])
    # Every worker runs the local run's dropout stream (the model's own generator, seeded
    # as train_dnet seeds it) over the whole global batch and keeps its own rows
    # (DNet.dropout_rows): the masks are exactly those of local training.
    net.seed_dropout(cfg.seed)
    model = prepare_model(net)  # DistributedDataParallel on CPU (gloo)
    opt, sched = optimizer_and_scheduler(model, cfg)
    curve: list[dict[str, float]] = []
    best = (float("inf"), 0, {k: v.clone() for k, v in net.state_dict().items()})
    t0 = time.perf_counter()
    for epoch in range(cfg.epochs):
        train_loss = _worker_epoch(model, net, opt, data, cfg, epoch, rank, world)
        sched.step(train_loss)
        net.eval()
        val_l1, val_rmse = _worker_validation(net, data)
        row = {
            "epoch": epoch + 1,
            "train_l1_m": train_loss,
            "val_l1_m": val_l1,
            "val_rmse_m": val_rmse,
            "lr": float(opt.param_groups[0]["lr"]),
        }
        curve.append(row)
        if row["val_l1_m"] < best[0]:
            best = (row["val_l1_m"], epoch + 1, {k: v.clone() for k, v in net.state_dict().items()})
    chosen = select_epoch(net, best, cfg)
    val_l1, val_rmse = _worker_validation(net, data)
    result: dict[str, Any] = {
        "curve": curve,
        "best_epoch": chosen,
        "val_metrics": {"val_l1_m": val_l1, "val_rmse_m": val_rmse, "epoch": chosen},
        "seconds": time.perf_counter() - t0,
        "windows": {"train": data.n_train, "val": data.n_val},
        "numerics": path.to_record(),
    }
    _report(net, result, rank)


@dataclass(frozen=True)
class _WorkerData:  # pragma: no cover - runs in Ray workers
    """A worker's data: every training window (``x_tr``, ``y_tr`` m), its own share
    (rows ``rank::world``) of the validation windows, and the two splits' sizes."""

    x_tr: torch.Tensor
    y_tr: torch.Tensor
    x_va: torch.Tensor
    y_va: torch.Tensor
    n_train: int
    n_val: int

    @classmethod
    def load(cls, dataset_dir: Path, cfg: TrainConfig, rank: int, world: int) -> _WorkerData:
        from morpinet_data.dataset.loading import load_split
        from morpinet_data.model.train import _split_indices

        data = load_split(dataset_dir, "train")
        tr_idx, va_idx = _split_indices(int(data.x.shape[0]), data.recording, cfg)
        x_tr, y_tr = data.x[tr_idx], data.dist_m[tr_idx]
        x_va, y_va = data.x[va_idx[rank::world]], data.dist_m[va_idx[rank::world]]
        return cls(x_tr, y_tr, x_va, y_va, int(tr_idx.size), int(va_idx.size))


def _summed(*values: float) -> list[float]:  # pragma: no cover - runs in Ray workers
    """``values`` summed over the workers (float64 ``all_reduce``)."""
    import torch
    import torch.distributed as dist

    t = torch.tensor(values, dtype=torch.float64)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return [float(v) for v in t]


def _worker_epoch(  # pragma: no cover - runs in Ray workers
    model: torch.nn.Module,
    net: DNet,
    opt: torch.optim.Optimizer,
    data: _WorkerData,
    cfg: TrainConfig,
    epoch: int,
    rank: int,
    world: int,
) -> float:
    """One epoch on this worker's rows of each global batch (``model``: the DDP wrapper of
    ``net``); the global batches' mean L1 (m), summed over the workers."""
    import torch
    from torch.nn import functional

    model.train()
    n = int(data.x_tr.shape[0])
    gen = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)  # as train_dnet
    perm = torch.randperm(n, generator=gen)
    total = 0.0
    for i in range(0, n, cfg.batch_size):
        idx = perm[i : i + cfg.batch_size]
        mine = idx[rank::world]
        net.dropout_rows = (int(idx.numel()), rank, world)
        opt.zero_grad(set_to_none=True)
        l1_sum = functional.l1_loss(
            model(data.x_tr[mine]).squeeze(1), data.y_tr[mine], reduction="sum"
        )
        # DDP mean -> the global batch mean
        (l1_sum * (world / idx.numel())).backward()  # type: ignore[no-untyped-call]
        opt.step()
        total += float(l1_sum.detach())
    net.dropout_rows = None
    (train_sum,) = _summed(total)
    return train_sum / n


def _worker_validation(net: DNet, data: _WorkerData) -> tuple[float, float]:  # pragma: no cover
    """Validation L1 and RMSE (m) of ``net`` (in eval mode) over every worker's share."""
    import torch

    with torch.no_grad():
        err = net(data.x_va).squeeze(1) - data.y_va
    abs_sum, sq_sum = _summed(float(err.abs().double().sum()), float(err.double().pow(2).sum()))
    return abs_sum / data.n_val, (sq_sum / data.n_val) ** 0.5


def _report(net: DNet, result: dict[str, Any], rank: int) -> None:  # pragma: no cover
    """Report the run to Ray Train; worker 0 with the weights and ``result`` as checkpoint."""
    import ray.train
    import torch

    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = None
        if rank == 0:
            torch.save(net.state_dict(), Path(tmp) / _WEIGHTS)
            (Path(tmp) / _RESULT).write_text(json.dumps(result))
            checkpoint = ray.train.Checkpoint.from_directory(tmp)
        ray.train.report({"val_l1_m": result["val_metrics"]["val_l1_m"]}, checkpoint=checkpoint)


def train_dnet_ray(
    dataset_dir: Path,
    cfg: TrainConfig,
    workers: int,
    address: str | None = None,
    init_state: dict[str, Any] | None = None,
) -> TrainResult:
    """Train D-Net on ``workers`` Ray Train CPU workers (see the module docstring).

    ``ray.init`` is local (``workers`` CPUs) unless ``address`` or ``$RAY_ADDRESS``
    names a cluster; ``dataset_dir`` must then be readable at the same path on
    every node (a shared mount).

    Raises:
        MorpinetError: ray is not installed, or training failed in a worker.
    """
    if workers < 1:
        raise MorpinetError(f"--workers {workers}: expected a positive number of workers")
    require_ray()
    import torch
    from ray.train import RunConfig, ScalingConfig
    from ray.train.torch import TorchConfig, TorchTrainer

    from morpinet_data.model.dnet import DNet

    init_ray(Engine("ray", jobs=workers, address=address))
    config = {
        "cfg": asdict(cfg),
        "dataset_dir": str(Path(dataset_dir).absolute()),
        "threads": max(1, cfg.threads // workers),
        "init_state": init_state,
    }
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="morpinet-ray-train-") as storage:
        trainer = TorchTrainer(
            _worker_loop,
            train_loop_config=config,
            torch_config=TorchConfig(backend="gloo"),
            scaling_config=ScalingConfig(num_workers=workers, use_gpu=False),
            run_config=RunConfig(name="dnet", storage_path=storage),
        )
        try:
            fit = trainer.fit()
        except Exception as exc:  # Ray wraps worker errors in its own types
            raise MorpinetError(f"ray training failed: {type(exc).__name__}: {exc}") from None
        if fit.checkpoint is None:
            raise MorpinetError("ray training failed: no checkpoint reported by worker 0")
        with fit.checkpoint.as_directory() as ckpt:
            state = torch.load(Path(ckpt) / _WEIGHTS, weights_only=True)
            res = json.loads((Path(ckpt) / _RESULT).read_text())
    model = DNet()
    model.load_state_dict(state)
    model.eval()
    log.info("ray training: %d workers, %.1f s", workers, time.perf_counter() - t0)
    return TrainResult(
        model=model,
        curve=res["curve"],
        best_epoch=res["best_epoch"],
        val_metrics=res["val_metrics"],
        seconds=time.perf_counter() - t0,
        windows=res["windows"],
        numerics=res.get("numerics"),
    )


def save_ray_model(
    result: TrainResult, cfg: TrainConfig, dataset_dir: Path, out: Path, workers: int
) -> ModelCard:
    """:func:`morpinet_data.model.train.save_model` with the ``engine`` record in ``model.json``."""
    from morpinet_data.model.train import save_model

    return save_model(result, cfg, dataset_dir, out, engine=engine_record(workers))


def engine_record(workers: int) -> dict[str, Any]:
    """The ``engine`` record added to ``model.json`` by a Ray-trained model."""
    ray = require_ray()
    return {
        "kind": "ray",
        "workers": workers,
        "backend": "gloo (torch DistributedDataParallel, CPU)",
        "ray_version": ray.__version__,
        "batch": "each global batch split row-wise over the workers; loss scaled so the "
        "DDP average is the global batch mean",
    }
