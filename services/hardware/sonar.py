"""The P3-AT's sonar ring: where its 16 transducers sit, and their latest ranges from the SIPs.

Pure code (no I/O). Facts:

- SIP layout (shared/docs/protocols.md, from AriaCoda's ArRobot SIP handling; the
  Pioneer operations manual's SIP table): after the compass byte, offset 22 from the
  packet start, a count byte n, then n pairs (sonar number u8, range u16 little-endian)
  in RangeConv units (1 mm on a P3-AT). A SIP carries only the readings taken since the
  previous SIP: ARCOS fires one transducer per array at a time, so the latest range of
  each transducer must be kept here, with its age. ``arcos.parse_sip`` decodes the pairs.
- Readings come only after the client sends SONAR 1 (ArCommands SONAR 28, int 1/0).
- The ring (AriaCoda params/p3at.p, ``SonarUnit <n> <x mm> <y mm> <heading deg>``): 8 front
  transducers 0-7 from the left side (+90 deg) to the right side (-90 deg), 8 rear ones
  8-15 from right (-90 deg) round the back to left (+90 deg); x forward, y left (REP-103).
- Reach: ``SonarMaxRange 4335`` mm in the same file; a longer or zero reading is "no echo
  within reach" and is reported as the cap.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

#: AriaCoda params/p3at.p SonarUnit lines: (x mm, y mm, heading deg), transducers 0-15.
P3AT_SONAR_UNITS_MM_DEG = (
    (147, 136, 90), (193, 119, 50), (227, 79, 30), (245, 27, 10),
    (245, -27, -10), (227, -79, -30), (193, -119, -50), (147, -136, -90),
    (-144, -136, -90), (-189, -119, -130), (-223, -79, -150), (-241, -27, -170),
    (-241, 27, 170), (-223, 79, 150), (-189, 119, 130), (-144, 136, 90),
)
#: params/p3at.p SonarMaxRange (mm): readings are capped here
P3AT_SONAR_MAX_RANGE_M = 4.335


@dataclass(frozen=True)
class Transducer:
    """One transducer's pose on the base: position (m) and pointing direction (rad, CCW from forward)."""

    x_m: float
    y_m: float
    heading_rad: float


P3AT_RING = tuple(Transducer(x / 1000.0, y / 1000.0, math.radians(h)) for x, y, h in P3AT_SONAR_UNITS_MM_DEG)
FRONT = tuple(range(0, 8))
REAR = tuple(range(8, 16))


@dataclass
class SonarRing:
    """The latest range of each transducer, from the SIPs' (number, range) readings.

    ``update`` takes one SIP's readings (ranges already in metres) at time ``t_s`` and
    returns how many it refused (a number outside the ring). A reading of 0 or beyond
    ``max_range_m`` is the cap (no echo within reach). :meth:`start` marks when the sonar
    was enabled: until its first reading a transducer reports the cap, aged from then.
    """

    transducers: tuple[Transducer, ...] = P3AT_RING
    max_range_m: float = P3AT_SONAR_MAX_RANGE_M
    readings: int = 0  # readings taken, all transducers
    refused: int = 0  # readings naming a transducer the ring does not have
    ranges_m: list[float] = field(init=False)
    _stamps: list[float | None] = field(init=False, repr=False)
    _started_t_s: float | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.ranges_m = [self.max_range_m] * len(self.transducers)
        self._stamps = [None] * len(self.transducers)

    def start(self, t_s: float) -> None:
        """The sonar was (re-)enabled at ``t_s``: readings from before are forgotten."""
        self.__post_init__()
        self._started_t_s = t_s

    @property
    def started(self) -> bool:
        return self._started_t_s is not None

    def capped(self, range_m: float) -> float:
        """A reading in metres as a range: 0, beyond reach or not finite -> the cap."""
        if not (math.isfinite(range_m) and 0.0 < range_m < self.max_range_m):
            return self.max_range_m
        return range_m

    def update(self, readings_m: list[tuple[int, float]], t_s: float) -> int:
        """Take one SIP's (number, range in m) readings; returns how many were refused."""
        refused = 0
        for number, range_m in readings_m:
            if not 0 <= number < len(self.transducers):
                refused += 1
                continue
            self.ranges_m[number] = self.capped(range_m)
            self._stamps[number] = t_s
            self.readings += 1
        self.refused += refused
        return refused

    def ages_s(self, t_s: float, cap_s: float = 1.0e6) -> list[float]:
        """Seconds since each transducer's reading (since :meth:`start` for one never read), finite."""
        origin = self._started_t_s if self._started_t_s is not None else t_s
        return [min(cap_s, max(0.0, t_s - (stamp if stamp is not None else origin))) for stamp in self._stamps]


def readings_m(sonars: list[tuple[int, int]], range_conv_mm: float) -> list[tuple[int, float]]:
    """A SIP's raw (number, range in RangeConv units) pairs in metres."""
    return [(number, units * range_conv_mm / 1000.0) for number, units in sonars]
