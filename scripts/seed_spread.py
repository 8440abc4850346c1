"""How much D-Net's results vary with the seed alone: train a pipeline's recipe over N
seeds, evaluate each, and name the shipped candidate by a rule fixed in advance.

For each seed: ``morpinet-data train PIPELINE --seed S --out OUT/seed_S --resume`` (a
killed spread continues where it stopped; a finished seed is not trained again), then
``morpinet-data evaluate PIPELINE --model OUT/seed_S`` under the honest protocol (the
default: the model card's gyro calibration), as ``make evaluate MODEL=dir`` runs it.
Writes ``OUT/seed_spread.json`` and ``OUT/seed_spread.md`` after every seed: per seed the
validation L1 (selection data: training recordings only), PRMSE / PMAE (m) of MoRPINet
(mean over IMUs, and per IMU: mean over the test trajectories), of MoRPINet-fused (all
IMUs at once), and D-Net's DRMSE / DMAE over the test windows; then mean ± std (sample
standard deviation) and min–max over the seeds.

The candidate rule, stated before any result: the seed whose validation L1 is the median
of the seeds' (with an even count, the lower of the two middle values; ties: the earlier
seed in the list). Test figures play no part in it.

    .venv/bin/python scripts/seed_spread.py pipelines/paper.yaml --seeds 5
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
PAPER_SEED = 210
RULE = (
    "the seed whose validation L1 is the median of the seeds' (even count: the lower "
    "middle value; ties: the earlier seed); test figures play no part"
)


def default_seeds(n: int) -> list[int]:
    """The paper's seed first, then the next ``n - 1`` integers."""
    return [PAPER_SEED + k for k in range(n)]


def _run(cmd: list[str], log: Path) -> None:
    with open(log, "ab") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, check=False)
    if r.returncode != 0:
        sys.exit(f"error: {' '.join(cmd)} failed (exit {r.returncode}); see {log}")


def train_and_evaluate(
    pipeline: Path, seed: int, out: Path, build: Path, data: Path, epochs: int | None
) -> Path:
    """Train and evaluate one seed into ``out/seed_<seed>``; its metrics.json."""
    cli = [sys.executable, "-m", "morpinet_data"]
    model = out / f"seed_{seed}"
    model.mkdir(parents=True, exist_ok=True)
    log = model / "log.txt"
    if not (model / "model.json").exists():
        extra = ["--epochs", str(epochs)] if epochs is not None else []
        _run(
            [
                *cli,
                *("train", str(pipeline), "--build", str(build), "--out", str(model)),
                *("--seed", str(seed), "--resume", *extra),
            ],
            log,
        )
    metrics = model / "report" / "metrics.json"
    if not metrics.exists() or metrics.stat().st_mtime < (model / "model.json").stat().st_mtime:
        _run(
            [
                *cli,
                *("evaluate", str(pipeline), "--model", str(model), "--data", str(data)),
                *("--build", str(build), "--out", str(model / "report")),
            ],
            log,
        )
    return metrics


def seed_row(seed: int, model_dir: Path, metrics_path: Path) -> dict[str, Any]:
    """One seed's figures (m) from its model.json and metrics.json."""
    card = json.loads((model_dir / "model.json").read_text())
    m = json.loads(metrics_path.read_text())
    ov = m["overall"]
    row: dict[str, Any] = {
        "seed": seed,
        "weights_sha256": card["weights_sha256"],
        "numerics": (card.get("numerics") or {}).get("mode", "native"),
        "selected_epoch": card["selected_epoch"],
        "val_l1_m": card["validation"]["val_l1_m"],
        "prmse_m": ov["MoRPINet"]["prmse_m"],
        "pmae_m": ov["MoRPINet"]["pmae_m"],
        "fused_prmse_m": ov["MoRPINet-fused"]["prmse_m"],
        "fused_pmae_m": ov["MoRPINet-fused"]["pmae_m"],
        "drmse_m": ov["dnet"]["drmse_m"],
        "dmae_m": ov["dnet"]["dmae_m"],
    }
    per_imu: dict[str, dict[str, list[float]]] = {}
    for name, rec in sorted(m["recordings"].items()):
        if "MoRPINet" not in rec:
            continue
        imu = name.rsplit("_", 1)[1]
        acc = per_imu.setdefault(imu, {"prmse_m": [], "pmae_m": []})
        acc["prmse_m"].append(rec["MoRPINet"]["prmse_m"])
        acc["pmae_m"].append(rec["MoRPINet"]["pmae_m"])
    for imu, acc in per_imu.items():
        row[f"imu{imu}_prmse_m"] = statistics.fmean(acc["prmse_m"])
        row[f"imu{imu}_pmae_m"] = statistics.fmean(acc["pmae_m"])
    return row


def summary(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean, sample std (0 for one seed), min and max of every figure over the seeds."""
    keys = [k for k in rows[0] if k.endswith("_m")]
    out = {}
    for k in keys:
        v = [float(r[k]) for r in rows if k in r]
        out[k] = {
            "mean": statistics.fmean(v),
            "std": statistics.stdev(v) if len(v) > 1 else 0.0,
            "min": min(v),
            "max": max(v),
        }
    return out


def candidate(rows: list[dict[str, Any]]) -> int:
    """The seed :data:`RULE` names."""
    order = sorted(range(len(rows)), key=lambda i: (rows[i]["val_l1_m"], i))
    return int(rows[order[(len(rows) - 1) // 2]]["seed"])


def markdown(doc: dict[str, Any]) -> str:
    rows, summ = doc["runs"], doc["summary"]
    cols = [
        ("val L1", "val_l1_m", 4),
        ("PRMSE", "prmse_m", 3),
        ("PMAE", "pmae_m", 3),
        ("fused PRMSE", "fused_prmse_m", 3),
        ("fused PMAE", "fused_pmae_m", 3),
        ("DRMSE", "drmse_m", 4),
    ]
    imus = sorted({k for r in rows for k in r if k.startswith("imu") and k.endswith("_prmse_m")})
    cols += [(f"IMU {k[3:].split('_')[0]} PRMSE", k, 3) for k in imus]
    head = "| seed | epoch | " + " | ".join(c[0] for c in cols) + " |"
    lines = [
        f"# Seed spread: {doc['pipeline']} ({len(rows)} seeds, numerics {doc['numerics']})",
        "",
        "Metres; honest protocol; MoRPINet is the mean over IMUs; columns by IMU: mean over "
        "the test trajectories. Candidate rule (fixed in advance): " + doc["rule"] + ".",
        "",
        head,
        "|" + "---|" * (len(cols) + 2),
    ]
    for r in rows:
        mark = " (candidate)" if r["seed"] == doc["candidate"] else ""
        cells = " | ".join(f"{r[k]:.{d}f}" if k in r else "" for _, k, d in cols)
        lines.append(f"| {r['seed']}{mark} | {r['selected_epoch']} | {cells} |")
    lines.append(
        "| mean ± std | | "
        + " | ".join(f"{summ[k]['mean']:.{d}f} ± {summ[k]['std']:.{d}f}" for _, k, d in cols)
        + " |"
    )
    lines.append(
        "| min–max | | "
        + " | ".join(f"{summ[k]['min']:.{d}f}–{summ[k]['max']:.{d}f}" for _, k, d in cols)
        + " |"
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("pipeline", type=Path, nargs="?", default=REPO / "pipelines" / "paper.yaml")
    ap.add_argument(
        "--seeds",
        default="5",
        help="N (the paper's 210, then 211, ...) or a list 1,2,3 (one seed: 210,)",
    )
    ap.add_argument("--build", type=Path, default=REPO / "build")
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared/datasets/morpinet-public")
    ap.add_argument("--out", type=Path, default=None, help="default BUILD/seeds/<pipeline>")
    ap.add_argument("--epochs", type=int, default=None, help="override (a quick trial)")
    args = ap.parse_args()
    seeds = (
        [int(s) for s in args.seeds.split(",") if s.strip()]
        if "," in args.seeds
        else default_seeds(int(args.seeds))
    )
    out = args.out or args.build / "seeds" / args.pipeline.stem
    rows: list[dict[str, Any]] = []
    for seed in seeds:
        metrics = train_and_evaluate(args.pipeline, seed, out, args.build, args.data, args.epochs)
        rows.append(seed_row(seed, out / f"seed_{seed}", metrics))
        modes = sorted({r["numerics"] for r in rows})
        doc = {
            "pipeline": args.pipeline.stem,
            "seeds": seeds,
            "done": [r["seed"] for r in rows],
            "numerics": "/".join(modes),
            "epochs": args.epochs,
            "rule": RULE,
            "candidate": candidate(rows),
            "runs": rows,
            "summary": summary(rows),
        }
        (out / "seed_spread.json").write_text(json.dumps(doc, indent=2) + "\n")
        (out / "seed_spread.md").write_text(markdown(doc))
    sys.stdout.write(f"{out / 'seed_spread.md'}\n")


if __name__ == "__main__":
    main()
