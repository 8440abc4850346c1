"""The Ray engine (scale extra): a local Ray with 2 CPUs, small real inputs.

Synced MCAPs are imported into tmp_path from the public dataset with the
project's writer (write_published_mcap); the raw recording is the embedded
sample (data/sample: raw g, IMUs 4 and 5, RTK log rebuilt from the published
track). Skipped when ray is not installed; CI installs the scale extra.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.dataset as pads
import pytest
import yaml
from mcap.reader import make_reader

ray = pytest.importorskip("ray")
DecoderFactory = pytest.importorskip("mcap_ros2.decoder").DecoderFactory

from morpinet_data.dataset.handoff import write_published_mcap  # noqa: E402
from morpinet_data.dataset.pipeline import load_pipeline  # noqa: E402
from morpinet_data.dataset.windows import WINDOW_SCHEMA, build_dataset  # noqa: E402
from morpinet_data.ingest.published import load_published  # noqa: E402
from morpinet_data.mcap.contract import SCHEMA_SYNCED_IMU  # noqa: E402
from morpinet_data.mcap.synced import SYNCED_IMU_CHANNELS, decode_synced_imu, read_synced  # noqa: E402
from morpinet_data.scale.engine import Engine  # noqa: E402

RAY2 = Engine("ray", jobs=2)
# Short recordings (about 45 s each) keep Ray's tasks and training small.
RECS = [("g", "train"), ("e", "train"), ("d", "test"), ("b", "ins")]


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray of 2 CPUs for the module (a small object store)."""
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        object_store_memory=128 * 2**20,
        configure_logging=False,
    )
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def build(tmp_path_factory, data_root) -> Path:
    """A build folder with g, e (train; e is the validation recording), d (test), b (ins)."""
    b = tmp_path_factory.mktemp("ray_build")
    for name, _ in RECS:
        write_published_mcap(
            b / "mcap" / "synced" / "published" / f"{name}.mcap", load_published(data_root, name)
        )
    (b / "pipelines").mkdir()
    recs = [{"name": n, "source": "published", "split": s} for n, s in RECS]
    training = {"epochs": 2, "val_recordings": ["e"], "batch_size": 256}
    (b / "pipelines" / "t.yaml").write_text(
        yaml.safe_dump({"schema_version": 1, "name": "t", "recordings": recs, "training": training})
    )
    return b


def test_ray_read_mcap_gives_the_project_readers_imu_values(build):
    """ray.data.read_mcap on our synced MCAP: /imu/4 rows equal read_synced (m/s^2, rad/s, ns)."""
    path = build / "mcap" / "synced" / "published" / "g.mcap"
    ours = read_synced(path)
    ds = ray.data.read_mcap(str(path), topics={"/imu/4", "/rtk/ned"}, include_metadata=True)
    rows = ds.to_pandas()
    imu = rows[rows["topic"] == "/imu/4"].sort_values("log_time")
    assert len(imu) == ours.imu["4"].shape[0] == 12 * ours.epoch_ns.size
    # Ray decodes JSON only: the CDR IMU messages come as their bytes, 60 each, which
    # one numpy view (or mcap-ros2-support, as here) decodes.
    assert set(imu["message_encoding"]) == {"cdr"}
    imu_schemas = set(imu["schema_name"])
    assert imu_schemas == {SCHEMA_SYNCED_IMU}
    with open(path, "rb") as f:
        schemas = make_reader(f).get_summary().schemas.values()
    decode = DecoderFactory().decoder_for("cdr", next(s for s in schemas if s.name in imu_schemas))
    data = [decode(b) for b in imu["data"].tolist()]
    values = np.array([[getattr(d, c) for c in SYNCED_IMU_CHANNELS] for d in data])
    np.testing.assert_array_equal(values, ours.imu["4"])
    np.testing.assert_array_equal(imu["log_time"].to_numpy(), ours.imu_time_ns["4"])
    np.testing.assert_array_equal([d.packet_counter for d in data], ours.source_index["4"])
    # The project's decoder of those bytes, as a Ray batch transform (README).
    cols = (
        ds.filter(lambda r: r["topic"] == "/imu/4")
        .map_batches(
            lambda b: {"log_time": b["log_time"], **decode_synced_imu(list(b["data"]))},
            batch_format="numpy",
        )
        .to_pandas()
        .sort_values("log_time")
    )
    np.testing.assert_array_equal(cols[list(SYNCED_IMU_CHANNELS)].to_numpy(), ours.imu["4"])
    np.testing.assert_array_equal(cols["packet_counter"].to_numpy(), ours.source_index["4"])
    ned = rows[rows["topic"] == "/rtk/ned"].sort_values("log_time")
    np.testing.assert_array_equal(
        np.array([[d["north_m"], d["east_m"], d["down_m"]] for d in ned["data"]]), ours.ned_m
    )


