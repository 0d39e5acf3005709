"""Keep freed memory in the process for reuse, instead of handing it back to the kernel at once.

Every frame the pipeline allocates and frees the same large arrays: the network's activations for
22 players are tens of MB a layer. glibc serves each request above its mmap threshold (at most
32 MiB, however it adapts) with a fresh mmap and unmaps it on free, so the next batch's array
page-faults in again and the kernel zeroes every page first: about 100,000 page faults per
network batch of 22 players at 256 points. Raising the mmap and trim thresholds serves those
arrays from the heap, whose freed chunks are reused; memory then stays near its peak instead of
falling between frames. docs/measurements.md has what it gains and costs (`sportcap bench pipeline
--baseline system-allocator`).

jemalloc or tcmalloc (what PyTorch's CPU tuning guides suggest) would do the same, but only as a
system library preloaded before the interpreter starts; glibc's own `mallopt` can be called at any
time from the process itself, so the project sets it here and needs nothing installed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os

from sportcap.errors import ConfigError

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
        raise ConfigError(f"{ENV}={choice!r}: expected 'keep' (the default) or 'system'")
    if choice == "system":
        return False
    mallopt = _libc_function("mallopt", (ctypes.c_int, ctypes.c_int), ctypes.c_int)
    if mallopt is None:
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))


class _MallInfo2(ctypes.Structure):  # glibc's malloc.h
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks",
                                                "uordblks", "fordblks", "keepcost")]


def in_use_bytes() -> int | None:
    """Bytes that glibc's malloc has handed out and not had back (heap chunks and mmapped blocks,
    all arenas); None on another C library or glibc before 2.33. What the resident memory holds
    beyond this is freed memory kept for reuse, code, or other allocators' (rerun's mimalloc)."""
    mallinfo2 = _libc_function("mallinfo2", (), _MallInfo2)
    if mallinfo2 is None:
        return None
    m = mallinfo2()
    return m.uordblks + m.hblkhd


@functools.cache
def _libc_function(name: str, argtypes: tuple, restype):
    """The C library's function `name`, typed; None where the library or the function is missing.
    Looked up once: find_library runs ldconfig, and in_use_bytes is sampled once a second."""
    try:
        f = getattr(ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6"), name)
    except (OSError, AttributeError):
        return None
    f.argtypes, f.restype = list(argtypes), restype
    return f
