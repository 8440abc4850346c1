"""PinnedAdam: torch's Adam update, its bias corrections without the C library's pow."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from morpinet_data.model.adam import PinnedAdam
from morpinet_data.model.numerics import power

# Adam's bias-correction powers (beta1 0.9, beta2 0.999) over 20,000 steps, as hex.
_POWERS = """
import sys
from morpinet_data.model.numerics import power
use = power if sys.argv[1] == "power" else (lambda b, n: b ** float(n))
print(",".join(use(b, n).hex() for n in range(1, 20001) for b in (0.9, 0.999)))
"""


def _powers(kind: str, env: dict[str, str]) -> str:
    r = subprocess.run(
        [sys.executable, "-c", _POWERS, kind],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        check=True,
    )
    return r.stdout


def test_power_is_the_exact_power_for_small_exponents():
    for base in (0.9, 0.999, 0.5, 1.5):
        for n in range(8):
            assert power(base, n) == pytest.approx(base**n, rel=1e-15)
    assert power(0.5, 10) == 2.0**-10 and power(0.9, 0) == 1.0


def test_power_is_the_same_without_libms_fma_variants_where_pow_is_not():
    """glibc dispatches pow by instruction set: without its FMA variant (GLIBC_TUNABLES)
    some of Adam's bias-correction powers have other last bits; power()'s do not."""
    plain = {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F"}
    assert _powers("power", {}) == _powers("power", plain)
    if "fma" not in open("/proc/cpuinfo").read().split():  # noqa: SIM115
        pytest.skip("this CPU has no FMA: libm runs one variant either way")
    assert _powers("libm", {}) != _powers("libm", plain)


def test_pinned_adam_is_torchs_adam():
    """The same update, state and state_dict as torch.optim.Adam (single-tensor) over 400
    steps of a least-squares problem: equal to float rounding (rel 1e-6)."""
    gen = torch.Generator().manual_seed(0)
    w0 = torch.randn(50, 20, generator=gen)
    xs = torch.randn(400, 20, generator=gen)

    def run(make):
        w = w0.clone().requires_grad_(True)
        opt = make([w])
        for x in xs:
            opt.zero_grad()
            ((w @ x) ** 2).sum().backward()
            opt.step()
        return w.detach(), opt.state_dict()

    a, sa = run(lambda p: PinnedAdam(p, lr=0.0025))
    b, sb = run(lambda p: torch.optim.Adam(p, lr=0.0025, foreach=False, fused=False))
    torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)
    assert float(a.sub(w0).abs().max()) > 0.1  # it moved
    assert sa["param_groups"] == sb["param_groups"]
    assert sorted(sa["state"][0]) == sorted(sb["state"][0]) == ["exp_avg", "exp_avg_sq", "step"]
    assert float(sa["state"][0]["step"]) == float(sb["state"][0]["step"]) == 400.0
    # A torch Adam state continues in PinnedAdam (the checkpoint format is torch's).
    again = PinnedAdam([a.clone().requires_grad_(True)], lr=0.0025)
    again.load_state_dict(sb)
    assert float(again.state_dict()["state"][0]["step"]) == 400.0
