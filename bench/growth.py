"""How the data path's cost grows with recording length: ingest, sync, windows at 1x, 4x, 16x.

Inputs: a DOT export and its RTK log (default: raw_imu_g_4.csv of the public
dataset and the embedded sample's rtk_g.nmea.gz) repeated ``k`` times end to end
as one longer recording (:func:`long_recording`): copy ``i`` is shifted by
``i`` spans in SampleTimeFine (wrapping at 2**32 us: a 16x recording passes the
wrap), PacketCounter (continuing, modulo 2**16 like the SDK's counter: 65,536
samples are 9.1 min at 120 Hz) and UTC, the span being the longer of the two
logs rounded up to the 100 ms epoch grid, so the repeated RTK track stays on
the grid and matches its IMU copy; an uneven pause (0 to 1.2 s) after each
copy keeps the best lag unique; each IMU copy is padded to its slot with its
last sample held, so SampleTimeFine and PacketCounter run on without a gap. An optional clock drift (ppm) stretches
SampleTimeFine about its first sample.

Each stage runs in a fresh process (``python bench/growth.py stage ...``) so
its peak resident memory is its own: time (wall), peak RSS (VmHWM) and the
peak after imports. ``run_growth`` returns per size: minutes of recording, input bytes,
and per stage seconds and MiB, plus the fitted slopes (s and MiB per minute of
recording) and the worst ratio of time per minute between sizes (1.0 = linear).
"""

from __future__ import annotations

import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import polars as pl  # noqa: E402

from morpinet_data.ingest.dot_csv import column_name, read_dot_csv  # noqa: E402
from morpinet_data.ingest.rtk import read_rtk_log  # noqa: E402
from morpinet_data.synth.dot_csv import write_dot_csv  # noqa: E402
from morpinet_data.synth.nmea import write_nmea  # noqa: E402

SIZES = (1, 4, 16)
_GGA_CODE = {"fixed": 4, "float": 5, "dgps": 2, "single": 1, "none": 0}


