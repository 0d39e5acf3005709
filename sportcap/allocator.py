"""Keep freed memory in the process for reuse, instead of handing it back to the kernel at once.

Every frame the pipeline allocates and frees the same large arrays: the network's activations for
22 players are tens of MB a layer. glibc serves each request above its mmap threshold (at most
32 MiB, however it adapts) with a fresh mmap and unmaps it on free, so the next batch's array
page-faults in again and the kernel zeroes every page first: about 100,000 page faults per
network batch of 22 players at 256 points. Raising the mmap and trim thresholds serves those
arrays from the heap, whose freed chunks are reused; memory then stays near its peak instead of
falling between frames. README, Measured numbers, has what it gains and costs.

jemalloc or tcmalloc (what PyTorch's CPU tuning guides suggest) would do the same, but only as a
system library preloaded before the interpreter starts; glibc's own `mallopt` can be called at any
time from the process itself, so the project sets it here and needs nothing installed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

ENV = "SPORTCAP_ALLOCATOR"  # "system" leaves the C library's allocator as it is
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h
_MMAP_THRESHOLD = 1 << 30  # requests below this come from the heap
_TRIM_THRESHOLD = 2**31 - 1  # free memory at the heap's top kept up to this (mallopt takes a C int)


def keep_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds for this process (see the module docstring). Returns
    whether they were set: False where the environment says `SPORTCAP_ALLOCATOR=system` or the C
    library is not glibc (macOS, musl), which then behave as before."""
    choice = os.environ.get(ENV, "keep")
    if choice not in ("keep", "system"):
        raise ValueError(f"{ENV}={choice!r}: expected 'keep' (the default) or 'system'")
    if choice == "system":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
        mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
