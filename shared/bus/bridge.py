"""The bridge from Zenoh's threads into the asyncio loop: one call, safe during shutdown."""
from __future__ import annotations

import asyncio
from typing import Any, Callable


def call_in_loop(loop: asyncio.AbstractEventLoop, fn: Callable[..., Any], *args: Any) -> None:
    """Schedule ``fn(*args)`` in ``loop`` from any thread (Zenoh calls back on its own); does
    nothing once the loop is closed (a sample that arrives during shutdown)."""
    try:
        loop.call_soon_threadsafe(fn, *args)
    except RuntimeError:  # loop closed
        pass
