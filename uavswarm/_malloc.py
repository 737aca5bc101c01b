"""Keep freed memory in the process instead of handing it back to the OS at once.

A batched step allocates and frees dozens of temporaries of a few hundred kB.  With glibc's
defaults each one is a fresh ``mmap`` (or the heap top is trimmed), so every step pays page
faults for memory it just gave back: measured here at B = 8192 as 5.6 ms per step instead of
3.9 ms.  ``keep_freed_memory`` raises glibc's mmap and trim thresholds once per process (a few
tens of MB stay mapped).  It is a no-op off glibc; set ``UAVSWARM_NO_MALLOC_TUNING=1`` to opt out.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

_done = False
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


def keep_freed_memory() -> bool:
    """Tune glibc's allocator once; returns whether it was tuned (now or before)."""
    global _done
    if _done:
        return True
    if not sys.platform.startswith("linux") or os.environ.get("UAVSWARM_NO_MALLOC_TUNING"):
        return False
    mallopt = None
    for name in ("libc.so.6", ctypes.util.find_library("c")):  # find_library runs ldconfig
        try:
            mallopt = ctypes.CDLL(name).mallopt
            break
        except (OSError, AttributeError, TypeError):
            continue
    if mallopt is None:
        return False
    # some glibc versions refuse an mmap threshold above HEAP_MAX_SIZE / 2 (32 MB on 64-bit):
    # fall back to smaller ones rather than give up (the temporaries are well below 32 MB)
    ok = any(mallopt(_M_MMAP_THRESHOLD, size) for size in (256 << 20, 32 << 20, 512 << 10))
    ok = bool(mallopt(_M_TRIM_THRESHOLD, 512 << 20)) and ok
    ok = bool(mallopt(_M_TOP_PAD, 64 << 20)) and ok
    _done = ok
    return _done
