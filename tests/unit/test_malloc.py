"""robo_asym.malloc: freed activation-sized blocks are reused instead of being faulted in again."""

import platform
import subprocess
import sys

import pytest

from robo_asym import malloc

# 30 rounds of allocating, touching and freeing a 64 MiB tensor (an update's activations), then the
# process's minor page faults during those rounds (the first round is left out: it maps the memory once).
# torch, not numpy: numpy asks the kernel for huge pages on large arrays, which hides the effect.
PROBE = """
import resource
import torch
from robo_asym.malloc import keep_freed_memory
state = keep_freed_memory()
torch.ones(16 * 2**20)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(30):
    a = torch.ones(16 * 2**20)
    del a
print(state, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(env: dict[str, str]) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, check=True)
    state, faults = out.stdout.split()
    return state, int(faults)


def _small_pages_only() -> bool:
    """Whether fresh anonymous memory faults in 4 KiB pages (transparent huge pages not 'always')."""
    try:
        with open("/sys/kernel/mm/transparent_hugepage/enabled") as f:
            return "[always]" not in f.read()
    except OSError:
        return True


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc only")
@pytest.mark.skipif(not _small_pages_only(), reason="transparent huge pages 'always': faults are 2 MiB, not counted")
@pytest.mark.skipif("LD_PRELOAD" in __import__("os").environ, reason="a preloaded allocator ignores mallopt")
def test_freed_blocks_are_reused_not_faulted_in_again():
    import os

    env = dict(os.environ)
    kept = _faults({**env, "ROBO_ASYM_MALLOC": "keep-freed"})
    system = _faults({**env, "ROBO_ASYM_MALLOC": "system"})
    assert kept[0] == "keep-freed" and system[0] == "system"
    pages = 30 * 64 * 2**20 // 4096  # every round faults its 16,384 pages in again under glibc's defaults
    assert system[1] > 0.9 * pages
    # kept: most rounds reuse the freed block (1 to 7 of the 30 rounds faulted in, over several runs)
    assert kept[1] < pages / 2


def test_a_bad_setting_is_refused(monkeypatch):
    monkeypatch.setattr(malloc, "_state", None)
    monkeypatch.setenv("ROBO_ASYM_MALLOC", "jemalloc")
    with pytest.raises(ValueError, match="ROBO_ASYM_MALLOC must be 'keep-freed' or 'system'"):
        malloc.keep_freed_memory()
