"""ONNX export of D-Net (input ``imu`` (batch, 6, 24) float32, output ``distance_m`` (batch, 1))."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from morpinet_data.core.atomic import atomic_output

__all__ = ["export_dnet"]


def export_dnet(model: Any, path: Path) -> None:
    """Export ``model`` (eval mode) to ``path`` atomically, with a dynamic batch axis."""
    import torch

    model.eval()
    buf = io.BytesIO()
    torch.onnx.export(
        model,
        (torch.zeros(1, 6, 24),),
        buf,  # type: ignore[arg-type]  # file objects are accepted
        input_names=["imu"],
        output_names=["distance_m"],
        dynamic_axes={"imu": {0: "batch"}, "distance_m": {0: "batch"}},
        opset_version=17,
        dynamo=False,
    )
    with atomic_output(Path(path)) as f:
        f.write(buf.getvalue())
