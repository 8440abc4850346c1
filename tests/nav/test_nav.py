"""Navigation methods: each on its own, on seeded synthetic motion or the real data.

Synthetic IMU streams are generated here from a known body motion (units in the
test names); real-data tests use the published weights and synced arrays.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from morpinet_data.errors import InputFormatError
from morpinet_data.model.dnet import DNet, dropout_mask, load_state_dict_file
from morpinet_data.nav.dead_reckoning import dead_reckon, position_errors
from morpinet_data.nav.heading import (
    PUBLISHER_FUSION,
    fusion_yaw_ccw,
    level_quaternion_ned,
    madgwick_yaw_ccw,
    window_mean,
)
from morpinet_data.nav.ins import GRAVITY_MPS2, _qmul, ins_2d, ins_3d, quaternion_scan
from morpinet_data.nav.morpi import calibrate_gain, morpi_steps, morpi_track

RATE = 120.0


def _slither(seconds: float = 40.0, seed: int = 3, tilt_deg: float = 3.0):
    """A level-ish body slithering at 0.6 m/s: yaw rate 0.8 sin(2 pi 0.25 t) rad/s, z down."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * RATE)) / RATE
    yaw_rate = 0.8 * np.sin(2 * np.pi * 0.25 * t)  # body z down: positive = clockwise
    imu = np.zeros((t.size, 6))
    tilt = np.deg2rad(tilt_deg)
    imu[:, 0] = GRAVITY_MPS2 * np.sin(tilt)  # a constant nose-up pitch
    imu[:, 2] = -GRAVITY_MPS2 * np.cos(tilt)
    imu[:, 1] = 0.6 * yaw_rate  # centripetal: v * w to the right for a clockwise turn
    imu[:, 5] = yaw_rate
    imu[:, 3:] += rng.normal(scale=0.002, size=(t.size, 3))
    imu[:, :3] += rng.normal(scale=0.02, size=(t.size, 3))
    true_ccw = -np.concatenate([[0.0], np.cumsum((yaw_rate[1:] + yaw_rate[:-1]) / 2 / RATE)])
    return imu, true_ccw


@pytest.mark.parametrize("fn", [fusion_yaw_ccw, madgwick_yaw_ccw])
def test_heading_filters_track_yaw_within_20_mrad(fn):
    imu, true_ccw = _slither()
    yaw = fn(imu[:, :3], imu[:, 3:], RATE)
    assert np.abs(yaw - true_ccw).max() < 0.02  # rad, over 40 s of slithering


def test_fusion_ned_feed_and_the_publishers_nwu_mirror_agree_rad():
    """The NED convention is honoured (set as an attribute), so both feeds give one yaw."""
    imu, true_ccw = _slither()
    ned = fusion_yaw_ccw(imu[:, :3], imu[:, 3:], RATE)
    nwu = fusion_yaw_ccw(imu[:, :3], imu[:, 3:], RATE, settings=PUBLISHER_FUSION)
    assert np.abs(nwu - true_ccw).max() < 0.02
    assert np.abs(ned - nwu).max() < 0.005
    # Yaw 0 is the start attitude, before sample 0.
    assert abs(ned[0] - (-imu[0, 5] / RATE)) < 1e-3


@pytest.mark.parametrize("p", [0.1, 0.5])
def test_dropout_masks_are_seeded_and_inverted(p):
    a = dropout_mask(np.random.default_rng(7), (512, 300), p)
    b = dropout_mask(np.random.default_rng(7), (512, 300), p)
    assert torch.equal(a, b)
    kept = a > 0
    values = torch.unique(a)
    assert values.numel() == 2 and values[0] == 0 and float(values[1]) == pytest.approx(1 / (1 - p))
    assert float(kept.float().mean()) == pytest.approx(1 - p, abs=0.01)
    model = DNet()
    x = torch.randn(64, 6, 24)
    model.train()
    model.seed_dropout(3)
    y1 = model(x)
    model.seed_dropout(3)
    assert torch.equal(y1, model(x))
    assert not torch.equal(y1, model(x))  # the stream moves on
    model.eval()
    assert torch.equal(model(x), model(x))


