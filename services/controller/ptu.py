"""PTU aiming (thesis section 3.6.1): keep the target's centroid in the image centre.

Perception gives the angles from the optical axis to the reprojected template centroid,
eqs. 3.6.1/3.6.2 (alpha = atan(s (cx - xc) / f), beta = atan(s (cy - yc) / f), here
``pan_error_rad`` positive left and ``tilt_error_rad`` positive up), measured in a frame
taken with the PTU at ``frame_pan_rad``/``frame_tilt_rad``. The absolute set-point that
centres the target is therefore::

    pan  = frame_pan  + pan_error
    tilt = frame_tilt + tilt_error

clipped to the unit's range. Referring the error to the pan of the *frame* (not to the
PTU's present position) keeps a delayed measurement from being applied twice. The same
holds for the platform under the PTU: the pan is relative to the robot's base, so a robot
that turned by ``base_turn`` (odometry, heading now minus heading at the frame's capture)
since the frame was taken needs ``pan = frame_pan + pan_error - base_turn`` (at the 1.5 rad/s
turns of a figure-eight and 0.15 s from capture to set-point, 13 deg that the thesis's
set-point leaves to the next frame, while the turn carries the person towards the edge of
the view). While
perception is blind (a short gap) the pan follows the tracker's predicted bearing
``atan2(-tx, tz)`` (base-aligned state) and the tilt holds; when the target is lost the
PTU holds its last set-point. A deadband keeps measurement noise from jittering the unit
(motion blur, section 3.6.1).

Pacing (:class:`PtuPacing`, this project's): a centroid or prediction set-point is slewed to
at the speed that carries the unit from where it reports it is (``hardware/ptu_state``; the
last set-point when that is stale) to the new set-point in the time between set-points (their
measured interval, ``pace_intervals`` of them), not at the unit's top speed. A camera
that jumps to each new set-point at 100 deg/s smears the frames taken while it jumps (at the
sim's 20 ms exposure and 525 px focal length, 18 px) and stands still between; paced, it turns
as smoothly as the person's bearing does. In the kinematic loop (tests/controller/
kinematic_loop.py, where a frame whose image moves faster than 0.6 rad/s is not detected) the
share of frames with the person in view that are detected went 0.933 -> 0.985 over five
scenarios at 1.0 and 1.5 m/s, and ``zigzag`` at 1.5 m/s was no longer lost on either seed;
half an interval (the top speed nearly always) changed nothing, two intervals were in between;
slewing from the last set-point instead of the unit's position lost one of the two.
The speeds come from a ladder (``min_speed_rad_s`` times powers of sqrt 2 up to
``speed_rad_s``; the slowest that arrives in time) so that the unit is sent a new speed only
when the need changes by about 40 %: every command is one more exchange on the 9600-baud line.
The search's looks keep the top speed (their timing assumes it).

On by default (``pace_intervals`` 1; 0: always the top speed) since session 10: in thirteen
pairs of realistic `follow sim` runs at 1 m/s run in turn (``zigzag``, ``figure8``, ``circle``,
``escape`` seeds 0-2, ``turn`` seed 1) the median longest gap without a detection fell from
17.9 s to 5.5 s (shorter with pacing in 7 pairs, longer in 4). At 1.5 m/s (session 11, twelve
pairs: ``straight``, ``turn``, ``circle``, ``figure8`` seeds 0-2, load about 4) the detected share
of the frames with the person in view and at least half visible rose 0.835 -> 0.881 (mean of
the runs) with the pointing error unchanged (median 2.5 deg), while the person was kept in 10
runs without and 8 with (6 pairs differed: 4 for the top speed, 2 for pacing; no mechanism of
pacing's found in the lost runs). Session 9's six pairs at 1.5 m/s did not measure pacing: the
pan speeds recorded show both sides unpaced (their services had imported another checkout's
code; shared/child_python.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import msgspec


class PtuConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """PTU-D46 ranges (about +-159 deg pan, +31/-47 deg tilt) and the aiming deadband."""

    pan_min_rad: float = -math.radians(159.0)
    pan_max_rad: float = math.radians(159.0)
    tilt_min_rad: float = -math.radians(47.0)
    tilt_max_rad: float = math.radians(31.0)
    deadband_rad: float = math.radians(0.3)
    #: the slew speed asked of the unit (PS/TS; the driver clamps it to the unit's upper limit
    #: PU/TU). The D46's power-on default is 1000 counts/s (51 deg/s); at that speed the PTU
    #: trails a person whose bearing swings at 80-110 deg/s at a figure-eight's crossing.
    speed_rad_s: float = math.radians(100.0)
    #: a centroid or prediction set-point is reached in this many set-point intervals (module
    #: docstring; 0: always at ``speed_rad_s``), at no less than ``min_speed_rad_s``
    pace_intervals: float = 1.0
    min_speed_rad_s: float = math.radians(10.0)

    def validate(self) -> None:
        if not (self.pan_min_rad < self.pan_max_rad and self.tilt_min_rad < self.tilt_max_rad and self.deadband_rad >= 0):
            raise ValueError("ptu: need pan_min < pan_max, tilt_min < tilt_max, deadband >= 0")
        if not (math.isfinite(self.speed_rad_s) and self.speed_rad_s > 0):
            raise ValueError("ptu: speed_rad_s must be finite and positive")
        if not (math.isfinite(self.pace_intervals) and self.pace_intervals >= 0):
            raise ValueError("ptu: pace_intervals must be finite and >= 0")
        if not (math.isfinite(self.min_speed_rad_s) and 0 < self.min_speed_rad_s <= self.speed_rad_s):
            raise ValueError("ptu: need 0 < min_speed_rad_s <= speed_rad_s")


@dataclass(frozen=True)
class PtuSetpoint:
    pan_rad: float
    tilt_rad: float
    source: str  # "centroid" | "tracker" | "search" | "hold"


class PtuAim:
    def __init__(self, config: PtuConfig = PtuConfig()):
        self.config = config
        self.pan = 0.0
        self.tilt = 0.0

    def _set(self, pan: float, tilt: float, source: str) -> PtuSetpoint:
        c = self.config
        pan = min(max(pan, c.pan_min_rad), c.pan_max_rad)
        tilt = min(max(tilt, c.tilt_min_rad), c.tilt_max_rad)
        if abs(pan - self.pan) >= c.deadband_rad:
            self.pan = pan
        if abs(tilt - self.tilt) >= c.deadband_rad:
            self.tilt = tilt
        return PtuSetpoint(self.pan, self.tilt, source)

    def from_centroid(self, frame_pan: float, frame_tilt: float, pan_error: float, tilt_error: float,
                      base_turn: float = 0.0) -> Optional[PtuSetpoint]:
        """Set-point from one detection (eqs. 3.6.1, 3.6.2), less the robot's turn ``base_turn``
        since the frame's capture (module docstring); None for non-finite input."""
        values = (frame_pan, frame_tilt, pan_error, tilt_error, base_turn)
        if not all(math.isfinite(v) for v in values):
            return None
        return self._set(frame_pan + pan_error - base_turn, frame_tilt + tilt_error, "centroid")

    def from_bearing(self, tx: float, tz: float) -> Optional[PtuSetpoint]:
        """Pan towards a predicted target position (base-aligned frame), tilt held."""
        if not (math.isfinite(tx) and math.isfinite(tz)) or tz <= 0.0 and tx == 0.0:
            return None
        return self._set(math.atan2(-tx, tz), self.tilt, "tracker")

    def toward(self, pan: float) -> Optional[PtuSetpoint]:
        """Pan to ``pan`` (the search's look or sweep), tilt held."""
        if not math.isfinite(pan):
            return None
        return self._set(pan, self.tilt, "search")

    def hold(self) -> PtuSetpoint:
        return PtuSetpoint(self.pan, self.tilt, "hold")


