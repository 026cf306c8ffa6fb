"""Safety limits on a forward speed: the distance kept to the person, and obstacles seen by the sonar.

Both are pure functions over numbers and numpy arrays, applied by the loop (loop.py) after
every law and before the platform's limits, so that no law, thesis or ours, can break them.

- :func:`person_speed_limit`: never closer than ``safe_distance_m`` (0.8 m) to the person.
  The robot closes on the person at v cos(alpha) while the person moves away at v_away
  (the tracker's velocity estimate along the line of sight, negative when stepping back
  toward the robot), so the forward speed is capped at
  ``(v_away + k (rho - d_safe)) / max(cos alpha, 0.2)``: the person's own speed at the safe
  distance (0 when standing), less (backing away) inside it, out of the way beyond.
- :func:`obstacle_speed_limit`: slow for and stop before an obstacle in the direction of
  travel. Each transducer i at (x_i, y_i) pointing along h_i with range r_i saw an echo at
  ``p_i = (x_i + r_i cos h_i, y_i + r_i sin h_i)`` (base frame, REP-103); echoes inside the
  robot's corridor (|p_y| <= ``corridor_half_width_m``) ahead of the front transducers when
  driving forward (behind the rear ones when reversing) give the clearance c (m from the
  robot's edge). The speed toward them is capped at ``k (c - stop_m)`` (``stop_m`` = 0.4 m:
  zero there, and zero closer), so the robot slows from ``stop_m + v / k`` on. Readings at
  ``max_range_m`` are no echo. Turning on the spot is never limited. The sonar also hears the
  person being followed (about 1 m ahead): echoes within ``person_echo_radius_m`` of the
  tracker's estimate of the person are the person, whom :func:`person_speed_limit` keeps at
  the safe distance, not an obstacle (otherwise following would be capped near
  ``k (1.0 - 0.4)`` m/s).
- :class:`LeadSpeed`: how fast the nearest echo ahead moves along the direction of travel
  (the robot's own speed plus the rate at which its clearance opens, a least-squares slope
  over the last ``lead_window_s`` of readings of one continuous echo). A person walking
  ahead in the same direction (a passer-by who fell in between robot and target, a crowd in
  a corridor) is not a wall: the cap becomes ``u + k (c - stop_m - T u)`` with ``u`` the
  echo's speed (floored at 0; 0 while unknown: the static rule above), so the robot follows
  it at its speed ``lead_gap_s`` (T) further back per m/s instead of standing behind it
  (adaptive cruise control's constant time gap). The gap is what keeps a lead that stops
  suddenly safe while the estimate catches up (T u covers the estimate's lag at the lead's
  speed); nearer than ``stop_m`` the robot still slows below the lead's speed. Measured
  against the static rule in the realistic sim (docs/tracking-control.md, "Sonar").
"""
from __future__ import annotations

import math

import msgspec
import numpy as np


class SafetyConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The ``[controller.safety]`` config section."""

    safe_distance_m: float = 0.8  # to the person (camera to the person's back)
    person_gain: float = 1.5  # 1/s
    obstacle_stop_m: float = 0.4  # clearance at which the robot stands
    obstacle_gain: float = 1.0  # 1/s: at 1 m clearance, 0.6 m/s
    corridor_half_width_m: float = 0.35  # the P3-AT is 0.50 m wide; plus a margin
    sonar_stale_s: float = 1.0  # older sonar readings are not used (and counted)
    person_echo_radius_m: float = 0.5  # a torso's radius (~0.25 m) plus the estimate's error
    #: the echo ahead's speed is the slope of its clearance over this long (the ring refreshes
    #: each transducer every 0.32 s: about three independent readings)
    lead_window_s: float = 1.0
    #: a clearance that jumps by more than this between readings is another echo: start over
    lead_jump_m: float = 0.3
    #: the constant time gap kept behind a moving echo, per its speed (s)
    lead_gap_s: float = 0.5

    def validate(self) -> None:
        values = (self.safe_distance_m, self.person_gain, self.obstacle_stop_m, self.obstacle_gain,
                  self.corridor_half_width_m, self.sonar_stale_s, self.person_echo_radius_m, self.lead_window_s,
                  self.lead_jump_m, self.lead_gap_s)
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError("safety: distances, gains and times must be finite and positive")


def person_speed_limit(range_m: float, bearing_rad: float, away_m_s: float = 0.0,
                       config: SafetyConfig = SafetyConfig()) -> float:
    """The largest forward speed (m/s; negative: back away) that keeps ``safe_distance_m``
    from a person ``range_m`` away at ``bearing_rad``, moving away at ``away_m_s``."""
    closing = max(math.cos(bearing_rad), 0.2)
    return (away_m_s + config.person_gain * (range_m - config.safe_distance_m)) / closing


def obstacle_clearance(v_m_s: float, ranges_m, x_m, y_m, heading_rad, max_range_m: float,
                       corridor_half_width_m: float = 0.35, person_xy=None, person_echo_radius_m: float = 0.5) -> float:
    """Clearance (m) to the nearest echo in the direction of travel of ``v_m_s``; inf when none.

    ``person_xy``: the followed person's position in the base frame (m), or None; echoes within
    ``person_echo_radius_m`` of it are the person, not an obstacle."""
    r = np.asarray(ranges_m, float)
    if r.size == 0 or v_m_s == 0.0:
        return math.inf
    x, y, h = np.asarray(x_m, float), np.asarray(y_m, float), np.asarray(heading_rad, float)
    px, py = x + r * np.cos(h), y + r * np.sin(h)
    echo = (r < max_range_m) & (np.abs(py) <= corridor_half_width_m)
    if person_xy is not None:
        echo &= np.hypot(px - person_xy[0], py - person_xy[1]) > person_echo_radius_m
    if v_m_s > 0:
        ahead = echo & (px > 0)
        clearance = px[ahead] - x.max()
    else:
        ahead = echo & (px < 0)
        clearance = x.min() - px[ahead]
    return float(max(clearance.min(), 0.0)) if clearance.size else math.inf


def obstacle_speed_limit(v_m_s: float, ranges_m, x_m, y_m, heading_rad, max_range_m: float,
                         config: SafetyConfig = SafetyConfig(), person_xy=None) -> float:
    """``v_m_s`` slowed for (and stopped before ``obstacle_stop_m`` of) a standing obstacle in its
    direction (the followed person at ``person_xy``, base frame, excepted); one that moves on:
    :func:`speed_behind` with its :class:`LeadSpeed`."""
    clearance = obstacle_clearance(v_m_s, ranges_m, x_m, y_m, heading_rad, max_range_m, config.corridor_half_width_m,
                                   person_xy, config.person_echo_radius_m)
    if math.isinf(clearance):
        return v_m_s
    return speed_behind(v_m_s, clearance, 0.0, config)


def speed_behind(v_m_s: float, clearance_m: float, lead_m_s: float = 0.0, config: SafetyConfig = SafetyConfig()) -> float:
    """``v_m_s`` capped for an echo ``clearance_m`` ahead in its direction moving on at
    ``lead_m_s`` (>= 0 counts): ``max(u + k (c - stop - T u), 0)`` (the module docstring)."""
    u = max(lead_m_s, 0.0) if math.isfinite(lead_m_s) else 0.0
    k = config.obstacle_gain
    cap = max(u + k * (clearance_m - config.obstacle_stop_m - config.lead_gap_s * u), 0.0)
    return min(v_m_s, cap) if v_m_s > 0 else max(v_m_s, -cap)


class LeadSpeed:
    """The speed of the nearest echo ahead along the robot's direction of travel, from the
    clearances of successive sonar readings and the robot's own speed (module docstring).

    ``add(t, clearance, robot_v)`` once per new reading (clearance inf: no echo, start over);
    ``speed()``: the least-squares slope of clearance over time plus the mean robot speed over
    the window, or 0.0 while fewer than three readings span half the window (unknown: the
    static rule)."""

    def __init__(self, config: SafetyConfig = SafetyConfig()):
        self.config = config
        self._t: list[float] = []
        self._c: list[float] = []
        self._v: list[float] = []

    def add(self, t: float, clearance_m: float, robot_v_m_s: float) -> None:
        if not (math.isfinite(t) and math.isfinite(clearance_m) and math.isfinite(robot_v_m_s)):
            self.clear()
            return
        if self._t and (t <= self._t[-1] or abs(clearance_m - self._c[-1]) > self.config.lead_jump_m):
            self.clear()  # time went backwards, or another echo
        self._t.append(t)
        self._c.append(clearance_m)
        self._v.append(robot_v_m_s)
        while self._t[0] < t - self.config.lead_window_s:
            del self._t[0], self._c[0], self._v[0]

    def clear(self) -> None:
        self._t.clear()
        self._c.clear()
        self._v.clear()

    def speed(self) -> float:
        if len(self._t) < 3 or self._t[-1] - self._t[0] < 0.5 * self.config.lead_window_s:
            return 0.0
        t = np.asarray(self._t) - self._t[-1]
        slope = float(np.polyfit(t, np.asarray(self._c), 1)[0])
        return max(slope + float(np.mean(self._v)), 0.0)