def test_engine_ray_imports_and_windows_in_one_task(build, data_root, tmp_path):
    """windows --import-published on Ray: each task imports its recording, then windows it;
    the same MCAPs, Parquet files and dataset.json as the two stages done locally."""
    pipe = load_pipeline(build / "pipelines" / "t.yaml", data_root)
    ref = build_dataset(pipe, build, tmp_path / "ref", jobs=1)
    fused = tmp_path / "fused"
    card = build_dataset(pipe, fused, fused / "datasets" / "t", engine=RAY2, import_published=True)
    assert card == ref
    for name, _ in RECS:
        rel = Path("mcap") / "synced" / "published" / f"{name}.mcap"
        assert (fused / rel).read_bytes() == (build / rel).read_bytes(), name
        assert (fused / rel).with_suffix(".arrays").is_file()
    for f in sorted((tmp_path / "ref" / "windows").iterdir()):
        assert f.read_bytes() == (fused / "datasets" / "t" / "windows" / f.name).read_bytes()
    ours = (fused / "datasets" / "t" / "dataset.json").read_bytes()
    assert ours == (tmp_path / "ref" / "dataset.json").read_bytes()


def test_engine_ray_windows_equal_local_rows_and_bytes(build, data_root):
    """build_dataset on Ray (one task per recording) = local: the same rows, the same files."""
    pipe = load_pipeline(build / "pipelines" / "t.yaml", data_root)
    local = build_dataset(pipe, build, build / "datasets" / "local", jobs=1)
    on_ray = build_dataset(pipe, build, build / "datasets" / "ray", engine=RAY2)
    assert on_ray == local

    def table(name: str):
        t = pads.dataset(build / "datasets" / name / "windows", schema=WINDOW_SCHEMA).to_table()
        return t.sort_by(
            [("recording", "ascending"), ("imu", "ascending"), ("window", "ascending")]
        )

    a, b = table("local"), table("ray")
    assert a.num_rows > 1000
    assert a.equals(b)
    for f in sorted((build / "datasets" / "local" / "windows").iterdir()):
        assert f.read_bytes() == (build / "datasets" / "ray" / "windows" / f.name).read_bytes()
    assert (build / "datasets" / "local" / "dataset.json").read_bytes() == (
        build / "datasets" / "ray" / "dataset.json"
    ).read_bytes()


