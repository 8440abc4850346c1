"""The navigation verbs: ``evaluate`` (the paper's metrics and report) and ``navigate`` (one
synced MCAP streamed as the robot would)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from morpinet_data.cli.boundary import guard
from morpinet_data.cli.common import BuildOpt, DataOpt, PipelineArg, Reporter, err, note, print_line

__all__ = ["evaluate", "navigate"]


def evaluate(
    pipeline: PipelineArg,
    model_dir: Annotated[
        Path | None,
        typer.Option("--model", help="A model folder from `train` (weights.pt, model.json)."),
    ] = None,
    weights: Annotated[
        Path | None,
        typer.Option(
            "--weights", help="A bare D-Net state_dict, e.g. the published Dnet_weights.pth."
        ),
    ] = None,
    data: DataOpt = None,
    build: BuildOpt = Path("build"),
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", help="Report folder (default: BUILD/reports/<pipeline name>)."),
    ] = None,
    heading: Annotated[
        str | None, typer.Option("--heading", help="Heading filter: fusion (default) or madgwick.")
    ] = None,
    lookahead: Annotated[
        int | None,
        typer.Option(
            "--lookahead",
            min=0,
            max=1,
            help="1: heading of window i from window i+1 (the publisher's); 0: causal.",
        ),
    ] = None,
    protocol: Annotated[
        str | None,
        typer.Option(
            "--protocol",
            help="honest (default) or publisher: the publisher's evaluation quirk for quirk "
            "(a compatibility mode to compare with its figures).",
        ),
    ] = None,
    gyro_bias: Annotated[
        str | None,
        typer.Option(
            "--gyro-bias",
            help="none or training (default: the model card's evaluation.gyro_bias, else "
            "none): remove each IMU's gyro z bias, estimated on the train split, before the "
            "heading filter (honest protocol).",
        ),
    ] = None,
) -> None:
    """Evaluate MoRPINet, MoRPI-A/G and INS-2D/3D: metrics.json, report.md and trajectory PNGs."""
    from morpinet_data import api

    with guard(), Reporter("evaluate") as progress:
        res = api.evaluate(
            pipeline,
            model_dir,
            weights,
            data,
            build,
            out_dir,
            heading,
            lookahead,
            progress,
            protocol=protocol,
            gyro_bias=gyro_bias,
        )
    ov = res.metrics.overall
    for m in ("MoRPINet", "MoRPI-A", "MoRPI-G", "INS-2D", "INS-3D"):
        if m in ov:
            note(f"{m:9s} PRMSE {ov[m]['prmse_m']:8.3f} m  PMAE {ov[m]['pmae_m']:8.3f} m")
    d = ov["dnet"]
    note(f"D-Net     DRMSE {d['drmse_m']:.4f} m  DMAE {d['dmae_m']:.4f} m")
    print_line(res.report)


def navigate(
    synced: Annotated[Path, typer.Argument(help="A synced MCAP (from sync or import-published).")],
    model_dir: Annotated[
        Path, typer.Option("--model", help="A model folder (weights.pt; dnet.onnx if exported).")
    ],
    out_path: Annotated[Path, typer.Option("--out", help="The pose-stream MCAP to write (.mcap).")],
    onnx: Annotated[
        bool | None,
        typer.Option(
            "--onnx/--torch",
            help="D-Net on ONNX Runtime (MODEL/dnet.onnx) or torch; default: ONNX when "
            "dnet.onnx exists and onnxruntime is installed.",
        ),
    ] = None,
) -> None:
    """Stream a synced MCAP message by message through MoRPINet (causal heading, one D-Net
    window each 0.2 s) and write the pose stream; prints per-window latency and peak memory."""
    from morpinet_data import api

    backend = "auto" if onnx is None else ("onnx" if onnx else "torch")
    with guard():
        result = api.navigate(synced, model_dir, out_path, backend)
    lat = result.latency_summary()
    windows = sum(result.windows.values())
    err.print(
        f"{windows} windows ({', '.join(f'imu {i}: {n}' for i, n in result.windows.items())}), "
        f"D-Net on {result.backend}; latency per window p50 {lat['p50_us']:.0f} us, "
        f"p99 {lat['p99_us']:.0f} us, max {lat['max_us']:.0f} us; heading filter "
        f"{result.sample_us_mean:.1f} us per sample; peak memory {result.peak_rss_mb:.0f} MB "
        f"(process RSS); {result.messages} messages in {result.seconds:.1f} s",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    print_line(out_path)
