"""The engine without Ray: the local pool, file placement through pyarrow.fs, errors.

Inputs are the embedded sample (data/sample) and files the tests copy from it,
mutated at test time where an error is wanted.
"""

from __future__ import annotations

import gzip
import subprocess
import sys
from functools import partial
from pathlib import Path

import pytest

from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.scale.engine import Engine, Job, is_uri, join_uri, run_job, uri_exists


def _gunzip_stage(_: None, paths) -> int:
    data = gzip.decompress(paths["src"].read_bytes())
    paths["dst"].write_bytes(data)
    return len(data)


def test_local_pool_keeps_the_order_of_the_items(sample_dir, tmp_path):
    """Two spawned workers; results in item order; file:// outputs land where named."""
    srcs = sorted(sample_dir.glob("*.gz"))
    jobs = [
        Job(None, {"src": s.as_uri()}, {"dst": (tmp_path / "out" / s.stem).as_uri()}) for s in srcs
    ]
    sizes = Engine("local", jobs=2).map(partial(run_job, _gunzip_stage), jobs)
    assert sizes == [len(gzip.decompress(s.read_bytes())) for s in srcs]
    for s in srcs:
        assert (tmp_path / "out" / s.stem).read_bytes() == gzip.decompress(s.read_bytes())
        assert uri_exists((tmp_path / "out" / s.stem).as_uri())


def test_uri_helpers():
    assert is_uri("s3://bucket/x") and is_uri("file:///tmp") and not is_uri("build/x")
    assert join_uri("s3://b/fleet/", "synced", "g.mcap") == "s3://b/fleet/synced/g.mcap"
    with pytest.raises(MorpinetError, match="nosuch://x"):
        uri_exists("nosuch://x")


def test_a_bad_input_is_reported_by_the_uri_it_was_given_as(sample_dir, tmp_path):
    """A malformed DOT line behind a file:// URI: the error names that URI and the line."""
    from morpinet_data.ingest import read_dot_csv

    text = gzip.decompress((sample_dir / "raw_imu_g_4.csv.gz").read_bytes()).decode()
    lines = text.splitlines()
    lines[40] = lines[40].replace(",", ";", 3)
    bad = tmp_path / "raw_imu_g_4.csv"
    bad.write_text("\n".join(lines) + "\n")

    def stage(_: None, paths) -> None:
        read_dot_csv(paths["csv"])

    with pytest.raises(InputFormatError) as exc:
        run_job(stage, Job(None, {"csv": bad.as_uri()}))
    assert exc.value.path == bad.as_uri() and exc.value.line is not None  # as the user named it


def test_engine_names_are_checked():
    with pytest.raises(MorpinetError, match="expected one of local, ray"):
        Engine("spark")


