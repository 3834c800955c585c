"""Memory settings of a process that analyses large tables (glibc; elsewhere nothing changes).

At n rows every temporary array of the fits holds n × 8 bytes. glibc serves each block above its
mmap threshold (32 MB at most by default) with a fresh mapping and unmaps it when it is freed,
so the kernel faults in and zeroes every page of every temporary again: at 1e7 rows that was
about 40 % of the analysis' CPU time. `keep_freed_memory` raises the mmap and trim thresholds so
that freed blocks stay in the heap and serve the next temporaries; the process's RSS then stays
near its peak until `release_freed_memory` or exit. `kept_freed_memory()` does both around one
piece of work and puts glibc's initial thresholds back.
"""

from __future__ import annotations

import ctypes
import sys
from collections.abc import Iterator
from contextlib import contextmanager

M_TRIM_THRESHOLD = -1  # <malloc.h>
M_MMAP_THRESHOLD = -3
LARGEST_THRESHOLD = 2**31 - 1  # mallopt takes an int: blocks of 2 GiB and more are still mapped
DEFAULT_THRESHOLD = 128 * 1024  # glibc's initial mmap and trim thresholds


def _glibc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)  # the C library this process already runs on
    except OSError:
        return None
    if not (hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim")):
        return None
    return libc


def keep_freed_memory() -> bool:
    """Keep freed blocks of any size below 2 GiB in the heap for reuse; True when set."""
    libc = _glibc()
    if libc is None:
        return False
    return bool(libc.mallopt(M_MMAP_THRESHOLD, LARGEST_THRESHOLD)) and bool(
        libc.mallopt(M_TRIM_THRESHOLD, LARGEST_THRESHOLD))


def release_freed_memory() -> bool:
    """Return the heap's free memory to the system now (malloc_trim); True when some was."""
    libc = _glibc()
    return bool(libc.malloc_trim(0)) if libc is not None else False


@contextmanager
def kept_freed_memory() -> Iterator[bool]:
    """Freed blocks kept for reuse inside the block; afterwards glibc's initial thresholds again
    and the free memory returned. Yields whether the setting took effect."""
    kept = keep_freed_memory()
    try:
        yield kept
    finally:
        libc = _glibc()
        if kept and libc is not None:
            libc.mallopt(M_MMAP_THRESHOLD, DEFAULT_THRESHOLD)
            libc.mallopt(M_TRIM_THRESHOLD, DEFAULT_THRESHOLD)
            libc.malloc_trim(0)
