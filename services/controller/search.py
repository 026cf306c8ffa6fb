"""Search and re-acquire after a loss: the follower's state machine (following, searching, given_up).

Pure (no bus, no clock): :meth:`Search.step` takes the tracker's status, the bearing of its
estimate (robot base frame, positive left: tracked, predicted, or the coasted prediction of a
lost target, odometry compensated, for the tracker's ``reacquire_within_s``; the last one is
kept when none comes), the tracker's own time since it last fused a measurement and the
time, and says what to do:

- ``following``: nothing to search; the PTU follows the detections (ptu.py). A tracker
  status ``lost`` after a target was followed starts a search, and so does a track that has
  only coasted (``predicting``) for ``search_after_s``: the tracker keeps predicting through a
  brief loss (its ``lost_after_s``, 2 s: a passer-by's occlusion) and the robot drives on the
  prediction meanwhile, but a person who stepped out of view must be looked for sooner.
  How long the track has coasted is the tracker's ``since_measurement_s``, never a clock
  of the controller's own: the status ``tracking`` only means "fused within 1.5 frame
  intervals of the capture" (a loaded machine's latency makes every state ``predicting``),
  and a restarted tracker's fresh track has no past here (the controller's memory of the
  one before the restart would start a sweep that turns the camera away from the person).
- ``searching`` (for at most ``give_up_after_s``): the PTU turns to the last known bearing and
  looks there for ``look_s``, then sweeps ``sweep_half_width_rad`` either side of it at
  ``sweep_rate_rad_s`` (a triangle wave). When the bearing is beyond ``pan_reach_rad`` (the
  PTU's range less a margin), the platform turns in place toward it at ``turn_rate_rad_s``
  until it is within reach. Optionally (``pursue_s`` > 0; off by default) for the first
  ``pursue_s`` of the search the platform also drives
  on toward the tracker's coasted prediction (``pursue``: the loop runs the law on it, with
  every safety limit): a person hidden by a passer-by walks on, and a robot that stands
  while they do is soon too far to recognise them (about 3-4 m for a template enrolled at
  1.5 m); after that the whereabouts are too much of a guess to drive to. A
  fused measurement (status ``tracking`` or ``predicting`` with ``since_measurement_s``
  within ``search_after_s``) ends the search: the tracker fuses a detection after a loss
  only when it is consistent with the prediction (its re-acquisition gate,
  services/tracker/ekf.py), so a look-alike elsewhere never ends it. ``predicting`` that
  coasted longer (a search started by ``search_after_s``) is the same coasting track: the
  search goes on.
- ``given_up``: the robot stands and the PTU holds; a later consistent detection resumes
  following.

``blind`` and stale states change no state here (the loop stops the robot on them), but a
search waits through them: the PTU holds the searched bearing (the last known one) and the
look starts again when states with poses return. Nothing judges what the camera sees then
(perception or capture silent, or the tracker dead and restarting), and a sweep meanwhile
only turns the camera away from where the person was: the restarted service's first frames
would miss them (the fault run with ``kill:perception`` found them 2.2-3.5 s after the kill,
session 5).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import msgspec

STATES = ("following", "searching", "given_up")


class SearchConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The ``[controller.search]`` config section."""

    give_up_after_s: float = 10.0
    #: a track that only coasted this long starts the search (the tracker's lost_after_s is longer)
    search_after_s: float = 1.0
    look_s: float = 0.3
    sweep_half_width_rad: float = math.radians(45.0)
    sweep_rate_rad_s: float = math.radians(90.0)  # faster finds sooner but blurs the view (3.6.1)
    pan_reach_rad: float = math.radians(150.0)  # PTU-D46: +-159 deg
    turn_rate_rad_s: float = 0.8
    #: drive on toward the coasted prediction this long after the search starts (0, the default:
    #: stand). Off until it can tell an occlusion from a dead perception: the tracker's lost state
    #: carries a coasted estimate in both, and a robot must not drive on when nothing watches.
    pursue_s: float = 0.0

    def validate(self) -> None:
        values = (self.give_up_after_s, self.look_s, self.sweep_half_width_rad, self.sweep_rate_rad_s,
                  self.pan_reach_rad, self.turn_rate_rad_s, self.pursue_s, self.search_after_s)
        if not all(math.isfinite(v) and v >= 0 for v in values) or self.give_up_after_s <= 0:
            raise ValueError("search: times, angles and rates must be finite and not negative, give_up_after_s positive")