def test_missing_ray_is_one_line(tmp_path, repo_root):
    """--engine ray without ray installed: exit 1 and one line naming the scale extra."""
    code = (
        "import sys; sys.modules['ray'] = None\n"
        "from morpinet_data.cli.app import main\n"
        "sys.argv = ['morpinet-data', 'windows', 'pipelines/sample.yaml', '--build', "
        f"{str(tmp_path)!r}, '--engine', 'ray']\n"
        "main()\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=repo_root, capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    # The error boundary names the verb's main input (the file is always named).
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: pipelines/sample.yaml: ray is not installed"), r.stderr
    assert "morpinet-data[scale]" in lines[0]
    assert not any(Path(tmp_path).iterdir())


def test_unknown_engine_on_the_cli_is_one_line(repo_root, tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "morpinet_data.cli.app",
            "windows",
            "pipelines/sample.yaml",
            "--build",
            str(tmp_path),
            "--engine",
            "spark",
        ],
        cwd=repo_root,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1
    assert (
        r.stderr.strip() == "error: pipelines/sample.yaml: --engine 'spark': expected local or ray"
    )


def test_a_fleet_recording_is_its_base_shifted_rotated_and_remixed(data_root, tmp_path):
    """Fleet spec -> synced MCAP: IMU rows are the base's (gyro deg/s -> rad/s) from the shift
    on; the NED track is the base's turned about down (distances kept, m); ids renumbered."""
    import numpy as np

    from morpinet_data.ingest.published import load_published
    from morpinet_data.mcap.synced import read_synced
    from morpinet_data.synth.fleet import generate_fleet, plan_fleet

    specs = plan_fleet(data_root, 3, seed=5)
    assert specs == plan_fleet(data_root, 3, seed=5)
    assert len({s.base for s in specs}) == 3
    (summary,) = generate_fleet(data_root, tmp_path, 1, seed=5)
    spec = specs[0]
    rec = read_synced(tmp_path / f"{spec.name}.mcap")
    base = load_published(data_root, spec.base)
    s = spec.shift_epochs
    assert rec.epoch_ns[0] == spec.t0_ns and np.all(np.diff(rec.epoch_ns) == 100_000_000)
    assert sorted(rec.imu) == [str(i + 1) for i in range(len(spec.imus))]
    for new, src in spec.imus:
        a = base.imu[src][12 * s :]
        np.testing.assert_allclose(rec.imu[new], np.column_stack([a[:, :3], np.deg2rad(a[:, 3:])]))
    ned0 = base.ned_m[s:] - base.ned_m[s]
    np.testing.assert_allclose(np.hypot(*rec.ned_m[:, :2].T), np.hypot(*ned0[:, :2].T), atol=1e-9)
    np.testing.assert_allclose(rec.ned_m[:, 2], ned0[:, 2])
    turn = np.angle((rec.ned_m[-1, 0] + 1j * rec.ned_m[-1, 1]) / (ned0[-1, 0] + 1j * ned0[-1, 1]))
    assert np.isclose(np.mod(turn, 2 * np.pi), spec.rotation_rad, atol=1e-6)
    assert summary["epochs"] == rec.epoch_ns.size


def test_ingest_sync_verb_on_the_local_engine(sample_dir, tmp_path, repo_root):
    """`ingest-sync` on a manifest of the sample (IMU 4 only): raw/, synced/, sync/ written;
    a manifest naming a missing file: exit 1, one line, nothing written."""
    import json

    import yaml

    from morpinet_data.mcap.synced import read_synced

    (tmp_path / "m").mkdir()
    manifest = tmp_path / "m" / "fleet.yaml"
    rec = {
        "name": "g",
        "imu": {"4": str(sample_dir / "raw_imu_g_4.csv.gz")},
        "rtk": str(sample_dir / "rtk_g.nmea.gz"),
    }
    manifest.write_text(yaml.safe_dump({"recordings": [rec]}))
    cli = [sys.executable, "-m", "morpinet_data.cli.app", "ingest-sync", str(manifest), "--out-dir"]
    r = subprocess.run(
        [*cli, str(tmp_path / "out")], cwd=repo_root, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr
    synced = read_synced(tmp_path / "out" / "synced" / "g.mcap")
    assert list(synced.imu) == ["4"] and synced.imu["4"].shape[0] == 12 * synced.epoch_ns.size
    assert "clocks" in json.loads((tmp_path / "out" / "sync" / "g.json").read_text())
    assert (tmp_path / "out" / "raw" / "g.mcap").stat().st_size > 0
    bad = tmp_path / "m" / "bad.yaml"
    bad.write_text(yaml.safe_dump({"recordings": [{**rec, "rtk": "nope.nmea"}]}))
    r = subprocess.run(
        [*cli[:-2], str(bad), "--out-dir", str(tmp_path / "out2")],
        cwd=repo_root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [
        f"error: {bad}: recordings[0]: {tmp_path / 'm' / 'nope.nmea'}: file not found"
    ]
    assert not (tmp_path / "out2").exists()
