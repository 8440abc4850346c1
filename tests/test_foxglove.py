"""Seeing it in Foxglove: one timeline, results MCAP, the shipped layout, covariance, navigate.

Real data: ``make evaluate`` on the embedded sample (raw g, IMUs 4 and 5) into a
temporary build; the published trajectories d, e, f, g imported from ../shared;
RTK variants written at test time from the sample's own fixes (an RTKLIB .pos by
the project's writer, the NMEA log with a GST sentence added after each GGA).
Every ``foxglove.*`` message is validated against the official Foxglove JSON
Schemas vendored in ``tests/foxglove_schemas`` (MIT, see its LICENSE).
"""

from __future__ import annotations

import gzip
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from typer.testing import CliRunner

from morpinet_data.cli.app import app
from morpinet_data.dataset.handoff import write_published_mcap
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.evaluation.evaluate import EvalConfig, _recording
from morpinet_data.evaluation.stream import dnet_predictor, navigate
from morpinet_data.ingest.dot_csv import read_dot_csv
from morpinet_data.ingest.published import load_published
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.ingest.rtk.nmea import nmea_checksums
from morpinet_data.mcap.raw import read_raw
from morpinet_data.mcap.reader import read_mcap, read_topic_frame
from morpinet_data.mcap.synced import read_synced
from morpinet_data.model.dnet import load_state_dict_file
from morpinet_data.scale.raw_ingest import write_raw_mcap
from morpinet_data.synth.pos import write_pos

OFFICIAL = Path(__file__).parent / "foxglove_schemas"
FIVE_MIN_NS = 300 * 10**9
TOLERANCE_M = 1e-6


@pytest.fixture(scope="module")
def validators() -> dict[str, jsonschema.protocols.Validator]:
    out = {}
    for p in OFFICIAL.glob("*.json"):
        doc = json.loads(p.read_text())
        jsonschema.Draft202012Validator.check_schema(doc)
        out[doc["title"]] = jsonschema.Draft202012Validator(doc)
    return out


def _validate_file(path: Path, validators) -> dict[str, int]:
    """Validate every foxglove.* message of ``path``; counts per schema."""
    seen: dict[str, int] = {}
    own: dict[str, jsonschema.protocols.Validator] = {}
    with open(path, "rb") as f:
        for schema, _, msg in make_reader(f, validate_crcs=True).iter_messages():
            if schema.name in ("morpinet.EvalWindow", "morpinet.NavWindow"):  # embedded schemas
                if schema.name not in own:
                    own[schema.name] = jsonschema.Draft202012Validator(json.loads(schema.data))
                own[schema.name].validate(json.loads(msg.data))
                seen[schema.name] = seen.get(schema.name, 0) + 1
            if not schema.name.startswith("foxglove."):
                continue
            assert schema.name in validators, f"{path.name}: no official schema for {schema.name}"
            validators[schema.name].validate(json.loads(msg.data))
            seen[schema.name] = seen.get(schema.name, 0) + 1
    return seen


