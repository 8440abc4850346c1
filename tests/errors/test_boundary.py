"""The error boundary, the error family and atomic-write hygiene.

Real inputs (the sample) wherever a file is read; the file-size limit is a real
``RLIMIT_FSIZE`` on a child process. A full disk cannot be made here without
privileges, so that one is an ``OSError(ENOSPC)`` raised inside the writer.
"""

from __future__ import annotations

import errno
import os
import pickle
import resource
import subprocess
import sys
from pathlib import Path

import pytest
from realfiles import SAMPLE, Real, files_under, run_cli

from morpinet_data.core.atomic import atomic_output, temporaries_of
from morpinet_data.errors import (
    InputFormatError,
    MorpinetError,
    OutputError,
    PipelineError,
    SchemaError,
)


def _ingest_args(out: Path) -> list[str]:
    return [
        "ingest",
        "--imu",
        str(SAMPLE / "raw_imu_g_4.csv.gz"),
        "--imu",
        str(SAMPLE / "raw_imu_g_5.csv.gz"),
        "--rtk",
        str(SAMPLE / "rtk_g.nmea.gz"),
        "--recording",
        "g",
        "--out",
        str(out),
    ]


def test_errors_keep_file_line_col_field_across_processes() -> None:
    errs: list[MorpinetError] = [
        InputFormatError("a/b.csv", 12, "found x, expected y", col=3, field="Acc_X"),
        MorpinetError("no motion", path="raw.mcap"),
        MorpinetError("x.mcap: already named"),
        OutputError("o.mcap", "cannot write"),
        PipelineError("p.yaml", ["3:5: name: found 1, expected a string", "no recording"]),
        SchemaError("x.mcap", ["a", "b"]),
    ]
    for e in errs:
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e)
    assert str(errs[0]) == "a/b.csv:12:3: Acc_X: found x, expected y"
    assert str(errs[1]) == "raw.mcap: no motion"
    assert errs[2].with_path("x.mcap").path is None  # the message names it already
    assert errs[4].lines() == [
        "p.yaml:3:5: name: found 1, expected a string",
        "p.yaml: no recording",
    ]


def test_internal_error_is_one_line_and_debug_shows_the_traceback(
    real: Real, monkeypatch: pytest.MonkeyPatch
) -> None:
    import morpinet_data.cli.inspect as inspect_mod

    def broken(path: Path) -> dict[str, object]:  # a bug below the CLI
        return {"x": 1 / 0}

    monkeypatch.setattr(inspect_mod, "inspect_mcap", broken)
    r = run_cli("inspect", real.raw_mcap)
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 1 and len(lines) == 1, r.stderr
    assert lines[0].startswith(f"error: {real.raw_mcap}: internal error, please report")
    assert "ZeroDivisionError" in lines[0] and "--debug" in lines[0]
    r = run_cli("--debug", "inspect", real.raw_mcap)
    assert r.exit_code == 1 and "Traceback (most recent call last)" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: ")
    r = run_cli("inspect", real.raw_mcap, "--debug")
    assert r.exit_code == 1 and "Traceback (most recent call last)" in r.stderr
    monkeypatch.setenv("MORPINET_DEBUG", "1")
    r = run_cli("inspect", real.raw_mcap)
    assert r.exit_code == 1 and "Traceback" in r.stderr


def test_usage_errors_stay_exit_2(real: Real) -> None:
    r = run_cli("sync", real.raw_mcap, "--min-confidence", "7", "--out", "x.mcap")
    assert r.exit_code == 2
    r = run_cli("no-such-verb")
    assert r.exit_code == 2


def test_stale_temporaries_are_removed_live_ones_kept(tmp_path: Path) -> None:
    target = tmp_path / "g.mcap"
    stale = tmp_path / ".g.mcap.k1ll3d.tmp"  # a SIGKILLed writer's: nobody holds its lock
    stale.write_bytes(b"partial")
    other = tmp_path / ".h.mcap.k1ll3d.tmp"  # another target's: not ours to remove
    other.write_bytes(b"partial")
    with atomic_output(target) as first:
        assert not stale.exists()
        first.write(b"first")
        live = temporaries_of(target)
        assert len(live) == 1
        with atomic_output(target) as second:  # a concurrent writer of the same target
            now = temporaries_of(target)
            assert len(now) == 2 and set(live) <= set(now)  # the first one's is locked: kept
            second.write(b"second")
    assert target.read_bytes() == b"first" and other.exists()
    assert temporaries_of(target) == []


def test_a_failed_write_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "o.json"
    with pytest.raises(OutputError, match="disk is full"), atomic_output(target) as f:
        f.write(b"{")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    with pytest.raises(KeyError), atomic_output(target) as f:
        raise KeyError("a bug")
    assert files_under(tmp_path) == set()


def _limit_file_size() -> None:  # runs in the child before exec
    resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, 1_000_000))


def test_file_size_limit_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "g.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "morpinet_data.cli.app", *_ingest_args(out)],
        capture_output=True,
        text=True,
        preexec_fn=_limit_file_size,
        timeout=300,
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1, r.stderr
    errs = [ln for ln in lines if ln.startswith("error:")]
    assert errs == [lines[-1]] and "g.mcap" in errs[0] and "file-size limit" in errs[0], r.stderr
    assert "Traceback" not in r.stderr
    assert files_under(tmp_path) == set()


def test_two_concurrent_writers_to_one_out(tmp_path: Path) -> None:
    out = tmp_path / "g.mcap"
    cmd = [sys.executable, "-m", "morpinet_data.cli.app", *_ingest_args(out)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in "ab"]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err.decode()
    assert files_under(tmp_path) == {"g.mcap"}
    r = run_cli("inspect", out, "--json")
    assert r.exit_code == 0 and '"message_count"' in r.stdout
