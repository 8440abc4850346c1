"""Benchmarks of morpinet-data, written as JSON (``make bench``).

Each figure is the best of several runs (wall clock), with its target. Run on
the 2-core reference machine; the machine's facts are recorded beside them.

* ``ingest_g4_mb_per_s``: raw_imu_g_4.csv (+ the sample's RTK log) -> raw MCAP,
  one process; MB/s of CSV input (target >= 60), beside polars' plain
  ``read_csv`` of the same file (``ingest_over_polars_read_csv``).
* ``import_all_published_s``: every published trajectory with IMU files ->
  synced MCAP, 2 worker threads (target <= 10 s).
* ``sync_sample_s``: the embedded sample's raw MCAP -> synced MCAP (read, align,
  write), one process (target <= 2 s).
* ``dataset_side_by_side``: ``make dataset PIPELINE=paper`` from an empty build
  folder (plan, then one windows process that imports to MCAP and windows to
  Parquet), 2 jobs, in rounds beside
  ``bench/publisher_loader.py`` and ``bench/lower_bound.py`` (targets: at most
  0.5x the publisher's loader and 2.5x the lower bound, ratios within a round);
  ``dataset_paper_s``: the same build, best of 2, for the stages after it.
* ``growth``: ingest, sync and windows at 1x, 4x and 16x the g_4 export (time and
  peak memory, and their slopes per minute of recording; ``bench/growth.py``).
* ``load_train_split_s``: the paper dataset's training split into float32
  tensors (target <= 0.3 s).
* ``evaluate_all_s``: every method on the 20 test and 10 straight-line
  recordings, reading the synced MCAPs included (target <= 1.5 s).
* ``train_epoch_s`` and ``train_speed``: loading the training split + one D-Net
  epoch + validation, 1 thread (target <= 1.0 s), the same beside one busy process
  (target <= 2x), and batch-1 latency quiet and loaded (target p99 <= 1 ms);
  ``bench/train_speed.py``.
* ``dnet_latency_us``: D-Net inference per window, batch 1 and batch 1024.
* ``greis_read_us_per_fix``: the sample's RTK track written as a Javad GREIS log,
  read back, us per fix, wall clock (target: at most ``nmea_read_us_per_fix``, the
  NMEA reader on the same track); ``*_cpu_us_per_fix``: the same in CPU time of the
  process (all threads: the NMEA reader runs polars threads, the GREIS one numpy).
* ``navigate_window_latency_us``: the streaming navigator (``morpinet-data navigate``)
  per window (D-Net + dead reckoning + output), p50/p99/max on published g;
  ``navigate_peak_memory_mb``: peak RSS and peak Python heap (tracemalloc) on g (43 s)
  and r (680 s), each in a fresh process: memory must not grow with length.
* ``host_steal_pct``: per bench, the share of this machine's CPU time that the
  hypervisor gave to other guests while it ran (steal, from ``/proc/stat``; null
  where there is none). A bench with a high share ran on a contended host: its wall
  times are longer than the code's, so compare runs with low shares.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from morpinet_data import __version__  # noqa: E402
from morpinet_data.dataset.handoff import write_published_mcap  # noqa: E402
from morpinet_data.errors import MorpinetError  # noqa: E402
from morpinet_data.ingest import list_trajectories, load_published, read_dot_csv, read_rtk_log  # noqa: E402
from morpinet_data.mcap.raw import read_raw  # noqa: E402
from morpinet_data.scale.raw_ingest import write_raw_mcap  # noqa: E402


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) clock ticks of all CPUs so far, from ``/proc/stat``; None where
    the file or its steal column is missing (not Linux, or a kernel before 2.6.11)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    ticks = [int(x) for x in fields[1:9]]  # user nice system idle iowait irq softirq steal
    return ticks[7], sum(ticks)


def steal_pct(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """Percent of the CPU time between two :func:`cpu_ticks` that was stolen (run by
    the hypervisor for other guests); None without both readings or time between."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return round(100.0 * (after[0] - before[0]) / (after[1] - before[1]), 1)


