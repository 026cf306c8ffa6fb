"""The fixed-rate control loop's pure step: latest tracker state + clock -> velocity command.

``ControlLoop.step(state, now)`` is called at ``rate_hz`` (default 20 Hz) by the service
with whatever tracker state arrived last (latest-value-wins; the loop never waits for
one). Per call:

1. no state, a non-finite state, a state stamped in the future (beyond
   ``max_future_s``) or a clock that went backwards -> zero at once (``invalid``);
2. a state older than ``stale_after_s`` (default 0.3 s) -> zero at once (``stale``):
   stale data means zero velocity, so this safety stop is the one command exempt from
   the acceleration limits (the platform's own deceleration applies);
3. status ``blind`` (the tracker has had no pose message at all for its ``silent_after_s``:
   perception or capture is stalled or dead, which is not an occlusion) -> zero at once
   (``blind``), like a stale state: nothing is watching the person any more;
4. status ``lost`` -> ramp to zero within the deceleration limits (``ramp``, then ``lost``),
   and forget the PI integral; while searching (search.py) the platform may turn in place
   toward a predicted bearing beyond the PTU's reach (``search_omega``: ``search``); when the
   search asks for it (``pursue``: its ``pursue_s``, off by default) the law drives on toward
   the tracker's coasted prediction instead, with every limit of step 5 (``pursue``);
5. otherwise the configured law (laws.py) on the state, the PI integral of eq. 3.6.7
   (conditional anti-windup), the safety limits (safety.py: never closer than 0.8 m to the
   person, backing away only from a measured person, never on a prediction; slow for and stop
   0.4 m before a sonar echo in the direction of travel, behind one that moves on at its own
   speed: safety.LeadSpeed) and
   :func:`laws.limit` -> ``track`` (fresh measurement) or ``predict`` (the tracker is
   coasting through a gap). A person behind the base (tz <= 0: seen with the PTU turned past
   90 deg) is turned toward in place (``behind``): forward or back along the base's axis only
   drives away from them or into them.

The step interval used for integration and acceleration limiting is the measured one,
clamped to [0, 2 / rate_hz] so a late tick cannot authorise a large jump.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import msgspec
import numpy as np

from services.controller import laws
from services.controller.law_registry import LAW_NAMES, make_law
from services.controller.laws import Gains, Limits
from services.controller.ptu import PtuConfig
from services.controller.safety import (LeadSpeed, SafetyConfig, obstacle_clearance, obstacle_speed_limit,
                                        person_speed_limit, speed_behind)
from services.controller.search import SearchConfig
from services.controller.trail import TrailConfig, pursuit_omega


class ControllerConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The [controller] config section; ``[controller.gains]``, ``[controller.limits]``,
    ``[controller.ptu]`` sub-tables (shared.config builds it strictly)."""

    law: str = "hold"
    desired_range_m: float = laws.DESIRED_RANGE_M  # the template's enrolment distance
    rate_hz: float = 20.0
    #: also step at once when a state fused from a fresh measurement arrives, besides the fixed
    #: ticks: saves up to one period (50 ms at 20 Hz) of capture-to-command latency
    step_on_measurement: bool = True
    stale_after_s: float = 0.3
    max_future_s: float = 0.2
    gains: Gains = msgspec.field(default_factory=Gains)
    limits: Limits = msgspec.field(default_factory=Limits)
    ptu: PtuConfig = msgspec.field(default_factory=PtuConfig)
    search: SearchConfig = msgspec.field(default_factory=SearchConfig)
    safety: SafetyConfig = msgspec.field(default_factory=SafetyConfig)
    trail: TrailConfig = msgspec.field(default_factory=TrailConfig)

    def validate(self) -> None:
        if self.law not in LAW_NAMES:
            raise ValueError(f"law {self.law!r}: choose from {', '.join(LAW_NAMES)}")
        if not (0.5 <= self.rate_hz <= 200.0):
            raise ValueError(f"rate_hz {self.rate_hz}: expected 0.5..200")
        if not 0.3 <= self.desired_range_m <= 5.0:
            raise ValueError(f"desired_range_m {self.desired_range_m}: expected 0.3..5 m")
        if self.stale_after_s <= 0 or self.max_future_s < 0:
            raise ValueError("stale_after_s must be positive and max_future_s not negative")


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
class SonarInput:
    """What the loop needs of a Sonar message (shared.messages.Sonar): ranges and transducer
    poses in the base frame, and the reading's stamp."""

    stamp: float
    max_range_m: float
    ranges_m: tuple
    x_m: tuple
    y_m: tuple
    heading_rad: tuple

    @classmethod
    def from_message(cls, msg) -> "SonarInput":
        return cls(msg.header.stamp, msg.max_range_m, tuple(msg.ranges_m), tuple(msg.x_m), tuple(msg.y_m),
                   tuple(msg.heading_rad))


@dataclass(frozen=True)
class Command:
    v_m_s: float
    omega_rad_s: float
    reason: str
    law: str
    capture_stamp: float


