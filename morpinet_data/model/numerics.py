"""D-Net's numerical path on the CPU: ``pinned`` (one path on every x86-64 CPU) or ``native``.

The same code, torch, data and seed give the same weights on one CPU model. Across CPU
models the arithmetic differs wherever torch picks kernels by the CPU's instruction set,
and each of these changes the weights on its own:

* ATen's own vectorised kernels (elementwise operations, reductions, the L1 loss,
  LayerNorm, Adam's updates, the initial weights' draws): one build per instruction set
  (``DEFAULT``, ``AVX2``, ``AVX512``), chosen once, at torch's first operation in a
  process, from ``ATEN_CPU_CAPABILITY`` or else the CPU;
* MKL's sgemm (every linear layer; the convolution too when oneDNN is off): one code
  branch per instruction set unless MKL's conditional numerical reproducibility (CNR)
  names one, fixed at MKL's first call. ``COMPATIBLE`` is the one branch that every
  x86-64 CPU runs; a named branch (``AVX2``, ``AVX2,STRICT``) falls back to the CPU's own
  choice on a CPU without that instruction set, so it pins nothing there;
* oneDNN (the convolution while ``torch.backends.mkldnn`` is on): JIT kernels per
  instruction set, even under MKL CNR;
* the number of intra-op threads (how a kernel splits its work and its sums).

``pinned`` fixes all of them: ATen's ``DEFAULT`` kernels, MKL CNR ``COMPATIBLE``, the
convolution without oneDNN (torch's own unfold and MKL's sgemm), ``threads`` intra-op
threads (a fixed number of the training config, never the machine's core count),
deterministic algorithms, float32 matmul precision ``highest`` (no reduced-precision
products), and Adam's single-tensor update (the path torch takes on the CPU anyway, named
so that no heuristic moves it to the foreach or fused kernels) with its bias corrections
computed without the C library's ``pow``, which glibc dispatches by instruction set
(:class:`morpinet_data.model.adam.PinnedAdam`). The remaining arithmetic is our own and
ISA-independent: dropout masks from PCG64 integers, the batch parts' gradients summed in
part order (:class:`morpinet_data.model.train._BatchParts`). ``native``: torch's own
choices on this CPU (faster; the weights depend on the CPU model).

What ``pinned`` does not fix: the versions of torch (with its MKL and oneDNN), numpy and
Python (the card records torch's); a training run is the same bits only with the same.

ATen's capability and MKL's branch are process-wide and fixed at their first use:
:func:`apply` sets them while they are still open (before torch's first operation; importing
torch alone does not fix them) and reads back what is in force; where they were fixed
otherwise, :func:`apply` raises :class:`NumericsError` and
:func:`morpinet_data.model.train.train_dnet` trains in a child process started with the
pinned environment (:data:`PINNED_ENV`). Inference: :func:`pin_kernels` (the kernels
only; :func:`morpinet_data.model.dnet.load_state_dict_file` calls it by default).
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform
from collections.abc import MutableMapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from morpinet_data.errors import MorpinetError

__all__ = [
    "MODES",
    "PINNED_ENV",
    "NumericsError",
    "NumericsState",
    "apply",
    "cpu_model",
    "current",
    "deterministic",
    "pin_environment",
    "pin_kernels",
    "power",
]

MODES = ("pinned", "native")

# Read by torch at its first operation and by MKL at its first call (not at import).
PINNED_ENV = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE"}

# mkl_cbwr.h: the branch query and the branch values this module names.
_MKL_CBWR_BRANCH = 1
_MKL_CBWR_NAMES = {
    0: "OFF",
    1: "BRANCH_OFF",
    2: "AUTO",
    3: "COMPATIBLE",
    4: "SSE2",
    6: "SSSE3",
    7: "SSE4_1",
    8: "SSE4_2",
    9: "AVX",
    10: "AVX2",
    12: "AVX512",
    14: "AVX512_E1",
}
_MKL_CBWR_COMPATIBLE = 3
_MKL_CBWR_STRICT = 0x10000


_OPTIMIZER = {
    "pinned": "PinnedAdam: torch's single-tensor Adam, bias corrections without libm pow",
    "native": "torch.optim.Adam, single-tensor update (foreach=False, fused=False)",
}


class NumericsError(MorpinetError):
    """The pinned numerical path cannot be set in this process (torch already runs another)."""


@dataclass(frozen=True)
class NumericsState:
    """The numerical path in force: what ``model.json`` records as ``numerics``."""

    mode: str  # "pinned" or "native" (what was asked; the fields say what is in force)
    aten_cpu_capability: str  # torch.backends.cpu.get_cpu_capability()
    mkl_cbwr: str | None  # MKL's CNR branch (None: torch without MKL)
    mkldnn_enabled: bool  # oneDNN for the convolution
    intra_op_threads: int
    deterministic_algorithms: bool
    float32_matmul_precision: str
    optimizer: str
    torch_version: str
    cpu: str  # the CPU model of the process that trained

    def to_record(self) -> dict[str, Any]:
        """The JSON object of ``model.json``'s ``numerics``."""
        return asdict(self)


def power(base: float, n: int) -> float:
    """``base ** n`` for an integer ``n >= 0`` by squaring, in float64 multiplications only
    (the same bits on every CPU, unlike the C library's ``pow``)."""
    result, square = 1.0, base
    while n:
        if n & 1:
            result *= square
        square *= square
        n >>= 1
    return result


