"""Keep freed memory in the process for reuse instead of handing it back to the kernel (glibc only).

A CPU update of a pixel learner allocates and frees activation tensors of tens of MiB each step (a batch
of 32 x 9 frames at 84 px through 32-channel convolutions is about 60 MiB per layer). glibc serves every
allocation above its mmap threshold (at most 32 MiB) with freshly mapped pages and unmaps them on
``free``, so each update page-faults all its activations in again. On the 2-core EPYC this was 211,000
minor faults per second during a distillation run, and half the CPU time was spent in the kernel.
With mmap off (``M_MMAP_MAX`` 0) and trimming raised (``M_TRIM_THRESHOLD`` 2 GiB), freed blocks stay in
the heap and the next update reuses them: learner updates were 1.15-1.47x faster in eval/RESULTS.md,
with the same peak memory. Freed memory below 2 GiB stays with the process until it exits.

Training and distillation call :func:`keep_freed_memory` once at start-up (``prepare_compute``);
``ROBO_ASYM_MALLOC=system`` leaves glibc's defaults. Elsewhere (musl, macOS, Windows), and when another
allocator is preloaded (``LD_PRELOAD`` naming jemalloc, tcmalloc or mimalloc, which ignore glibc's
``mallopt``), it does nothing. Allocations that the heap cannot serve still fall back to mmap inside glibc.
Env and Ray worker processes start fresh (forkserver, raylet) and keep glibc's defaults.
"""

from __future__ import annotations

import ctypes
import os
import platform

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**31 - 1  # mallopt takes a C int

_state: str | None = None  # None: not asked yet; else what keep_freed_memory did


def keep_freed_memory() -> str:
    """Turn glibc's mmap path off and raise its trim threshold, once per process. Returns the state:
    ``"keep-freed"`` (applied), ``"system"`` (``ROBO_ASYM_MALLOC=system``), ``"preloaded"`` (another
    allocator is preloaded), ``"unsupported"`` (not glibc, or mallopt refused the mmap setting)."""
    global _state
    if _state is not None:
        return _state
    choice = os.environ.get("ROBO_ASYM_MALLOC", "keep-freed")
    if choice not in ("keep-freed", "system"):
        raise ValueError(f"ROBO_ASYM_MALLOC must be 'keep-freed' or 'system', got {choice!r}")
    preload = os.environ.get("LD_PRELOAD", "")
    if choice == "system":
        _state = "system"
    elif any(name in preload for name in ("jemalloc", "tcmalloc", "mimalloc")):
        _state = "preloaded"
    elif platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        _state = "unsupported"
    else:
        libc = ctypes.CDLL("libc.so.6")
        # mmap off is what matters; the trim threshold only keeps the heap's top from being handed back
        _state = "keep-freed" if libc.mallopt(M_MMAP_MAX, 0) == 1 else "unsupported"
        if _state == "keep-freed":
            libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    return _state


def malloc_state() -> str:
    """What :func:`keep_freed_memory` did in this process (``"default"`` if it was not called)."""
    return _state or "default"
