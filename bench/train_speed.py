"""Training and D-Net inference speed, quiet and with one other busy process on the machine.

* ``epoch_s``: ``train_dnet`` for one epoch on the paper dataset: loading the
  training split, one epoch and validation (the wall time a user waits per epoch),
  with the default ``batch_split`` (each batch's parts on parallel threads);
  ``epoch_one_part_s``: the same with ``batch_split=1`` (one backward per batch);
* ``epoch_loaded_s``: the same while one other process keeps a core busy;
* ``latency_us``: D-Net batch-1 inference, p50 / p99 over 2,000 calls, quiet and
  under the same load;
* ``numerics``: the cost of the pinned numerical path (``TrainConfig.numerics``, the
  default; :mod:`morpinet_data.model.numerics`): seconds per epoch of the training loop
  (no data loading) with ``pinned`` and with ``native``, each in a fresh process (the
  pin is process-wide), the two alternated ``--repeat`` times (a shared machine's load
  then falls on both), and the ratio of their medians.

The figures above ``numerics`` run this process's default path: pinned.

Threads: ``TrainConfig.threads`` intra-op threads (1 by default; ``--threads``
measures another count), one thread per batch part (``TrainConfig.batch_split``, 2),
and 1 for inference. JSON to ``--out``.

    .venv/bin/python bench/train_speed.py --dataset build/datasets/paper
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _busy(cpu: int | None = None) -> subprocess.Popen[bytes]:
    """One other busy process (pinned to ``cpu`` when given)."""
    pin = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
    return subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=pin)


def _epoch(ds: Path, threads: int, repeat: int, batch_split: int | None = None) -> list[float]:
    from morpinet_data.model.train import TrainConfig, train_dnet

    split = {} if batch_split is None else {"batch_split": batch_split}
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        train_dnet(ds, TrainConfig(epochs=1, threads=threads, **split))
        out.append(time.perf_counter() - t0)
    return out


# One fresh process: ``epochs`` epochs with the given numerics; seconds per epoch of the loop.
_NUMERICS_CHILD = """
import json, sys
from pathlib import Path
from morpinet_data.model.train import TrainConfig, train_dnet
epochs = int(sys.argv[3])
r = train_dnet(Path(sys.argv[1]), TrainConfig(epochs=epochs, numerics=sys.argv[2]))
print(json.dumps({"epoch_s": r.seconds / epochs, "numerics": r.numerics}))
"""


def _numerics_cost(ds: Path, repeat: int, epochs: int = 2) -> dict[str, object]:
    """Pinned vs native seconds per epoch, alternated in fresh processes."""
    from morpinet_data.model.numerics import PINNED_ENV

    env = {k: v for k, v in os.environ.items() if k not in PINNED_ENV}  # the CPU's own
    times: dict[str, list[float]] = {"native": [], "pinned": []}
    paths: dict[str, object] = {}
    for _ in range(repeat):
        for mode in times:
            r = subprocess.run(
                [sys.executable, "-c", _NUMERICS_CHILD, str(ds), mode, str(epochs)],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            doc = json.loads(r.stdout.strip().splitlines()[-1])
            times[mode].append(doc["epoch_s"])
            paths[mode] = doc["numerics"]
    med = {m: statistics.median(v) for m, v in times.items()}
    return {
        "epochs_per_run": epochs,
        "epoch_pinned_s": times["pinned"],
        "epoch_native_s": times["native"],
        "median_pinned_s": med["pinned"],
        "median_native_s": med["native"],
        "pinned_over_native": med["pinned"] / med["native"],
        "paths": paths,
    }


def _latency(threads: int, calls: int = 2000) -> dict[str, float]:
    import torch

    from morpinet_data.model.dnet import DNet

    torch.set_num_threads(threads)
    model = DNet().eval()
    x = torch.zeros(1, 6, 24)
    times = np.empty(calls)
    with torch.no_grad():
        for _ in range(50):
            model(x)
        for i in range(calls):
            t0 = time.perf_counter()
            model(x)
            times[i] = time.perf_counter() - t0
    return {
        "p50": float(np.percentile(times, 50) * 1e6),
        "p99": float(np.percentile(times, 99) * 1e6),
    }


def measure(ds: Path, threads: int = 1, repeat: int = 3) -> dict[str, object]:
    """Every figure of the module docstring, quiet and with one busy process beside it.

    ``latency_loaded_pinned_us``: the same loaded latency with this process and the
    busy one pinned to different CPUs (a diagnostic: what is left without the
    scheduler putting both on one core).
    """
    from morpinet_data.model.train import TrainConfig

    res: dict[str, object] = {
        "threads": threads,
        "load_average_before": os.getloadavg(),
        "batch_split": TrainConfig().batch_split,
        "epoch_s": _epoch(ds, threads, repeat),
        "epoch_one_part_s": _epoch(ds, threads, repeat, batch_split=1),
        "latency_us": _latency(threads),
    }
    busy = _busy()
    try:
        time.sleep(0.5)
        res["epoch_loaded_s"] = _epoch(ds, threads, repeat)
        res["latency_loaded_us"] = _latency(threads)
    finally:
        busy.kill()
        busy.wait()
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if len(cpus) >= 2:
        busy = _busy(cpus[1])
        try:
            os.sched_setaffinity(0, {cpus[0]})
            time.sleep(0.5)
            res["latency_loaded_pinned_us"] = _latency(threads)
        finally:
            os.sched_setaffinity(0, set(cpus))
            busy.kill()
            busy.wait()
    res["numerics"] = _numerics_cost(ds, repeat)
    quiet, loaded = min(res["epoch_s"]), min(res["epoch_loaded_s"])  # type: ignore[type-var]
    res["loaded_over_quiet"] = loaded / quiet
    res["targets"] = {
        "epoch_s": "<= 1.0",
        "loaded_over_quiet": "<= 2",
        "latency_loaded_us.p99": "<= 1000",
    }
    return res


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--dataset", type=Path, default=REPO / "build" / "datasets" / "paper")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=REPO / "build" / "bench" / "train_speed.json")
    args = ap.parse_args()
    res: dict[str, object] = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        **measure(args.dataset, args.threads, args.repeat),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
