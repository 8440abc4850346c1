"""The import's hand-off to the windows stage: exactly what the MCAP's messages decode to, or nothing.

Synced MCAPs are imported into tmp_path from the public dataset (g, f, the gain
crop morpi_train/j and h); tests change them at test time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from morpinet_data.core.digest import sha256_file
from morpinet_data.dataset.handoff import (
    handoff_path,
    import_published_job,
    read_handoff,
    synced_for_windows,
    write_published_mcap,
)
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.dataset.windows import build_dataset
from morpinet_data.ingest.published import load_published
from morpinet_data.mcap.synced import read_synced

NAMES = ("g", "f", "morpi_train/j", "h")


@pytest.fixture(scope="module")
def imported(tmp_path_factory, data_root) -> Path:
    build = tmp_path_factory.mktemp("build")
    for n in NAMES:
        out = build / "mcap" / "synced" / "published" / f"{n.replace('/', '_')}.mcap"
        import_published_job((str(data_root), n, str(out)))
    return build


def _mcap(build: Path, name: str) -> Path:
    return build / "mcap" / "synced" / "published" / f"{name.replace('/', '_')}.mcap"


@pytest.mark.parametrize("name", ["g", "morpi_train/j"])
def test_handoff_equals_the_decoded_messages(imported, name):
    mcap = _mcap(imported, name)
    assert handoff_path(mcap).is_file()
    fast = read_handoff(mcap, sha256_file(mcap))
    slow = read_synced(mcap)
    assert fast is not None
    assert fast.name == slow.name and fast.metadata == slow.metadata
    assert fast.quality == slow.quality
    for a, b in [
        (fast.epoch_ns, slow.epoch_ns),
        (fast.ned_m, slow.ned_m),
        (fast.interpolated, slow.interpolated),
    ]:
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert list(fast.imu) == list(slow.imu)
    for i in slow.imu:
        for a, b in [
            (fast.imu[i], slow.imu[i]),
            (fast.imu_time_ns[i], slow.imu_time_ns[i]),
            (fast.source_index[i], slow.source_index[i]),
        ]:
            assert a.dtype == b.dtype and a.shape == b.shape
            assert np.array_equal(a, b)  # bit for bit: every float64 the JSON holds
        # Same memory layout, so downstream sums come out bit-identical.
        assert fast.imu[i].flags.f_contiguous == slow.imu[i].flags.f_contiguous


def test_handoff_of_other_bytes_is_ignored(imported, data_root, tmp_path):
    """An MCAP rewritten after its import (other content, same path) is read through its messages."""
    mcap = tmp_path / "g.mcap"
    mcap.write_bytes(_mcap(imported, "g").read_bytes())
    handoff_path(mcap).write_bytes(handoff_path(_mcap(imported, "g")).read_bytes())
    assert read_handoff(mcap, sha256_file(mcap)) is not None
    write_published_mcap(mcap, load_published(data_root, "f"))  # f's messages under g's name
    assert read_handoff(mcap, sha256_file(mcap)) is None
    assert read_handoff(mcap, "0" * 64) is None


def test_damaged_handoff_is_ignored(imported, tmp_path):
    mcap = tmp_path / "g.mcap"
    mcap.write_bytes(_mcap(imported, "g").read_bytes())
    good = handoff_path(_mcap(imported, "g")).read_bytes()
    handoff_path(mcap).write_bytes(good[: len(good) // 2])
    assert read_handoff(mcap, sha256_file(mcap)) is None
    handoff_path(mcap).write_bytes(b"not a zip file")
    assert read_handoff(mcap, sha256_file(mcap)) is None


def _pipe(tmp: Path, data_root: Path):
    recs = [
        {"name": "h", "source": "published", "split": "train"},
        {"name": "g", "source": "published", "split": "test"},
        {"name": "f", "source": "published", "split": "test"},
        {"name": "morpi_train/j", "source": "published", "split": "morpi_gain"},
    ]
    p = tmp / "pipelines" / "ho.yaml"
    p.parent.mkdir(exist_ok=True)
    p.write_text(yaml.safe_dump({"schema_version": 1, "name": "ho", "recordings": recs}))
    return load_pipeline(p, data_root)


def test_handoff_is_deterministic(imported, data_root, tmp_path):
    """Two imports of the same arrays give the same hand-off bytes (build outputs stay reproducible)."""
    out = tmp_path / "g.mcap"
    import_published_job((str(data_root), "g", str(out)))
    assert handoff_path(out).read_bytes() == handoff_path(_mcap(imported, "g")).read_bytes()


def test_dataset_is_byte_identical_with_and_without_handoffs(imported, data_root, tmp_path):
    pipe = _pipe(tmp_path, data_root)
    with_ho = tmp_path / "with"
    build_dataset(pipe, imported, with_ho, jobs=2)
    bare = tmp_path / "bare"
    for n in NAMES:  # the same MCAPs without hand-offs
        dst = _mcap(bare, n)
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(_mcap(imported, n).read_bytes())
    without = tmp_path / "without"
    build_dataset(pipe, bare, without, jobs=2)
    files = sorted(p.relative_to(with_ho) for p in with_ho.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(without) for p in without.rglob("*") if p.is_file())
    for f in files:
        assert (with_ho / f).read_bytes() == (without / f).read_bytes(), f


def test_flipped_byte_in_the_handoff_is_caught(imported, tmp_path):
    """A hand-off damaged in place (one byte of its arrays) is refused by its CRC, not used."""
    mcap = tmp_path / "g.mcap"
    mcap.write_bytes(_mcap(imported, "g").read_bytes())
    blob = bytearray(handoff_path(_mcap(imported, "g")).read_bytes())
    blob[-100] ^= 0x01  # inside the last array
    handoff_path(mcap).write_bytes(bytes(blob))
    assert read_handoff(mcap, sha256_file(mcap)) is None


def test_damaged_header_is_caught(imported, tmp_path):
    """The CRC covers the header too: a quality string, an array's offset or its name
    changed in place (the JSON still parses) is refused, and the MCAP is read instead
    (found by a byte-flip scan: such a header gave wrong arrays, or a KeyError)."""
    mcap = tmp_path / "g.mcap"
    mcap.write_bytes(_mcap(imported, "g").read_bytes())
    good = handoff_path(_mcap(imported, "g")).read_bytes()
    for old, new in [
        (b'"unknown"', b'"unknowo"'),  # the first epoch's fix quality
        (b'"offset":0', b'"offset":8'),  # the first array read 8 bytes late
        (b'"source_index.', b'"sourcd_index.'),  # an array the reader needs, renamed
    ]:
        assert old in good
        handoff_path(mcap).write_bytes(good.replace(old, new, 1))
        assert read_handoff(mcap, sha256_file(mcap)) is None, old
        synced, _ = synced_for_windows(mcap)
        ref = read_synced(mcap)
        assert synced.quality == ref.quality
        np.testing.assert_array_equal(synced.epoch_ns, ref.epoch_ns)
        for i in ref.imu:
            np.testing.assert_array_equal(synced.source_index[i], ref.source_index[i])
