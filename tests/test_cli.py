"""The CLI contract: exit 0 ok, 1 with one line 'error: ...' and no output file, 2 usage."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from morpinet_data.cli.app import app

runner = CliRunner()


def _run(*args: str):
    return runner.invoke(app, list(args))


def test_ingest_sample_end_to_end(tmp_path, sample_dir):
    out = tmp_path / "raw" / "g.mcap"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "morpinet_data.cli.app",
            "ingest",
            "--imu",
            str(sample_dir / "raw_imu_g_4.csv.gz"),
            "--imu",
            f"5={sample_dir / 'raw_imu_g_5.csv.gz'}",
            "--rtk",
            str(sample_dir / "rtk_g.nmea.gz"),
            "--out",
            str(out),
            "--recording",
            "g",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert out.exists() and r.stdout.strip() == str(out)
    assert "imu 4: 20965 samples kept" in r.stderr
    info = _run("inspect", str(out), "--json")
    assert info.exit_code == 0
    doc = json.loads(info.stdout)
    assert doc["channels"]["/imu/5"]["messages"] == 20970
    assert doc["channels"]["/rtk/fix"]["rate_hz"] == pytest.approx(10.0, abs=0.01)
    assert doc["metadata"]["recording"]["name"] == "g"
    table = _run("inspect", str(out))
    assert table.exit_code == 0 and "/rtk/status" in table.stdout


def test_ingest_prints_the_rtk_logs_warnings(tmp_path, sample_dir):
    """The sample's NMEA log with one GGA + RMC epoch written twice: the reader drops the
    repeat with a warning, and the CLI prints it, as it prints the exports' warnings, on
    one line; the output's path on stdout is not broken at 80 columns either."""
    import gzip

    lines = gzip.decompress((sample_dir / "rtk_g.nmea.gz").read_bytes()).splitlines(True)
    log = tmp_path / "rtk.nmea"
    log.write_bytes(b"".join(lines[:100] + lines[98:100] + lines[100:]))
    out = tmp_path / ("a_folder_name_long_enough_to_pass_the_80_columns_of_a_pipe" * 2) / "g.mcap"
    imu = str(sample_dir / "raw_imu_g_4.csv.gz")
    cmd = [sys.executable, "-m", "morpinet_data.cli.app", "ingest", "--imu", imu, "--rtk", str(log)]
    r = subprocess.run([*cmd, "--out", str(out)], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    assert f"warning: {log}: dropped 1 repeated GGA fix(s) (the same epoch" in r.stderr
    assert r.stdout == f"{out}\n"


def test_import_published_then_inspect(tmp_path, data_root):
    out = tmp_path / "g.mcap"
    r = _run("import-published", "--root", str(data_root), "--recording", "g", "--out", str(out))
    assert r.exit_code == 0, r.output
    doc = json.loads(_run("inspect", str(out), "--json").stdout)
    assert doc["channels"]["/imu/1"]["messages"] == 12 * doc["channels"]["/rtk/ned"]["messages"]
    assert doc["channels"]["/imu/1"]["rate_hz"] == pytest.approx(120.0, abs=0.01)


def _assert_domain_error(r, out: Path, pattern: str) -> None:
    assert r.exit_code == 1, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert pattern in lines[0], lines[0]
    assert "Traceback" not in r.output
    assert not out.exists()
    assert not list(out.parent.glob(f".{out.name}*"))


def test_malformed_csv_is_one_line_error_and_no_file(tmp_path, sample_dir, dot_rows):
    from morpinet_data.synth.dot_csv import write_dot_csv

    p = tmp_path / "bad_4.csv"
    write_dot_csv(p, dot_rows)
    lines = p.read_text().split("\n")
    lines[5] = lines[5].replace(", ", ", x", 1)
    p.write_text("\n".join(lines))
    out = tmp_path / "o.mcap"
    r = _run(
        "ingest", "--imu", str(p), "--rtk", str(sample_dir / "rtk_g.nmea.gz"), "--out", str(out)
    )
    _assert_domain_error(r, out, f"{p}:6: non-numeric field(s) SampleTimeFine='x")


def test_missing_files_and_bad_options(tmp_path, sample_dir):
    out = tmp_path / "o.mcap"
    r = _run(
        "ingest",
        "--imu",
        str(tmp_path / "nope_1.csv"),
        "--rtk",
        str(sample_dir / "rtk_g.nmea.gz"),
        "--out",
        str(out),
    )
    _assert_domain_error(r, out, "nope_1.csv: IMU export not found")
    r = _run(
        "ingest",
        "--imu",
        str(sample_dir / "raw_imu_g_4.csv.gz"),
        "--rtk",
        str(sample_dir / "rtk_g.nmea.gz"),
        "--out",
        str(tmp_path / "o.txt"),
    )
    assert r.exit_code == 1 and "output must end in .mcap" in r.stderr
    r = _run(
        "ingest",
        "--imu",
        str(sample_dir / "raw_imu_g_4.csv.gz"),
        "--imu",
        str(sample_dir / "raw_imu_g_4.csv.gz"),
        "--rtk",
        str(sample_dir / "rtk_g.nmea.gz"),
        "--out",
        str(out),
    )
    _assert_domain_error(r, out, "same IMU id")
    r = _run("ingest", "--rtk", str(sample_dir / "rtk_g.nmea.gz"), "--out", str(out))
    assert r.exit_code == 2  # usage: --imu is required


def test_nmea_without_date_needs_date_flag(tmp_path, sample_dir, ned_g):
    from morpinet_data.synth.simulate import RebuildConfig, rebuild_rtk_track

    tr = rebuild_rtk_track(ned_g[:30], RebuildConfig(static_before_s=0, static_after_s=0))
    log = tr.write_nmea(tmp_path / "gga_only.nmea", with_rmc=False)
    out = tmp_path / "o.mcap"
    args = [
        "ingest",
        "--imu",
        str(sample_dir / "raw_imu_g_4.csv.gz"),
        "--rtk",
        str(log),
        "--out",
        str(out),
    ]
    _assert_domain_error(_run(*args), out, "pass --date YYYY-MM-DD")
    assert _run(*args, "--date", "2024-06-01").exit_code == 0 and out.exists()


def test_import_trajectory_without_imus(tmp_path, data_root):
    out = tmp_path / "a.mcap"
    r = _run("import-published", "--root", str(data_root), "--recording", "a", "--out", str(out))
    _assert_domain_error(r, out, "trajectory 'a': no IMU files")


def test_inspect_rejects_non_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("hello")
    r = _run("inspect", str(p))
    assert r.exit_code == 1 and r.stderr.startswith("error: ") and "not a valid MCAP" in r.stderr


@pytest.mark.parametrize("verb", ["ingest", "import-published", "inspect", "sync"])
def test_help_explains_every_option(verb):
    r = _run(verb, "--help")
    assert r.exit_code == 0
    assert "--help" in r.stdout
    for opt in {
        "ingest": ["--imu", "--rtk", "--out", "--recording", "--date"],
        "import-published": ["--root", "--recording", "--out"],
        "inspect": ["--json"],
        "sync": ["--out", "--report", "--plot", "--force", "--per-sensor", "--min-confidence"],
    }[verb]:
        assert opt in r.stdout


def test_sync_sample_writes_mcap_report_and_plot(tmp_path, sample_dir):
    raw = tmp_path / "g_raw.mcap"
    assert (
        _run(
            "ingest",
            "--imu",
            str(sample_dir / "raw_imu_g_4.csv.gz"),
            "--imu",
            str(sample_dir / "raw_imu_g_5.csv.gz"),
            "--rtk",
            str(sample_dir / "rtk_g.nmea.gz"),
            "--out",
            str(raw),
        ).exit_code
        == 0
    )
    out, rep, png = tmp_path / "g.mcap", tmp_path / "g.json", tmp_path / "g.png"
    r = _run("sync", str(raw), "--out", str(out), "--report", str(rep), "--plot", str(png))
    assert r.exit_code == 0, r.output
    assert "imu 4: offset" in r.stderr and "lead l 0.0" in r.stderr
    doc = json.loads(rep.read_text())
    assert set(doc["clocks"]) == {"4", "5"}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    info = json.loads(_run("inspect", str(out), "--json").stdout)
    assert info["channels"]["/imu/4"]["messages"] == 12 * info["channels"]["/rtk/ned"]["messages"]
    assert "/rtk/fix" in info["channels"]
    assert info["metadata"]["recording"]["ned_origin"]["latitude_deg"] == pytest.approx(
        32.1133, abs=1e-3
    )


def test_sync_refuses_a_raw_file_that_is_not_raw(tmp_path, data_root):
    synced = tmp_path / "g.mcap"
    _run("import-published", "--root", str(data_root), "--recording", "g", "--out", str(synced))
    out = tmp_path / "o.mcap"
    r = _run("sync", str(synced), "--out", str(out))
    _assert_domain_error(r, out, "not a raw MCAP from ingest")
    r = _run("sync", str(synced), "--out", str(out), "--report", str(tmp_path / "r.txt"))
    assert r.exit_code == 1 and "--report must end in .json" in r.stderr


@pytest.mark.parametrize("pipeline", ["paper", "sample", "missing", "bad"])
def test_the_makefile_s_lean_plan_entry_is_the_plan_verb(tmp_path, repo_root, data_root, pipeline):
    """``python -m morpinet_data.dataset.plan`` (the Makefile's): the verb's stdout, stamps, error
    lines and exit status, in a process that imports no typer, rich or numpy."""
    path = {
        "missing": str(tmp_path / "none.yaml"),
        "bad": str(tmp_path / "bad.yaml"),
    }.get(pipeline, f"pipelines/{pipeline}.yaml")
    (tmp_path / "bad.yaml").write_text("name: x\nrecordings: [{name: h, source: nope}]\n")
    runs = {}
    for how, cmd in (
        ("verb", [sys.executable, "-m", "morpinet_data", "plan"]),
        ("lean", [sys.executable, "-m", "morpinet_data.dataset.plan"]),
    ):
        stamps = tmp_path / how
        args = [path, "--data", str(data_root), "--stamps", str(stamps)]
        r = subprocess.run([*cmd, *args], cwd=repo_root, capture_output=True, text=True)
        found = (
            sorted((p.name, p.read_bytes()) for p in stamps.glob("*")) if stamps.is_dir() else []
        )
        runs[how] = (r.returncode, r.stdout, r.stderr, found)
    assert runs["lean"] == runs["verb"]
    code, out, err, stamps = runs["lean"]
    if pipeline in ("paper", "sample"):
        assert code == 0 and "DATASET_" in out and len(stamps) == 2 and not err
    else:
        assert code == 1 and not out and err.startswith("error: ") and err.count("\n") >= 1
    probe = "import sys, morpinet_data.dataset.plan; print(sorted({'typer', 'rich', 'numpy'} & set(sys.modules)))"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"


def test_plan_and_windows_verbs(tmp_path, repo_root, data_root, monkeypatch):
    monkeypatch.chdir(repo_root)
    r = _run("plan", "pipelines/paper.yaml", "--data", str(data_root))
    assert r.exit_code == 0
    assert "$(PUBLISHED_paper) &:" in r.stdout and "morpinet-data windows" not in r.stdout
    assert "$(CLI) windows pipelines/paper.yaml" in r.stdout
    assert "mcap/synced/published/a.mcap" not in r.stdout  # a is missing: not planned
    bad = tmp_path / "pipelines" / "x.yaml"
    bad.parent.mkdir()
    bad.write_text("name: x\nrecordings: [{name: h, source: published, split: nope}]\n")
    r = _run("windows", str(bad), "--data", str(data_root), "--build", str(tmp_path / "b"))
    _assert_domain_error(
        r, tmp_path / "b" / "datasets" / "x" / "dataset.json", "unknown split 'nope'"
    )
    ok = tmp_path / "pipelines" / "y.yaml"
    ok.write_text("name: y\nrecordings: [{name: e, source: published, split: test}]\n")
    r = _run("windows", str(ok), "--data", str(data_root), "--build", str(tmp_path / "b"))
    _assert_domain_error(
        r,
        tmp_path / "b" / "datasets" / "y" / "dataset.json",
        "synced MCAP of recording 'e' not found",
    )
    assert (
        _run(
            "import-published",
            "--root",
            str(data_root),
            "--recording",
            "e",
            "--out-dir",
            str(tmp_path / "b" / "mcap" / "synced" / "published"),
        ).exit_code
        == 0
    )
    r = _run("windows", str(ok), "--data", str(data_root), "--build", str(tmp_path / "b"))
    assert r.exit_code == 0, r.output
    assert "test: 181 of 181 windows kept (e)" in r.stderr  # (364 - 3) // 2 + 1
    # --import-published: the import in the same process, the same windows.
    card = (tmp_path / "b" / "datasets" / "y" / "dataset.json").read_bytes()
    fused = tmp_path / "c"
    r = _run("windows", str(ok), "--build", str(fused), "--import-published")
    _assert_domain_error(
        r, fused / "datasets" / "y" / "dataset.json", "need the public dataset root"
    )
    r = _run(
        "windows", str(ok), "--data", str(data_root), "--build", str(fused), "--import-published"
    )
    assert r.exit_code == 0, r.output
    assert (fused / "mcap" / "synced" / "published" / "e.arrays").is_file()
    assert (fused / "datasets" / "y" / "dataset.json").read_bytes() == card


def test_verbosity_flags_anywhere_version_and_python_m(tmp_path, sample_dir):
    out = tmp_path / "g.mcap"
    args = [
        "ingest",
        "--imu",
        str(sample_dir / "raw_imu_g_4.csv.gz"),
        "--rtk",
        str(sample_dir / "rtk_g.nmea.gz"),
        "--out",
        str(out),
    ]
    quiet = _run(*args[:3], "-q", *args[3:])  # -q in the middle of the verb's options
    assert quiet.exit_code == 0, quiet.output
    assert quiet.stderr == "" and quiet.stdout.strip() == str(out)
    loud = _run(*args, "--verbose")  # and at the end
    assert loud.exit_code == 0 and "imu 4: 20965 samples kept" in loud.stderr
    assert _run("-q", *args, "-v").exit_code == 2  # not both: a usage error
    assert _run("inspect", str(out), "--json", "-q").exit_code == 0
    # after `--` a -v is an argument, not the flag
    assert _run("inspect", "--", "-v").exit_code == 1
    r = subprocess.run(
        [sys.executable, "-m", "morpinet_data", "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0 and r.stdout.strip().startswith("morpinet-data 0.")


def test_boolean_flags_have_no_value_placeholder():
    r = _run("sync", "--help")
    assert r.exit_code == 0
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines() if ln.strip().startswith("--")}
    for flag in ("--force", "--per-sensor", "--help"):
        assert "<bool>" not in lines[flag] and "BOOLEAN" not in lines[flag], lines[flag]
    assert _run("sync", "x.mcap", "--out", "y.mcap", "--force", "true").exit_code == 2
    assert "--resume" in _run("train", "--help").stdout


def test_a_verb_that_needs_no_torch_does_not_import_it(tmp_path, sample_dir):
    code = (
        "import sys\n"
        "from morpinet_data.cli.app import main\n"
        f"sys.argv = ['morpinet-data', 'ingest', '--imu', {str(sample_dir / 'raw_imu_g_4.csv.gz')!r},"
        f" '--rtk', {str(sample_dir / 'rtk_g.nmea.gz')!r}, '--out', {str(tmp_path / 'g.mcap')!r}]\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "assert 'torch' not in sys.modules, 'torch imported'\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "g.mcap").exists()
