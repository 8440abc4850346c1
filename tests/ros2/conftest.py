"""Fixtures of the ROS 2 tests: bags made from the embedded sample (trajectory g) with
``morpinet_data.synth.bags``, and the CSV path's chain to compare them with. Module- and
session-scoped: each bag and each chain is built once."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("rosbags")

from bagtools import SAMPLE, Chain, run_chain

from morpinet_data import api
from morpinet_data.ingest.dot_csv import DotExport, read_dot_csv
from morpinet_data.ingest.rtk import RtkFixes, read_rtk_log
from morpinet_data.synth.bags import write_recording_bag


@pytest.fixture(scope="session")
def sample_inputs() -> tuple[dict[str, DotExport], RtkFixes]:
    exports = {i: read_dot_csv(SAMPLE / f"raw_imu_g_{i}.csv.gz", imu_id=i) for i in ("4", "5")}
    return exports, read_rtk_log(SAMPLE / "rtk_g.nmea.gz")


@pytest.fixture(scope="session")
def bag_factory(tmp_path_factory: pytest.TempPathFactory, sample_inputs):  # type: ignore[no-untyped-def]
    made: dict[tuple[float, float, str], Path] = {}

    def make(imu_hz: float = 120.0, gnss_hz: float = 10.0, storage: str = "mcap") -> Path:
        key = (imu_hz, gnss_hz, storage)
        if key not in made:
            out = tmp_path_factory.mktemp("bags") / f"g_{imu_hz:g}_{gnss_hz:g}_{storage}"
            made[key] = write_recording_bag(out, *sample_inputs, imu_hz, gnss_hz, storage)
        return made[key]

    return make


@pytest.fixture(scope="session")
def csv_chain(tmp_path_factory: pytest.TempPathFactory) -> Chain:
    def ingest(raw: Path) -> None:
        api.ingest(
            [SAMPLE / "raw_imu_g_4.csv.gz", ("5", SAMPLE / "raw_imu_g_5.csv.gz")],
            SAMPLE / "rtk_g.nmea.gz",
            raw,
            recording="g",
        )

    return run_chain(tmp_path_factory.mktemp("csv"), ingest)


@pytest.fixture(scope="session")
def bag_chain(tmp_path_factory: pytest.TempPathFactory, bag_factory):  # type: ignore[no-untyped-def]
    chains: dict[tuple[float, float], Chain] = {}

    def chain(imu_hz: float = 120.0, gnss_hz: float = 10.0) -> Chain:
        if (imu_hz, gnss_hz) not in chains:
            bag = bag_factory(imu_hz, gnss_hz)
            chains[imu_hz, gnss_hz] = run_chain(
                tmp_path_factory.mktemp("bagchain"),
                lambda raw: api.ingest_bag(bag, raw, recording="g"),
            )
        return chains[imu_hz, gnss_hz]

    return chain


@pytest.fixture(scope="session")
def short_bag(tmp_path_factory: pytest.TempPathFactory, sample_inputs):  # type: ignore[no-untyped-def]
    """The first 20 s of trajectory g (IMUs 4 and 5, NavSatFix), for what needs a bag, not
    the trajectory: ``{"mcap": folder, "sqlite3": folder}``."""
    root = tmp_path_factory.mktemp("short")
    return {
        s: write_recording_bag(root / s, *sample_inputs, storage=s, span_s=20.0)
        for s in ("mcap", "sqlite3")
    }
