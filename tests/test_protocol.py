"""The two evaluation protocols on the real test trajectories, and their building blocks.

The publisher's figures (its own code, the published weights, d-g): MoRPINet PRMSE
1.923 m / PMAE 1.593 m, MoRPI-A 2.89 m, MoRPI-G 6.30 m, D-Net over 3,870 windows
(../shared/datasets/morpinet-public/README.md). The published arrays are imported into
tmp_path with the project's own writer.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.linalg import expm

from morpinet_data.dataset.handoff import write_published_mcap
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.dataset.windows import build_dataset
from morpinet_data.evaluation.evaluate import EvalConfig, evaluate
from morpinet_data.evaluation.protocols import compared_errors, publisher_psi0, window_headings
from morpinet_data.ingest.published import load_published
from morpinet_data.model.dnet import load_state_dict_file
from morpinet_data.nav.morpi import strapdown_heading

TESTS = ("d", "e", "f", "g")
CROPS = ("morpi_train/a", "morpi_train/j", "morpi_train/k", "morpi_train/n")


@pytest.fixture(scope="module")
def paper_test(tmp_path_factory, data_root):
    root = tmp_path_factory.mktemp("protocol")
    build = root / "build"
    for t in ("b", *TESTS, *CROPS):
        write_published_mcap(
            build / "mcap" / "synced" / "published" / f"{t.replace('/', '_')}.mcap",
            load_published(data_root, t),
        )
    recs = [{"name": "b", "source": "published", "split": "train"}]
    recs += [{"name": t, "source": "published", "split": "test"} for t in TESTS]
    recs += [{"name": c, "source": "published", "split": "morpi_gain"} for c in CROPS]
    p = root / "protocol.yaml"
    p.write_text(yaml.safe_dump({"schema_version": 1, "name": "protocol", "recordings": recs}))
    pipe = load_pipeline(p, data_root)
    build_dataset(pipe, build, build / "datasets" / "protocol")
    model = load_state_dict_file(data_root / "weights" / "Dnet_weights.pth")
    return pipe, build, model


def test_publisher_protocol_reproduces_the_publishers_figures(paper_test):
    pipe, build, model = paper_test
    m, _ = evaluate(pipe, build, model, {}, EvalConfig(protocol="publisher"))
    ov = m["overall"]
    assert ov["MoRPINet"]["prmse_m"] == pytest.approx(1.923, abs=0.002)
    assert ov["MoRPINet"]["pmae_m"] == pytest.approx(1.593, abs=0.002)
    assert ov["MoRPI-A"]["prmse_m"] == pytest.approx(2.89, rel=0.02)
    assert ov["MoRPI-G"]["prmse_m"] == pytest.approx(6.30, rel=0.02)
    assert ov["dnet"]["windows"] == 3870  # each recording's last window dropped
    assert ov["dnet"]["drmse_m"] == pytest.approx(0.0225, abs=5e-5)
    assert m["config"]["protocol"] == "publisher"


@pytest.fixture(scope="module")
def honest(paper_test):
    pipe, build, model = paper_test
    return evaluate(pipe, build, model, {}, EvalConfig())


def test_honest_protocol_gives_the_published_models_own_figure(honest):
    m, tracks = honest
    ov = m["overall"]
    assert ov["MoRPINet"]["prmse_m"] == pytest.approx(2.06, abs=0.03)
    assert ov["dnet"]["windows"] == 3890
    # f straddles due west: the honest heading has no jump of ~2 pi between windows.
    psi = tracks["f"].dnet["2"].heading_rad
    assert np.abs(np.diff(psi)).max() < 1.0


def test_window_headings_publisher_mean_wraps_and_honest_does_not():
    # A yaw sweeping through due west (pi from East) over the second window.
    yaw = np.linspace(0.0, 0.4, 96)
    starts = np.array([0, 24, 48])
    psi0 = 2.9
    honest = window_headings(yaw, starts, psi0, EvalConfig(), 24, 24)
    pub = window_headings(
        yaw,
        starts,
        publisher_psi0(np.sin(psi0), np.cos(psi0)),
        EvalConfig(protocol="publisher"),
        24,
        24,
    )
    assert pub[0] == pytest.approx(round(psi0, 4))
    assert honest[1] == pytest.approx(psi0 + yaw[48:72].mean() - yaw[0])
    # The window over 48..72 crosses +pi: its wrapped mean lands far from the true heading.
    assert abs(pub[1] - honest[1]) > 1.0
    assert pub[2] == pytest.approx(honest[2] - 2 * np.pi, abs=1e-3)


def test_publisher_psi0_rounds_to_4_decimals_in_0_2pi():
    assert publisher_psi0(-1.0, -1.0) == pytest.approx(round(np.arctan2(-1, -1), 4) + 2 * np.pi)
    assert publisher_psi0(1.0, 1.0) == round(np.pi / 4, 4)


def test_compared_errors_add_the_start_and_drop_the_last_window():
    est = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    gt = np.array([[1.0, 0.5], [2.0, 1.0], [3.0, 3.0]])
    assert np.allclose(compared_errors(est, gt, "honest"), [0.5, 1.0, 3.0])
    assert np.allclose(compared_errors(est, gt, "publisher"), [0.0, 0.5, 1.0])


def test_strapdown_heading_equals_the_matrix_exponential_product():
    rng = np.random.default_rng(5)
    w = rng.normal(scale=0.5, size=(200, 3))
    c = np.array([[np.cos(1.0), -np.sin(1.0), 0], [np.sin(1.0), np.cos(1.0), 0], [0, 0, 1]])
    ref = [np.arctan2(c[1, 0], c[0, 0])]
    for row in w:
        skew = np.array([[0, -row[2], row[1]], [row[2], 0, -row[0]], [-row[1], row[0], 0]])
        c = c @ expm(skew / 120.0)
        ref.append(np.arctan2(c[1, 0], c[0, 0]))
    assert np.abs(strapdown_heading(w, 1.0) - np.array(ref)).max() < 1e-9


def test_protocol_publisher_needs_its_heading():
    with pytest.raises(ValueError, match="look-ahead 1"):
        EvalConfig(protocol="publisher", lookahead_windows=0)
    with pytest.raises(ValueError, match="expected honest or publisher"):
        EvalConfig(protocol="paper")


def test_gyro_bias_from_the_training_split_removes_the_heading_drift(paper_test, honest):
    """Each DOT's gyro z bias, fitted on a training recording (b), applied to d-g."""
    pipe, build, model = paper_test
    m, _ = evaluate(pipe, build, model, {}, EvalConfig(gyro_bias="training"))
    bias = m["gyro_bias_rps"]["value"]
    assert set(bias) == {"1", "2", "3", "4", "5"}
    assert all(abs(v) < 0.03 for v in bias.values())  # rad/s
    # IMU 2 drifts most (about -0.7 deg/s of yaw, a positive z-down gyro bias).
    assert bias["2"] == max(bias.values())
    assert m["overall"]["MoRPINet"]["prmse_m"] < 0.9 * honest[0]["overall"]["MoRPINet"]["prmse_m"]


def test_heading_drift_is_the_slope_of_filter_minus_gt():
    from morpinet_data.nav.calibration import heading_drift_rps

    t = np.arange(24 * 300) / 120.0
    gt = np.mod(0.3 * np.sin(0.5 * t[::24]) + 3.0, 2 * np.pi)
    yaw = np.interp(t, t[::24], np.unwrap(gt)) + 0.01 * t  # 0.01 rad/s of drift
    drift = heading_drift_rps(yaw, np.arange(0, t.size, 24), gt, np.full(300, 0.1))
    assert drift == pytest.approx(0.01, abs=1e-3)