def test_ingest_sync_manifest_on_ray_with_file_uris(tmp_path, sample_dir):
    """A manifest with file:// inputs and a file:// output, on Ray, = the local engine's result."""
    from morpinet_data.scale.manifest import ingest_sync_manifest, load_manifest

    manifest = tmp_path / "fleet.yaml"
    uri = (sample_dir).resolve().as_uri()
    manifest.write_text(
        yaml.safe_dump(
            {
                "recordings": [
                    {
                        "name": "g",
                        "imu": {"4": f"{uri}/raw_imu_g_4.csv.gz", "5": f"{uri}/raw_imu_g_5.csv.gz"},
                        "rtk": f"{uri}/rtk_g.nmea.gz",
                    }
                ]
            }
        )
    )
    recs = load_manifest(manifest)
    ingest_sync_manifest(recs, (tmp_path / "ray").as_uri(), RAY2)
    ingest_sync_manifest(recs, tmp_path / "local", Engine())
    a, b = (
        read_synced(tmp_path / "ray/synced/g.mcap"),
        read_synced(tmp_path / "local/synced/g.mcap"),
    )
    np.testing.assert_array_equal(a.epoch_ns, b.epoch_ns)
    for i in ("4", "5"):
        np.testing.assert_array_equal(a.imu[i], b.imu[i])
        np.testing.assert_array_equal(a.source_index[i], b.source_index[i])
    # The reports agree; floats to 1e-9 relative (Ray workers run numpy with one BLAS
    # thread: the inter-IMU lag differs in the 14th digit).
    ra = _flat(json.loads((tmp_path / "ray/sync/g.json").read_text()))
    rb = _flat(json.loads((tmp_path / "local/sync/g.json").read_text()))
    assert ra.keys() == rb.keys()
    for k, v in ra.items():
        assert (
            v == pytest.approx(rb[k], rel=1e-9, abs=1e-12) if isinstance(v, float) else v == rb[k]
        ), k


def _flat(doc, prefix: str = "") -> dict:
    if isinstance(doc, dict):
        return {k: v for key, x in doc.items() for k, v in _flat(x, f"{prefix}/{key}").items()}
    if isinstance(doc, list):
        return {k: v for i, x in enumerate(doc) for k, v in _flat(x, f"{prefix}[{i}]").items()}
    return {prefix: doc}


def test_train_on_ray_is_local_training_with_one_worker_and_runs_on_two(build, data_root):
    """Ray Train, 2 epochs: 1 worker = the local run up to float rounding (same data, batches,
    dropout stream); 2 workers (DDP over gloo) run and write the local model card + engine."""
    from morpinet_data.model.train import TrainConfig, save_model, train_dnet
    from morpinet_data.model.train_ray import save_ray_model, train_dnet_ray

    pipe = load_pipeline(build / "pipelines" / "t.yaml", data_root)
    ds = build / "datasets" / "train"
    build_dataset(pipe, build, ds)
    cfg = TrainConfig.from_pipeline(pipe.training)
    local = train_dnet(ds, cfg)
    one = train_dnet_ray(ds, cfg, workers=1)
    assert one.windows == local.windows and one.best_epoch == local.best_epoch
    for a, b in zip(one.curve, local.curve, strict=True):
        for key in ("train_l1_m", "val_l1_m", "val_rmse_m", "lr"):
            assert a[key] == pytest.approx(b[key], rel=1e-4), key
    two = train_dnet_ray(ds, cfg, workers=2)
    assert two.windows == local.windows
    assert [r["epoch"] for r in two.curve] == [1, 2]
    # The same batches and the same dropout masks (each worker keeps its rows of the
    # global batch's masks): the local run up to float summation order.
    for a, b in zip(two.curve, local.curve, strict=True):
        for key in ("train_l1_m", "val_l1_m", "val_rmse_m", "lr"):
            assert a[key] == pytest.approx(b[key], rel=1e-4), key
    a = save_model(local, cfg, ds, build / "models" / "local")
    b = save_ray_model(two, cfg, ds, build / "models" / "ray", workers=2)
    assert a.engine is None and b.engine is not None and b.engine["workers"] == 2
    assert set(b.to_dict()) - set(a.to_dict()) == {"engine"}
    assert sorted(p.name for p in (build / "models" / "ray").iterdir()) == [
        "curve.csv",
        "curve.png",
        "model.json",
        "weights.pt",
    ]
    card = json.loads((build / "models" / "ray" / "model.json").read_text())
    ref = json.loads((build / "models" / "local" / "model.json").read_text())
    assert card["dataset"] == ref["dataset"] and card["hyper_parameters"] == ref["hyper_parameters"]
