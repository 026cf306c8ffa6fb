"""What both serial drivers (pioneer.py, ptu_d46.py) do to let go of a link."""
from __future__ import annotations

import asyncio
import contextlib
from typing import Optional


async def close_link(pump_task: Optional[asyncio.Task], stream: Optional[tuple]) -> None:
    """Cancel the reader task and close the writer of a ``(reader, writer)`` stream, ignoring
    the errors of a link that is already gone (a vanished port raises on close)."""
    if pump_task:
        pump_task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await pump_task
    if stream:
        with contextlib.suppress(Exception):
            stream[1].close()
