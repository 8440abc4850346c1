"""A fleet of synced recordings made from the published ones, for measuring scale-out.

Each fleet recording is one published trajectory (``b`` ... ``r`` with IMU
files) changed in three ways that keep it physically consistent:

* **time-shifted**: the first ``shift_epochs`` RTK epochs (and their 12 IMU
  samples each) are cut, and the time base starts at ``t0_ns`` (one hour apart
  per recording) instead of 0;
* **rotated about gravity**: the NED track is turned by ``rotation_rad`` about
  the down axis (north toward east); body-frame IMU samples are unchanged by a
  yaw of the whole run (Earth rate and magnetometers are not used), so GT
  distances are unchanged and GT headings move by the rotation;
* **IMUs mixed**: a random subset (2 or more) of the plate's IMUs, in random
  order, renumbered ``1 .. k`` (every IMU of the plate saw the same motion).

Written in the synced contract (the published import's: ``/imu/<ID>`` and
``/rtk/ned``, 12 samples per epoch) with the project's writer, plus a ``fleet``
metadata record naming the base trajectory and the three changes. Deterministic:
the same (seed, n) gives the same specs and the same bytes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from morpinet_data.errors import MorpinetError
from morpinet_data.scale.engine import Engine, Job, is_uri, join_uri, run_job

__all__ = ["FleetSpec", "generate_fleet", "plan_fleet", "write_fleet_recording"]

HOUR_NS = 3_600_000_000_000


@dataclass(frozen=True)
class FleetSpec:
    """How one fleet recording is made from a published trajectory.

    Attributes:
        name: ``fleet_0000`` ...
        base: the published trajectory (``g``).
        shift_epochs: RTK epochs cut from the start (0.1 s each).
        rotation_rad: heading rotation about the down axis, north toward east.
        imus: (new id, published id) pairs.
        t0_ns: time of the first epoch on the fleet's time base.
    """

    name: str
    base: str
    shift_epochs: int
    rotation_rad: float
    imus: tuple[tuple[str, str], ...]
    t0_ns: int


def _bases(root: Path) -> dict[str, list[str]]:
    """Published trajectory -> its IMU ids (those with IMU files; no gain crops)."""
    from morpinet_data.ingest import list_trajectories, load_published

    out = {}
    for n in list_trajectories(root):
        if "/" in n:
            continue  # gain crops: one IMU, short
        try:
            out[n] = list(load_published(root, n, check_values=False).imu)
        except MorpinetError:
            continue  # e.g. trajectory a: no IMU files in the public copy
    return out


def plan_fleet(root: Path, n: int, seed: int = 0) -> list[FleetSpec]:
    """``n`` fleet specs over the published trajectories of ``root`` (round-robin)."""
    bases = _bases(root)
    if not bases:
        raise MorpinetError("no published trajectory with IMU files", path=root)
    names = list(bases)
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(n):
        base = names[i % len(names)]
        have = bases[base]
        k = int(rng.integers(min(2, len(have)), len(have) + 1))
        ids = [have[j] for j in rng.permutation(len(have))[:k]]
        specs.append(
            FleetSpec(
                name=f"fleet_{i:04d}",
                base=base,
                shift_epochs=int(rng.integers(0, 50)),
                rotation_rad=round(float(rng.uniform(0, 2 * np.pi)), 6),
                imus=tuple((str(j + 1), src) for j, src in enumerate(ids)),
                t0_ns=i * HOUR_NS,
            )
        )
    return specs


def write_fleet_recording(args: tuple[FleetSpec, str], paths: Mapping[str, Path]) -> dict[str, Any]:
    """Write one fleet recording to ``paths["mcap"]`` (an engine :class:`Job` stage)."""
    from morpinet_data.ingest import load_published
    from morpinet_data.ingest.published import SAMPLES_PER_EPOCH
    from morpinet_data.mcap.contract import MCAP_ZSTD_LEVEL
    from morpinet_data.mcap.contract import recording_meta as _recording_meta
    from morpinet_data.mcap.synced import synced_channels as _synced_channels
    from morpinet_data.mcap.writer import write_mcap

    spec, root = args
    traj = load_published(Path(root), spec.base)
    s = spec.shift_epochs
    ned = traj.ned_m[s:] - traj.ned_m[s]
    c, sn = np.cos(spec.rotation_rad), np.sin(spec.rotation_rad)
    rotated = np.column_stack(
        [c * ned[:, 0] - sn * ned[:, 1], sn * ned[:, 0] + c * ned[:, 1], ned[:, 2]]
    )
    epoch_ns = spec.t0_ns + np.arange(rotated.shape[0], dtype=np.int64) * 100_000_000
    imus = {}
    for new_id, src in spec.imus:
        a = traj.imu[src][SAMPLES_PER_EPOCH * s :]
        imus[new_id] = (
            np.arange(SAMPLES_PER_EPOCH * s, traj.imu[src].shape[0], dtype=np.int64),
            np.column_stack([a[:, :3], np.deg2rad(a[:, 3:])]),
        )
    channels = _synced_channels(imus, epoch_ns, rotated, "unknown")
    meta = _recording_meta(
        spec.name,
        "synced",
        [i for i, _ in spec.imus],
        [],
        units={"accel": "m/s^2", "gyro": "rad/s", "ned": "m", "time": "ns"},
        frames={"imu": "body: x forward, y right, z down", "rtk": "local NED (north, east, down)"},
        time_base="fleet: t0_ns at the first epoch, 100 ms per epoch, 12 IMU samples each",
        ned_origin={"kind": "first epoch of the shifted track", "epoch": 0},
        source="morpinet_data.synth.fleet (a published trajectory time-shifted, rotated, IMUs mixed)",
        trajectory=spec.base,
    )
    fleet = {k: json.dumps(v) if not isinstance(v, str) else v for k, v in asdict(spec).items()}
    write_mcap(
        paths["mcap"],
        channels,
        [("recording", meta), ("fleet", fleet)],
        zstd_level=MCAP_ZSTD_LEVEL,
    )
    return {
        "name": spec.name,
        "base": spec.base,
        "imus": len(spec.imus),
        "epochs": int(rotated.shape[0]),
        "bytes": paths["mcap"].stat().st_size,
    }


def generate_fleet(
    root: Path, out: str | Path, n: int, seed: int = 0, engine: Engine | None = None
) -> list[dict[str, Any]]:
    """Write ``n`` fleet recordings as ``out/<name>.mcap`` (a folder or URI) on ``engine``.

    Returns one summary per recording (name, base, IMUs, epochs, bytes).
    """
    base = str(out) if is_uri(out) else str(Path(out).absolute())
    jobs = [
        Job(
            args=(s, str(Path(root).absolute())), outputs={"mcap": join_uri(base, f"{s.name}.mcap")}
        )
        for s in plan_fleet(Path(root), n, seed)
    ]
    return (engine or Engine()).map(partial(run_job, write_fleet_recording), jobs)
