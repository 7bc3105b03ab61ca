"""glibc's allocator, tuned per process by the commands (README: "memory").

glibc returns a freed block above its mmap threshold (128 KiB, rising with the frees it sees to
at most 32 MiB) to the kernel, and the next allocation of that size maps fresh pages that fault
in, zeroed, one by one. A rollout allocates and frees the same large tensors every step: at
80x80 / 16 robots / 60 worlds its [B, N, H*W] tensors are 25-50 MB, above the cap, and an
evaluation spent as much time in the kernel as in its own code (`comm=limited`, greedy + astar,
60 steps: 24.3 s, 14.4 s of it system time; with both thresholds at 1 GiB 10.2 s, 1.5 s).

`keep_freed_memory()` sets glibc's mmap and trim thresholds (mallopt) so that freed blocks stay
in the heap for the next step. It runs when a command starts, never on import; the process then
keeps up to `limit` bytes of freed memory. MALLOC_MMAP_THRESHOLD_ / MALLOC_TRIM_THRESHOLD_ in the
environment win, and a C library without mallopt is left alone.
"""

from __future__ import annotations

import ctypes
import os

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h
KEEP_BYTES = 1 << 30


def keep_freed_memory(limit: int = KEEP_BYTES) -> bool:
    """Raise glibc's mmap and trim thresholds to `limit` bytes; whether both were set."""
    if "MALLOC_MMAP_THRESHOLD_" in os.environ or "MALLOC_TRIM_THRESHOLD_" in os.environ:
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    trim = mallopt(M_TRIM_THRESHOLD, limit)
    mmap = mallopt(M_MMAP_THRESHOLD, limit)  # both set, whatever the first returned
    return bool(trim and mmap)