def _best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _runs(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _summary(values: list[float]) -> dict[str, float | list[float]]:
    import statistics

    return {"median": statistics.median(values), "range": [min(values), max(values)]}


def bench_ingest(csv: Path, rtk: Path, tmp: Path, repeat: int = 7) -> dict[str, object]:
    """Ingest of one DOT export (+ RTK log) in process, beside polars' plain read of the same CSV."""
    import polars as pl

    from morpinet_data import api

    def run() -> None:  # the verb, in process: the export and the RTK log read at once
        api.ingest([csv], rtk, tmp / "g4.mcap", recording="g")

    def plain() -> None:
        pl.read_csv(csv, skip_rows=1)

    run()  # warm the page cache and imports
    ours, theirs = [], []
    for _ in range(repeat):  # paired, so both see the same load
        ours += _runs(run, 1)
        theirs += _runs(plain, 1)
    mb = csv.stat().st_size / 1e6
    ratios = [o / t for o, t in zip(ours, theirs, strict=True)]
    return {
        "ingest_g4_s": min(ours),
        "ingest_g4_csv_mb": mb,
        "ingest_g4_mb_per_s": mb / min(ours),
        "ingest_g4_mb_per_s_range": [mb / max(ours), mb / min(ours)],
        "polars_read_csv_g4_mb_per_s_range": [mb / max(theirs), mb / min(theirs)],
        "ingest_over_polars_read_csv": _summary(ratios),
    }


def _wall_cpu(cmd: list[str], **kw: object) -> tuple[float, float, str]:
    """Wall seconds and CPU seconds (user + sys of the children) of one command."""
    import resource
    import subprocess

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)  # type: ignore[call-overload]
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, res.stdout


def _paper_dataset_cmd(build: Path, data: Path) -> list[str]:
    """``make dataset PIPELINE=paper`` into ``build`` (2 jobs), as a user runs it."""
    return [
        "make",
        "-C",
        str(REPO),
        "-j2",
        "dataset",
        "PIPELINE=paper",
        f"BUILD={build}",
        f"DATA={data}",
    ]


def _make_env() -> dict[str, str]:
    """This environment without the calling make's variables (MAKEFLAGS would leak -j)."""
    return {k: v for k, v in os.environ.items() if not k.startswith("MAKE")}


def bench_dataset_side_by_side(tmp: Path, data: Path, repeat: int = 5) -> dict[str, object]:
    """``make dataset PIPELINE=paper`` from an empty build beside the publisher's loader and the lower bound.

    One round = the three, whole processes (interpreter start included), in a
    rotating order so that a change of machine load hits all three; ratios are
    taken within each round. ``bench/publisher_loader.py``: the publisher's
    in-memory loading re-implemented; ``bench/lower_bound.py``: npy -> the same
    windows -> zstd Parquet, no MCAP (its in-process time reported too).
    """
    import json as _json

    env = _make_env()
    py = sys.executable
    build = tmp / "side_build"

    def make() -> tuple[float, float, str]:
        subprocess_rm(build)
        return _wall_cpu(
            _paper_dataset_cmd(build, data),
            env=env,
        )

    def publisher() -> tuple[float, float, str]:
        return _wall_cpu([py, str(REPO / "bench" / "publisher_loader.py"), "--data", str(data)])

    def bound() -> tuple[float, float, str]:
        subprocess_rm(tmp / "bound")
        return _wall_cpu(
            [
                py,
                str(REPO / "bench" / "lower_bound.py"),
                str(REPO / "pipelines" / "paper.yaml"),
                "--data",
                str(data),
                "--out",
                str(tmp / "bound"),
            ]
        )

    steps = {"dataset": make, "publisher_loader": publisher, "lower_bound": bound}
    rows: dict[str, list[tuple[float, float, str]]] = {k: [] for k in steps}
    names = list(steps)
    for i in range(repeat):
        for name in names[i % 3 :] + names[: i % 3]:
            rows[name].append(steps[name]())
    wall = {k: [r[0] for r in v] for k, v in rows.items()}
    cpu = {k: [r[1] for r in v] for k, v in rows.items()}
    bound_inproc = [
        _json.loads(r[2].strip().splitlines()[-1])["seconds"] for r in rows["lower_bound"]
    ]
    pub_inproc = [
        _json.loads(r[2].strip().splitlines()[-1])["seconds"] for r in rows["publisher_loader"]
    ]
    ratio_pub = [d / p for d, p in zip(wall["dataset"], wall["publisher_loader"], strict=True)]
    ratio_lb = [d / b for d, b in zip(wall["dataset"], wall["lower_bound"], strict=True)]
    ratio_lb_in = [d / b for d, b in zip(wall["dataset"], bound_inproc, strict=True)]
    return {
        "rounds": repeat,
        "wall_s": {k: _summary(v) for k, v in wall.items()},
        "cpu_s": {k: _summary(v) for k, v in cpu.items()},
        "publisher_loader_in_process_s": _summary(pub_inproc),
        "lower_bound_in_process_s": _summary(bound_inproc),
        "dataset_over_publisher_loader": _summary(ratio_pub),
        "dataset_over_lower_bound": _summary(ratio_lb),
        "dataset_over_lower_bound_in_process": _summary(ratio_lb_in),
        "targets": {
            "dataset_over_publisher_loader": "<= 0.5",
            "dataset_over_lower_bound": "<= 2.5",
        },
    }


