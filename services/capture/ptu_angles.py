"""The PTU's angles at a frame's capture instant, from the reported ``hardware/ptu_state`` history.

A camera frame carries the pan and tilt it was taken at (perception and the tracker turn its
pose into the robot's frame with them). The PTU reports its position at ``ptu_rate_hz``
(10 Hz), so the newest report is up to a period old when a frame is captured, and the PTU
turns at up to about 60 deg/s while it follows a sidestep or sweeps: the newest report alone
is up to 6 deg wrong then, and the tracker puts the person 6 deg off where they are.
:class:`PtuHistory` keeps the recent reports and gives the angles at the capture stamp:
interpolated between the two reports around it, or extrapolated from the last two at their
rate for at most ``max_extrapolation_s`` beyond the newest. No fresh report (older than
``fresh_s`` at ``now``), or a PTU reported disconnected: (0, 0), what a frame of a camera
without a PTU carries. Pure (no bus): the capture service feeds it.
"""
from __future__ import annotations

import bisect
from collections import deque

#: a report older than this (s) is no report: the PTU or its driver is gone
FRESH_S = 0.5
#: extrapolate beyond the newest report at most this long (s): one report period and a margin
MAX_EXTRAPOLATION_S = 0.15


class PtuHistory:
    def __init__(self, keep: int = 32, fresh_s: float = FRESH_S, max_extrapolation_s: float = MAX_EXTRAPOLATION_S):
        self.fresh_s = fresh_s
        self.max_extrapolation_s = max_extrapolation_s
        self.stamps: deque[float] = deque(maxlen=keep)
        self.angles: deque[tuple[float, float]] = deque(maxlen=keep)
        self.connected = False

    def add(self, stamp: float, connected: bool, pan_rad: float, tilt_rad: float) -> None:
        """One report (wall-clock stamp). A disconnected PTU forgets the history; a report not
        newer than the last is ignored (the history stays ordered)."""
        self.connected = connected
        if not connected:
            self.stamps.clear()
            self.angles.clear()
            return
        if self.stamps and stamp <= self.stamps[-1]:
            return
        self.stamps.append(stamp)
        self.angles.append((pan_rad, tilt_rad))

    def at(self, t: float, now: float) -> tuple[float, float]:
        """(pan, tilt) at wall-clock ``t``, judged at ``now``."""
        if not self.connected or not self.stamps or now - self.stamps[-1] > self.fresh_s:
            return 0.0, 0.0
        stamps = list(self.stamps)
        i = bisect.bisect_right(stamps, t)
        if i == 0:
            return self.angles[0]  # before the oldest kept: the oldest (no extrapolation back)
        if i < len(stamps):
            return _between(stamps[i - 1], self.angles[i - 1], stamps[i], self.angles[i], t)
        if len(stamps) < 2:
            return self.angles[-1]
        ahead = min(t, stamps[-1] + self.max_extrapolation_s)
        return _between(stamps[-2], self.angles[-2], stamps[-1], self.angles[-1], ahead)


def _between(t0: float, a0: tuple[float, float], t1: float, a1: tuple[float, float], t: float) -> tuple[float, float]:
    """The angles on the line through (t0, a0) and (t1, a1) at ``t``."""
    w = (t - t0) / (t1 - t0)
    return a0[0] + w * (a1[0] - a0[0]), a0[1] + w * (a1[1] - a0[1])

