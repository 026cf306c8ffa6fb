"""What both serial drivers (pioneer.py, ptu_d46.py) do to open and let go of a link."""
from __future__ import annotations

import asyncio
import contextlib
import os
import re
from typing import Optional


class LinkLost(Exception):
    """The serial link failed during a session."""


def open_error_text(error: BaseException) -> str:
    """Why a port did not open, once: ``No such file or directory`` rather than pyserial's
    ``[Errno 2] could not open port /dev/x: [Errno 2] No such file or directory: '/dev/x'``
    (the caller names the port)."""
    code = getattr(error, "errno", None)
    if not isinstance(code, int) or code <= 0:
        match = re.search(r"\[Errno (\d+)\]", str(error))
        code = int(match.group(1)) if match else None
    return os.strerror(code) if code else str(error)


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


def port_fd(port) -> int | None:
    """The file descriptor under a pyserial port: a device's ``fd``, a ``socket://`` URL's socket."""
    fd = getattr(port, "fd", None)
    if isinstance(fd, int) and fd >= 0:
        return fd
    sock = getattr(port, "_socket", None)
    if sock is not None:
        with contextlib.suppress(OSError, ValueError):
            return sock.fileno()
    return None
