"""What both device emulators (pioneer.py, ptu.py) share: the bytes queued for the host,
handed out once by ``poll_output``, and the guard on an emulated time step."""
from __future__ import annotations

import math


def drain(out: bytearray) -> bytes:
    """Everything queued in ``out`` since the last call, which leaves it empty."""
    data = bytes(out)
    out.clear()
    return data


def is_time_step(dt_s: float) -> bool:
    """Whether ``dt_s`` moves emulated time: a positive, finite number of seconds (else the
    emulator ignores the call)."""
    return dt_s > 0.0 and math.isfinite(dt_s)