@pytest.fixture(scope="module")
def built(tmp_path_factory, repo_root) -> Path:
    """``make evaluate`` on the embedded sample, in a temporary build."""
    build = tmp_path_factory.mktemp("build")
    env = {k: v for k, v in os.environ.items() if not k.startswith("MAKE")}
    r = subprocess.run(
        ["make", "-C", str(repo_root), f"BUILD={build}", "evaluate"],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return build


def test_sample_files_span_their_recording(built):
    raw_path = built / "mcap" / "raw" / "g.mcap"
    raw = read_raw(raw_path)
    rtk = int(raw.rtk_utc_ns[-1] - raw.rtk_utc_ns[0])
    imu = max(int(s.device_time_ns[-1] - s.device_time_ns[0]) for s in raw.imus.values())
    length = max(rtk, imu)
    spans = {}
    for kind in ("raw", "synced"):
        c = read_mcap(built / "mcap" / kind / "g.mcap")
        spans[kind] = c.end_ns - c.start_ns
        assert spans[kind] <= length + FIVE_MIN_NS, (kind, spans[kind], length)
    print(
        f"recording {length / 1e9:.2f} s; raw {spans['raw'] / 1e9:.2f} s, synced {spans['synced'] / 1e9:.2f} s"
    )


def test_results_mcap_opens_with_the_official_reader(built):
    path = built / "reports" / "sample" / "g.mcap"
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages())
    assert n == summary.statistics.message_count > 0
    with open(path, "rb") as f:  # the non-seeking reader checks the data-section CRC
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages()) == n
    topics = read_mcap(path).topics
    for stem in ("gt", "morpinet/4", "morpinet/5", "morpi_a/4", "ins_3d/5", "morpinet_fused"):
        for leaf, schema in (
            ("pose", "foxglove.PoseInFrame"),
            ("path", "foxglove.PosesInFrame"),
            ("fix", "foxglove.LocationFix"),
        ):
            assert topics[f"/{stem}/{leaf}"][0] == schema
    assert topics["/tf"][0] == "foxglove.FrameTransform"
    assert topics["/eval/4"][2] == topics["/gt/pose"][2] > 150


READERS = Path(__file__).parent / "reference_readers"


