"""Training in a child process with the pinned numerical path.

:func:`morpinet_data.model.train.train_dnet` comes here when ``numerics: pinned`` cannot
be set in the calling process (torch there already runs other kernels, fixed at its first
operation: :mod:`morpinet_data.model.numerics`). The child is ``python -m
morpinet_data.model.child_main JOB`` with :data:`~morpinet_data.model.numerics.PINNED_ENV` in
its environment; it trains with the same arguments, sends each epoch's curve row on its
stdout (one JSON object a line) and writes the result into the job's folder; the caller
gets the same :class:`~morpinet_data.model.train.TrainResult` (the same weights) as an
in-process run, its progress calls included. A domain error in the child is raised here
as the same one-line :class:`~morpinet_data.errors.MorpinetError`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from morpinet_data.errors import MorpinetError
from morpinet_data.model.config import TrainConfig
from morpinet_data.model.numerics import pin_environment

if TYPE_CHECKING:
    from morpinet_data.model.result import TrainResult

__all__ = ["IN_CHILD", "RESULT", "train_in_child"]

_CHILD_ENV = "MORPINET_PINNED_TRAINING_CHILD"
IN_CHILD = os.environ.get(_CHILD_ENV) == "1"  # this process is such a child: no grandchild
RESULT = "result.pt"  # the child writes its result here, in the job folder


def train_in_child(
    dataset_dir: Path,
    cfg: TrainConfig,
    progress: Callable[[int, dict[str, float]], None] | None = None,
    init_state: dict[str, Any] | None = None,
    checkpoint_dir: Path | None = None,
    resume: bool = False,
) -> TrainResult:
    """:func:`~morpinet_data.model.train.train_dnet`'s result, trained in a pinned child.

    Raises:
        MorpinetError: the child's domain error, or the child failed (its last line).
    """
    import torch

    from morpinet_data.model.dnet import DNet
    from morpinet_data.model.result import TrainResult

    with tempfile.TemporaryDirectory(prefix="morpinet-train-") as tmp:
        folder = Path(tmp)
        if init_state is not None:
            torch.save(init_state, folder / "init.pt")
        job = {
            "dataset_dir": str(Path(dataset_dir).absolute()),
            "cfg": asdict(cfg),
            "checkpoint_dir": None
            if checkpoint_dir is None
            else str(Path(checkpoint_dir).absolute()),
            "resume": resume,
            "init_state": init_state is not None,
        }
        (folder / "job.json").write_text(json.dumps(job))
        env = pin_environment(dict(os.environ))
        env[_CHILD_ENV] = "1"
        error = None
        with open(folder / "stderr.txt", "w+b") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "morpinet_data.model.child_main", str(folder)],
                stdout=subprocess.PIPE,
                stderr=err,
                env=env,
                text=True,
            )
            try:
                assert proc.stdout is not None
                for line in proc.stdout:
                    msg = _message(line)
                    if "error" in msg:
                        error = str(msg["error"])
                    elif "epoch" in msg and progress is not None:
                        progress(int(msg["epoch"]), dict(msg["row"]))
                rc = proc.wait()
            finally:
                if proc.poll() is None:  # interrupted here: stop the child too
                    proc.kill()
                    proc.wait()
            err.seek(0)
            tail = err.read().decode(errors="replace").strip().splitlines()
        if error is not None:
            raise MorpinetError(error)
        if rc != 0 or not (folder / RESULT).exists():
            last = tail[-1] if tail else "no message"
            raise MorpinetError(f"training in a pinned child process failed (exit {rc}): {last}")
        res = torch.load(folder / RESULT, map_location="cpu", weights_only=True)
    model = DNet()
    model.load_state_dict(res["model"])
    model.eval()
    return TrainResult(
        model=model,
        curve=list(res["curve"]),
        best_epoch=int(res["best_epoch"]),
        val_metrics=dict(res["val_metrics"]),
        seconds=float(res["seconds"]),
        windows=dict(res["windows"]),
        resumed_from=int(res["resumed_from"]),
        numerics=dict(res["numerics"]),
    )


def _message(line: str) -> dict[str, Any]:
    """One JSON object line of the child's stdout; anything else (a library's print): {}."""
    try:
        msg = json.loads(line)
    except ValueError:
        return {}
    return msg if isinstance(msg, dict) else {}
