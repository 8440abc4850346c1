"""Training and loading as the API runs them: the :class:`TrainConfig` of a pipeline and
the options, one training run (local or Ray Train) with its model folder, and what a
model folder's card says of the weights (for ``metrics.json``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from morpinet_data.errors import MorpinetError
from morpinet_data.model.config import TrainConfig
from morpinet_data.paths import MODEL_CARD
from morpinet_data.records import JSON, JSONObject, ModelCard

if TYPE_CHECKING:
    from morpinet_data.dataset.pipeline import Pipeline
    from morpinet_data.model.result import TrainResult

__all__ = ["card_info", "fit", "need_torch", "train_config"]


def need_torch(verb: str) -> None:
    """Refuse ``verb`` (``train``, ``loading D-Net``) in one line when torch is missing."""
    try:
        import torch  # noqa: F401
    except ImportError:
        raise MorpinetError(
            f"{verb} needs torch, which is not installed: pip install torch==2.13.0 "
            "(the CPU wheel), or pip install 'morpinet-data[torch]'"
        ) from None


def train_config(
    pipe: Pipeline, epochs: int | None, validation: str | None, seed: int | None
) -> TrainConfig:
    """The pipeline's ``training:`` with the options given (``None``: the pipeline's).

    Raises:
        MorpinetError: an unknown ``validation``, or settings the config refuses
            (naming the pipeline).
    """
    if validation is not None and validation not in ("paper", "by-recording"):
        raise MorpinetError(f"--validation {validation!r}: expected paper or by-recording")
    try:
        return TrainConfig.from_pipeline(
            pipe.training, epochs=epochs, validation=validation, seed=seed
        )
    except ValueError as exc:
        raise MorpinetError(f"training: {exc}", path=pipe.path) from None


def fit(
    dataset: Path,
    cfg: TrainConfig,
    target: Path,
    ray_workers: int | None,
    resume: bool,
    progress: Callable[[int, int, str], None],
) -> tuple[TrainResult, ModelCard]:
    """Train on ``dataset`` and write the model folder ``target``; the result and its card.

    ``ray_workers``: Ray Train on that many workers (no resume, no per-epoch progress);
    ``None``: this process, checkpointing into ``target`` every epoch (``resume``
    continues from there) and calling ``progress(epoch, epochs, losses)`` after each.
    """

    def tick(epoch: int, row: dict[str, float]) -> None:
        progress(
            epoch,
            cfg.epochs,
            f"L1 {row['train_l1_m']:.4f} m, val {row['val_l1_m']:.4f} m, lr {row['lr']:.2g}",
        )

    if ray_workers is not None:
        from morpinet_data.model.train_ray import save_ray_model, train_dnet_ray

        result = train_dnet_ray(dataset, cfg, ray_workers)
        return result, save_ray_model(result, cfg, dataset, target, ray_workers)
    from morpinet_data.model.train import save_model, train_dnet

    result = train_dnet(dataset, cfg, progress=tick, checkpoint_dir=target, resume=resume)
    return result, save_model(result, cfg, dataset, target)


def card_info(model_dir: Path) -> JSONObject:
    """What ``model_dir``'s ``model.json`` says of its weights (the dataset they were
    trained on, the validation, the selected epoch, the evaluation settings); ``{}``
    without a card."""
    if not (Path(model_dir) / MODEL_CARD).exists():
        return {}
    card = ModelCard.read(Path(model_dir) / MODEL_CARD)
    pipeline = card.dataset.get("pipeline")
    val: JSON = dict(card.validation)
    return {
        "model_json": str(Path(model_dir) / MODEL_CARD),
        "dataset_json_sha256": card.dataset.get("dataset_json_sha256"),
        "trained_on": pipeline.get("name") if isinstance(pipeline, dict) else None,
        "validation": val,
        "selected_epoch": card.selected_epoch,
        "evaluation": dict(card.evaluation or {}),
    }
