"""Handing the C allocator's free memory back to the OS (glibc's ``malloc_trim``).

Why a service needs it: glibc's malloc keeps what a thread frees in that thread's arena for
reuse, and after the first free of a large block it serves blocks up to that size (at most
32 MB) from the arena instead of from their own mappings (its dynamic mmap threshold). The
compute threads of capture (the renderer) and perception (the matcher) allocate and free
frame-sized temporaries on every frame, so an arena's resident size is the largest working
set it has seen, whether it is free now or not, and it rises in steps when a larger peak
comes (a near pedestrian's full-frame layers, a search at a larger scale). Measured in a
realistic ``follow sim`` (docs/reliability.md, "Memory"): perception's compute arena was a
64 MB heap, all resident, 34-57 MB of it free at any sample; capture's 47 MB, 10-12 MB free.
``malloc_trim(0)`` gives the free pages of every arena back (``madvise``), so that a process's
resident size is its live memory plus what it touched since the last call, where a high-water
mark only grows.

Large blocks in their own mappings (:func:`map_large_blocks`, capture and perception): the
trim gives back only what is free when it runs, and a compute thread re-touches within a
second much of its arena's free space, which fragments as the frames' temporaries change size
(capture's compute arena, 13 minutes into a realistic run: 63 MB, 36 MB of it in use, RSS still
rising in steps). A fixed ``M_MMAP_THRESHOLD`` (which also switches the dynamic threshold off)
serves every block of at least that size from its own mapping, returned to the OS on free, so
those never enter an arena. Measured (docs/reliability.md, "Memory"): rendering in a worker thread
as capture does, its arenas together 150 MB (82 MB free) by default, 29 MB (6 MB
free) at 1 MB; CPU a frame render 19.0 -> 20.1 ms, perception 35.7 -> 35.6 ms at 1 MB, render
24.8 ms at 128 KB (its pages faulted in on every frame, which the dynamic threshold exists to
avoid).

Hand-written: two ``ctypes`` calls into the C library; no maintained Python package wraps them.
Elsewhere than glibc (musl, macOS) there is no ``malloc_trim``: :func:`release_free_memory` and
:func:`map_large_blocks` return False and nothing is done.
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
M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter (malloc.h)
#: The threshold capture and perception set: a frame's float layers (640x480x3 float32: 3.7 MB)
#: and every other block of a megabyte or more get their own mapping (the module docstring says
#: what it costs).
LARGE_BLOCK_BYTES = 1 << 20


def can_release() -> bool:
    """Whether this process's C library can give free memory back (glibc)."""
    return _MALLOC_TRIM is not None


def map_large_blocks(threshold_bytes: int = LARGE_BLOCK_BYTES) -> bool:
    """Serve every malloc block of at least ``threshold_bytes`` from its own mapping, returned to
    the OS when freed, for the whole process from now on (glibc ``mallopt(M_MMAP_THRESHOLD)``;
    it also stops glibc raising the threshold as large blocks are freed). True when set, False
    (nothing done) without glibc. Call it at the start, before the large allocations."""
    if _MALLOC_TRIM is None:
        return False
    mallopt = ctypes.CDLL(ctypes.util.find_library("c")).mallopt
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return mallopt(M_MMAP_THRESHOLD, int(threshold_bytes)) == 1


def release_free_memory() -> bool:
    """Give the free pages of every malloc arena back to the OS (``malloc_trim(0)``). True when
    the C library has the call, False (nothing done) when not. Safe from any thread; it holds
    each arena's lock while trimming that arena."""
    if _MALLOC_TRIM is None:
        return False
    _MALLOC_TRIM(0)
    return True
