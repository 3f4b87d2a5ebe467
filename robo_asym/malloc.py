"""Keep freed memory in the process for reuse instead of handing it back to the kernel (glibc only).

A CPU update of a pixel learner allocates and frees activation tensors of tens of MiB each step (a batch
of 32 x 9 frames at 84 px through 32-channel convolutions is about 60 MiB per layer). glibc serves every
allocation above its mmap threshold (at most 32 MiB) with freshly mapped pages and unmaps them on
``free``, so each update page-faults all its activations in again. On the 2-core EPYC this was 211,000
minor faults per second during a distillation run, and half the CPU time was spent in the kernel.
With mmap off (``M_MMAP_MAX`` 0) and trimming raised (``M_TRIM_THRESHOLD`` 2 GiB), freed blocks stay in
the heap and the next update reuses them: learner updates 1.4x faster in eval/RESULTS.md, for about 10%
more peak memory.

Training and distillation call :func:`keep_freed_memory` once at start-up (``prepare_compute``);
``ROBO_ASYM_MALLOC=system`` leaves glibc's defaults. Elsewhere (musl, macOS, Windows) it does nothing.
Large allocations that the heap cannot serve still fall back to mmap inside glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import platform

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**31 - 1  # mallopt takes a C int

_state: str | None = None  # None: not asked yet; else what keep_freed_memory did


def keep_freed_memory() -> str:
    """Turn glibc's mmap path off and raise its trim threshold, once per process. Returns the state:
    ``"keep-freed"`` (applied), ``"system"`` (``ROBO_ASYM_MALLOC=system``), ``"unsupported"`` (not glibc,
    or mallopt refused)."""
    global _state
    if _state is not None:
        return _state
    choice = os.environ.get("ROBO_ASYM_MALLOC", "keep-freed")
    if choice not in ("keep-freed", "system"):
        raise ValueError(f"ROBO_ASYM_MALLOC must be 'keep-freed' or 'system', got {choice!r}")
    if choice == "system":
        _state = "system"
    elif platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        _state = "unsupported"
    else:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        ok = libc.mallopt(M_MMAP_MAX, 0) == 1 and libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
        _state = "keep-freed" if ok else "unsupported"
    return _state


def malloc_state() -> str:
    """What :func:`keep_freed_memory` did in this process (``"default"`` if it was not called)."""
    return _state or "default"
