"""Handing the C allocator's free memory back to the OS (glibc's ``malloc_trim``).

Why a service needs it: glibc's malloc keeps what a thread frees in that thread's arena for
reuse, and after the first free of a large block it serves blocks up to that size (at most
32 MB) from the arena instead of from their own mappings (its dynamic mmap threshold). The
compute threads of capture (the renderer) and perception (the matcher) allocate and free
frame-sized temporaries on every frame, so an arena's resident size is the largest working
set it has seen, whether it is free now or not, and it rises in steps when a larger peak
comes (a near pedestrian's full-frame layers, a search at a larger scale). Measured in a
realistic ``follow sim`` (README, "soak"): perception's compute arena was a 64 MB heap, all
resident, 34-57 MB of it free at any sample; capture's 47 MB, 10-12 MB free. ``malloc_trim(0)``
gives the free pages of every arena back (``madvise``), so that a process's resident size is
its live memory plus what it touched since the last call: bounded, where a high-water mark
only grows.

Not chosen: a fixed ``M_MMAP_THRESHOLD`` (every large temporary its own mapping, returned on
free) also bounds it, but faults in every page of every such temporary on every frame, which
the dynamic threshold exists to avoid; ``malloc_trim`` costs about 0.13 ms of CPU per MB it
returns, once a call.

Hand-written: one ``ctypes`` call into the C library; no maintained Python package wraps it.
Elsewhere than glibc (musl, macOS) there is no ``malloc_trim``: :func:`release_free_memory`
returns False and nothing is done.
"""
from __future__ import annotations

import ctypes
import ctypes.util
from typing import Callable, Optional


def _load_malloc_trim() -> Optional[Callable[[int], int]]:
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None  # CDLL: the call releases the GIL
        trim = libc.malloc_trim if libc is not None else None
    except (OSError, AttributeError):
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


_MALLOC_TRIM = _load_malloc_trim()


def can_release() -> bool:
    """Whether this process's C library can give free memory back (glibc)."""
    return _MALLOC_TRIM is not None


def release_free_memory() -> bool:
    """Give the free pages of every malloc arena back to the OS (``malloc_trim(0)``). True when
    the C library has the call, False (nothing done) when not. Safe from any thread; it holds
    each arena's lock while trimming that arena."""
    if _MALLOC_TRIM is None:
        return False
    _MALLOC_TRIM(0)
    return True
