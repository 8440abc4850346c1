"""What each difference between the publisher's evaluation and the honest one is worth.

Runs MoRPINet (one D-Net, default the published weights) on a pipeline's test
recordings along a chain from the honest protocol to the publisher's, one change at
a time, and MoRPI under the publisher's method with single pieces swapped; prints a
Markdown table and writes JSON (``--out``). Every figure: PRMSE / PMAE (m), mean over
recordings (= over trajectories of the mean over IMUs when each has 5).

    .venv/bin/python scripts/protocol_ablation.py --data ../shared/datasets/morpinet-public
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.dataset.windows import recording_windows, synced_mcap_path
from morpinet_data.evaluation.evaluate import EvalConfig, _raw_gyro_bias
from morpinet_data.evaluation.protocols import compared_errors, predict_distances, publisher_psi0
from morpinet_data.mcap.synced import read_synced
from morpinet_data.model.dnet import load_state_dict_file
from morpinet_data.nav.dead_reckoning import dead_reckon, position_errors
from morpinet_data.nav.heading import (
    HONEST_FUSION,
    PUBLISHER_FUSION,
    FusionSettings,
    fusion_yaw_ccw,
    window_mean,
    wrap_pi,
)
from morpinet_data.nav.morpi import calibrate_gain, publisher_gain, publisher_morpi

REPO = Path(__file__).resolve().parents[1]

# name, Fusion settings, yaw before sample 0, rounded psi0 for window 0, publisher's points,
# wrapped window mean
CHAIN: list[tuple[str, FusionSettings, bool, bool, bool, bool]] = [
    ("honest (default)", HONEST_FUSION, False, False, False, False),
    (
        "honest, rejection_timeout 600 (the old project path: 600 s in imufusion 1.3)",
        FusionSettings(rejection_timeout_s=600.0),
        False,
        False,
        False,
        False,
    ),
    (
        "+ Fusion defaults (rejection 90 deg, no timeout)",
        PUBLISHER_FUSION,
        False,
        False,
        False,
        False,
    ),
    ("+ yaw referenced before sample 0", PUBLISHER_FUSION, True, False, False, False),
    (
        "+ psi0 rounded to 4 decimals, used as is for window 0",
        PUBLISHER_FUSION,
        True,
        True,
        False,
        False,
    ),
    (
        "+ points compared: start point (error 0) added, last window dropped "
        "(= the publisher's code with the wrap fixed)",
        PUBLISHER_FUSION,
        True,
        True,
        True,
        False,
    ),
    (
        "+ mean of wrapped yaw (= the publisher's protocol)",
        PUBLISHER_FUSION,
        True,
        True,
        True,
        True,
    ),
]


def _rows(values: list[tuple[float, float]]) -> tuple[float, float]:
    a = np.array(values)
    return float(a[:, 0].mean()), float(a[:, 1].mean())


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--pipeline", type=Path, default=REPO / "pipelines" / "paper.yaml")
    ap.add_argument("--build", type=Path, default=REPO / "build")
    ap.add_argument("--weights", type=Path, default=None, help="default: the published weights")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    pipe = load_pipeline(args.pipeline, args.data)
    model = load_state_dict_file(args.weights or args.data / "weights" / "Dnet_weights.pth")
    chain: dict[str, list[tuple[float, float]]] = {c[0]: [] for c in CHAIN}
    crops = []
    for c in pipe.by_split("morpi_gain"):
        s = read_synced(synced_mcap_path(c, args.build))
        crops += [(a, s.ned_m) for a in s.imu.values()]
    gains = {m: (publisher_gain(crops, m), calibrate_gain(crops, m)) for m in "AG"}
    morpi_names = [
        "publisher's MoRPI",
        "  with the honest gain (sum of lengths / sum of terms)",
        "  with GT at the step's end peak (its off-by-one fixed)",
        "  without the raw-export gyro bias (g_4, g_5)",
    ]
    morpi: dict[str, dict[str, list[tuple[float, float]]]] = {
        m: {n: [] for n in morpi_names} for m in "AG"
    }
    samples = pipe.windows.samples
    stride = 12 * pipe.windows.stride_for("test")
    for rec in pipe.by_split("test"):
        synced = read_synced(synced_mcap_path(rec, args.build))
        w = recording_windows(synced, "test", pipe.windows, pipe.cleaning)
        k = w.start_epoch
        gt = (synced.ned_m[k + 2] - synced.ned_m[k[0]])[:, [1, 0]]
        d0 = synced.ned_m[k[0] + 2] - synced.ned_m[k[0]]
        s0 = int(12 * k[0])
        for imu_id, imu in synced.imu.items():
            d_hat = predict_distances(model, imu, k)
            yaws = {}
            for name, fs, before0, rounded, points, wrapped in CHAIN:
                if fs not in yaws:
                    yaws[fs] = fusion_yaw_ccw(imu[:, :3], imu[:, 3:], 120.0, 24, fs)
                yaw = yaws[fs]
                ref = (float(yaw[s0 - 1]) if s0 > 0 else 0.0) if before0 else float(yaw[s0])
                psi0 = (
                    publisher_psi0(float(d0[0]), float(d0[1]))
                    if rounded
                    else float(w.heading_rad[0])
                )
                rel = yaw - ref
                series = wrap_pi(rel + psi0) if wrapped else rel + psi0
                psi = window_mean(series, 12 * k, samples, 1, stride)
                if rounded:
                    psi[0] = psi0
                e = compared_errors(
                    dead_reckon(d_hat, psi), gt, "publisher" if points else "honest"
                )
                chain[name].append((float(np.sqrt(np.mean(e**2))), float(np.mean(e))))
            bias = _raw_gyro_bias(pipe, rec, imu_id)
            for m in "AG":
                variants = [
                    dict(gain=gains[m][0], bias=bias, end=False),
                    dict(gain=gains[m][1], bias=bias, end=False),
                    dict(gain=gains[m][0], bias=bias, end=True),
                    dict(gain=gains[m][0], bias=None, end=False),
                ]
                for n, v in zip(morpi_names, variants, strict=True):
                    est, ref_pos, _, _ = publisher_morpi(
                        imu, synced.ned_m, v["gain"], m, v["bias"], gt_at_step_end=v["end"]
                    )
                    e = position_errors(est, ref_pos)
                    morpi[m][n].append((float(np.sqrt(np.mean(e**2))), float(np.mean(e))))
    result: dict[str, Any] = {
        "MoRPINet": {n: _rows(v) for n, v in chain.items()},
        "MoRPI": {m: {n: _rows(v) for n, v in morpi[m].items()} for m in "AG"},
        "gains": {m: {"publisher": g[0], "honest": g[1]} for m, g in gains.items()},
        "config": {"protocol_check": EvalConfig(protocol="publisher").protocol},
    }
    sys.stdout.write(
        "| MoRPINet: step | PRMSE (m) | PMAE (m) | change (m) |\n|---|---|---|---|" + "\n"
    )
    prev = None
    for n, (pr, pm) in result["MoRPINet"].items():
        delta = "" if prev is None else f"{pr - prev:+.3f}"
        sys.stdout.write(f"| {n} | {pr:.4f} | {pm:.4f} | {delta} |" + "\n")
        if not n.startswith("honest, "):  # a side variant: the chain goes on from honest
            prev = pr
    for m in "AG":
        sys.stdout.write(f"\n| MoRPI-{m} | PRMSE (m) | PMAE (m) |\n|---|---|---|" + "\n")
        for n, (pr, pm) in result["MoRPI"][m].items():
            sys.stdout.write(f"| {n} | {pr:.3f} | {pm:.3f} |" + "\n")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
