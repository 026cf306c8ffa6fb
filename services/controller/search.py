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
  looks there for ``look_s``, then steps and stares either side of it (:func:`look_offsets`:
  looks evenly spaced at most ``look_step_rad`` apart, less than the view's width so that they
  overlap, out to one side and back through the searched bearing to the other: the bearing
  itself is looked at once per cycle, the camera passes it on the way), first toward the robot's
  forward axis when the prediction lies more than ``toward_axis_beyond_rad`` off it (the robot
  keeps the person ahead: a prediction far to one side has mostly run past them), else toward
  the side of the prediction
  the last detection lay on (the tracker's ``bearing_residual_rad``: the person seen left of the
  track is looked for left of it first; :meth:`Search.first_side`), else the side the person was
  leaving the view to (the bearing's rate when the search starts: a significant trend of the
  last detections, else the tracker's), holding each look for ``look_s`` once the PTU got
  there at the speed it is asked to slew at (``[controller.ptu] speed_rad_s``), also when the
  look widens with the uncertainty on the way. A camera that sweeps continuously sees nothing: at the PTU's 51 deg/s
  the sim's 20 ms exposure smears the frame by about 10 px, and perception found no one in a single frame of a 4 s sweep (the person in
  view, 2.7-4 m away; it finds them at 6 m in a still frame). The looks reach as far as the
  prediction is uncertain: ``sweep_sigmas`` standard deviations of the predicted bearing (from
  the tracker's covariance) beyond ``view_half_width_rad`` either side of the camera's axis
  (where perception's last-seen search window lies), at least ``min_sweep_half_width_rad``
  (11.5 deg: the prediction stays inside perception's centre window while the look shows more
  of that side), at most ``sweep_half_width_rad`` (also the width when the uncertainty is unknown).
  The looks open out as the coasted covariance grows. A fresh prediction's covariance is small,
  but where the person is lost it is no less wrong: a corner turned behind a passer-by, the end
  of a turn, a sidestep; with no floor its looks crept out at the covariance's pace (about
  15 deg/s) and the second side came 4-5 s after the loss (session 17). When the bearing is beyond ``pan_reach_rad`` (the
  PTU's range less a margin), the platform turns in place toward it at ``turn_rate_rad_s``
  until it is within reach. For the first ``pursue_s`` of the search (0, off, by default) the platform also drives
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
from typing import Annotated, Optional

import msgspec
import numpy as np

from services.controller.ptu import PtuConfig

STATES = ("following", "searching", "given_up")


class SearchConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The ``[controller.search]`` config section."""

    give_up_after_s: float = 10.0
    #: a track that only coasted this long starts the search (the tracker's lost_after_s is longer)
    search_after_s: float = 1.0
    #: how long each look holds still once the PTU got there: 3-5 frames, perception's search
    #: plan of a lost target (the last-seen window, the frame's middle, the whole frame)
    look_s: float = 0.4
    sweep_half_width_rad: float = math.radians(40.0)
    #: at most this far between looks: a look finds a print 0.4 m wide 1.5 m away within
    #: +-23 deg of its axis (the sim camera sees +-31 deg), so looks 40 deg apart overlap
    look_step_rad: float = math.radians(40.0)
    pan_reach_rad: float = math.radians(150.0)  # PTU-D46: +-159 deg
    turn_rate_rad_s: float = 0.8
    #: drive on toward the coasted prediction this long after the search starts (0, the default:
    #: stand). The search starts ``search_after_s`` into a gap and the tracker predicts (the loop
    #: drives on it) until its ``lost_after_s``, longer than a passer-by hides the person: only
    #: ``pursue_s`` beyond their difference drives on a lost track, on a guess (measured in the
    #: kinematic loop: it delays finding a person who sidestepped). Only while perception answers:
    #: a silent perception makes the status ``blind``, a dead one resets the track.
    pursue_s: float = 0.0
    #: drive on toward the coasted prediction (as ``pursue_s``) whenever it is farther than this
    #: (inf, the default: never). A person who walks on while the robot stands is beyond
    #: recognition within seconds (about 3-4 m for a template enrolled at 1.5 m), while a
    #: sidestep's coasted prediction stays near. The kinematic loop lost no run with 2.5 m, but
    #: end to end (session 10, four realistic pairs at 1 m/s in turn) the person was lost for good
    #: in three runs with it that were found again without: the coasted prediction of a lost
    #: person is often far off (a zigzag's corner turns it 40-100 deg past the person), and
    #: driving to it takes the camera away from where the person comes back into view.
    pursue_beyond_m: Annotated[float, msgspec.Meta(gt=0.0)] = math.inf  # Annotated: the config may say inf
    #: the sweep covers this many standard deviations of the predicted bearing ...
    sweep_sigmas: float = 2.0
    #: ... beyond this much either side of the camera's axis, where perception's search window
    #: lies (the last-seen box, grown); the sim camera sees +-31 deg
    view_half_width_rad: float = math.radians(10.0)
    #: the sweep's first side is toward the robot's forward axis when the searched bearing lies
    #: farther than this from it (the robot turns to keep the person ahead, and a prediction that
    #: ran off to one side has mostly run past them; Search.first_side); pi: never
    toward_axis_beyond_rad: float = math.radians(10.0)
    #: ... and never less than this: a coasted prediction's covariance does not know about
    #: corners or sidesteps (session 17). 11.5 deg keeps the prediction inside perception's centre
    #: window (the frame's middle third, +-11.5 deg, searched every fourth frame after a loss:
    #: services/perception/search.py), where a person hidden by a passer-by comes out; 20 deg,
    #: the first setting (24 realistic pairs with the one-pass cycle: kept 10 against 8), put it
    #: outside, and crossings were found later (longest gaps 2.0-2.1 s against 1.5-1.6)
    min_sweep_half_width_rad: float = math.radians(11.5)

    def validate(self) -> None:
        values = (self.give_up_after_s, self.look_s, self.sweep_half_width_rad, self.pan_reach_rad, self.turn_rate_rad_s, self.pursue_s, self.search_after_s, self.sweep_sigmas,
                  self.view_half_width_rad, self.min_sweep_half_width_rad, self.look_step_rad, self.toward_axis_beyond_rad)
        if not all(math.isfinite(v) and v >= 0 for v in values) or self.give_up_after_s <= 0:
            raise ValueError("search: times, angles and rates must be finite and not negative, give_up_after_s positive")
        if self.look_step_rad <= 0:
            raise ValueError("search: look_step_rad must be positive")
        if not self.pursue_beyond_m > 0:
            raise ValueError("search: pursue_beyond_m must be positive (inf: never)")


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


def bearing_sigma(tx: float, tz: float, covariance) -> Optional[float]:
    """Standard deviation of the bearing atan2(-tx, tz) from the row-major 3x3 covariance of
    (tx, tz, phi), to first order: J P J^T with J = (-tz, tx) / (tx^2 + tz^2). None when the
    position is at the origin or the result is not finite."""
    r2 = tx * tx + tz * tz
    if r2 < 1e-6 or len(covariance) < 5:
        return None
    jx, jz = -tz / r2, tx / r2
    var = jx * jx * covariance[0] + 2.0 * jx * jz * covariance[1] + jz * jz * covariance[4]
    return math.sqrt(var) if math.isfinite(var) and var >= 0.0 else None


def bearing_rate(tx: float, tz: float, vx: float, vz: float) -> float:
    """Rate (rad/s) of the bearing atan2(-tx, tz) of a target at (tx, tz) moving at (vx, vz)
    (base-aligned frame): (tx vz - tz vx) / (tx^2 + tz^2); 0 at the origin."""
    r2 = tx * tx + tz * tz
    return (tx * vz - tz * vx) / r2 if r2 >= 1e-6 else 0.0


#: a bearing trend counts when its slope is this many standard errors from zero (a t-test at
#: about 95 %); not fitted: over 215 recorded realistic ``escape`` search starts, 1, 2 and 3 put
#: the first look on the person's side in 74, 76 and 75 of the 113 with the person more than
#: 25 deg off the searched bearing, against 69 taking every slope's sign (session 12)
TREND_SIGNIFICANCE = 2.0


class BearingTrend:
    """The rate (rad/s, positive left) at which the person's measured bearing moved over their
    last detections: the least-squares slope of (capture time, base-frame bearing: the frame's
    pan plus the centroid's offset) over the newest ``window_s``; None with fewer than three,
    or when the slope is within ``TREND_SIGNIFICANCE`` standard errors of zero (its sign is the
    gait's sway and the detections' noise: the search then takes the tracker's side).

    The search's first side comes from it: the side the person was leaving the view to. The
    tracker's velocity cannot say: its motion model walks along the person's heading, so a
    sidestep (heading unchanged) never reaches it (in the kinematic ``escape`` the tracker's
    bearing drifted right while the person left the view to the left)."""

    def __init__(self, window_s: float = 0.5):
        self.window_s = window_s
        self._t: list[float] = []
        self._b: list[float] = []

    def add(self, t: float, bearing_rad: float) -> None:
        if not (math.isfinite(t) and math.isfinite(bearing_rad)) or (self._t and t <= self._t[-1]):
            return
        self._t.append(t)
        self._b.append(bearing_rad)
        while self._t[0] < t - self.window_s:
            del self._t[0], self._b[0]

    def rate(self, now: float) -> Optional[float]:
        """The slope, or None when fewer than three detections lie within ``window_s`` of the
        newest, the newest is older than 3 ``window_s`` at ``now`` (an old track's trend), or
        the slope is not significant: |slope| <= ``TREND_SIGNIFICANCE`` se, se^2 = (sum of the
        squared residuals / (n - 2)) / sum (t - mean t)^2 (two points have no residual to tell)."""
        n = len(self._t)
        if n < 3 or now - self._t[-1] > 3.0 * self.window_s:
            return None  # (add keeps the times strictly increasing)
        t = np.asarray(self._t) - self._t[-1]
        b = np.asarray(self._b)
        slope, intercept = np.polyfit(t, b, 1)
        residual = b - (slope * t + intercept)
        se = math.sqrt(float(residual @ residual) / (n - 2) / float(np.sum((t - t.mean()) ** 2)))
        return float(slope) if abs(slope) > TREND_SIGNIFICANCE * se else None


def look_offsets(half_width_rad: float, step_rad: float) -> list[float]:
    """The looks of one cycle of the search, as offsets from the searched bearing: out to one
    side and back through the middle to the other, evenly spaced at most ``step_rad`` apart, the
    outermost at ``half_width_rad`` (n = ceil(h / step) each side, a = h / n): [0, a, .., h, ..,
    a, -a, .., -h, .., -a]; [0] when there is nothing to sweep. The searched bearing is looked at
    once, first: a second look there on the way to the other side (before session 17) held the
    second side back by ``look_s`` while the person, mostly off the prediction by then, walked on."""
    if half_width_rad <= 0.0:
        return [0.0]
    n = max(1, math.ceil(half_width_rad / step_rad - 1e-9))
    out_side = [half_width_rad * k / n for k in range(1, n + 1)]
    out_and_back = out_side + out_side[-2::-1]
    return [0.0] + out_and_back + [-a for a in out_and_back]


class Search:
    """The follower's state machine (module docstring). ``pan_speed_rad_s``: the speed the PTU
    is asked to slew at (``[controller.ptu] speed_rad_s``): each look is held for its move at
    that speed and ``look_s``."""

    def __init__(self, config: SearchConfig = SearchConfig(), pan_speed_rad_s: float = PtuConfig().speed_rad_s):
        if not (math.isfinite(pan_speed_rad_s) and pan_speed_rad_s > 0):
            raise ValueError("search: the PTU's speed must be finite and positive")
        self.config = config
        self.pan_speed_rad_s = pan_speed_rad_s
        self.state = "following"
        self.since = 0.0
        self.bearing = 0.0
        self._seen_target = False
        self._arrive = 0.0  # when the PTU gets to the current look (at pan_speed_rad_s); it holds look_s
        self._look = 0  # which look of the cycle (look_offsets; its width changes with the uncertainty)
        self._look_offset = 0.0  # the current look's offset from the searched bearing, unsigned
        self._side = 1.0  # the sweep's first side: +1 left, -1 right
        self._sided = False  # the first side was chosen (from the bearing's rate)

    def _enter(self, state: str, now: float) -> None:
        self.state = state
        self.since = self._arrive = now
        self._look, self._side, self._look_offset = 0, 1.0, 0.0
        self._sided = False

    def _choose_side(self, bearing_rate: float) -> None:
        """The sweep's first side: the way the bearing moved (unchanged when it did not)."""
        if not self._sided and bearing_rate != 0.0 and math.isfinite(bearing_rate):
            self._side, self._sided = math.copysign(1.0, bearing_rate), True

    def first_side(self, bearing_residual: float, bearing_rate: float) -> None:
        """The sweep's first side when the search starts: toward the robot's forward axis when the
        searched bearing (``self.bearing``) lies more than ``toward_axis_beyond_rad`` off it; else the side of
        the prediction the last detection lay on (``bearing_residual``, the tracker's: detection
        less estimate), else (no residual) the way the bearing moved.

        Why the axis first (session 17): the robot turns to keep the person ahead, so a
        prediction far to one side has mostly run past them (a turn carried on, a sidestep's
        track overshooting, a coasted heading swung out). Over 398 recorded realistic search
        starts (sessions 14-17, the tracker replayed on their inputs for the residual) with the
        person more than 10 deg off the prediction 0.5 s in (206), the side toward the axis was
        theirs in 80 % where the prediction lay 15-40 deg off the axis and 93 % beyond, 36-45 %
        within 15 deg; the residual's in 57 % overall (75 % within 5 deg of the axis). Together
        (the axis beyond 10 deg, else the residual) 76 % (5-15 deg thresholds: 74-76 %; at 1 s
        in, 73 % against the residual's 50 %); by scenario `escape` 82 %, `turn` 92 %, `figure8`
        73 %, `zigzag` 56 % (residual 72, 66, 45, 44 %).

        Why the residual before the trend: the prediction carries the last second's motion on,
        and the person is seldom where it says but on the side the last detection already
        departed to: behind the prediction where a turn ended or a passer-by's print slid over
        theirs, beyond it where a sidestep outran the track. Over 131 recorded realistic search
        starts (sessions 14-16, every scenario) with the person more than 10 deg off the
        prediction 0.5 s in, the residual's side was the person's in 74 % (80 % where it was
        over 3 deg; `escape` 79 %, `turn` 90 %, `zigzag` 60 %), the trend's in 28 %: the trend is
        the motion the prediction already extrapolated (docs/tracking-control.md, session 16).
        That count took the residual from the recorded states; with the tracker replayed for it
        (session 17, above) the residual is right in 57 %, and below 5 deg it is noise, which is
        why the axis comes first where the prediction is off it."""
        if math.isfinite(self.bearing) and abs(self.bearing) > self.config.toward_axis_beyond_rad:
            self._side, self._sided = -math.copysign(1.0, self.bearing), True
        elif bearing_residual != 0.0 and math.isfinite(bearing_residual):
            self._side, self._sided = math.copysign(1.0, bearing_residual), True
        else:
            self._choose_side(bearing_rate)

    def sweep_half_width(self, sigma: Optional[float]) -> float:
        """How far either side of the predicted bearing to sweep for a bearing uncertainty of
        ``sigma`` (None: unknown, the widest sweep)."""
        c = self.config
        if sigma is None:
            return c.sweep_half_width_rad
        return min(c.sweep_half_width_rad, max(c.min_sweep_half_width_rad, c.sweep_sigmas * sigma - c.view_half_width_rad))

    def step(self, status: Optional[str], predicted_bearing: Optional[float], since_measurement_s: Optional[float],
             now: float, bearing_sigma: Optional[float] = None, bearing_rate: float = 0.0,
             predicted_range_m: Optional[float] = None, bearing_residual: float = 0.0) -> SearchStep:
        """One tick: the tracker's ``status`` (None when stale or missing), the bearing of its
        estimate (None when it has none), the tracker's time since it last fused a measurement
        (None or negative: it never did) at ``now``; the bearing's standard deviation
        (None: unknown) and rate (rad/s, positive left: the sweep first goes the way the person
        was moving across the view; :class:`BearingTrend` of the last detections, else the
        tracker's); the tracker's bearing residual of the last detection (0: none; the first
        side, :meth:`first_side`)."""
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
            # the first side: where the last detection lay off the prediction, else the way the
            # person was moving when last seen, at the search's start
            self.first_side(bearing_residual, bearing_rate)
        if self.state == "searching" and now - self.since > c.give_up_after_s:
            self._enter("given_up", now)
        if self.state == "searching" and status in (None, "blind"):
            # nothing looks at the frames: hold the bearing, look (and sweep) again later
            self._arrive, self._look, self._look_offset = now, 0, 0.0
        changed = self.state != before
        if self.state == "following":
            return SearchStep("following", self.since, 0.0, None, 0.0, changed)
        if self.state == "given_up":
            return SearchStep("given_up", self.since, self.bearing, None, 0.0, changed)
        reach = c.pan_reach_rad
        centre = min(max(self.bearing, -reach), reach)
        half = self.sweep_half_width(bearing_sigma if predicted_bearing is not None else None)
        looks = look_offsets(half, c.look_step_rad)
        if now - self._arrive > c.look_s and len(looks) > 1:  # on to the next look
            if self._look == 0:
                self._choose_side(bearing_rate)
            self._look += 1
        # each look holds look_s once the PTU got there: its move at pan_speed_rad_s, also when
        # the look moves on while the PTU is on its way (it widens with the uncertainty; a look
        # timed by its first, narrower move ended before the PTU got there)
        move = abs(looks[self._look % len(looks)] - self._look_offset)
        if move > 0.0:
            self._arrive = max(self._arrive, now) + move / self.pan_speed_rad_s
        self._look_offset = looks[self._look % len(looks)]
        offset = self._side * self._look_offset
        pan = min(max(centre + offset, -reach), reach)
        omega = math.copysign(c.turn_rate_rad_s, self.bearing) if abs(self.bearing) > reach else 0.0
        far = predicted_range_m is not None and predicted_range_m > c.pursue_beyond_m
        return SearchStep("searching", self.since, self.bearing, pan, omega, changed,
                          pursue=(c.pursue_s > 0 and now - self.since <= c.pursue_s) or far)
