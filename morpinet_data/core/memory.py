"""Process memory policy for the heavy stages: freed memory kept for reuse.

On the reference machine fresh memory is the dearest part of a data stage: every
new page is zeroed by the kernel (and first touched by the host behind the VM).
glibc's malloc maps each block above its mmap threshold (128 KiB at first) afresh
and trims the top of its heap back to the OS, so a stage that frees and allocates
blocks of a few MiB over and over page-faults them in again each time.
:func:`keep_freed_memory` raises both thresholds for the length of a stage.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
from collections.abc import Iterator

log = logging.getLogger(__name__)

# glibc mallopt parameters and its defaults (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_GLIBC_DEFAULT_THRESHOLD = 128 * 1024


@contextlib.contextmanager
def keep_freed_memory(limit_bytes: int = 1 << 30) -> Iterator[None]:
    """While the block runs, glibc's malloc keeps freed blocks up to ``limit_bytes`` for reuse.

    Blocks up to 32 MiB come from the heap (glibc's largest mmap threshold on 64-bit
    systems) and the heap top is kept up to ``limit_bytes``; both thresholds are set
    back to glibc's defaults after the block and the kept memory is returned
    (``malloc_trim``). Nothing computed changes, only where its memory comes from.
    Process-wide, as ``mallopt`` is. A no-op where the C library has no ``mallopt``
    (not glibc).

    Used by training (a step frees and allocates activations of 1-4 MiB: ~15% of a
    step) and the dataset build (Arrow, numpy and zstd buffers of a chunk or a
    recording: about a third fewer page faults, up to 0.5 s less system time).
    """
    try:
        libc = ctypes.CDLL(None)
        mallopt, malloc_trim = libc.mallopt, libc.malloc_trim
    # Not glibc (TypeError: Windows, which has no CDLL(None)): nothing to tune.
    except (OSError, AttributeError, TypeError):  # pragma: no cover
        yield
        return
    trim = ctypes.c_int(min(limit_bytes, (1 << 31) - 1))  # mallopt takes an int
    if not (
        mallopt(_M_MMAP_THRESHOLD, ctypes.c_int(min(limit_bytes, 32 << 20)))
        and mallopt(_M_TRIM_THRESHOLD, trim)
    ):
        log.debug("mallopt refused the thresholds: freed memory is not kept")
    try:
        yield
    finally:
        mallopt(_M_MMAP_THRESHOLD, ctypes.c_int(_GLIBC_DEFAULT_THRESHOLD))
        mallopt(_M_TRIM_THRESHOLD, ctypes.c_int(_GLIBC_DEFAULT_THRESHOLD))
        malloc_trim(ctypes.c_size_t(0))