def pin_environment(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """``env`` with :data:`PINNED_ENV` set (for a child process, or this one before torch)."""
    env.update(PINNED_ENV)
    return env


@functools.cache
def _mkl() -> ctypes.CDLL | None:
    """torch's statically linked MKL (its service functions), or None without one."""
    import torch

    if not torch.backends.mkl.is_available():  # type: ignore[no-untyped-call]
        return None
    for name in ("libtorch_cpu.so", "libtorch_cpu.dylib", "torch_cpu.dll"):
        path = Path(torch.__file__).parent / "lib" / name
        if path.exists():
            lib = ctypes.CDLL(str(path))
            if hasattr(lib, "mkl_serv_cbwr_get") and hasattr(lib, "mkl_serv_cbwr_set"):
                return lib
    return None


def _mkl_branch() -> str | None:
    lib = _mkl()
    if lib is None:
        return None
    value = int(lib.mkl_serv_cbwr_get(_MKL_CBWR_BRANCH))
    name = _MKL_CBWR_NAMES.get(value & ~_MKL_CBWR_STRICT, str(value & ~_MKL_CBWR_STRICT))
    return f"{name},STRICT" if value & _MKL_CBWR_STRICT else name


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` says."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def current(mode: str) -> NumericsState:
    """What is in force in this process, labelled ``mode``."""
    import torch

    return NumericsState(
        mode=mode,
        aten_cpu_capability=str(torch.backends.cpu.get_cpu_capability()),
        mkl_cbwr=_mkl_branch(),
        mkldnn_enabled=bool(torch.backends.mkldnn.enabled),
        intra_op_threads=int(torch.get_num_threads()),
        deterministic_algorithms=bool(torch.are_deterministic_algorithms_enabled()),
        float32_matmul_precision=str(torch.get_float32_matmul_precision()),
        optimizer=_OPTIMIZER.get(mode, _OPTIMIZER["native"]),
        torch_version=str(torch.__version__),
        cpu=cpu_model(),
    )


def deterministic(threads: int) -> None:
    """``threads`` intra-op threads and deterministic algorithms, without their NaN fill
    of every new tensor (each kernel writes all of its output, so the fill changes only
    the time). Process-wide, as ``torch.set_num_threads`` is."""
    import torch

    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    torch.utils.deterministic.fill_uninitialized_memory = False  # type: ignore[attr-defined]


def apply(mode: str, threads: int) -> NumericsState:
    """Set this process's numerical path and return it (see the module docstring).

    Both modes: ``threads`` intra-op threads and deterministic algorithms. ``pinned``
    also: :func:`pin_kernels`. ``native``: oneDNN on (torch's default); ATen's kernels and
    MKL's branch stay as this process has them (pinned for good once a pinned call has
    fixed them).

    Raises:
        NumericsError: ``pinned`` where torch or MKL already run other kernels in this
            process, or where torch has no MKL.
        ValueError: an unknown mode.
    """
    if mode not in MODES:
        raise ValueError(f"numerics {mode!r}: expected pinned or native")
    import torch

    deterministic(threads)
    if mode == "native":
        torch.backends.mkldnn.enabled = True  # type: ignore[assignment]
        return current(mode)
    pin_kernels()
    return current(mode)


def pin_kernels() -> None:
    """The pinned kernels, process-wide (training and inference): ATen's ``DEFAULT``
    kernels and MKL CNR ``COMPATIBLE`` (:data:`PINNED_ENV` while they are read;
    ``os.environ`` is left as it was), oneDNN off, float32 matmul precision ``highest``.

    Raises:
        NumericsError: torch or MKL already run other kernels in this process (the pin
            then changed nothing that they fixed), or torch has no MKL.
    """
    import torch

    torch.backends.mkldnn.enabled = False  # type: ignore[assignment]
    if torch.get_float32_matmul_precision() != "highest":
        torch.set_float32_matmul_precision("highest")
    lib = _mkl()
    if lib is None:
        raise NumericsError(
            "numerics pinned: this torch has no MKL to pin (torch.backends.mkl); "
            "use the CPU wheel torch==2.13.0, or numerics: native"
        )
    # The variables only while ATen and MKL read them (here, if not before), then back as
    # they were: a child process of this one gets its own choice, not this pin.
    saved = {k: os.environ.get(k) for k in PINNED_ENV}
    pin_environment(os.environ)
    try:
        torch.backends.cpu.get_cpu_capability()  # fixes ATen's kernels (if still open)
        if _mkl_branch() != "COMPATIBLE":
            lib.mkl_serv_cbwr_set(_MKL_CBWR_COMPATIBLE)  # refused once MKL has run: read back
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    wrong = [
        f"{name} {got} (pinned: {want})"
        for name, got, want in (
            ("ATen CPU capability", str(torch.backends.cpu.get_cpu_capability()), "DEFAULT"),
            ("MKL CNR branch", _mkl_branch(), "COMPATIBLE"),
        )
        if got != want
    ]
    if wrong:
        raise NumericsError(
            f"numerics pinned: torch in this process already runs {', '.join(wrong)}, fixed "
            "at its first operation; pin before it (import morpinet_data.model.numerics and "
            "call apply('pinned', threads) first), or use numerics: native"
        )