def long_recording(
    csv: Path,
    rtk: Path,
    copies: int,
    out_dir: Path,
    drift_ppm: float = 0.0,
    imu_id: str = "4",
    pause_step_s: float = 0.1,
) -> tuple[Path, Path, float]:
    """Write ``copies`` end-to-end repeats of a DOT export and its RTK log.

    Returns:
        the DOT CSV, the NMEA log, and the recording length in minutes.
    """
    e = read_dot_csv(csv, imu_id)
    fixes = read_rtk_log(rtk).data
    rows = e.data.rename({column_name(h): h for h in e.headers}).select(e.headers)
    stf = e.data["device_time_ns"].to_numpy() // 1000  # unwrapped SampleTimeFine, us
    period_us = e.nominal_period_us
    imu_span_us = int(stf[-1] - stf[0] + round(period_us))
    utc = fixes["utc_ns"].to_numpy()
    rtk_span_us = int((utc[-1] - utc[0]) // 1000 + 100_000)
    span_us = math.ceil(max(imu_span_us, rtk_span_us) / 100_000) * 100_000
    # Copy i starts at starts_us[i]: one span plus an uneven pause (0 .. 1.2 s, in
    # 100 ms steps) after each copy, so that the repeated track has one best lag
    # (equal pauses would make every multiple of the span fit as well).
    step_us = round(pause_step_s * 10) * 100_000  # on the 100 ms grid
    pauses_us = np.array([(i * 7) % 13 for i in range(copies)], np.int64) * step_us
    starts_us = np.concatenate([[0], np.cumsum(span_us + pauses_us)[:-1]])
    t0 = int(stf[0])
    parts = []
    # Each copy is padded to its whole slot (span + pause) with its last sample
    # held (the robot standing still), so the IMU log has no gap: SampleTimeFine
    # and PacketCounter run on without a jump from one copy into the next.
    n_rows = rows.height
    slot = np.diff(np.concatenate([starts_us, [starts_us[-1] + span_us]]))
    for i in range(copies):
        pad = max(round(slot[i] / period_us) - n_rows, 0)
        t_pad = stf[-1] + np.rint(np.arange(1, pad + 1) * period_us).astype(np.int64)
        t = np.concatenate([stf, t_pad]) + starts_us[i]
        t = t0 + np.rint((t - t0) * (1.0 + drift_ppm * 1e-6)).astype(np.int64)
        first_pc = round(starts_us[i] / period_us)
        copy = pl.concat([rows, rows[-1:].select(pl.all().repeat_by(pad).explode())])
        parts.append(
            copy.with_columns(
                pl.Series("SampleTimeFine", t % (1 << 32)),
                pl.Series("PacketCounter", (first_pc + np.arange(copy.height)) % (1 << 16)),
            )
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    dot = out_dir / f"raw_imu_x{copies}_{imu_id}.csv"
    write_dot_csv(dot, pl.concat(parts), preamble={"OutputRate": "120Hz"})
    n = fixes.height
    shift_ns = np.repeat(starts_us * 1000, n)
    log = out_dir / f"rtk_x{copies}.nmea"
    write_nmea(
        log,
        np.tile(utc, copies) + shift_ns,
        np.tile(fixes["latitude_deg"].to_numpy(), copies),
        np.tile(fixes["longitude_deg"].to_numpy(), copies),
        np.tile(fixes["height_m"].to_numpy(), copies),
        np.tile(
            fixes["quality"].replace_strict(_GGA_CODE, return_dtype=pl.Int64).to_numpy(), copies
        ),
        np.tile(fixes["satellites"].to_numpy(), copies),
    )
    minutes = float(starts_us[-1] + span_us) / 60e6
    return dot, log, minutes


def peak_rss_mib() -> float:
    """Peak resident memory of this process (MiB): VmHWM, which exec resets.

    (``ru_maxrss`` would carry the parent's size across fork + exec.)
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _stage(args: list[str]) -> dict[str, float]:
    """One stage in this process: {seconds, peak_mib, base_mib}."""
    stage, work = args[0], Path(args[1])
    from morpinet_data.dataset.pipeline import load_pipeline
    from morpinet_data.dataset.windows import build_dataset
    from morpinet_data.ingest.dot_csv import read_dot_csv as read_csv
    from morpinet_data.mcap.raw import read_raw
    from morpinet_data.scale.raw_ingest import write_raw_mcap
    from morpinet_data.sync.align import synchronize, write_sync_result

    base = peak_rss_mib()
    t0 = time.perf_counter()
    if stage == "ingest":
        write_raw_mcap(
            work / "raw.mcap", "x", [read_csv(Path(args[2]), "4")], read_rtk_log(Path(args[3]))
        )
    elif stage == "sync":
        rec = read_raw(work / "raw.mcap")
        write_sync_result(work / "mcap" / "synced" / "x.mcap", rec, synchronize(rec))
    elif stage == "windows":
        build_dataset(load_pipeline(work / "x.yaml"), work, work / "dataset")
    else:
        raise SystemExit(f"unknown stage {stage}")
    return {"seconds": time.perf_counter() - t0, "peak_mib": peak_rss_mib(), "base_mib": base}


def _pipeline_yaml(work: Path, dot: Path, log: Path) -> Path:
    import yaml

    p = work / "x.yaml"
    p.write_text(
        yaml.safe_dump(
            {
                "schema_version": 1,
                "name": "x",
                "recordings": [
                    {
                        "name": "x",
                        "source": "raw",
                        "split": "test",
                        "imu": {"4": str(dot)},
                        "rtk": str(log),
                    }
                ],
            }
        )
    )
    return p


def _fit(x: list[float], y: list[float]) -> float:
    return float(np.polyfit(np.asarray(x), np.asarray(y), 1)[0])


def run_growth(
    csv: Path, rtk: Path, tmp: Path, sizes: tuple[int, ...] = SIZES, repeat: int = 1
) -> dict[str, Any]:
    """Generate each size, run each stage ``repeat`` times in fresh processes; medians."""
    out: dict[str, Any] = {"sizes": {}}
    for k in sizes:
        work = tmp / f"x{k}"
        dot, log, minutes = long_recording(csv, rtk, k, work / "input")
        _pipeline_yaml(work, dot, log)
        row: dict[str, Any] = {"minutes": minutes, "csv_mb": dot.stat().st_size / 1e6}
        for stage in ("ingest", "sync", "windows"):
            runs = []
            for _ in range(repeat):
                cmd = [sys.executable, __file__, "stage", stage, str(work), str(dot), str(log)]
                res = subprocess.run(cmd, check=True, capture_output=True, text=True)
                runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
            med = {key: float(np.median([r[key] for r in runs])) for key in runs[0]}
            med["seconds_range"] = [
                min(r["seconds"] for r in runs),
                max(r["seconds"] for r in runs),
            ]
            row[stage] = med
        out["sizes"][f"{k}x"] = row
    rows = list(out["sizes"].values())
    minutes = [r["minutes"] for r in rows]
    for stage in ("ingest", "sync", "windows"):
        secs = [r[stage]["seconds"] for r in rows]
        peak = [r[stage]["peak_mib"] for r in rows]
        per_min = [s / m for s, m in zip(secs, minutes, strict=True)]
        above = [r[stage]["peak_mib"] - r[stage]["base_mib"] for r in rows]
        out[stage] = {
            "seconds_per_minute": _fit(minutes, secs),
            "mib_per_minute": _fit(minutes, peak),
            "mib_above_imports_per_minute": _fit(minutes, above),
            "time_per_minute_ratio_16x_to_4x": per_min[-1] / per_min[-2] if len(rows) > 2 else None,
        }
    return out


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "stage":
        print(json.dumps(_stage(sys.argv[2:])))
        return
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--csv", type=Path, required=True)
    ap.add_argument("--rtk", type=Path, default=REPO / "data" / "sample" / "rtk_g.nmea.gz")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        print(json.dumps(run_growth(args.csv, args.rtk, Path(tmp), repeat=args.repeat), indent=2))


if __name__ == "__main__":
    main()
