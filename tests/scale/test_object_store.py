"""Object stores for real: an S3-compatible server on loopback, through pyarrow.fs.

moto's standalone server listens on 127.0.0.1 (a free port) for the session; the
credentials and the endpoint come only from the environment (``AWS_ACCESS_KEY_ID``,
``AWS_SECRET_ACCESS_KEY``, ``AWS_ENDPOINT_URL``), as pyarrow.fs and polars read them.
``ingest-sync`` reads the sample from ``s3://`` and writes ``raw/``, ``synced/`` and
``sync/`` there; the objects are read back and compared with a local build of the same
manifest. The dataset built from the synced MCAP is put on the store and read back
with pyarrow, polars and Hugging Face datasets.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from scalefiles import REPO, SAMPLE, run_cli, tree

pytest.importorskip("moto")

_ENV = {
    "AWS_ACCESS_KEY_ID": "testing",
    "AWS_SECRET_ACCESS_KEY": "testing",
    "AWS_DEFAULT_REGION": "us-east-1",
    "AWS_REGION": "us-east-1",
    "AWS_EC2_METADATA_DISABLED": "true",
    "AWS_ALLOW_HTTP": "true",  # polars' object_store: a plain-HTTP endpoint
}


@pytest.fixture(scope="session")
def s3_endpoint() -> Iterator[str]:
    """A moto S3 server on 127.0.0.1 with buckets ``fleet``; the AWS variables point at it."""
    from moto.server import ThreadedMotoServer
    from pyarrow import fs

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    assert host == "127.0.0.1"
    url = f"http://127.0.0.1:{port}"
    saved = {k: os.environ.get(k) for k in [*_ENV, "AWS_ENDPOINT_URL", "AWS_PROFILE"]}
    os.environ.update(_ENV, AWS_ENDPOINT_URL=url)
    os.environ.pop("AWS_PROFILE", None)
    try:
        fs.S3FileSystem(endpoint_override=url, allow_bucket_creation=True).create_dir("fleet")
        yield url
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        server.stop()


def _s3() -> Any:
    from pyarrow import fs

    return fs.FileSystem.from_uri("s3://fleet")[0]  # endpoint and keys from the environment


def _put(local: Path, key: str) -> None:
    with open(local, "rb") as src, _s3().open_output_stream(key) as dst:
        shutil.copyfileobj(src, dst)


def _get(key: str) -> bytes:
    with _s3().open_input_stream(key) as f:
        return bytes(f.read())


def _objects(prefix: str) -> dict[str, str]:
    """Every object under ``prefix`` -> the sha256 of its bytes, read back."""
    from pyarrow import fs

    infos = _s3().get_file_info(fs.FileSelector(prefix, recursive=True))
    return {
        i.path[len(prefix) + 1 :]: hashlib.sha256(_get(i.path)).hexdigest()
        for i in infos
        if i.type == fs.FileType.File
    }


def _manifest(path: Path, imu4: str, imu5: str, rtk: str) -> Path:
    path.write_text(
        f"recordings:\n  - name: g\n    imu: {{4: {imu4}, 5: {imu5}}}\n    rtk: {rtk}\n"
    )
    return path


def test_ingest_sync_from_and_to_s3_matches_a_local_build(s3_endpoint: str, tmp_path: Path) -> None:
    """The sample on the store, ``ingest-sync`` to the store and to a folder: the same raw
    MCAP and sync report byte for byte (provenance names the URIs, not the task's scratch
    copies: before, each run recorded its own temporary folder), the same synced MCAP but
    for where it says its raw MCAP lies (the store or the folder)."""
    from morpinet_data.mcap.raw import read_raw
    from morpinet_data.mcap.synced import read_synced

    names = ("raw_imu_g_4.csv.gz", "raw_imu_g_5.csv.gz", "rtk_g.nmea.gz")
    for n in names:
        _put(SAMPLE / n, f"fleet/in/{n}")
    m = _manifest(tmp_path / "m.yaml", *(f"s3://fleet/in/{n}" for n in names))
    r = run_cli("ingest-sync", m, "--out-dir", "s3://fleet/out")
    assert r.exit_code == 0, r.stderr
    again = run_cli("ingest-sync", m, "--out-dir", "s3://fleet/out")  # the stamp matches
    assert again.exit_code == 0 and "g: up to date" in again.stderr, again.stderr
    r = run_cli("ingest-sync", m, "--out-dir", tmp_path / "local")
    assert r.exit_code == 0, r.stderr
    local = tree(tmp_path / "local")
    remote = _objects("fleet/out")
    assert (
        sorted(remote)
        == ["done/g.json", "raw/g.mcap", "sync/g.json", "synced/g.mcap"]
        == sorted(local)
    )
    assert remote["raw/g.mcap"] == local["raw/g.mcap"]
    assert remote["sync/g.json"] == local["sync/g.json"]
    stamps = [
        json.loads(_get("fleet/out/done/g.json")),
        json.loads((tmp_path / "local" / "done" / "g.json").read_text()),
    ]
    assert stamps[0]["key"] == stamps[1]["key"]  # the same inputs' content, the same key
    (tmp_path / "back").mkdir()
    for key in remote:
        (tmp_path / "back" / key.replace("/", "_")).write_bytes(_get(f"fleet/out/{key}"))
    raw = read_raw(tmp_path / "back" / "raw_g.mcap")
    sources = json.loads(raw.metadata["recording"]["source_files"])
    assert [s["path"] for s in sources] == [f"s3://fleet/in/{n}" for n in names]
    ours, ref = (
        read_synced(tmp_path / "back" / "synced_g.mcap"),
        read_synced(tmp_path / "local" / "synced" / "g.mcap"),
    )
    assert (ours.epoch_ns == ref.epoch_ns).all() and (ours.ned_m == ref.ned_m).all()
    assert (
        all((ours.imu[i] == ref.imu[i]).all() for i in ref.imu)
        and ours.imu.keys() == ref.imu.keys()
    )
    mine, theirs = dict(ours.metadata["recording"]), dict(ref.metadata["recording"])
    raw_of = [json.loads(d.pop("source_files"))[0] for d in (mine, theirs)]
    assert raw_of[0]["path"] == "s3://fleet/out/raw/g.mcap"
    assert raw_of[1]["path"] == str(tmp_path / "local" / "raw" / "g.mcap")
    assert {k: v for k, v in raw_of[0].items() if k != "path"} == {
        k: v for k, v in raw_of[1].items() if k != "path"
    }
    assert mine == theirs
    assert {k: v for k, v in ours.metadata.items() if k != "recording"} == {
        k: v for k, v in ref.metadata.items() if k != "recording"
    }


def test_a_remote_output_that_is_an_input_is_refused(s3_endpoint: str, tmp_path: Path) -> None:
    """An object-store output named like an input (written another way): one line, no
    object written."""
    _put(SAMPLE / "rtk_g.nmea.gz", "fleet/same/sync/g.json")
    m = _manifest(
        tmp_path / "m.yaml",
        str(SAMPLE / "raw_imu_g_4.csv.gz"),
        str(SAMPLE / "raw_imu_g_5.csv.gz"),
        "s3://fleet/same//sync/./g.json",
    )
    r = run_cli("ingest-sync", m, "--out-dir", "s3://fleet/same")
    assert r.exit_code == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        "error: s3://fleet/same/sync/g.json: g's report is the same file as g's rtk "
        "s3://fleet/same//sync/./g.json; an output never replaces an input of the same run: "
        "expected a new name"
    ]
    assert list(_objects("fleet/same")) == ["sync/g.json"]


def test_the_parquet_dataset_reads_back_from_s3(
    s3_endpoint: str, tmp_path: Path, sample_mcaps: tuple[Path, Path]
) -> None:
    """The sample's dataset folder put on the store object by object, read back: every
    file's sha256 equal to the local build; pyarrow.dataset, polars and Hugging Face
    datasets (fsspec over pyarrow's S3 client) read the windows equal to the local files."""
    import polars as pl
    import pyarrow.dataset as pads
    from fsspec.implementations.arrow import ArrowFSWrapper
    from pyarrow import fs

    datasets = pytest.importorskip("datasets")
    (tmp_path / "pipelines").mkdir()
    text = (REPO / "pipelines" / "sample.yaml").read_text()
    pipe = tmp_path / "pipelines" / "sample.yaml"
    pipe.write_text(text.replace("data/sample/", f"{SAMPLE}/"))
    (tmp_path / "build" / "mcap" / "synced").mkdir(parents=True)
    shutil.copy(sample_mcaps[1], tmp_path / "build" / "mcap" / "synced" / "g.mcap")
    ds = tmp_path / "ds"
    r = run_cli("windows", pipe, "--build", tmp_path / "build", "--out", ds)
    assert r.exit_code == 0, r.stderr
    fs.copy_files(str(ds), "fleet/ds", destination_filesystem=_s3())
    local = tree(ds)
    assert _objects("fleet/ds") == local and "windows/g.parquet" in local
    want = pl.read_parquet(ds / "windows" / "g.parquet")
    table = pads.dataset("fleet/ds/windows", filesystem=_s3(), format="parquet").to_table()
    assert pl.from_arrow(table).equals(want)
    assert pl.read_parquet("s3://fleet/ds/windows/g.parquet").equals(want)  # object_store, env

    class ArrowS3(ArrowFSWrapper):  # type: ignore[misc]
        protocol = "s3"

        def __init__(self, **kwargs: Any) -> None:
            super().__init__(_s3(), **kwargs)

    import fsspec

    fsspec.register_implementation("s3", ArrowS3, clobber=True)
    try:
        hf = datasets.load_dataset(
            "parquet",
            data_files={"test": "s3://fleet/ds/windows/g.parquet"},
            cache_dir=str(tmp_path / "hf"),
        )
    finally:
        sys.modules["fsspec.registry"]._registry.pop("s3", None)  # back to fsspec's own
    assert hf["test"].num_rows == want.height
    assert pl.from_arrow(hf["test"].data.table).equals(want)