def subprocess_rm(path: Path) -> None:
    import shutil

    shutil.rmtree(path, ignore_errors=True)


def bench_growth(csv: Path, rtk: Path, tmp: Path, repeat: int = 3) -> dict[str, object]:
    """Ingest, sync and windows at 1x, 4x, 16x recording length (bench/growth.py)."""
    import growth  # bench/, this script's folder, is on sys.path

    return growth.run_growth(csv, rtk, tmp / "growth", repeat=repeat)


def bench_greis(sample: Path, tmp: Path) -> dict[str, float]:
    """GREIS (.jps) vs NMEA reading, us per fix, on the sample's track written both ways."""
    import gzip

    import numpy as np

    from morpinet_data.synth.greis import write_greis

    nmea = tmp / "rtk_g.nmea"
    nmea.write_bytes(gzip.decompress((sample / "rtk_g.nmea.gz").read_bytes()))
    fx = read_rtk_log(nmea).data
    jps = tmp / "rtk_g.jps"
    code = fx["quality_code"].to_numpy()
    write_greis(
        jps,
        fx["utc_ns"].to_numpy(),
        fx["latitude_deg"].to_numpy(),
        fx["longitude_deg"].to_numpy(),
        fx["height_m"].to_numpy(),
        np.where(code == 4, 4, np.where(code == 5, 3, 1)),
    )
    n = fx.height
    assert read_rtk_log(jps).data.height == n
    t_greis = _best(lambda: read_rtk_log(jps), repeat=15)
    t_nmea = _best(lambda: read_rtk_log(nmea), repeat=15)

    def cpu(path: Path) -> float:  # CPU seconds of this process, all threads, best of 15
        out = []
        for _ in range(15):
            t0 = time.process_time()
            read_rtk_log(path)
            out.append(time.process_time() - t0)
        return min(out)

    return {
        "greis_read_us_per_fix": t_greis / n * 1e6,
        "nmea_read_us_per_fix": t_nmea / n * 1e6,
        "greis_read_cpu_us_per_fix": cpu(jps) / n * 1e6,
        "nmea_read_cpu_us_per_fix": cpu(nmea) / n * 1e6,
        "greis_fixes": n,
        "greis_mb_per_s": jps.stat().st_size / 1e6 / t_greis,
    }


def bench_sync(sample: Path, tmp: Path) -> dict[str, float]:
    from morpinet_data.sync.align import synchronize, write_sync_result

    raw = tmp / "sample_raw.mcap"
    write_raw_mcap(
        raw,
        "g",
        [read_dot_csv(sample / f"raw_imu_g_{i}.csv.gz") for i in ("4", "5")],
        read_rtk_log(sample / "rtk_g.nmea.gz"),
    )

    def run() -> None:
        rec = read_raw(raw)
        r = synchronize(rec)
        write_sync_result(tmp / "sample_synced.mcap", rec, r)

    return {"sync_sample_s": _best(run)}


def bench_dataset(tmp: Path, data: Path) -> dict[str, float]:
    import subprocess

    from morpinet_data.dataset.windows import load_split

    def run() -> None:
        build = tmp / "paper_build"
        subprocess_rm(build)
        env = _make_env()
        subprocess.run(
            _paper_dataset_cmd(build, data),
            check=True,
            capture_output=True,
            env=env,
        )

    seconds = _best(run, repeat=2)
    build = tmp / "paper_build"
    ds = build / "datasets" / "paper"
    load = _best(lambda: load_split(ds, "train"), repeat=3)
    n = int(load_split(ds, "train").x.shape[0])
    return {
        "dataset_paper_s": seconds,
        "load_train_split_s": load,
        "train_windows": n,
        **bench_evaluate(build, data),
        **bench_train(ds),
    }


