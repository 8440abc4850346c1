"""The pinned training child: ``python -m morpinet_data.model.child_main JOB``.

Started by :func:`morpinet_data.model.child.train_in_child` with the pinned environment;
trains the job in ``JOB/job.json``, sends each epoch's curve row as one JSON line on
stdout, a domain error as ``{"error": ...}``, and saves the result in ``JOB/result.pt``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from morpinet_data.errors import MorpinetError
from morpinet_data.model.child import RESULT
from morpinet_data.model.config import TrainConfig


def _main(folder: Path) -> int:  # pragma: no cover - runs in the child process
    import torch

    from morpinet_data.model.train import train_dnet

    job = json.loads((folder / "job.json").read_text())
    cfg = TrainConfig(**{**job["cfg"], "val_recordings": tuple(job["cfg"]["val_recordings"])})

    def send(msg: dict[str, Any]) -> None:
        sys.stdout.write(json.dumps(msg) + "\n")
        sys.stdout.flush()

    init = torch.load(folder / "init.pt", weights_only=True) if job["init_state"] else None
    try:
        r = train_dnet(
            Path(job["dataset_dir"]),
            cfg,
            progress=lambda epoch, row: send({"epoch": epoch, "row": row}),
            init_state=init,
            checkpoint_dir=None if job["checkpoint_dir"] is None else Path(job["checkpoint_dir"]),
            resume=bool(job["resume"]),
        )
    except MorpinetError as exc:
        send({"error": str(exc)})
        return 1
    torch.save(
        {
            "model": r.model.state_dict(),
            "curve": r.curve,
            "best_epoch": r.best_epoch,
            "val_metrics": r.val_metrics,
            "seconds": r.seconds,
            "windows": r.windows,
            "resumed_from": r.resumed_from,
            "numerics": r.numerics,
        },
        folder / RESULT,
    )
    return 0


if __name__ == "__main__":  # pragma: no cover - the child process
    sys.exit(_main(Path(sys.argv[1])))
