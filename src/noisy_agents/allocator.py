"""glibc ``malloc`` settings for training: tensors reuse freed memory instead of new pages.

By default glibc serves every allocation above a threshold (128 KB, rising to at most 32 MB as
big blocks are freed) with its own ``mmap`` and hands it back to the kernel when freed, and it
returns freed memory at the top of its heap above 128 KB too. A PPO minibatch allocates and
frees tens of activation and gradient tensors of 1-30 MB, so every minibatch faulted in (and
the kernel zeroed) fresh pages again. Serving allocations up to 32 MB from the heap and keeping
up to 1 GB of freed memory there ends most of those page faults, at the same peak memory
(``tests/test_allocator.py`` counts them; ``BENCHMARKS.md`` has the speed).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

#: ``mallopt`` parameters, from glibc's ``malloc.h``.
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Allocations up to this size come from the heap (glibc's largest allowed on 64-bit systems).
MMAP_THRESHOLD_BYTES = 32 * 2**20
#: Freed memory kept at the top of the heap before any of it goes back to the kernel.
TRIM_THRESHOLD_BYTES = 2**30
#: Environment variables through which a user sets these themselves (their setting wins).
USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")


def keep_freed_memory() -> bool:
    """Apply the settings above to this process; ``False`` where they do not apply (not glibc,
    or the user set glibc's malloc tunables in the environment)."""
    if any(name in os.environ for name in USER_SETTINGS):
        return False
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):  # no glibc (macOS, musl)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )
