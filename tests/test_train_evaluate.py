"""Training (a few epochs, deterministic) and evaluation on real published recordings.

Datasets are built into tmp_path from the public b, c (as training recordings) and
d, g (test) with the project's own import and windows stages.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch
import yaml

from morpinet_data.dataset.handoff import write_published_mcap
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.dataset.windows import build_dataset
from morpinet_data.errors import MorpinetError
from morpinet_data.evaluation.evaluate import EvalConfig, evaluate
from morpinet_data.ingest.published import load_published
from morpinet_data.model.dnet import load_state_dict_file
from morpinet_data.model.train import TrainConfig, save_model, train_dnet
from morpinet_data.records import Checkpoint, ModelCard, validate_document


@pytest.fixture(scope="module")
def small(tmp_path_factory, data_root):
    root = tmp_path_factory.mktemp("small")
    build = root / "build"
    for t in ("b", "c", "d", "g", "morpi_train/j"):
        write_published_mcap(
            build / "mcap" / "synced" / "published" / f"{t.replace('/', '_')}.mcap",
            load_published(data_root, t),
        )
    (root / "pipelines").mkdir()
    p = root / "pipelines" / "small.yaml"
    p.write_text(
        yaml.safe_dump(
            {
                "schema_version": 1,
                "name": "small",
                "recordings": [
                    {"name": "b", "source": "published", "split": "train"},
                    {"name": "c", "source": "published", "split": "train"},
                    {"name": "d", "source": "published", "split": "test"},
                    {"name": "g", "source": "published", "split": "test"},
                    {"name": "morpi_train/j", "source": "published", "split": "morpi_gain"},
                ],
                "training": {"epochs": 3, "batch_size": 256, "val_recordings": ["c"]},
            }
        )
    )
    pipe = load_pipeline(p, data_root)
    build_dataset(pipe, build, build / "datasets" / "small")
    return pipe, build


def test_training_is_deterministic_and_learns(small, tmp_path):
    pipe, build = small
    cfg = TrainConfig.from_pipeline(pipe.training)
    ds = build / "datasets" / "small"
    a = train_dnet(ds, cfg)
    b = train_dnet(ds, cfg)
    for k, v in a.model.state_dict().items():
        assert torch.equal(v, b.model.state_dict()[k]), k
    assert a.curve[-1]["train_l1_m"] < a.curve[0]["train_l1_m"]
    assert a.windows["val"] > 0 and a.windows["train"] > 0
    meta = save_model(a, cfg, ds, tmp_path / "m")
    assert meta.dataset["dataset_json_sha256"] and len(meta.curve) == 3
    # The default numerical path, recorded (tests/model/test_reproducible.py: its bits).
    assert meta.hyper_parameters["numerics"] == "pinned"
    assert meta.numerics is not None and meta.numerics["mode"] == "pinned"
    assert meta.numerics["aten_cpu_capability"] == "DEFAULT"
    assert (tmp_path / "m" / "curve.png").exists()
    assert ModelCard.read(tmp_path / "m" / "model.json") == meta
    rows = (tmp_path / "m" / "curve.csv").read_text().splitlines()
    assert rows[0] == "epoch,train_l1_m,val_l1_m,val_rmse_m,lr" and len(rows) == 4
    assert float(rows[3].split(",")[1]) == a.curve[2]["train_l1_m"]
    # weights.pt is a bare state_dict: it loads like the published file.
    load_state_dict_file(tmp_path / "m" / "weights.pt")
    paper = train_dnet(ds, TrainConfig.from_pipeline(pipe.training, validation="paper", epochs=1))
    assert paper.windows["val"] == round(0.1 * (paper.windows["train"] + paper.windows["val"]))


def test_by_recording_validation_needs_a_training_recording(small):
    pipe, build = small
    cfg = TrainConfig.from_pipeline(pipe.training, val_recordings=["zz"])
    with pytest.raises(MorpinetError, match="none of \\['zz'\\] is in the training split") as e:
        train_dnet(build / "datasets" / "small", cfg)
    assert "training.val_recordings, or use --validation paper" in str(e.value)  # the remedy
    with pytest.raises(MorpinetError, match="unknown key"):
        TrainConfig.from_pipeline({"epochz": 3})


def test_evaluate_every_method_with_the_published_weights(small, data_root):
    pipe, build = small
    model = load_state_dict_file(data_root / "weights" / "Dnet_weights.pth")
    metrics, tracks = evaluate(pipe, build, model, {"source": "published"}, EvalConfig())
    assert set(metrics["trajectories"]) == {"d", "g"}
    assert set(metrics["recordings"]) == {f"{t}_{i}" for t in "dg" for i in "12345"}
    ov = metrics["overall"]
    for m in ("MoRPINet", "MoRPI-A", "MoRPI-G", "INS-2D", "INS-3D"):
        assert ov[m]["prmse_m"] > 0 and ov[m]["pmae_m"] <= ov[m]["prmse_m"]
    # The ordering the paper reports: MoRPINet < MoRPI-A < MoRPI-G << INS.
    assert ov["MoRPINet"]["prmse_m"] < ov["MoRPI-A"]["prmse_m"] < ov["MoRPI-G"]["prmse_m"]
    assert ov["MoRPI-G"]["prmse_m"] < ov["INS-2D"]["prmse_m"]
    assert 0.015 < ov["dnet"]["drmse_m"] < 0.03
    fused = ov["MoRPINet-fused"]  # all 5 IMUs at once
    assert 0 < fused["pmae_m"] <= fused["prmse_m"]
    assert set(metrics["trajectories"]["d"]["MoRPINet-fused"]) >= {"prmse_m", "pmae_m", "imus"}
    assert metrics["morpi_gain"]["source"].startswith("gain crops")
    assert tracks["d"].gt.shape[1] == 2
    json.dumps(metrics)  # JSON-ready
    causal = evaluate(pipe, build, model, {}, EvalConfig(lookahead_windows=0, heading="madgwick"))[
        0
    ]
    assert causal["config"]["heading"] == "madgwick"
    assert causal["overall"]["MoRPINet"]["prmse_m"] < ov["MoRPI-G"]["prmse_m"]


def _train_cmd(pipe, build, out, *extra):
    return [
        sys.executable,
        "-m",
        "morpinet_data",
        "train",
        str(pipe.path),
        "--build",
        str(build),
        "--out",
        str(out),
        "--log-every",
        "2",
        *extra,
    ]


def test_resume_after_sigkill_gives_byte_identical_weights(tiny, tmp_path):
    """A run killed (SIGKILL) after epoch 2 of 4, then `train --resume`, ends with the same
    weights.pt bytes as an uninterrupted run; the killed run left curve.csv and a checkpoint."""
    pipe, build = tiny
    whole = tmp_path / "whole"
    r = subprocess.run(_train_cmd(pipe, build, whole), capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    # stderr is not a terminal: one line per 2 epochs, with elapsed time and ETA
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("train: ")]
    assert [ln.split(",")[0] for ln in lines] == ["train: 2/4 (50%)", "train: 4/4 (100%)"]
    assert all("elapsed" in ln and "ETA" in ln for ln in lines)
    assert not (whole / "checkpoint.pt").exists()  # removed once the model is saved

    killed = tmp_path / "killed"
    p = subprocess.Popen(_train_cmd(pipe, build, killed), stderr=subprocess.DEVNULL)
    meta = killed / "checkpoint.json"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None:
        if meta.exists() and Checkpoint.read(meta).epochs_done >= 2:
            break
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert p.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    done = Checkpoint.read(meta).epochs_done
    assert 2 <= done < 4 and not (killed / "weights.pt").exists()
    assert validate_document("record.checkpoint", json.loads(meta.read_text())) == []
    assert len((killed / "curve.csv").read_text().splitlines()) - 1 >= done
    r = subprocess.run(
        _train_cmd(pipe, build, killed, "--resume"), capture_output=True, text=True, check=False
    )
    assert r.returncode == 0, r.stderr
    assert "resumed after epoch" in r.stderr
    assert (killed / "weights.pt").read_bytes() == (whole / "weights.pt").read_bytes()
    a, b = ModelCard.read(whole / "model.json"), ModelCard.read(killed / "model.json")
    assert a.curve == b.curve and a.weights_sha256 == b.weights_sha256
    assert (killed / "curve.csv").read_bytes() == (whole / "curve.csv").read_bytes()


def test_resume_refuses_a_checkpoint_of_other_settings(tiny, tmp_path):
    pipe, build = tiny
    out, ds = tmp_path / "m", build / "datasets" / "tiny"
    train_dnet(ds, TrainConfig.from_pipeline(pipe.training, epochs=1), checkpoint_dir=out)
    other = TrainConfig.from_pipeline(pipe.training, epochs=2, seed=1)
    with pytest.raises(MorpinetError, match="checkpoint of other training settings"):
        train_dnet(ds, other, checkpoint_dir=out, resume=True)


def test_resume_refuses_a_file_that_is_not_a_checkpoint(tiny, tmp_path):
    """A checkpoint.pt torch can load but without this tool's 'meta' record (a list, or
    a dict without it) is one MorpinetError, not an AttributeError; random bytes too."""
    import torch

    pipe, build = tiny
    out, ds = tmp_path / "m", build / "datasets" / "tiny"
    out.mkdir()
    cfg = TrainConfig.from_pipeline(pipe.training, epochs=1)
    for obj in ({"meta": [1, 2]}, {"x": 1}, [1]):
        torch.save(obj, out / "checkpoint.pt")
        with pytest.raises(MorpinetError, match="not a training checkpoint of this tool"):
            train_dnet(ds, cfg, checkpoint_dir=out, resume=True)
    (out / "checkpoint.pt").write_bytes(bytes(range(256)) * 4)
    with pytest.raises(
        MorpinetError, match=r"not a readable training checkpoint \([^\n]{1,160}\)$"
    ):
        train_dnet(ds, cfg, checkpoint_dir=out, resume=True)


def _weights_digest(result) -> str:
    import hashlib

    h = hashlib.sha256()
    for _, v in sorted(result.model.state_dict().items()):
        h.update(v.numpy().tobytes())
    return h.hexdigest()


def test_batch_parts_give_the_same_bits_on_one_core_or_two(tiny, tmp_path):
    """batch_split 2 (the default): each batch's two parts on two threads, or one after the
    other where the process has one core (a fresh process pinned to CPU 0): the same weights.
    batch_split 1 is a different, equally deterministic run; both learn."""
    if not hasattr(os, "sched_setaffinity"):
        pytest.skip("no CPU affinity on this platform")
    pipe, build = tiny
    ds = build / "datasets" / "tiny"
    cfg = TrainConfig.from_pipeline(pipe.training, epochs=2)
    assert cfg.batch_split == 2
    two = train_dnet(ds, cfg)
    code = (
        "import os, sys, hashlib; os.sched_setaffinity(0, {0}); "
        "from pathlib import Path; from morpinet_data.model.train import TrainConfig, train_dnet; "
        f"r = train_dnet(Path({str(ds)!r}), TrainConfig.from_pipeline({pipe.training!r}, epochs=2)); "
        "h = hashlib.sha256(); "
        "[h.update(v.numpy().tobytes()) for _, v in sorted(r.model.state_dict().items())]; "
        "print(h.hexdigest())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == _weights_digest(two)
    one = train_dnet(ds, TrainConfig.from_pipeline(pipe.training, epochs=2, batch_split=1))
    assert _weights_digest(one) != _weights_digest(two)
    for r in (one, two):
        assert r.curve[-1]["train_l1_m"] < r.curve[0]["train_l1_m"]
    # The two runs see the same batches and masks: their losses agree to float rounding.
    assert one.curve[0]["train_l1_m"] == pytest.approx(two.curve[0]["train_l1_m"], rel=1e-4)
    with pytest.raises(ValueError, match="batch_split"):
        TrainConfig(batch_split=0)


def test_validation_in_blocks_is_one_pass_on_any_number_of_threads(small, data_root):
    """Validation errors in blocks of VAL_BLOCK_ROWS windows, on two threads or on one, are
    the bits of one pass over all windows (the published weights on the small dataset's
    training windows, more than one block)."""
    from concurrent.futures import ThreadPoolExecutor

    from morpinet_data.dataset.windows import load_split
    from morpinet_data.model.train import VAL_BLOCK_ROWS, deterministic_torch, validation_errors

    _, build = small
    data = load_split(build / "datasets" / "small", "train")
    assert data.x.shape[0] > VAL_BLOCK_ROWS  # two blocks, the second a partial one
    deterministic_torch(1)
    model = load_state_dict_file(data_root / "weights" / "Dnet_weights.pth").eval()
    with torch.no_grad():
        one_pass = model(data.x).squeeze(1) - data.dist_m
    with ThreadPoolExecutor(max_workers=2) as pool:
        threaded = validation_errors(model, data.x, data.dist_m, pool)
    assert torch.equal(threaded, one_pass)
    assert torch.equal(validation_errors(model, data.x, data.dist_m), one_pass)
    assert validation_errors(model, data.x[:0], data.dist_m[:0]).shape == (0,)