def speed_ladder(min_speed_rad_s: float, max_speed_rad_s: float) -> list[float]:
    """``min`` times powers of sqrt 2 below ``max``, then ``max``."""
    ladder, speed = [], min_speed_rad_s
    while speed < max_speed_rad_s * (1.0 - 1e-9):
        ladder.append(speed)
        speed *= math.sqrt(2.0)
    return ladder + [max_speed_rad_s]


def paced_speed(step_rad: float, time_s: float, ladder: list[float]) -> float:
    """The slowest speed of ``ladder`` that covers ``step_rad`` within ``time_s`` (the top one
    when none does, or when there is no time)."""
    if not (time_s > 0 and math.isfinite(step_rad)):
        return ladder[-1]
    need = abs(step_rad) / time_s
    return next((speed for speed in ladder if speed >= need), ladder[-1])


class PtuPacing:
    """The pan speed for each centroid set-point (module docstring): ``speed(step, now)`` with
    ``step`` the change of the set-point; the interval between set-points is a running mean
    (weight ``smoothing`` on the newest), restarted after a pause longer than ``max_interval_s``."""

    def __init__(self, config: PtuConfig = PtuConfig(), smoothing: float = 0.3, max_interval_s: float = 0.5):
        self.config = config
        self.ladder = speed_ladder(config.min_speed_rad_s, config.speed_rad_s)
        self.smoothing, self.max_interval_s = smoothing, max_interval_s
        self.interval_s: Optional[float] = None
        self._last: Optional[float] = None

    def speed(self, step_rad: float, now: float) -> float:
        dt = now - self._last if self._last is not None else math.inf
        if dt > self.max_interval_s:  # the first set-point, or the first after a pause
            self.interval_s = None
        elif dt > 0:
            self.interval_s = dt if self.interval_s is None else self.interval_s + self.smoothing * (dt - self.interval_s)
        self._last = now
        if self.config.pace_intervals <= 0 or self.interval_s is None:
            return self.config.speed_rad_s
        return paced_speed(step_rad, self.config.pace_intervals * self.interval_s, self.ladder)