class ControlLoop:
    def __init__(self, config: ControllerConfig = ControllerConfig()):
        self.config = config
        self.law = make_law(config.law, config.gains, config.desired_range_m)
        self.v = 0.0
        self.omega = 0.0
        self.integral = 0.0
        self._last_now: Optional[float] = None
        self.lead = LeadSpeed(config.safety)  # the echo ahead's own speed (safety.py)
        self._sonar_stamp: Optional[float] = None
        self.counters = {"track": 0, "predict": 0, "pursue": 0, "stale": 0, "blind": 0, "ramp": 0, "lost": 0, "search": 0, "invalid": 0,
                         "person_limited": 0, "behind": 0, "obstacle_limited": 0, "sonar_stale": 0}

    def _zero(self, reason: str, capture_stamp: float) -> Command:
        self.v = self.omega = 0.0
        self.integral = 0.0
        self.counters[reason] += 1
        return Command(0.0, 0.0, reason, self.config.law, capture_stamp)

    def step(self, state: Optional[StateInput], now: float, search_omega: float = 0.0,
             sonar: Optional[SonarInput] = None, pursue: bool = False,
             aim: Optional[tuple[float, float]] = None) -> Command:
        """One tick of the loop at wall-clock ``now`` with the latest state (or None);
        ``search_omega``: the search's turn in place, used only while the target is lost;
        ``pursue``: the search asks to drive on toward a lost state's coasted prediction;
        ``sonar``: the latest sonar reading (None: no sonar; older than ``sonar_stale_s``:
        not used, counted ``sonar_stale``); ``aim``: the point of the person's trail to steer for
        (trail.py, base frame; None: the law's own turn)."""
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
        if state.status == "blind":
            return self._zero("blind", capture)
        if state.status == "lost" and pursue and state.tz > 0.0:
            return self._follow(state, dt, now, sonar, "pursue", aim)
        if state.status == "lost":
            self.integral = 0.0
            v, omega = laws.limit(0.0, search_omega, self.v, self.omega, dt, c.limits)
            self.v, self.omega = float(v), float(omega)
            if search_omega != 0.0:
                reason = "search"
            else:
                reason = "ramp" if (self.v != 0.0 or self.omega != 0.0) else "lost"
            self.counters[reason] += 1
            return Command(self.v, self.omega, reason, c.law, capture)
        if state.status not in ("tracking", "predicting"):
            return self._zero("invalid", capture)
        return self._follow(state, dt, now, sonar, "track" if state.status == "tracking" else "predict", aim)

    def _follow(self, state: StateInput, dt: float, now: float, sonar: Optional[SonarInput], reason: str,
                aim: Optional[tuple[float, float]] = None) -> Command:
        """The law on ``state``, the PI integral, the safety and platform limits (step 5)."""
        c = self.config
        capture = state.capture_stamp
        v_raw, omega_raw = self.law(state.tx, state.tz, state.phi, self.integral, state.vx, state.vz, state.omega)
        geo = self.law.geometry(state.tx, state.tz, state.phi)
        self.integral = float(laws.integrate(self.integral, geo.range_error_m, dt, v_raw, c.limits))
        away = (state.vx * state.tx + state.vz * state.tz) / max(float(geo.range_m), 1e-6)
        v_raw = self._safe(float(v_raw), float(geo.range_m), float(geo.alpha_rad), away, sonar, now,
                           measured=reason == "track")
        if state.tz <= 0.0:
            # the person behind the base (the PTU turned past 90 deg: a corner turned while the
            # robot drove on, or a search): driving either way along the base's axis only takes
            # the robot away or, backing, into them; it turns toward them in place
            v_raw = 0.0
            self.counters["behind"] += 1
        trail = c.trail
        if (aim is not None and reason == "track" and trail.lookahead_m > 0
                and abs(float(geo.alpha_rad)) <= trail.max_bearing_rad):
            share = min(max(v_raw / trail.blend_speed_m_s, 0.0), 1.0) if trail.blend_speed_m_s > 0 else 1.0
            omega_raw = share * pursuit_omega(v_raw, *aim) + (1.0 - share) * float(omega_raw)
        v, omega = laws.limit(v_raw, omega_raw, self.v, self.omega, dt, c.limits)
        self.v, self.omega = float(v), float(omega)
        self.counters[reason] += 1
        return Command(self.v, self.omega, reason, c.law, capture)

    def _safe(self, v: float, range_m: float, bearing_rad: float, away_m_s: float, sonar: Optional[SonarInput],
              now: float, measured: bool = True) -> float:
        """``v`` within the safe distance to the person and clear of sonar echoes ahead; backing
        away (the law's or the limit's) only from a ``measured`` person: on a prediction the robot at most stands (an
        extrapolated sidestep can run the estimate into the robot while the person is 2 m away,
        and reversing blind is no safer than standing; the sonar still guards the front)."""
        c = self.config.safety
        if not math.isfinite(v):
            return v  # laws.limit makes it zero
        cap = person_speed_limit(range_m, bearing_rad, away_m_s, c)
        if not measured:
            v, cap = max(v, 0.0), max(cap, 0.0)
        if v > cap:
            v = cap
            self.counters["person_limited"] += 1
        if sonar is not None:
            if now - sonar.stamp > c.sonar_stale_s:
                self.counters["sonar_stale"] += 1
            else:
                person_xy = (range_m * math.cos(bearing_rad), range_m * math.sin(bearing_rad))  # base frame
                # the clearance ahead: the cap when driving forward, and the lead's track
                ahead = obstacle_clearance(1.0, sonar.ranges_m, sonar.x_m, sonar.y_m, sonar.heading_rad,
                                           sonar.max_range_m, c.corridor_half_width_m, person_xy, c.person_echo_radius_m)
                if sonar.stamp != self._sonar_stamp:  # a new reading: how fast does the echo ahead move?
                    self._sonar_stamp = sonar.stamp
                    self.lead.add(sonar.stamp, ahead, self.v)  # the last command stands for the robot's speed
                if v > 0:
                    slowed = speed_behind(v, ahead, self.lead.speed(), c) if math.isfinite(ahead) else v
                else:  # standing or reversing: the rear array's clearance
                    slowed = obstacle_speed_limit(v, sonar.ranges_m, sonar.x_m, sonar.y_m, sonar.heading_rad,
                                                  sonar.max_range_m, c, person_xy)
                if slowed != v:
                    v = slowed
                    self.counters["obstacle_limited"] += 1
        return v

