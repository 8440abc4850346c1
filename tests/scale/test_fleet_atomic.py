"""A failure leaves nothing: a fleet recording's outputs, and a report folder, as sets.

``ingest-sync`` writes ``raw/<name>.mcap``, ``synced/<name>.mcap`` and
``sync/<name>.json`` for each recording as one set: a recording whose sync fails
leaves none of them (before, its raw MCAP stayed). ``evaluate`` moves its report
folder's files in together: a move that fails late leaves the folder as it was
(before, the files moved in before the failing one stayed, replacing the old ones).
"""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest
from scalefiles import REPO, SAMPLE, run_cli, sample_pipeline_build, tree

from morpinet_data.core.atomic import output_set
from morpinet_data.errors import OutputError
from morpinet_data.ingest.rtk.nmea import nmea_checksums


def _set_field(line: str, index: int, value: str) -> str:
    body = line[1 : line.index("*")].split(",")
    body[index] = value
    text = ",".join(body)
    return f"${text}*{int(nmea_checksums([text.encode()])[0]):02X}"


def _rtk_never_moves(out: Path) -> Path:
    """The sample's RTK log with every fix at the first position: ingest reads it, sync
    finds no motion to align the clocks on."""
    lines = gzip.decompress((SAMPLE / "rtk_g.nmea.gz").read_bytes()).decode().splitlines()
    first = next(ln for ln in lines if ln[3:6] == "GGA").split(",")
    moved = []
    for ln in lines:
        if ln[3:6] in ("GGA", "RMC"):
            k = (2, 4) if ln[3:6] == "GGA" else (3, 5)
            ln = _set_field(_set_field(ln, k[0], first[2]), k[1], first[4])
        moved.append(ln)
    out.write_text("\n".join(moved) + "\n")
    return out


def test_a_fleet_recording_whose_sync_fails_leaves_nothing(tmp_path: Path) -> None:
    """Recording ``good`` is written whole; ``still`` (its sync fails: no motion) leaves
    no raw MCAP, no synced MCAP and no report, and the run is one error line."""
    rtk = _rtk_never_moves(tmp_path / "still.nmea")
    imu = SAMPLE / "raw_imu_g_4.csv.gz"
    (tmp_path / "m.yaml").write_text(
        "recordings:\n"
        f"  - {{name: good, imu: {{4: {imu}}}, rtk: {SAMPLE / 'rtk_g.nmea.gz'}}}\n"
        f"  - {{name: still, imu: {{4: {imu}}}, rtk: {rtk}}}\n"
    )
    out = tmp_path / "out"
    r = run_cli("ingest-sync", tmp_path / "m.yaml", "--out-dir", out)
    assert r.exit_code == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "no motion" in lines[0]
    assert sorted(tree(out)) == [
        "done/good.json",
        "raw/good.mcap",
        "sync/good.json",
        "synced/good.mcap",
    ]


def test_a_fleet_rerun_that_fails_keeps_the_previous_set(tmp_path: Path) -> None:
    """A recording built once, then run again with a log whose sync fails: its three
    files are byte for byte the first run's."""
    imu = SAMPLE / "raw_imu_g_4.csv.gz"
    manifest = tmp_path / "m.yaml"
    manifest.write_text(
        f"recordings:\n  - {{name: g, imu: {{4: {imu}}}, rtk: {SAMPLE / 'rtk_g.nmea.gz'}}}\n"
    )
    out = tmp_path / "out"
    assert run_cli("ingest-sync", manifest, "--out-dir", out).exit_code == 0
    first = tree(out)
    rtk = _rtk_never_moves(tmp_path / "still.nmea")
    manifest.write_text(f"recordings:\n  - {{name: g, imu: {{4: {imu}}}, rtk: {rtk}}}\n")
    r = run_cli("ingest-sync", manifest, "--out-dir", out)
    assert r.exit_code == 1 and "no motion" in r.stderr, r.stderr
    assert tree(out) == first


def test_an_output_set_that_fails_late_puts_back_what_it_replaced(tmp_path: Path) -> None:
    """Three targets in two folders; the second published early, the third blocked by a
    folder of the same name: the first two keep their previous bytes, nothing new."""
    a, b, c = tmp_path / "x" / "a.bin", tmp_path / "y" / "b.bin", tmp_path / "y" / "c.bin"
    for p in (a, b):
        p.parent.mkdir(exist_ok=True)
        p.write_bytes(b"old " + p.name.encode())
    c.mkdir()
    before = tree(tmp_path)
    with pytest.raises(OutputError, match=r"c\.bin: is a folder"), output_set([a, b, c]) as outs:
        for p in (a, b):
            outs.path(p).write_bytes(b"new")
        outs.publish(b)
        assert b.read_bytes() == b"new"
        outs.path(c).write_bytes(b"new")
    assert tree(tmp_path) == before


def test_evaluate_that_fails_late_leaves_the_report_folder_as_it_was(
    tmp_path: Path, sample_mcaps: tuple[Path, Path]
) -> None:
    """The report folder of an earlier run (its files stand in for the earlier report);
    ``report.md`` is a folder there, so evaluate's last step (moving the report in)
    fails after the plots, the results MCAP and the rest were moved: the folder is byte
    for byte what it was, and the error is one line."""
    pytest.importorskip("torch")
    pipe = sample_pipeline_build(tmp_path, sample_mcaps[1])
    report = tmp_path / "report"
    report.mkdir()
    for name in ("g.png", "g.mcap", "metrics.json"):
        (report / name).write_text(f"the earlier run's {name}\n")
    (report / "report.md").mkdir()
    (report / "report.md" / "notes.txt").write_text("in the way\n")
    before = tree(report)
    args = ["evaluate", pipe, "--model", REPO / "models" / "paper", "--build", tmp_path / "build"]
    r = run_cli(*args, "--out", report)
    assert r.exit_code == 1, r.stderr
    assert tree(report) == before
    assert r.stderr.strip().splitlines() == [
        f"error: {report / 'report.md'}: is a folder, expected a file name; nothing was moved in"
    ]
