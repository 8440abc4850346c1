"""Scale-out figures of the Ray engine over a fleet of recordings (run by ``make bench``).

A fleet of ``--fleet`` synced recordings (default 200) is generated from the
public dataset (:mod:`morpinet_data.synth.fleet`: time-shifted, rotated about
gravity, IMUs mixed), then the windows stage (the same per-recording function
``windows`` runs) is mapped over it:

* ``ray.workers_<n>``: a fresh local Ray of ``n`` CPUs, one task per recording:
  wall seconds, recordings/s and input MB/s (synced MCAP bytes), per worker too;
  the mean in-task wall and CPU seconds; peak RSS per worker process (MB, ``ru_maxrss``).
* ``local.jobs_<n>``: the local process pool on the same fleet, for comparison.
* ``ray.task_overhead_ms``: a no-op task's cost, from 400 tasks on 2 workers
  (throughput) and one-by-one round trips (latency); ``ray.init_s``: starting
  a local Ray.

CPU seconds (``time.process_time`` in the task) are given beside wall seconds: on
a shared machine they are the figure that carries over to dedicated cores.
Every figure is one run (this is minutes of work); the machine's load is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from morpinet_data.dataset.pipeline import Recording, load_pipeline  # noqa: E402
from morpinet_data.dataset.windows import _one_recording  # noqa: E402
from morpinet_data.scale.engine import Engine  # noqa: E402
from morpinet_data.synth.fleet import generate_fleet  # noqa: E402


def _timed(job: tuple[Any, ...]) -> dict[str, Any]:
    """The windows stage on one recording, with its time, process and peak RSS."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = _one_recording(job)  # type: ignore[arg-type]
    return {
        "name": res["name"],
        "seconds": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "pid": os.getpid(),
        "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _noop(_: int) -> dict[str, Any]:
    return {
        "pid": os.getpid(),
        "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _ingest_sync_cost(tmp: Path) -> dict[str, float]:
    """One raw recording (the sample: g, 2 IMUs, 175 s) through ingest + sync, in-process."""
    from morpinet_data.mcap.raw import read_raw
    from morpinet_data.scale.engine import Job, run_job
    from morpinet_data.scale.manifest import ManifestRecording, ingest_sync_stage

    sample = REPO / "data" / "sample"
    rec = ManifestRecording(
        "g",
        {i: str(sample / f"raw_imu_g_{i}.csv.gz") for i in ("4", "5")},
        str(sample / "rtk_g.nmea.gz"),
    )
    outs = {k: str(tmp / "is" / f"g.{k}") for k in ("raw", "synced", "report", "stamp")}
    job = Job(rec, {**{f"imu:{i}": p for i, p in rec.imu.items()}, "rtk": rec.rtk}, outs)
    best = cpu = float("inf")
    for _ in range(2):
        t0, c0 = time.perf_counter(), time.process_time()
        run_job(ingest_sync_stage, job)
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    raw = read_raw(Path(outs["raw"]))
    imu_s = sum((v.device_time_ns[-1] - v.device_time_ns[0]) / 1e9 for v in raw.imus.values())
    return {
        "seconds": round(best, 2),
        "cpu_s": round(cpu, 2),
        "imu_streams": len(raw.imus),
        "recording_s": round(float(imu_s) / len(raw.imus), 1),
        "cpu_s_per_imu_hour": round(cpu / float(imu_s) * 3600, 1),
    }


def _figures(wall: float, tasks: list[dict[str, Any]], mb: float, n: int) -> dict[str, Any]:
    peaks: dict[int, float] = {}
    for t in tasks:
        peaks[t["pid"]] = max(peaks.get(t["pid"], 0.0), t["maxrss_mb"])
    return {
        "wall_s": round(wall, 2),
        "recordings_per_s": round(len(tasks) / wall, 2),
        "recordings_per_s_per_worker": round(len(tasks) / wall / n, 2),
        "input_mb_per_s": round(mb / wall, 1),
        "input_mb_per_s_per_worker": round(mb / wall / n, 1),
        "mean_task_s": round(sum(t["seconds"] for t in tasks) / len(tasks), 3),
        "mean_task_cpu_s": round(sum(t["cpu_s"] for t in tasks) / len(tasks), 3),
        "worker_processes": len(peaks),
        "peak_rss_mb_per_worker": round(max(peaks.values()), 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", type=Path, required=True, help="public MoRPINet dataset root")
    ap.add_argument("--fleet", type=int, default=200, help="fleet recordings to generate")
    ap.add_argument("--out", type=Path, default=REPO / "build" / "bench" / "ray.json")
    args = ap.parse_args()
    import ray

    pipe = load_pipeline(REPO / "pipelines" / "paper.yaml", args.data)
    out: dict[str, Any] = {
        "fleet_recordings": args.fleet,
        "stage": "windows (paper settings, train split: stride 1, cleaned)",
        "load_average_at_start": os.getloadavg(),
    }
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        out["ingest_sync_sample"] = _ingest_sync_cost(tmp)
        t0 = time.perf_counter()
        fleet = generate_fleet(
            args.data, tmp / "fleet", args.fleet, seed=0, engine=Engine("local", 2)
        )
        out["fleet_generate_s_2_jobs"] = round(time.perf_counter() - t0, 1)
        mb = sum(f["bytes"] for f in fleet) / 1e6
        out["fleet_mb"] = round(mb, 1)
        out["fleet_recording_hours"] = round(sum(f["epochs"] for f in fleet) / 36_000, 2)

        def jobs(tag: str) -> list[tuple[Any, ...]]:
            d = tmp / tag
            d.mkdir()
            return [
                (
                    Recording(f["name"], "published", "train"),
                    str(tmp / "fleet" / f"{f['name']}.mcap"),
                    str(d / f"{f['name']}.parquet"),
                    pipe,
                    None,  # no import: the fleet's MCAPs are there
                )
                for f in fleet
            ]

        out["local"] = {}
        for n in (1, 2):
            js = jobs(f"local{n}")
            t0 = time.perf_counter()
            tasks = Engine("local", n).map(_timed, js)
            out["local"][f"jobs_{n}"] = _figures(time.perf_counter() - t0, tasks, mb, n)
        out["ray"] = {"version": ray.__version__}
        for n in (1, 2):
            t0 = time.perf_counter()
            ray.init(
                num_cpus=n,
                include_dashboard=False,
                log_to_driver=False,
                object_store_memory=256 * 2**20,
                configure_logging=False,
            )
            out["ray"][f"init_s_{n}_cpus"] = round(time.perf_counter() - t0, 2)
            eng = Engine("ray", n)
            noops = eng.map(_noop, list(range(20)))  # start the workers
            if n == 2:  # a no-op task's cost, on warm idle workers
                t0 = time.perf_counter()
                noops = eng.map(_noop, list(range(400)))
                out["ray"]["task_overhead_ms_throughput"] = round(
                    (time.perf_counter() - t0) / 400 * 1e3, 2
                )
                t0 = time.perf_counter()
                for i in range(50):
                    eng.map(_noop, [i])
                out["ray"]["task_overhead_ms_round_trip"] = round(
                    (time.perf_counter() - t0) / 50 * 1e3, 2
                )
            out["ray"][f"idle_worker_rss_mb_{n}"] = round(max(t["maxrss_mb"] for t in noops), 1)
            js = jobs(f"ray{n}")
            t0 = time.perf_counter()
            tasks = eng.map(_timed, js)
            out["ray"][f"workers_{n}"] = _figures(time.perf_counter() - t0, tasks, mb, n)
            ray.shutdown()
    out["load_average_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