def bench_evaluate(build: Path, data: Path) -> dict[str, float]:
    import torch

    from morpinet_data.dataset.pipeline import load_pipeline
    from morpinet_data.evaluation.evaluate import EvalConfig, evaluate
    from morpinet_data.model.dnet import load_state_dict_file

    torch.set_num_threads(2)
    pipe = load_pipeline(REPO / "pipelines" / "paper.yaml", data)
    model = load_state_dict_file(data / "weights" / "Dnet_weights.pth")
    seconds = _best(lambda: evaluate(pipe, build, model, {}, EvalConfig()), repeat=2)
    x1, xb = torch.zeros(1, 6, 24), torch.zeros(1024, 6, 24)
    with torch.no_grad():
        one = _best(lambda: [model(x1) for _ in range(200)], repeat=3) / 200
        batch = _best(lambda: model(xb), repeat=5) / 1024
    return {
        "evaluate_all_s": seconds,
        "dnet_latency_us": {"batch_1": one * 1e6, "batch_1024": batch * 1e6},
    }


def bench_train(ds: Path) -> dict[str, object]:
    """``bench/train_speed.py``'s figures: epoch (load + 1 epoch + validation) quiet and
    beside one busy process, and D-Net batch-1 latency, both ways."""
    import train_speed  # bench/, this script's folder, is on sys.path

    res = train_speed.measure(ds)
    return {"train_epoch_s": min(res["epoch_s"]), "train_speed": res}  # type: ignore[type-var]


def bench_import(root: Path, tmp: Path) -> dict[str, float]:
    from morpinet_data import api

    names = []
    for n in list_trajectories(root):
        try:
            load_published(root, n)
            names.append(n)
        except MorpinetError:
            continue

    def run() -> None:  # the CLI's own import (largest first, 2 processes), always rewriting
        api.import_published(root, names, out_dir=tmp, jobs=2, force=True)

    return {"import_all_published_s": _best(run, repeat=2), "import_trajectories": len(names)}


def _navigate_child(args: tuple[str, str, bool]) -> dict[str, float]:
    """One streaming-navigator run in a fresh process (so peak RSS is its own: VmHWM,
    which exec resets; ``ru_maxrss`` would carry the benchmark process's peak)."""
    import tracemalloc

    from growth import peak_rss_mib

    from morpinet_data.evaluation.stream import dnet_predictor, navigate

    synced, out, trace = args
    predict, backend = dnet_predictor(REPO / "models" / "paper", "auto")
    if trace:
        tracemalloc.start()
    res = navigate(Path(synced), Path(out), predict, backend)
    peak_heap = tracemalloc.get_traced_memory()[1] if trace else 0
    if trace:
        tracemalloc.stop()
    lat = res.latency_summary()
    return {
        "backend_onnxruntime": float(backend == "onnxruntime"),
        "windows": float(sum(res.windows.values())),
        "p50_us": lat["p50_us"],
        "p99_us": lat["p99_us"],
        "max_us": lat["max_us"],
        "filter_us_per_sample": res.sample_us_mean,
        "peak_python_heap_mb": peak_heap / 2**20,
        "peak_rss_mb": peak_rss_mib(),
        "wall_s": res.seconds,
    }


def bench_navigate(root: Path, tmp: Path) -> dict[str, object]:
    """Streaming navigator: latency per window on g (43 s) and memory on g vs r (680 s)."""
    import multiprocessing as mp

    paths = {}
    for traj in ("g", "r"):
        paths[traj] = tmp / f"nav_{traj}.mcap"
        write_published_mcap(paths[traj], load_published(root, traj))

    ctx = mp.get_context("spawn")
    runs = {}
    for name, traj, trace in (
        ("latency_g", "g", False),
        ("memory_g", "g", True),
        ("memory_r", "r", True),
    ):
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
            runs[name] = pool.submit(
                _navigate_child, (str(paths[traj]), str(tmp / f"out_{name}.mcap"), trace)
            ).result()
    g, mg, mr = runs["latency_g"], runs["memory_g"], runs["memory_r"]
    return {
        "navigate_window_latency_us": {k: round(g[k], 1) for k in ("p50_us", "p99_us", "max_us")},
        "navigate_backend": "onnxruntime" if g["backend_onnxruntime"] else "torch",
        "navigate_filter_us_per_sample": round(g["filter_us_per_sample"], 2),
        "navigate_peak_memory_mb": {
            "g_43s_rss": round(mg["peak_rss_mb"], 1),
            "r_680s_rss": round(mr["peak_rss_mb"], 1),
            "g_43s_python_heap": round(mg["peak_python_heap_mb"], 2),
            "r_680s_python_heap": round(mr["peak_python_heap_mb"], 2),
        },
        "navigate_runs": runs,
    }


