"""The model verbs: ``train`` (D-Net on a pipeline's training split) and ``export-onnx``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from morpinet_data.cli.boundary import guard
from morpinet_data.cli.common import BuildOpt, PipelineArg, Reporter, note, print_line

__all__ = ["export_onnx", "train"]


def train(
    pipeline: PipelineArg,
    dataset: Annotated[
        Path | None,
        typer.Option("--dataset", help="Dataset folder (default: BUILD/datasets/<pipeline name>)."),
    ] = None,
    build: BuildOpt = Path("build"),
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Model folder to write (default: BUILD/models/<pipeline name>)."
        ),
    ] = None,
    epochs: Annotated[
        int | None, typer.Option("--epochs", min=1, help="Override the number of epochs.")
    ] = None,
    validation: Annotated[
        str | None,
        typer.Option(
            "--validation",
            help="paper (random 90/10 of the windows) or by-recording (held-out recordings).",
        ),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Override the seed.")] = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue from the checkpoint in the model folder (written every epoch): the "
            "same final weights as an uninterrupted run.",
        ),
    ] = False,
    log_every: Annotated[
        int,
        typer.Option(
            "--log-every", min=1, help="Without a terminal: one progress line every N epochs."
        ),
    ] = 10,
    engine: Annotated[
        str,
        typer.Option(
            "--engine",
            help="local (this process) or ray (Ray Train, DDP over gloo on --workers CPU "
            "workers; RAY_ADDRESS names a cluster). Needs the scale extra for ray.",
        ),
    ] = "local",
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Ray Train workers with --engine ray.")
    ] = 2,
) -> None:
    """Train D-Net on the pipeline's training split: weights.pt, model.json, curve.csv, curve.png."""
    from morpinet_data import api

    with guard(), Reporter("train", every=log_every, lines=True) as progress:
        res = api.train(
            pipeline,
            dataset,
            build,
            out_dir,
            epochs,
            validation,
            seed,
            resume,
            progress=progress,
            engine=engine,
            workers=workers,
        )
    resumed = f" (resumed after epoch {res.result.resumed_from})" if res.result.resumed_from else ""
    note(
        f"trained {res.config.epochs} epochs in {res.result.seconds:.0f} s{resumed}; selected "
        f"epoch {res.card.selected_epoch}, validation L1 {res.card.validation['val_l1_m']:.4f} m "
        f"({res.config.validation})"
    )
    print_line(res.out / "model.json")


def export_onnx(
    model_dir: Annotated[
        Path | None, typer.Option("--model", help="A model folder from `train`.")
    ] = None,
    weights: Annotated[
        Path | None, typer.Option("--weights", help="A bare D-Net state_dict.")
    ] = None,
    out_path: Annotated[
        Path | None, typer.Option("--out", help="The .onnx to write (default: MODEL/dnet.onnx).")
    ] = None,
) -> None:
    """Export D-Net to ONNX (input 'imu' (batch, 6, 24) float32 -> output 'distance_m' (batch, 1))."""
    from morpinet_data import api

    with guard():
        target = api.export_onnx(model_dir, weights, out_path)
    print_line(target)
