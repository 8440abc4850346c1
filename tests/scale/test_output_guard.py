"""No output of a run replaces one of its inputs, and no two outputs are one file.

Each case runs a verb whose output is one of its inputs (the same path, a hard link, a
symbolic link, a folder that holds it) on real files, and asserts exit 1, one line
``error: ...`` naming both places, and every file of the case folder byte for byte as
it was (no output, no temporary). Before the guard these runs exited 0, having
replaced the input (``sync R --out R``, ``navigate S --out S``, ``windows --out`` the
synced folder) or written one file for two outputs.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from scalefiles import REPO, SAMPLE, run_cli, sample_pipeline_build, tree

from morpinet_data.core.paths_guard import check_distinct, place
from morpinet_data.errors import MorpinetError


@dataclass
class Case:
    args: list[object]
    needles: list[str]


def _sync_same(d: Path, raw: Path, synced: Path) -> Case:
    r = shutil.copy(raw, d / "R.mcap")
    return Case(["sync", r, "--out", r], ["R.mcap: --out is the same file as the raw MCAP"])


def _sync_hard_link(d: Path, raw: Path, synced: Path) -> Case:
    r = shutil.copy(raw, d / "R.mcap")
    os.link(r, d / "H.mcap")
    return Case(["sync", r, "--out", d / "H.mcap"], ["H.mcap: --out", "R.mcap (a hard link"])


def _sync_symlink(d: Path, raw: Path, synced: Path) -> Case:
    r = shutil.copy(raw, d / "R.mcap")
    (d / "L.mcap").symlink_to(r)
    return Case(["sync", r, "--out", d / "L.mcap"], ["L.mcap: --out", "(a symbolic link"])


def _sync_two_outputs_one_file(d: Path, raw: Path, synced: Path) -> Case:
    r = shutil.copy(raw, d / "R.mcap")
    (d / "x.json").write_text("{}\n")
    os.link(d / "x.json", d / "x.png")
    args = ["sync", r, "--out", d / "S.mcap", "--report", d / "x.json", "--plot", d / "x.png"]
    return Case(args, ["x.json: --report and --plot", "x.png are one file"])


def _navigate_same(d: Path, raw: Path, synced: Path) -> Case:
    pytest.importorskip("torch")
    s = shutil.copy(synced, d / "S.mcap")
    args = ["navigate", s, "--model", REPO / "models" / "paper", "--out", s]
    return Case(args, ["S.mcap: --out is the same file as the synced MCAP"])


def _ingest_hard_link(d: Path, raw: Path, synced: Path) -> Case:
    csv = shutil.copy(SAMPLE / "raw_imu_g_4.csv.gz", d / "raw_imu_g_4.csv.gz")
    os.link(csv, d / "out.mcap")
    args = ["ingest", "--imu", csv, "--rtk", SAMPLE / "rtk_g.nmea.gz", "--out", d / "out.mcap"]
    return Case(args, ["out.mcap: --out is the same file as the IMU export", "hard link"])


def _windows_out_is_the_synced_folder(d: Path, raw: Path, synced: Path) -> Case:
    (d / "pipelines").mkdir()
    text = (REPO / "pipelines" / "sample.yaml").read_text()
    (d / "pipelines" / "sample.yaml").write_text(text.replace("data/sample/", f"{SAMPLE}/"))
    (d / "build" / "mcap" / "synced").mkdir(parents=True)
    shutil.copy(synced, d / "build" / "mcap" / "synced" / "g.mcap")
    args = [
        "windows",
        d / "pipelines" / "sample.yaml",
        "--build",
        d / "build",
        "--out",
        d / "build" / "mcap",
    ]
    return Case(args, ["mcap: --out would replace the folder holding the synced MCAP of 'g'"])


def _export_bag_out_holds_the_source(d: Path, raw: Path, synced: Path) -> Case:
    pytest.importorskip("rosbags")
    r = run_cli("export-bag", synced, "--out", d / "bag")
    assert r.exit_code == 0, r.stderr
    s = shutil.copy(synced, d / "bag" / "s.mcap")
    return Case(["export-bag", s, "--out", d / "bag"], ["--out would replace the folder"])


def _export_onnx_hard_link(d: Path, raw: Path, synced: Path) -> Case:
    pytest.importorskip("onnx")
    model = shutil.copytree(REPO / "models" / "paper", d / "model")
    os.link(model / "weights.pt", d / "w.onnx")
    args = ["export-onnx", "--model", model, "--out", d / "w.onnx"]
    return Case(args, ["w.onnx: --out is the same file as the weights", "hard link"])


def _import_published_hard_link(d: Path, raw: Path, synced: Path) -> Case:
    root = REPO.parent / "shared" / "datasets" / "morpinet-public"
    root = Path(os.environ.get("MORPINET_DATA", root))
    from morpinet_data.ingest.published import load_published

    if not (root / "dataset" / "syncdata" / "morpi_train").is_dir():
        pytest.skip("public MoRPINet dataset not found")
    array = load_published(root, "morpi_train/j", check_values=False).files[0]
    copy = shutil.copytree(root / "dataset", d / "pub" / "dataset", symlinks=False)
    local = copy / array.relative_to(root / "dataset")
    os.link(local, d / "j.mcap")
    args = ["import-published", "--root", d / "pub", "--recording", "morpi_train/j"]
    return Case([*args, "--out", d / "j.mcap"], ["j.mcap: --out is the same file as"])


def _ingest_sync_names_one_file(d: Path, raw: Path, synced: Path) -> Case:
    rec = "  - name: {}\n    imu: {{4: {}}}\n    rtk: {}\n"
    imu, rtk = SAMPLE / "raw_imu_g_4.csv.gz", SAMPLE / "rtk_g.nmea.gz"
    text = "recordings:\n" + rec.format("x/y", imu, rtk) + rec.format("x_y", imu, rtk)
    (d / "m.yaml").write_text(text)
    args = ["ingest-sync", d / "m.yaml", "--out-dir", d / "out"]
    return Case(args, ["m.yaml:5:5: recordings[1]: name 'x_y' and recordings[0] 'x/y' (line 2)"])


def _ingest_bag_out_in_the_bag(d: Path, raw: Path, synced: Path) -> Case:
    pytest.importorskip("rosbags")
    from morpinet_data.ingest.dot_csv import read_dot_csv
    from morpinet_data.ingest.rtk import read_rtk_log
    from morpinet_data.synth.bags import write_recording_bag

    exports = {"4": read_dot_csv(SAMPLE / "raw_imu_g_4.csv.gz", imu_id="4")}
    bag = write_recording_bag(
        d / "bag", exports, read_rtk_log(SAMPLE / "rtk_g.nmea.gz"), span_s=20.0
    )
    store = next(p for p in sorted(bag.iterdir()) if p.suffix == ".mcap")
    args = ["ingest", "--bag", bag, "--out", store, "--min-imu-rate", "1"]
    return Case(args, [f"{store.name}: --out lies in the bag folder"])


CASES: dict[str, Callable[[Path, Path, Path], Case]] = {
    "ingest --bag --out the bag's own .mcap": _ingest_bag_out_in_the_bag,
    "sync R --out R": _sync_same,
    "sync --out a hard link of R": _sync_hard_link,
    "sync --out a symbolic link to R": _sync_symlink,
    "sync --report and --plot one file": _sync_two_outputs_one_file,
    "navigate S --out S": _navigate_same,
    "ingest --out a hard link of an export": _ingest_hard_link,
    "windows --out the folder of the synced MCAPs": _windows_out_is_the_synced_folder,
    "export-bag --out the folder holding the source": _export_bag_out_holds_the_source,
    "export-onnx --out a hard link of the weights": _export_onnx_hard_link,
    "import-published --out a hard link of an array": _import_published_hard_link,
    "ingest-sync names x/y and x_y": _ingest_sync_names_one_file,
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_an_output_never_replaces_an_input(
    name: str, tmp_path: Path, sample_mcaps: tuple[Path, Path]
) -> None:
    c = CASES[name](tmp_path, *sample_mcaps)
    before = tree(tmp_path)
    r = run_cli(*c.args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 1, (r.stderr, r.exception)
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for needle in c.needles:
        assert needle in lines[0], (needle, lines[0])
    assert tree(tmp_path) == before  # every input byte for byte, and nothing new


def test_evaluate_out_is_the_synced_folder(tmp_path: Path, sample_mcaps: tuple[Path, Path]) -> None:
    """``evaluate --out BUILD/mcap/synced`` would write the results MCAP g.mcap over the
    synced g.mcap it reads: refused before any work."""
    pytest.importorskip("torch")
    pipe = sample_pipeline_build(tmp_path, sample_mcaps[1])
    synced_dir = tmp_path / "build" / "mcap" / "synced"
    before = tree(tmp_path)
    args = ["evaluate", pipe, "--model", REPO / "models" / "paper", "--build", tmp_path / "build"]
    r = run_cli(*args, "--out", synced_dir)
    assert r.exit_code == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: {synced_dir / 'g.mcap'}: the results MCAP of 'g' is the same file as the "
        f"synced MCAP of 'g' {synced_dir / 'g.mcap'}; an output never replaces an input of "
        "the same run: expected a new name"
    ]
    assert tree(tmp_path) == before


def test_places_of_uris_and_paths(tmp_path: Path) -> None:
    """URIs compare as normalised text; ``file://`` is the local path; a folder that is
    replaced must not hold an input; a file written must not lie in a folder read whole."""
    assert place("s3://bucket/fleet//raw/./g.mcap").same(place("S3://bucket/fleet/raw/g.mcap"))
    assert not place("s3://bucket/fleet/raw/g.mcap").same(place("s3://other/fleet/raw/g.mcap"))
    (tmp_path / "a.csv").write_text("x\n")
    assert place(f"file://{tmp_path}/a.csv").same(place(tmp_path / "a.csv"))
    with pytest.raises(MorpinetError, match=r"--out-dir's raw is the same file as .*s3://b/x"):
        check_distinct([("the log", "s3://b/x")], [("--out-dir's raw", "s3://b//x")])
    with pytest.raises(MorpinetError, match="would replace the folder holding the log"):
        check_distinct([("the log", "s3://b/d/x.nmea")], [], folders=[("--out", "s3://b/d/")])
    with pytest.raises(MorpinetError, match="lies in the bag folder"):
        check_distinct(
            [], [("--out", tmp_path / "b" / "o.mcap")], trees=[("the bag folder", tmp_path / "b")]
        )
    check_distinct(  # distinct places pass, None is skipped
        [("the log", tmp_path / "a.csv"), ("none", None)],
        [("--out", tmp_path / "o.mcap"), ("--out-dir", "s3://b/d/o.mcap")],
    )
