"""Exponential backoff between retries: the one schedule of the serial drivers and the service supervisor.

Pure code (no I/O, no asyncio; the caller sleeps). Used by the Pioneer driver's
reconnection (services/hardware/pioneer.py), the hardware service's PTU reconnection
(services/hardware/service.py) and the restart of crashed services (follow/supervisor.py).

Schedule: ``first_s``, then doubling up to ``max_s``; a zero ``first_s`` is followed by
``floor_s`` (doubling zero would stay zero). :meth:`Backoff.reset` after a success.

Failures that repeat at every attempt are logged at every *step* of the schedule only:
:meth:`Backoff.should_report` is true for attempts 1, 2, 4, 8, ... of one outage (and at
least once per ``report_max_s``), so a port that stays missing is said a dozen times in an
hour, not 7200 times.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Backoff:
    """The delay before the next retry: ``first_s`` doubling to ``max_s`` (see the module docstring)."""

    first_s: float
    max_s: float
    floor_s: float = 0.05
    #: a failure that keeps repeating is reported at least this often (s of retrying)
    report_max_s: float = 60.0
    delay_s: float = field(init=False)
    failures: int = field(default=0, init=False)  # consecutive failures since the last reset
    _waited_since_report_s: float = field(default=0.0, init=False, repr=False)

    def __post_init__(self) -> None:
        if not (0.0 <= self.first_s <= self.max_s and self.floor_s > 0.0):
            raise ValueError(f"backoff {self.first_s} .. {self.max_s} s (floor {self.floor_s})")
        self.delay_s = self.first_s

    def next_delay(self) -> float:
        """Count a failure; the delay to wait before the next attempt (the schedule moves on)."""
        self.failures += 1
        delay = self.delay_s
        self.delay_s = min(max(delay * 2.0, self.floor_s), self.max_s)
        self._waited_since_report_s += delay
        return delay

    def should_report(self) -> bool:
        """Whether the failure just counted should be logged: the 1st, 2nd, 4th, 8th ... of
        this outage, or the first after ``report_max_s`` of retrying without a report."""
        n = self.failures
        if n and (n & (n - 1)) == 0 or self._waited_since_report_s >= self.report_max_s:
            self._waited_since_report_s = 0.0
            return True
        return False

    def reset(self) -> None:
        """A success: the next failure starts the schedule (and its reports) afresh."""
        self.delay_s = self.first_s
        self.failures = 0
        self._waited_since_report_s = 0.0