def _typescript_read(paths: list[Path]) -> list[dict]:
    """``paths`` through the TypeScript reference reader (``reference_readers/read_mcap.js``)."""
    node = shutil.which("node")
    if node is None or not (READERS / "node_modules" / "@mcap" / "core").is_dir():
        pytest.skip(
            "the TypeScript MCAP reader is not installed: make reference-readers (needs node, npm)"
        )
    r = subprocess.run(
        [node, str(READERS / "read_mcap.js"), *map(str, paths)],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    out: list[dict] = json.loads(r.stdout)
    return out


def test_every_mcap_reads_in_foxglove_s_reader(built, tmp_path, data_root):
    """The raw, synced and results MCAPs of the sample chain, and a published synced one,
    read by @mcap/core (the TypeScript reference reader Foxglove uses; pinned in
    reference_readers/): every message of every channel (chunk CRCs validated, each JSON
    payload parsed), the statistics' counts, the metadata records, and the stream
    reader over the whole file, all as this project's reader gives them."""
    pub = tmp_path / "published_g.mcap"
    write_published_mcap(pub, load_published(data_root, "g"))
    paths = [*sorted(built.rglob("*.mcap")), pub]
    assert len(paths) >= 4
    decoded = 0
    for path, got in zip(paths, _typescript_read(paths), strict=True):
        ours = read_mcap(path)
        assert got["errors"] == [], (path.name, got["errors"])
        assert got["topics"] == {t: n for t, (_, _, n) in ours.topics.items() if n}, path
        assert got["stream_messages"] == sum(n for _, _, n in ours.topics.values()) > 0
        assert got["metadata"] == list(ours.metadata), path
        # The CDR channels (the synced IMU streams) as Foxglove's own ROS 2 decoder
        # (@foxglove/rosmsg2-serialization) reads them: every message, the same values.
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        cdr = {c.topic for c in summary.channels.values() if c.message_encoding == "cdr"}
        assert set(got["decoded"]) == cdr, path
        for topic, dec in got["decoded"].items():
            frame = read_topic_frame(path, topic)
            assert dec["count"] == frame.height and dec["trailing"] == 0
            body = frame.drop("log_time_ns")
            ints = {c for c, t in body.schema.items() if t.is_integer()}  # BigInt: as text
            for row, js in ((0, dec["first"]), (-1, dec["last"])):
                want = body.row(row, named=True)
                assert {k: int(v) if k in ints else v for k, v in js.items()} == want
            assert set(dec["sums"]) == set(body.columns)
            for col in body.columns:
                assert dec["sums"][col] == pytest.approx(body[col].sum(), rel=1e-9, abs=1e-9)
            decoded += 1
    # The raw (2 IMUs), synced (2) and results (2) files of the sample, the import (5).
    assert decoded >= 11


def test_results_tracks_equal_the_metrics(built):
    """The error topic reproduces metrics.json's PRMSE (the file holds the evaluated numbers)."""
    path = built / "reports" / "sample" / "g.mcap"
    metrics = json.loads((built / "reports" / "sample" / "metrics.json").read_text())
    with open(path, "rb") as f:
        rows = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/eval/4"])]
    err = np.array([r["morpinet_error_m"] for r in rows])
    assert np.sqrt(np.mean(err**2)) == pytest.approx(
        metrics["recordings"]["g_4"]["MoRPINet"]["prmse_m"], rel=1e-12
    )


def test_every_foxglove_message_validates(built, validators, tmp_path, data_root, sample_dir):
    counts: dict[str, dict[str, int]] = {}
    for path in sorted(built.rglob("*.mcap")):
        counts[str(path.relative_to(built))] = _validate_file(path, validators)
    pub = tmp_path / "published_g.mcap"
    write_published_mcap(pub, load_published(data_root, "g"))
    counts["published g"] = _validate_file(pub, validators)
    # RTK logs with stated sigmas: covariance type 2.
    fixes = read_rtk_log(sample_dir / "rtk_g.nmea.gz")
    d = fixes.data
    q = np.where(np.arange(d.height) % 50 < 45, 1, 2)  # fixed, with float stretches
    pos = tmp_path / "g.pos"
    write_pos(
        pos,
        d["utc_ns"].to_numpy(),
        d["latitude_deg"].to_numpy(),
        d["longitude_deg"].to_numpy(),
        d["height_m"].to_numpy(),
        q,
        d["satellites"].to_numpy(),
    )
    e4 = read_dot_csv(sample_dir / "raw_imu_g_4.csv.gz")
    raw_pos = tmp_path / "raw_pos.mcap"
    write_raw_mcap(raw_pos, "g", [e4], read_rtk_log(pos))
    counts["raw with .pos"] = _validate_file(raw_pos, validators)
    assert all(n > 0 for c in counts.values() for n in c.values())
    seen = {name for c in counts.values() for name in c if name.startswith("foxglove.")}
    assert seen == {
        "foxglove.LocationFix",
        "foxglove.PoseInFrame",
        "foxglove.PosesInFrame",
        "foxglove.FrameTransform",
    }
    print(json.dumps(counts, indent=1))


def _fix_messages(path: Path) -> list[dict]:
    with open(path, "rb") as f:
        return [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/rtk/fix"])]


def test_covariance_from_rtklib_sigmas_and_colour_by_quality(tmp_path, sample_dir):
    fixes = read_rtk_log(sample_dir / "rtk_g.nmea.gz")
    d = fixes.data
    q = np.where(np.arange(d.height) % 50 < 45, 1, 2)
    pos = tmp_path / "g.pos"
    write_pos(
        pos,
        d["utc_ns"].to_numpy(),
        d["latitude_deg"].to_numpy(),
        d["longitude_deg"].to_numpy(),
        d["height_m"].to_numpy(),
        q,
        d["satellites"].to_numpy(),
    )
    sdn, sde, sdu = (float(x) for x in pos.read_text().splitlines()[3].split()[7:10])
    out = tmp_path / "raw.mcap"
    write_raw_mcap(out, "g", [read_dot_csv(sample_dir / "raw_imu_g_4.csv.gz")], read_rtk_log(pos))
    msgs = _fix_messages(out)
    assert {m["position_covariance_type"] for m in msgs} == {2}
    cov = np.array([m["position_covariance"] for m in msgs])
    assert np.allclose(cov[:, [0, 4, 8]], [sde**2, sdn**2, sdu**2], rtol=1e-12)
    colours = {(json.dumps(m["color"], sort_keys=True)) for m in msgs}
    assert len(colours) == 2  # fixed and float epochs are told apart
    fixed = [m["color"] for m, qq in zip(msgs, q, strict=True) if qq == 1]
    assert fixed[0]["g"] > fixed[0]["r"]  # fixed is green
    # Sync keeps the stated covariance on the synced /rtk/fix.
    raw = read_raw(out)
    assert np.allclose(raw.sigma_neu_m, [sdn, sde, sdu])


def test_covariance_from_nmea_gst_else_the_default(tmp_path, sample_dir):
    lines = gzip.decompress((sample_dir / "rtk_g.nmea.gz").read_bytes()).decode().splitlines()
    out_lines, sig = [], []
    for i, line in enumerate(lines):
        out_lines.append(line)
        if "GGA," in line and i % 4 == 0:  # every other epoch gets a GST
            tod = line.split(",")[1]
            s = (0.011 + 0.001 * (i % 7), 0.013, 0.031)
            body = f"GNGST,{tod},0.02,0.02,0.01,45.0,{s[0]:.3f},{s[1]:.3f},{s[2]:.3f}"
            out_lines.append(f"${body}*{int(nmea_checksums([body])[0]):02X}")
            sig.append((tod, s))
    nmea = tmp_path / "g.nmea"
    nmea.write_text("\n".join(out_lines) + "\n")
    out = tmp_path / "raw.mcap"
    write_raw_mcap(out, "g", [read_dot_csv(sample_dir / "raw_imu_g_4.csv.gz")], read_rtk_log(nmea))
    msgs = _fix_messages(out)
    types = [m["position_covariance_type"] for m in msgs]
    assert types.count(2) == len(sig) and types.count(1) == len(msgs) - len(sig)
    stated = [m for m in msgs if m["position_covariance_type"] == 2]
    for m, (_, s) in zip(stated, sig, strict=True):
        # ENU diagonal: east = longitude sigma, north = latitude sigma, up = altitude sigma
        assert m["position_covariance"][0] == pytest.approx(float(f"{s[1]:.3f}") ** 2)
        assert m["position_covariance"][4] == pytest.approx(float(f"{s[0]:.3f}") ** 2)
        assert m["position_covariance"][8] == pytest.approx(float(f"{s[2]:.3f}") ** 2)
    default = next(m for m in msgs if m["position_covariance_type"] == 1)
    assert default["position_covariance"][0] == pytest.approx(0.02**2)  # fixed: 2 cm documented


def _layout_refs(layout: dict) -> list[tuple[str, str | None]]:
    """(topic, field path or None) of every topic reference in a Foxglove layout."""
    refs: list[tuple[str, str | None]] = []
    for pid, cfg in layout["configById"].items():
        kind = pid.split("!")[0]
        if kind == "Plot":
            for p in cfg["paths"]:
                topic, _, field = p["value"].partition(".")
                refs.append((topic, field))
        elif kind == "RawMessages":
            topic, _, field = cfg["topicPath"].partition(".")
            refs.append((topic, field or None))
        elif kind == "3D":
            refs += [(t, None) for t in cfg["topics"]]
        elif kind == "map":
            refs += [(t, None) for t in (*cfg["topicColors"], *cfg["disabledTopics"])]
            refs.append((cfg["followTopic"], None))
    return refs


def test_shipped_layout_names_only_what_make_evaluate_writes(built, repo_root):
    layout = json.loads((repo_root / "foxglove" / "morpinet.layout.json").read_text())
    path = built / "reports" / "sample" / "g.mcap"
    topics = read_mcap(path).topics
    refs = _layout_refs(layout)
    kinds = {pid.split("!")[0] for pid in layout["configById"]}
    assert {"3D", "map", "Plot", "RawMessages"} <= kinds
    assert len(refs) > 10
    fields: dict[str, set[str]] = {}
    with open(path, "rb") as f:
        wanted = sorted({t for t, _ in refs if t in topics})
        ros2 = pytest.importorskip("mcap_ros2.decoder").DecoderFactory()  # the dev extra
        for schema, ch, m in make_reader(f).iter_messages(topics=wanted):
            if ch.message_encoding == "cdr":  # the IMU stream, decoded by mcap-ros2-support
                decoded = ros2.decoder_for("cdr", schema)(m.data)
                fields.setdefault(ch.topic, set()).update(decoded.__slots__)
            else:
                fields.setdefault(ch.topic, set()).update(json.loads(m.data))
    for topic, field in refs:
        assert topic in topics, f"layout names {topic}, not in {path.name}"
        if field:
            assert field in fields[topic], f"layout names {topic}.{field}"
    plotted = {f"{t}.{f}" for t, f in refs if f}
    assert {"/imu/4.gyro_z_rps", "/eval/4.dnet_distance_m", "/eval/4.gt_distance_m"} <= plotted
    assert "/eval/4.morpinet_error_m" in plotted


MODEL = Path(__file__).resolve().parents[1] / "models" / "paper"


def _batch_vs_stream(
    synced_path: Path, pipeline: Path, name: str, backend: str, tmp: Path, data: Path | None = None
):
    pipe = load_pipeline(pipeline, data_root=data)
    rec = next(r for r in pipe.recordings if r.name == name)
    model = load_state_dict_file(MODEL / "weights.pt")
    _, tracks = _recording(
        model, rec, read_synced(synced_path), pipe, EvalConfig(lookahead_windows=0), {}
    )
    predict, used = dnet_predictor(MODEL, backend)
    res = navigate(synced_path, tmp / f"{name}_nav.mcap", predict, used, keep_positions=True)
    worst = 0.0
    for imu_id, est in tracks.methods.items():
        assert np.array_equal(res.start_epoch[imu_id], tracks.windows.start_epoch)
        worst = max(worst, float(np.abs(res.positions_en_m[imu_id] - est["MoRPINet"].en_m).max()))
    return worst, res


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_navigate_equals_batch_on_the_sample(built, repo_root, tmp_path, backend, validators):
    synced = built / "mcap" / "synced" / "g.mcap"
    worst, res = _batch_vs_stream(
        synced, repo_root / "pipelines" / "sample.yaml", "g", backend, tmp_path
    )
    print(f"sample g ({res.backend}): max |stream - batch| = {worst:.2e} m")
    assert worst <= TOLERANCE_M
    assert res.windows == {"4": 209, "5": 209}
    lat = res.latency_summary()
    assert 0 < lat["p50_us"] <= lat["p99_us"] <= lat["max_us"] * 1.0024
    seen = _validate_file(tmp_path / "g_nav.mcap", validators)
    assert seen["foxglove.PoseInFrame"] == seen["foxglove.LocationFix"] == 2 * 209


@pytest.mark.parametrize("traj", ["d", "e", "f", "g"])
def test_navigate_equals_batch_on_the_paper_test_recordings(tmp_path, data_root, repo_root, traj):
    synced = tmp_path / f"{traj}.mcap"
    write_published_mcap(synced, load_published(data_root, traj))
    worst, res = _batch_vs_stream(
        synced, repo_root / "pipelines" / "paper.yaml", traj, "auto", tmp_path, data_root
    )
    print(f"{traj} ({res.backend}): max |stream - batch| = {worst:.2e} m over {res.windows}")
    assert worst <= TOLERANCE_M
    assert len(res.windows) == 5


def test_navigate_cli(built, tmp_path, validators):
    synced = built / "mcap" / "synced" / "g.mcap"
    out = tmp_path / "nav.mcap"
    r = CliRunner().invoke(app, ["navigate", str(synced), "--model", str(MODEL), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "latency per window p50" in r.stderr and "onnxruntime" in r.stderr
    assert "peak memory" in r.stderr
    assert _validate_file(out, validators)["foxglove.PoseInFrame"] == 418
    # A raw MCAP is not a synced one: one line, nothing written.
    bad = tmp_path / "bad.mcap"
    r = CliRunner().invoke(
        app,
        [
            "navigate",
            str(built / "mcap" / "raw" / "g.mcap"),
            "--model",
            str(MODEL),
            "--out",
            str(bad),
        ],
    )
    assert r.exit_code == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "not a synced MCAP" in lines[0]
    assert not bad.exists() and not list(tmp_path.glob(".bad.mcap*"))
    # A synced MCAP with a damaged chunk (bytes flipped at test time): one line, nothing written.
    data = bytearray(synced.read_bytes())
    with open(synced, "rb") as f:
        chunk = sorted(
            make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )[1]
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2  # inside the compressed records
    data[mid] ^= 0xFF
    data[mid + 1] ^= 0x55
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    r = CliRunner().invoke(
        app, ["navigate", str(damaged), "--model", str(MODEL), "--out", str(bad)]
    )
    assert r.exit_code == 1, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    # zstd refuses the frame, or it decodes and the chunk's CRC refuses the records
    # (which, depends on what the flipped bytes hit).
    assert len(lines) == 1 and re.match(
        rf"error: {re.escape(str(damaged))}: (corrupt MCAP|chunk at offset \d+: CRC mismatch)",
        lines[0],
    ), r.stderr
    assert not bad.exists() and not list(tmp_path.glob(".bad.mcap*"))


def test_publisher_protocol_results_mcap_carries_each_track_at_its_own_times(
    built, repo_root, tmp_path, validators
):
    """``evaluate --protocol publisher``: the publisher's MoRPI has one point per step (its
    own times), the other methods one per test window; every message validates."""
    from morpinet_data import api

    out = tmp_path / "publisher"
    res = api.evaluate(
        repo_root / "pipelines" / "sample.yaml",
        model_dir=repo_root / "models" / "paper",
        build=built,
        out=out,
        protocol="publisher",
    )
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["config"]["protocol"] == "publisher"
    assert sorted(p.name for p in out.iterdir()) == ["g.mcap", "g.png", "metrics.json", "report.md"]
    assert res.report == out / "report.md"
    seen = _validate_file(out / "g.mcap", validators)
    assert seen["foxglove.PoseInFrame"] > 0
    windows = read_topic_frame(out / "g.mcap", "/eval/4")
    assert windows.height == 209
    assert "morpinet_error_m" in windows.columns
    assert "morpi_a_error_m" not in windows.columns  # no point of its track at a window end
    row = doc["recordings"]["g_4"]
    for mode in ("a", "g"):
        steps = row[f"MoRPI-{mode.upper()}_steps"]["steps"]
        with open(out / "g.mcap", "rb") as f:
            times = [
                m.log_time
                for _, _, m in make_reader(f).iter_messages(topics=[f"/morpi_{mode}/4/pose"])
            ]
        assert len(times) == steps + 1  # the start point, then the end of each step
        assert times == sorted(times) and len(set(times)) == len(times)
    with open(out / "g.mcap", "rb") as f:
        net = [m.log_time for _, _, m in make_reader(f).iter_messages(topics=["/morpinet/4/pose"])]
    assert net == windows["log_time_ns"].to_list()


def test_a_failed_evaluate_leaves_its_report_folder_as_it_was(tmp_path):
    """The report folder's outputs are written as one set: a failure part-way leaves none."""
    from morpinet_data.core.atomic import staged_outputs

    out = tmp_path / "report"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    with (
        pytest.raises(ValueError, match="the results writer failed"),
        staged_outputs(out, last=("metrics.json",)) as staging,
    ):
        (staging / "d.png").write_bytes(b"png")
        (staging / "metrics.json").write_text('{"new": 1}')
        raise ValueError("the results writer failed")
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
    assert (out / "metrics.json").read_text() == "{}"
    with staged_outputs(out, last=("metrics.json",)) as staging:
        (staging / "d.png").write_bytes(b"png")
        (staging / "metrics.json").write_text('{"new": 1}')
    assert sorted(p.name for p in out.iterdir()) == ["d.png", "metrics.json"]
    assert (out / "metrics.json").read_text() == '{"new": 1}'
