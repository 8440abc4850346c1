"""The ingest verbs: ``ingest`` (DOT exports + an RTK log, or a ROS 2 bag, to a raw
MCAP) and ``import-published`` (published trajectories to synced MCAPs)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from morpinet_data.cli.boundary import guard
from morpinet_data.cli.common import (
    EngineOpt,
    Reporter,
    jobs_option,
    note,
    parse_pairs,
    print_line,
    warn,
)

if TYPE_CHECKING:
    from morpinet_data.api import IngestResult

__all__ = ["import_published", "ingest"]

ImuOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--imu",
        help="A Movella DOT CSV export (.csv or .csv.gz), as [ID=]PATH. The IMU id is ID, "
        "else the file stem's trailing _<n> (raw_imu_g_4.csv -> 4). Repeat for each sensor. "
        "With --bag: ID=TOPIC, a sensor_msgs/msg/Imu topic (default: every Imu topic).",
    ),
]
RtkOpt = Annotated[
    Path | None,
    typer.Option(
        "--rtk",
        help="The RTK receiver's log: NMEA 0183 (GGA + RMC/ZDA), RTKLIB .pos or Javad GREIS "
        "(.jps); gzip is read too.",
    ),
]
BagOpt = Annotated[
    Path | None,
    typer.Option(
        "--bag",
        help="A ROS 2 recording instead of --imu files and --rtk: a rosbag2 folder "
        "(metadata.yaml + .mcap or .db3) or a bare .mcap/.db3. Needs the ros extra.",
    ),
]
GnssOpt = Annotated[
    str | None,
    typer.Option(
        "--gnss",
        help="With --bag: the sensor_msgs/msg/NavSatFix or nmea_msgs/msg/Sentence topic "
        "(default: the one there is).",
    ),
]
MountOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--mount",
        help="With --bag: ID=MOUNT, how an IMU is mounted: flu (REP-103, the default), frd, "
        "upside-down, rpy:R,P,Y (degrees) or xyzw:X,Y,Z,W (the IMU frame in base_link).",
    ),
]
MinImuRateOpt = Annotated[
    float | None,
    typer.Option(
        "--min-imu-rate",
        help="With --bag: the IMU rate floor in Hz (default 60, what D-Net's 24-sample "
        "window needs); lower it only for a raw MCAP to sync or inspect.",
    ),
]
RecordingOpt = Annotated[
    str | None,
    typer.Option(
        "--recording",
        help="Recording name stored in metadata; default: the output file's stem.",
    ),
]
DateOpt = Annotated[
    str | None,
    typer.Option(
        "--date", help="UTC date YYYY-MM-DD for NMEA logs with GGA but no RMC/ZDA sentence."
    ),
]


def _parse_imu(spec: str) -> tuple[str | None, Path]:
    m = re.fullmatch(r"([A-Za-z0-9]+)=(.+)", spec)
    if m and not Path(spec).exists():
        return m.group(1), Path(m.group(2))
    return None, Path(spec)


def _check_sources(
    imu: list[str] | None,
    rtk: Path | None,
    bag: Path | None,
    gnss: str | None,
    mount: list[str] | None,
    min_imu_rate: float | None,
) -> None:
    """Usage errors for a bad mix of the DOT options (``--imu`` files, ``--rtk``) and the
    bag options (``--bag``, ``--imu`` topics, ``--gnss``, ``--mount``, ``--min-imu-rate``)."""
    if bag is None:
        if not imu or rtk is None:
            raise typer.BadParameter("give --imu files and --rtk, or --bag", param_hint="--imu")
        for name, given in (("--gnss", gnss), ("--mount", mount), ("--min-imu-rate", min_imu_rate)):
            if given:
                raise typer.BadParameter(f"{name} is for --bag", param_hint=name)
    elif rtk is not None:
        raise typer.BadParameter(
            "--rtk is for DOT exports; a bag's GNSS is --gnss TOPIC", param_hint="--rtk"
        )
    else:
        for spec in imu or []:
            value = spec.split("=", 1)[-1]
            if value.lower().endswith((".csv", ".csv.gz")) or Path(value).is_file():
                raise typer.BadParameter(
                    f"{spec!r}: with --bag, --imu names a topic (ID=TOPIC, e.g. "
                    "4=/imu/4/data); DOT exports are ingested without --bag",
                    param_hint="--imu",
                )


def _print_ingested(res: IngestResult) -> None:
    """One summary line per IMU and one for the GNSS, each file's warnings, the MCAP's path."""
    for e in res.exports:
        r = e.report
        extra = f", {len(r.gaps)} gap(s)" if r.gaps else ""
        ros = getattr(r, "ros", None)
        if isinstance(ros, dict):
            lag = ros["log_minus_header_ns"]
            note(
                f"imu {e.imu_id}: {ros['topic']} {r.rows_read} messages at {ros['rate_hz']:.3f} Hz "
                f"-> {r.rows_kept} samples ({ros['resampling']['method'].split(':')[0]}){extra}; "
                f"sample time {ros['sample_time']}, log - header {lag['min'] / 1e6:.3f} / "
                f"{lag['median'] / 1e6:.3f} / {lag['max'] / 1e6:.3f} ms (min / median / max)"
            )
        else:
            note(
                f"imu {e.imu_id}: {r.rows_kept} samples kept of {r.rows_read} rows "
                f"({r.dropped_startup_zero} start-up, {r.dropped_truncated_final} truncated{extra})"
            )
        for w in r.warnings:
            warn(f"{e.path}: {w}")
    ros = getattr(res.fixes.report, "ros", None)
    if isinstance(ros, dict) and "status_counts" in ros:
        note(
            f"gnss: {ros['topic']} {ros['messages']} fixes at {ros['rate_hz']:.3f} Hz -> "
            f"{res.fixes.report.epochs} epochs ({ros['interpolated_epochs']} interpolated), "
            f"{ros['dropped_no_fix']} without a fix dropped"
        )
    else:
        note(f"rtk: {res.fixes.report.epochs} epochs ({res.fixes.time_source})")
    for w in res.fixes.report.warnings:
        warn(f"{res.fixes.path}: {w}")
    print_line(res.out)


def ingest(
    out_path: Annotated[Path, typer.Option("--out", help="The raw MCAP to write (.mcap).")],
    imu: ImuOpt = None,
    rtk: RtkOpt = None,
    bag: BagOpt = None,
    gnss: GnssOpt = None,
    mount: MountOpt = None,
    min_imu_rate: MinImuRateOpt = None,
    recording: RecordingOpt = None,
    date: DateOpt = None,
) -> None:
    """Read raw DOT exports and an RTK log, or a ROS 2 bag, into one raw MCAP (device
    clocks, sensor frame)."""
    from morpinet_data import api

    _check_sources(imu, rtk, bag, gnss, mount, min_imu_rate)
    with guard(), Reporter("ingest") as progress:
        if bag is not None:
            res = api.ingest_bag(
                bag,
                out_path,
                imu=parse_pairs(imu, "--imu") or None,
                gnss=gnss,
                mounts=parse_pairs(mount, "--mount") or None,
                recording=recording,
                date=date,
                progress=progress,
                min_imu_hz=min_imu_rate,
            )
        else:
            assert rtk is not None  # checked above
            res = api.ingest(
                [_parse_imu(s) for s in imu or []],
                rtk,
                out_path,
                recording,
                date,
                progress=progress,
            )
    _print_ingested(res)


def import_published(
    root: Annotated[
        Path,
        typer.Option("--root", help="The public MoRPINet dataset (folder with dataset/syncdata)."),
    ],
    recording: Annotated[
        list[str],
        typer.Option(
            "--recording",
            help="Trajectory letter (e.g. g) or a gain crop (morpi_train/j). "
            "Repeat for several (then use --out-dir).",
        ),
    ],
    out_path: Annotated[
        Path | None,
        typer.Option("--out", help="The synced MCAP to write (.mcap), for one recording."),
    ] = None,
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out-dir",
            help="Write <recording>.mcap here for each recording (morpi_train/j -> "
            "morpi_train_j.mcap), skipping those newer than their arrays.",
        ),
    ] = None,
    jobs: Annotated[
        int, jobs_option("Worker threads with --out-dir (the import runs without the GIL).")
    ] = 1,
    engine: EngineOpt = "local",
) -> None:
    """Import published trajectories (all their IMUs) straight into the synced contract."""
    from morpinet_data import api

    with guard(), Reporter("import") as progress:
        res = api.import_published(
            root,
            recording,
            out=out_path,
            out_dir=out_dir,
            jobs=jobs,
            progress=progress,
            engine=engine,
        )
    skipped = len(res.skipped)
    note(
        f"imported {len(res.imported)} trajectory(ies)"
        + (f", {skipped} up to date" if skipped else "")
    )
    for t in res.targets:
        print_line(t)