def bench_ray(data: Path, tmp: Path) -> dict[str, object]:
    """The Ray engine over a fleet of $FLEET (200) recordings (bench/ray_bench.py), if ray is installed."""
    import importlib.util
    import subprocess

    if importlib.util.find_spec("ray") is None:
        return {"ray_engine": "skipped: ray not installed (pip install -e '.[scale]')"}
    out = tmp / "ray.json"
    subprocess.run(
        [
            sys.executable,
            str(REPO / "bench" / "ray_bench.py"),
            "--data",
            str(data),
            "--out",
            str(out),
            "--fleet",
            os.environ.get("FLEET", "200"),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return {"ray_engine": json.loads(out.read_text())}


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--data", default="", help="public MoRPINet dataset root (skips those benches if empty)"
    )
    ap.add_argument("--out", type=Path, default=REPO / "build" / "bench" / "bench.json")
    ap.add_argument(
        "--only", choices=["", "data"], default="", help="data: only the data-path benches"
    )
    ap.add_argument(
        "--rounds", type=int, default=5, help="rounds of the side-by-side dataset bench"
    )
    args = ap.parse_args()
    sample = REPO / "data" / "sample"
    results: dict[str, object] = {
        "tool_version": __version__,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
        "targets": {
            "ingest_g4_mb_per_s": ">= 60",
            "import_all_published_s": "<= 10",
            "sync_sample_s": "<= 2",
            "dataset_paper_s": "<= 0.5x publisher_loader, <= 2.5x lower_bound (dataset_side_by_side)",
            "load_train_split_s": "<= 0.3",
            "evaluate_all_s": "<= 1.5",
            "train_epoch_s": "<= 1.0 (load + 1 epoch + validation; under load <= 2x: train_speed)",
            "greis_read_us_per_fix": "<= nmea_read_us_per_fix",
            "navigate_window_latency_us": "p99 < 200000 (the 0.2 s window period: real time)",
            "navigate_peak_memory_mb": "the same on r (680 s) as on g (43 s)",
        },
    }
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        data = Path(args.data) if args.data else None
        csv = data / "dataset/raw_data/imu_csv/raw_imu_g_4.csv" if data else None
        if csv is None or not csv.exists():
            import gzip

            csv = tmp / "raw_imu_g_4.csv"
            csv.write_bytes(gzip.decompress((sample / "raw_imu_g_4.csv.gz").read_bytes()))
        steal: dict[str, float | None] = {}
        results["host_steal_pct"] = steal

        def section(name: str, fn, *a, **kw):  # fn's result, its steal share recorded
            before = cpu_ticks()
            out = fn(*a, **kw)
            steal[name] = steal_pct(before, cpu_ticks())
            return out

        results.update(section("ingest", bench_ingest, csv, sample / "rtk_g.nmea.gz", tmp))
        results.update(section("sync", bench_sync, sample, tmp))
        results.update(section("greis", bench_greis, sample, tmp))
        if args.only in ("", "data") and data and data.exists():
            results["dataset_side_by_side"] = section(
                "dataset_side_by_side",
                bench_dataset_side_by_side,
                tmp,
                data.resolve(),
                repeat=args.rounds,
            )
        if args.only in ("", "data"):
            results["growth"] = section("growth", bench_growth, csv, sample / "rtk_g.nmea.gz", tmp)
        if args.only == "" and data and data.exists():
            results.update(section("import", bench_import, data, tmp))
            results.update(section("dataset_train_evaluate", bench_dataset, tmp, data.resolve()))
            results.update(section("navigate", bench_navigate, data, tmp))
            results.update(section("ray", bench_ray, data.resolve(), tmp))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
