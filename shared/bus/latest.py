"""Latest-value slots: the newest message on a key wins, older ones are overwritten, never queued."""
from __future__ import annotations

import asyncio
import time
from typing import Generic, Optional, TypeVar

M = TypeVar("M")


class Latest(Generic[M]):
    """Latest-value-wins slot: older values are overwritten, never queued.

    ``value`` is the newest message (or None), ``received_at`` the monotonic time it
    arrived, ``count`` how many arrived. ``await wait_new()`` returns the next value
    newer than the one last taken with ``take()``/``wait_new()``.
    """

    def __init__(self) -> None:
        self.value: Optional[M] = None
        self.received_at: float = 0.0
        self.count = 0
        self._taken = 0
        self._event = asyncio.Event()

    def _set(self, msg: M) -> None:
        self.value = msg
        self.received_at = time.monotonic()
        self.count += 1
        self._event.set()

    def age(self) -> float:
        """Seconds since the newest value arrived (inf when none has)."""
        return time.monotonic() - self.received_at if self.count else float("inf")

    def take(self) -> Optional[M]:
        """The newest value if it was not taken yet, else None."""
        if self.count == self._taken:
            return None
        self._taken = self.count
        self._event.clear()
        return self.value

    @property
    def dropped(self) -> int:
        """Values overwritten before anyone took them is not tracked per value; this is the
        number of arrivals not taken since the last take."""
        return self.count - self._taken

    async def wait_new(self, timeout: Optional[float] = None) -> Optional[M]:
        if self.count == self._taken:
            self._event.clear()
            try:
                await asyncio.wait_for(self._event.wait(), timeout)
            except asyncio.TimeoutError:
                return None
        return self.take()