@pytest.mark.parametrize("rows", [2048, 1692, 7, 1])
def test_batch_parts_make_the_masks_of_the_whole_batch(rows):
    """draw_noise + masks_for per part (rows a:b, any cut) = draw_masks of the whole batch,
    bit for bit, and the generator ends in the same state."""
    whole, parted = DNet(), DNet()
    parted.load_state_dict(whole.state_dict())
    whole.seed_dropout(11)
    parted.seed_dropout(11)
    masks = whole.draw_masks(rows)
    noise = parted.draw_noise(rows)
    cuts = sorted({0, rows // 3, rows // 2, rows})
    for a, b in itertools.pairwise(cuts):
        for m, part in zip(masks, parted.masks_for(noise, rows, (a, b)), strict=True):
            assert torch.equal(m[a:b], part)
    assert [m.shape for m in masks] == [(rows, 161), (rows, 512), (rows, 32)]
    assert whole.dropout_state == parted.dropout_state
    # forward with the whole batch's masks given = forward drawing them itself
    x = torch.randn(rows, 6, 24)
    whole.train()
    parted.train()
    whole.seed_dropout(5)
    parted.seed_dropout(5)
    assert torch.equal(whole(x), parted(x, parted.draw_masks(rows)))


def test_levelling_quaternion_matches_a_known_pitch_rad():
    imu, _ = _slither(seconds=1.0, tilt_deg=5.0)
    q = level_quaternion_ned(imu[:24, :3])
    pitch = math.asin(2 * (q[0] * q[2] - q[3] * q[1]))
    assert pitch == pytest.approx(np.deg2rad(5.0), abs=0.01)


def test_window_mean_and_lookahead():
    yaw = np.arange(100, dtype=float)
    starts = np.array([0, 24, 48])
    assert np.allclose(window_mean(yaw, starts, 24, 0), [11.5, 35.5, 59.5])
    assert np.allclose(window_mean(yaw, starts, 24, 1, 24), [35.5, 59.5, 83.5])
    assert window_mean(yaw, np.array([72]), 24, 1, 24)[0] == pytest.approx(
        87.5
    )  # clamped at the end


def test_dead_reckoning_east_north_m():
    pos = dead_reckon(np.array([1.0, 1.0, 2.0]), np.array([0.0, np.pi / 2, np.pi]))
    assert np.allclose(pos, [[1, 0], [1, 1], [-1, 1]])
    assert np.allclose(position_errors(pos, np.zeros((3, 2))), [1, math.sqrt(2), math.sqrt(2)])


def test_quaternion_scan_equals_the_sequential_product():
    rng = np.random.default_rng(0)
    dq = rng.normal(size=(100, 4))
    dq /= np.linalg.norm(dq, axis=1, keepdims=True)
    seq = [dq[0]]
    for d in dq[1:]:
        seq.append(_qmul(seq[-1], d))
    seq = np.array(seq)
    seq /= np.linalg.norm(seq, axis=1, keepdims=True)
    assert np.abs(quaternion_scan(dq) - seq).max() < 1e-12


@pytest.mark.parametrize("ins", [ins_2d, ins_3d])
def test_ins_turn_then_accelerate_lands_east_m(ins):
    """Heading north, a 90 deg clockwise turn in 1 s, then 1 m/s^2 forward for 8 s: due east."""
    imu = np.zeros((1224, 6))
    imu[:, 2] = -GRAVITY_MPS2
    imu[24:144, 5] = np.pi / 2
    imu[144:, 0] = 1.0
    pos = ins(imu, np.pi / 2) if ins is ins_2d else ins(imu, np.pi / 2, level_samples=24)
    t = (1224 - 145) / RATE
    assert pos[-1, 0] == pytest.approx(0.5 * t * t, rel=0.01)
    assert abs(pos[-1, 1]) < 0.05


def test_morpi_steps_and_gain_recover_a_known_length_m():
    t = np.arange(int(60 * RATE)) / RATE
    imu = np.zeros((t.size, 6))
    imu[:, 1] = 2.0 * np.sin(2 * np.pi * 0.5 * t)  # fy: one peak every 2 s (240 samples)
    imu[:, 5] = 0.8 * np.sin(2 * np.pi * 0.5 * t)
    st = morpi_steps(imu, "A")
    assert st.peaks.size == 30 and np.allclose(np.diff(st.peaks), 240, atol=1)
    assert np.allclose(st.terms, 4.0**0.25, atol=1e-3)
    ned = np.zeros((t.size // 12, 3))
    ned[:, 1] = np.arange(ned.shape[0]) * 0.05  # 0.5 m/s east
    gain = calibrate_gain([(imu, ned)], "A")
    length = (st.peaks[-1] // 12 - st.peaks[0] // 12) * 0.05
    assert gain * st.terms.sum() == pytest.approx(length, rel=1e-9)
    pos, steps, turns = morpi_track(imu, np.zeros(t.size), gain, "A", np.array([st.peaks[-1]]))
    assert steps == 29 and turns == 0 and pos[0, 0] == pytest.approx(length, rel=1e-9)


def test_published_weights_reproduce_the_publishers_dnet_errors(data_root):
    """DRMSE and DMAE on d, e, f, g: the publisher's code measured 0.0225 and 0.0170 m."""
    from morpinet_data.ingest.published import load_published

    model = load_state_dict_file(data_root / "weights" / "Dnet_weights.pth")
    errs = []
    for traj in "defg":
        t = load_published(data_root, traj)
        ned = t.ned_m
        k = np.arange(0, ned.shape[0] - 2, 2)[
            :-1
        ]  # every complete window but the last, as published
        dist = np.hypot(*(ned[k + 2, :2] - ned[k, :2]).T)
        for a in t.imu.values():
            x = np.column_stack([a[:, :3], np.deg2rad(a[:, 3:])]).astype(np.float32)
            w = np.stack([x[12 * i : 12 * i + 24].T for i in k])
            with torch.no_grad():
                d = model(torch.from_numpy(w)).squeeze(1).double().numpy()
            errs.append(d - dist)
    e = np.concatenate(errs)
    assert e.size == 3870
    assert np.sqrt(np.mean(e**2)) == pytest.approx(0.0225, abs=0.0005)
    assert np.mean(np.abs(e)) == pytest.approx(0.0170, abs=0.0005)


def test_bad_weights_are_a_domain_error(tmp_path):
    p = tmp_path / "w.pth"
    torch.save({"fc1.weight": torch.zeros(3, 3)}, p)
    with pytest.raises(InputFormatError, match="not D-Net weights"):
        load_state_dict_file(p)
    p.write_bytes(b"junk")
    with pytest.raises(InputFormatError, match="not a readable torch state_dict"):
        load_state_dict_file(p)


def test_onnx_export_matches_torch(tmp_path):
    import onnxruntime as ort

    from morpinet_data.model.onnx import export_dnet

    torch.manual_seed(0)
    model = DNet().eval()
    export_dnet(model, tmp_path / "d.onnx")
    x = np.random.default_rng(1).normal(size=(37, 6, 24)).astype(np.float32)
    got = ort.InferenceSession(str(tmp_path / "d.onnx")).run(None, {"imu": x})[0]
    with torch.no_grad():
        want = model(torch.from_numpy(x)).numpy()
    assert np.abs(got - want).max() < 1e-5
