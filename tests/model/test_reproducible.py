"""The pinned numerical path: the same weights and ONNX bytes whatever instruction sets
torch, MKL and oneDNN may use; the native path differs between them.

Other CPUs are simulated on this one by limiting each library's kernel dispatch in a
fresh process: MKL (``MKL_ENABLE_INSTRUCTIONS``), oneDNN (``ONEDNN_MAX_CPU_ISA``) and
ATen (``ATEN_CPU_CAPABILITY``), each to SSE4.2 or (where this CPU has more) AVX2, beside
this CPU without limits (its best: AVX-512 where it has it); the SSE4.2 one also without
glibc's FMA and AVX2 variants of libm (``GLIBC_TUNABLES``) and numpy's dispatch above
its baseline (``NPY_DISABLE_CPU_FEATURES``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from morpinet_data.model import numerics
from morpinet_data.model.config import TrainConfig
from morpinet_data.model.train import train_dnet

_LIMITS = (
    "MKL_ENABLE_INSTRUCTIONS",
    "ONEDNN_MAX_CPU_ISA",
    "ATEN_CPU_CAPABILITY",
    "MKL_CBWR",
    "GLIBC_TUNABLES",
    "NPY_DISABLE_CPU_FEATURES",
)

# One child: train 2 epochs with the given numerics, export ONNX (unless "-"), print the
# digests.
_CHILD = """
import hashlib, json, sys
from pathlib import Path
from morpinet_data.model.onnx import export_dnet
from morpinet_data.model.train import TrainConfig, train_dnet
ds, numerics, onnx = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
r = train_dnet(ds, TrainConfig(epochs=2, batch_size=512, validation="paper", numerics=numerics))
h = hashlib.sha256()
for _, v in sorted(r.model.state_dict().items()):
    h.update(v.numpy().tobytes())
if str(onnx) != "-":
    export_dnet(r.model, onnx)
print(json.dumps({"weights": h.hexdigest(), "numerics": r.numerics,
                  "onnx": None if str(onnx) == "-" else hashlib.sha256(onnx.read_bytes()).hexdigest()}))
"""


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    line = next((ln for ln in text.splitlines() if ln.startswith("flags")), "")
    return set(line.split(":", 1)[-1].split())


def _simulated_cpus() -> dict[str, dict[str, str]]:
    """Environments that make the libraries dispatch as on other CPUs (this CPU's
    instruction sets only)."""
    flags = _cpu_flags()
    cpus = {
        "this CPU": {},
        "SSE4.2": {
            "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
            "ONEDNN_MAX_CPU_ISA": "SSE41",
            "ATEN_CPU_CAPABILITY": "default",
            "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F",
            "NPY_DISABLE_CPU_FEATURES": "X86_V3,X86_V4,AVX512_ICL,AVX512_SPR",
        },
    }
    if "avx2" in flags:
        cpus["AVX2"] = {
            "MKL_ENABLE_INSTRUCTIONS": "AVX2",
            "ONEDNN_MAX_CPU_ISA": "AVX2",
            "ATEN_CPU_CAPABILITY": "avx2",
        }
    return cpus


def _train_child(ds: Path, mode: str, limits: dict[str, str], onnx: str) -> dict[str, object]:
    env = {k: v for k, v in os.environ.items() if k not in _LIMITS}
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, str(ds), mode, str(onnx)],
        env={**env, **limits},
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    result: dict[str, object] = json.loads(r.stdout.strip().splitlines()[-1])
    return result


@pytest.fixture(scope="module")
def runs(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    """(mode, simulated CPU) -> the child's digests and numerics record (the ONNX
    export's with the pinned path)."""
    out = tmp_path_factory.mktemp("onnx")
    return {
        f"{mode} {cpu}": _train_child(
            tiny_dataset, mode, env, str(out / f"{i}.onnx") if mode == "pinned" else "-"
        )
        for mode in numerics.MODES
        for i, (cpu, env) in enumerate(_simulated_cpus().items())
    }


def test_pinned_weights_and_onnx_are_the_same_bytes_on_every_simulated_cpu(runs):
    pinned = {k: v for k, v in runs.items() if k.startswith("pinned ")}
    assert len(pinned) >= 2
    assert len({r["weights"] for r in pinned.values()}) == 1, pinned
    assert len({r["onnx"] for r in pinned.values()}) == 1, pinned
    for r in pinned.values():  # set by the package over the limits of the environment
        rec = r["numerics"]
        assert rec["mode"] == "pinned" and rec["aten_cpu_capability"] == "DEFAULT"
        assert rec["mkl_cbwr"] == "COMPATIBLE" and rec["mkldnn_enabled"] is False
        assert rec["intra_op_threads"] == 1 and rec["deterministic_algorithms"] is True


def test_native_weights_depend_on_the_instruction_sets(runs):
    """Without the pin, MKL's, oneDNN's and ATen's dispatch change the weights (on a CPU
    with AVX2: its kernels and the SSE4.2 ones differ)."""
    native = {k: v for k, v in runs.items() if k.startswith("native ")}
    caps = {r["numerics"]["aten_cpu_capability"] for r in native.values()}
    assert "DEFAULT" in caps  # the limits took effect in the children
    if "avx2" not in _cpu_flags():
        pytest.skip("this CPU has no AVX2: the simulated CPUs are one instruction set")
    assert len({r["weights"] for r in native.values()}) > 1, native
    pinned = {r["weights"] for k, r in runs.items() if k.startswith("pinned ")}
    assert not pinned & {r["weights"] for r in native.values()}


def test_pinned_training_here_gives_the_childrens_weights(runs, tiny_dataset):
    """In this test process torch may already run its native kernels: train_dnet then
    trains in a pinned child process; either way the weights are the pinned ones, and
    its progress calls arrive."""
    import hashlib

    seen: list[int] = []
    r = train_dnet(
        tiny_dataset,
        TrainConfig(epochs=2, batch_size=512, validation="paper"),
        progress=lambda epoch, _row: seen.append(epoch),
    )
    h = hashlib.sha256()
    for _, v in sorted(r.model.state_dict().items()):
        h.update(v.numpy().tobytes())
    assert h.hexdigest() == runs["pinned this CPU"]["weights"]
    assert seen == [1, 2] and r.numerics is not None and r.numerics["mode"] == "pinned"


def test_apply_refuses_the_pin_once_torch_runs_other_kernels():
    code = (
        "import torch; torch.ones(4).sum(); "
        "from morpinet_data.model import numerics; numerics.apply('pinned', 1)"
    )
    env = {k: v for k, v in os.environ.items() if k not in _LIMITS}
    env["ATEN_CPU_CAPABILITY"] = "avx2"  # torch's first operation runs its AVX2 kernels
    r = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    assert r.returncode != 0
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("morpinet_data.model.numerics.NumericsError: numerics pinned:")
    assert "ATen CPU capability AVX2 (pinned: DEFAULT)" in last
    with pytest.raises(ValueError, match="numerics 'fast': expected pinned or native"):
        TrainConfig(numerics="fast")
    with pytest.raises(ValueError, match="expected pinned or native"):
        numerics.apply("fast", 1)
