"""The robot's recent odometry poses, interpolated at the capture times of measurements (tracker) and of frames (controller)."""
from __future__ import annotations

import math
from bisect import bisect_left
from collections import deque

from shared.geometry import wrap_angle as wrap


class OdometryHistory:
    """A short history of odometry poses, interpolated at capture times."""

    def __init__(self, horizon_s: float = 5.0):
        self.samples: deque[tuple[float, float, float, float, float, float]] = deque()
        self.times: deque[float] = deque()  # the samples' times, for bisection
        self.horizon_s = horizon_s

    def add(self, t: float, x: float, y: float, theta: float, v: float = 0.0, omega: float = 0.0) -> bool:
        if not all(math.isfinite(a) for a in (t, x, y, theta, v, omega)):
            return False
        if self.samples and t < self.samples[-1][0]:
            return False
        self.samples.append((t, x, y, theta, v, omega))
        self.times.append(t)
        while self.times[0] < t - self.horizon_s:
            self.samples.popleft()
            self.times.popleft()
        return True

    def turned(self, since: float, until: float) -> float:
        """The heading change (rad, counter-clockwise) from ``since`` to ``until``; 0 without history."""
        if not self.samples:
            return 0.0
        return wrap(self.pose(until)[2] - self.pose(since)[2])

    def pose(self, t: float) -> tuple[float, float, float]:
        """Robot pose at ``t``: interpolated inside the history, extrapolated (<= 0.5 s) after it."""
        if not self.samples:
            return (0.0, 0.0, 0.0)
        i = len(self.times) if t > self.times[-1] else bisect_left(self.times, t)
        if i == 0:
            return self.samples[0][1:4]
        if i >= len(self.samples):
            t0, x, y, th, v, om = self.samples[-1]
            dt = min(max(t - t0, 0.0), 0.5)
            return (x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, wrap(th + om * dt))
        t0, x0, y0, th0 = self.samples[i - 1][:4]
        t1, x1, y1, th1 = self.samples[i][:4]
        a = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        return (x0 + a * (x1 - x0), y0 + a * (y1 - y0), wrap(th0 + a * wrap(th1 - th0)))
