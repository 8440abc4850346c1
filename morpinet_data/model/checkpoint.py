"""Training checkpoints and curves of :func:`morpinet_data.model.train.train_dnet`.

Every epoch (with ``checkpoint_dir``) writes ``curve.csv`` (the curve so far) and
``checkpoint.pt``: model, optimizer, scheduler, best state, curve and the torch RNG
state, the dropout generator's included, with ``checkpoint.json`` describing it
(:class:`~morpinet_data.records.Checkpoint`), each atomically. A checkpoint belongs to
one run: its settings but ``epochs`` (:func:`config_sha256`) and its ``dataset.json``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from morpinet_data.core.atomic import atomic_output
from morpinet_data.errors import MorpinetError, error_detail
from morpinet_data.model.config import TrainConfig
from morpinet_data.paths import CHECKPOINT, CHECKPOINT_META, CURVE_CSV
from morpinet_data.records import Checkpoint

if TYPE_CHECKING:
    import torch

    from morpinet_data.model.dnet import DNet

__all__ = [
    "CURVE_COLUMNS",
    "Checkpoints",
    "RunState",
    "cloned_state",
    "config_sha256",
    "load_checkpoint",
    "save_checkpoint",
    "write_curve_csv",
]

log = logging.getLogger(__name__)

CURVE_COLUMNS = ("epoch", "train_l1_m", "val_l1_m", "val_rmse_m", "lr")


def config_sha256(cfg: TrainConfig) -> str:
    """Hash of the settings a checkpoint belongs to (all but ``epochs``: a run may be extended)."""
    doc = {k: v for k, v in asdict(cfg).items() if k != "epochs"}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=list).encode()).hexdigest()


def write_curve_csv(curve: list[dict[str, float]], path: Path) -> None:
    """The training curve as CSV (one row per epoch; L1 and RMSE in m), atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CURVE_COLUMNS)
    for r in curve:
        w.writerow([int(r["epoch"]), *(repr(float(r[c])) for c in CURVE_COLUMNS[1:])])
    with atomic_output(path) as f:
        f.write(buf.getvalue().encode())


def save_checkpoint(folder: Path, state: dict[str, Any], meta: dict[str, Any]) -> None:
    import torch

    buf = io.BytesIO()
    torch.save({**state, "meta": meta}, buf)
    blob = buf.getvalue()
    with atomic_output(folder / CHECKPOINT) as f:
        f.write(blob)
    Checkpoint(
        schema_version="1",
        epochs_done=int(meta["epochs_done"]),
        epochs_total=int(meta["epochs_total"]),
        config_sha256=str(meta["config_sha256"]),
        dataset_json_sha256=str(meta["dataset_json_sha256"]),
        checkpoint_sha256=hashlib.sha256(blob).hexdigest(),
    ).write(folder / CHECKPOINT_META)


def load_checkpoint(folder: Path, cfg: TrainConfig, dataset_sha: str) -> dict[str, Any] | None:
    """The checkpoint in ``folder`` if any; refuses one of another run."""
    import torch

    path = folder / CHECKPOINT
    if not path.exists():
        return None
    try:
        state: dict[str, Any] = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file
        raise MorpinetError(
            f"{path}: not a readable training checkpoint ({error_detail(exc)})"
        ) from None
    meta = state.get("meta") if isinstance(state, dict) else None
    if not isinstance(meta, dict) or not isinstance(meta.get("epochs_done"), int):
        raise MorpinetError(
            f"{path}: not a training checkpoint of this tool (no 'meta' record with "
            "'epochs_done'); remove it or train without --resume"
        )
    if meta.get("config_sha256") != config_sha256(cfg):
        raise MorpinetError(
            f"{path}: checkpoint of other training settings (config sha256 "
            f"{str(meta.get('config_sha256'))[:12]}, expected {config_sha256(cfg)[:12]}); "
            "remove it or train without --resume"
        )
    if meta.get("dataset_json_sha256") != dataset_sha:
        raise MorpinetError(
            f"{path}: checkpoint of another dataset (dataset.json changed); "
            "remove it or train without --resume"
        )
    if int(meta["epochs_done"]) > cfg.epochs:
        raise MorpinetError(
            f"{path}: checkpoint at epoch {meta['epochs_done']}, beyond --epochs {cfg.epochs}"
        )
    return state


@dataclass
class RunState:
    """What the epochs so far leave: the curve, the best epoch (validation L1 m, epoch,
    state_dict), and (resumed) the epochs and seconds of the run before this process."""

    curve: list[dict[str, float]]
    best: tuple[float, int, dict[str, Any]]
    start: int = 0
    spent_s: float = 0.0

    def record(self, row: dict[str, float], model: DNet) -> None:
        """One finished epoch's curve row; ``model``'s weights kept when it is the best."""
        self.curve.append(row)
        if row["val_l1_m"] < self.best[0]:
            self.best = (row["val_l1_m"], int(row["epoch"]), cloned_state(model))


def cloned_state(model: torch.nn.Module) -> dict[str, Any]:
    return {k: v.clone() for k, v in model.state_dict().items()}


@dataclass(frozen=True)
class Checkpoints:
    """The checkpoint folder of a run and the record every checkpoint there carries."""

    folder: Path
    meta: dict[str, Any]

    @classmethod
    def open(cls, folder: Path, dataset_dir: Path, cfg: TrainConfig) -> Checkpoints:
        from morpinet_data.core.digest import sha256_file

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        meta = {
            "epochs_total": cfg.epochs,
            "config_sha256": config_sha256(cfg),
            "dataset_json_sha256": sha256_file(Path(dataset_dir) / "dataset.json"),
        }
        return cls(folder, meta)

    def resume(
        self,
        cfg: TrainConfig,
        model: DNet,
        opt: torch.optim.Adam,
        sched: torch.optim.lr_scheduler.ReduceLROnPlateau,
        run: RunState,
    ) -> None:
        """Load the folder's checkpoint, if any, into the model, optimizer, scheduler,
        torch RNG and ``run``."""
        import torch

        ck = load_checkpoint(self.folder, cfg, self.meta["dataset_json_sha256"])
        if ck is None:
            return
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["torch_rng"])
        model.dropout_state = ck["dropout_rng"]
        run.best = (ck["best_val"], ck["best_epoch"], ck["best_state"])
        run.curve = list(ck["curve"])
        run.start, run.spent_s = int(ck["meta"]["epochs_done"]), float(ck["seconds"])
        log.info("resuming from %s at epoch %d", self.folder / CHECKPOINT, run.start + 1)

    def save(
        self,
        model: DNet,
        opt: torch.optim.Adam,
        sched: torch.optim.lr_scheduler.ReduceLROnPlateau,
        run: RunState,
        epochs_done: int,
        seconds: float,
    ) -> None:
        """``curve.csv`` and ``checkpoint.pt`` after epoch ``epochs_done`` (1-based)."""
        import torch

        write_curve_csv(run.curve, self.folder / CURVE_CSV)
        save_checkpoint(
            self.folder,
            {
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "torch_rng": torch.get_rng_state(),
                "dropout_rng": model.dropout_state,
                "best_val": run.best[0],
                "best_epoch": run.best[1],
                "best_state": run.best[2],
                "curve": run.curve,
                "seconds": seconds,
            },
            {**self.meta, "epochs_done": epochs_done},
        )
