"""The fixed-rate control loop's pure step: latest tracker state + clock -> velocity command.

``ControlLoop.step(state, now)`` is called at ``rate_hz`` (default 20 Hz) by the service
with whatever tracker state arrived last (latest-value-wins; the loop never waits for
one). Per call:

1. no state, a non-finite state, a state stamped in the future (beyond
   ``max_future_s``) or a clock that went backwards -> zero at once (``invalid``);
2. a state older than ``stale_after_s`` (default 0.3 s) -> zero at once (``stale``):
   stale data means zero velocity, so this safety stop is the one command exempt from
   the acceleration limits (the platform's own deceleration applies);
3. status ``lost`` -> ramp to zero within the deceleration limits (``ramp``, then ``lost``),
   and forget the PI integral;
4. otherwise the configured law (laws.py) on the state, the PI integral of eq. 3.6.7
   (conditional anti-windup) and :func:`laws.limit` -> ``track`` (fresh measurement) or
   ``predict`` (the tracker is coasting through a gap).

The step interval used for integration and acceleration limiting is the measured one,
clamped to [0, 2 / rate_hz] so a late tick cannot authorise a large jump.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from services.controller import laws
from services.controller.laws import Gains, Limits


@dataclass(frozen=True)
class LoopConfig:
    """The [controller] config section (gains and limits may appear flat in it too)."""

    law: str = "hybrid"
    rate_hz: float = 20.0
    stale_after_s: float = 0.3
    max_future_s: float = 0.2
    gains: Gains = field(default_factory=Gains)
    limits: Limits = field(default_factory=Limits)

    @classmethod
    def from_config(cls, section: dict | None) -> "LoopConfig":
        section = dict(section or {})
        law = section.get("law", cls.law)
        if not isinstance(law, str) or law not in laws.LAW_NAMES:
            raise ValueError(f"[controller] law = {law!r}: choose from {', '.join(laws.LAW_NAMES)}")
        values = {}
        for key in ("rate_hz", "stale_after_s", "max_future_s"):
            if key in section:
                value = section[key]
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                    raise ValueError(f"[controller] {key} = {value!r}: expected a positive number")
                values[key] = float(value)
        gains = Gains.from_config({**section, **(section.get("gains") or {})})
        limits = Limits.from_config({**section, **(section.get("limits") or {})})
        return replace(cls(), law=law, gains=gains, limits=limits, **values)


@dataclass(frozen=True)
class StateInput:
    """What the loop needs of a TrackerState (see shared.messages.TrackerState)."""

    stamp: float
    status: str
    tx: float
    tz: float
    phi: float
    vx: float = 0.0
    vz: float = 0.0
    omega: float = 0.0
    capture_stamp: float = 0.0

    @classmethod
    def from_message(cls, msg) -> "StateInput":
        return cls(msg.header.stamp, msg.status, msg.tx, msg.tz, msg.phi, msg.vx, msg.vz,
                   getattr(msg, "omega_rad_s", 0.0), msg.header.capture_stamp)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.stamp, self.tx, self.tz, self.phi, self.vx, self.vz,
                                               self.omega, self.capture_stamp))


@dataclass(frozen=True)
class Command:
    v_m_s: float
    omega_rad_s: float
    reason: str
    law: str
    capture_stamp: float


class ControlLoop:
    def __init__(self, config: LoopConfig = LoopConfig()):
        self.config = config
        self.law = laws.make_law(config.law, config.gains)
        self.v = 0.0
        self.omega = 0.0
        self.integral = 0.0
        self._last_now: Optional[float] = None
        self.counters = {"track": 0, "predict": 0, "stale": 0, "ramp": 0, "lost": 0, "invalid": 0}

    def _zero(self, reason: str, capture_stamp: float) -> Command:
        self.v = self.omega = 0.0
        self.integral = 0.0
        self.counters[reason] += 1
        return Command(0.0, 0.0, reason, self.config.law, capture_stamp)

    def step(self, state: Optional[StateInput], now: float) -> Command:
        """One tick of the loop at wall-clock ``now`` with the latest state (or None)."""
        c = self.config
        nominal = 1.0 / c.rate_hz
        if not math.isfinite(now) or (self._last_now is not None and now < self._last_now):
            # do not move the reference back: a clock step must not shrink the stale check
            return self._zero("invalid", now if math.isfinite(now) else 0.0)
        dt = nominal if self._last_now is None else min(now - self._last_now, 2 * nominal)
        self._last_now = now
        if state is None:
            return self._zero("stale", now)
        if not state.is_finite() or state.stamp - now > c.max_future_s:
            return self._zero("invalid", now)
        capture = state.capture_stamp
        if now - state.stamp > c.stale_after_s:
            return self._zero("stale", capture)
        if state.status == "lost":
            self.integral = 0.0
            v, omega = laws.limit(0.0, 0.0, self.v, self.omega, dt, c.limits)
            self.v, self.omega = float(v), float(omega)
            reason = "ramp" if (self.v != 0.0 or self.omega != 0.0) else "lost"
            self.counters[reason] += 1
            return Command(self.v, self.omega, reason, c.law, capture)
        if state.status not in ("tracking", "predicting") or state.tz <= 0.0:
            return self._zero("invalid", capture)
        v_raw, omega_raw = self.law(state.tx, state.tz, state.phi, self.integral, state.vx, state.vz, state.omega)
        geo = laws.geometry(state.tx, state.tz, state.phi, c.gains.desired_range_m)
        self.integral = float(laws.integrate(self.integral, geo.range_error_m, dt, v_raw, c.limits))
        v, omega = laws.limit(v_raw, omega_raw, self.v, self.omega, dt, c.limits)
        self.v, self.omega = float(v), float(omega)
        reason = "track" if state.status == "tracking" else "predict"
        self.counters[reason] += 1
        return Command(self.v, self.omega, reason, c.law, capture)

