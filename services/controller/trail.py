"""The person's trail: where they walked (odometry frame), and the point on it the robot steers for.

A robot that steers at the person's position cuts the inside of every curve: pursuing a
point that walks a circle of radius R at distance d, it settles on the circle of radius
sqrt(R^2 - d^2), 0.4 m inside at R = 3 m and d = 1.5 m. There it meets what the person walked
round (a companion walking beside them on the inside of the curve, slower there than the
person: the sonar slowed the robot to that pace in the realistic sim world, and the person
was lost behind the companion). Where the person walked is free, so the robot drives their
path: the points where they were measured (``tracking`` states only, never a prediction),
kept ``spacing_m`` apart for ``max_age_s``; the robot steers by pure pursuit (Coulter 1992)
for the oldest point not yet passed that is at least ``lookahead_m`` away::

    kappa = 2 y / (x^2 + y^2),  omega = v kappa       ((x, y): the point in the base frame)

A point with x <= 0 (beside or behind the robot) has been passed and is dropped. With a
lookahead L the robot cuts a curve of radius R by only R - sqrt(R^2 - L^2) (0.08 m at
R = 3 m, L = 0.7 m). Pure and small: no bus, no clock (the times are the caller's).
"""
from __future__ import annotations

import math
from collections import deque
from typing import Optional

import msgspec


class TrailConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The ``[controller.trail]`` config section (``lookahead_m`` 0: off, the law's own turn)."""

    lookahead_m: float = 0.0
    spacing_m: float = 0.1
    max_age_s: float = 6.0
    #: below this forward speed the law's own turn takes over, blended in linearly (pure pursuit
    #: turns no robot that stands; the law faces a standing person)
    blend_speed_m_s: float = 0.3
    #: beyond this bearing of the person (about the camera's half field of view) the law's own turn
    #: takes over: a person stepping aside is turned toward, not their path followed
    max_bearing_rad: float = math.radians(35.0)

    def validate(self) -> None:
        values = (self.lookahead_m, self.spacing_m, self.max_age_s, self.blend_speed_m_s, self.max_bearing_rad)
        if not all(math.isfinite(v) and v >= 0 for v in values) or self.spacing_m <= 0 or self.max_age_s <= 0:
            raise ValueError("trail: lengths, times and angles must be finite and not negative; spacing and age positive")


class Trail:
    """Breadcrumbs of the measured person (odometry frame), oldest first."""

    def __init__(self, config: TrailConfig = TrailConfig()):
        self.config = config
        self._points: deque = deque()  # (t, x, y)

    def __len__(self) -> int:
        return len(self._points)

    def clear(self) -> None:
        self._points.clear()

    def add(self, t: float, x: float, y: float) -> None:
        """The person measured at (x, y) (odometry frame) at time ``t``; refused when not finite."""
        if not all(math.isfinite(v) for v in (t, x, y)):
            return
        if self._points:
            t_last, x_last, y_last = self._points[-1]
            if t < t_last:
                return
            if math.hypot(x - x_last, y - y_last) < self.config.spacing_m:
                return
        self._points.append((t, x, y))
        while self._points and self._points[0][0] < t - self.config.max_age_s:
            self._points.popleft()

    def aim(self, x_r: float, y_r: float, theta_r: float) -> Optional[tuple[float, float]]:
        """The point to steer for, in the base frame of the robot at (x_r, y_r, theta_r): the
        oldest point ahead (x > 0) at least ``lookahead_m`` away; points passed are dropped.
        None when the trail holds no such point."""
        c, s = math.cos(theta_r), math.sin(theta_r)
        lookahead = self.config.lookahead_m
        while self._points:
            _, x, y = self._points[0]
            dx, dy = x - x_r, y - y_r
            xb, yb = c * dx + s * dy, -s * dx + c * dy
            if xb <= 0.0:
                self._points.popleft()  # passed
                continue
            if math.hypot(xb, yb) >= lookahead:
                return xb, yb
            if len(self._points) == 1:
                return None
            self._points.popleft()  # nearer than the lookahead: on to the next
        return None


def pursuit_omega(v_m_s: float, x_m: float, y_m: float) -> float:
    """Pure pursuit's turn rate for a point (x, y) in the base frame at forward speed v:
    v 2 y / (x^2 + y^2) (0 at the origin)."""
    d2 = x_m * x_m + y_m * y_m
    return 2.0 * v_m_s * y_m / d2 if d2 > 1e-9 else 0.0