@dataclass(frozen=True)
class SearchStep:
    """What the search asks for this tick."""

    state: str
    since: float  # when this state began
    bearing_rad: float  # the last known bearing, searched (0 when following)
    pan_rad: Optional[float]  # where the PTU should look; None: leave it to the tracking aim
    omega_rad_s: float  # platform turn in place (0 unless the bearing is out of the PTU's reach)
    changed: bool  # the state changed on this step
    pursue: bool = False  # drive on toward the coasted prediction (the first pursue_s of a search)


def triangle(phase: float) -> float:
    """A triangle wave of period 4 and amplitude 1: 0 at phase 0, 1 at 1, 0 at 2, -1 at 3."""
    p = phase % 4.0
    return p if p <= 1.0 else (2.0 - p if p <= 3.0 else p - 4.0)


class Search:
    def __init__(self, config: SearchConfig = SearchConfig()):
        self.config = config
        self.state = "following"
        self.since = 0.0
        self.bearing = 0.0
        self._seen_target = False
        self._look_from = 0.0  # when the search's current look at its bearing began

    def _enter(self, state: str, now: float) -> None:
        self.state = state
        self.since = self._look_from = now

    def step(self, status: Optional[str], predicted_bearing: Optional[float], since_measurement_s: Optional[float],
             now: float) -> SearchStep:
        """One tick: the tracker's ``status`` (None when stale or missing), the bearing of its
        estimate (None when it has none), the tracker's time since it last fused a measurement
        (None or negative: it never did) at ``now``."""
        c = self.config
        before = self.state
        if predicted_bearing is not None and math.isfinite(predicted_bearing):
            self.bearing = predicted_bearing  # the last prediction is kept when it runs out
        coasted = since_measurement_s if since_measurement_s is not None and since_measurement_s >= 0 else math.inf
        live = status == "tracking" or (status == "predicting" and coasted <= c.search_after_s)
        if live:  # a live track (after a loss: one the tracker's gate let in)
            self._seen_target = True
            if self.state != "following":
                self._enter("following", now)
        elif status in ("lost", "predicting") and self._seen_target and self.state == "following":
            self._enter("searching", now)  # lost, or coasted longer than search_after_s
        if self.state == "searching" and now - self.since > c.give_up_after_s:
            self._enter("given_up", now)
        if self.state == "searching" and status in (None, "blind"):
            self._look_from = now  # nothing looks at the frames: hold the bearing, look again later
        changed = self.state != before
        if self.state == "following":
            return SearchStep("following", self.since, 0.0, None, 0.0, changed)
        if self.state == "given_up":
            return SearchStep("given_up", self.since, self.bearing, None, 0.0, changed)
        reach = c.pan_reach_rad
        centre = min(max(self.bearing, -reach), reach)
        looked = now - self._look_from
        offset = 0.0
        if looked > c.look_s and c.sweep_half_width_rad > 0:
            offset = c.sweep_half_width_rad * triangle((looked - c.look_s) * c.sweep_rate_rad_s / c.sweep_half_width_rad)
        pan = min(max(centre + offset, -reach), reach)
        omega = math.copysign(c.turn_rate_rad_s, self.bearing) if abs(self.bearing) > reach else 0.0
        return SearchStep("searching", self.since, self.bearing, pan, omega, changed, pursue=now - self.since <= c.pursue_s)
