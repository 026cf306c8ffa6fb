"""What the emulated sonar ring hears: ranges from circles (people) and segments (walls), pure geometry.

No I/O (it sits beside the emulators package, not in it, so that the sim world's core
imports it without the asyncio hosts). The emulated P3-AT (emulators/pioneer.py) asks it
what each fired transducer reads. A transducer's beam is modelled as ``rays`` rays spread evenly over
``+-half_beam_rad`` about its heading; its range is the nearest hit of any ray on any
circle or segment, capped at ``max_range_m`` (no echo within reach). A transducer inside
a circle reads 0. The beam width (30 deg in all) is a modelling assumption (the Pioneer's
Polaroid-type transducers are usually described as about that wide); specular misses,
cross-talk and the minimum range of a real sonar are not modelled.

Frames: the world frame of the simulation (x, y in metres, angles counter-clockwise);
the robot pose gives the base frame, transducers sit in it (services/hardware/sonar.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

#: a person seen by a sonar at torso height: a circle of this radius (m)
PERSON_RADIUS_M = 0.25
HALF_BEAM_RAD = math.radians(15.0)
RAYS = 7


@dataclass
class SonarWorld:
    """What the sonar can hit: ``circles`` [(x, y, radius)] and ``segments`` [(x1, y1, x2, y2)], world frame."""

    circles: list[tuple[float, float, float]] = field(default_factory=list)
    segments: list[tuple[float, float, float, float]] = field(default_factory=list)


def ray_circle(ox: float, oy: float, dx: float, dy: float, cx: float, cy: float, r: float) -> float:
    """Distance along the unit ray (o, d) to the circle, 0 from inside, inf for a miss."""
    fx, fy = ox - cx, oy - cy
    b = dx * fx + dy * fy
    c = fx * fx + fy * fy - r * r
    if c <= 0.0:
        return 0.0
    disc = b * b - c
    if disc < 0.0 or b > 0.0:  # no intersection, or the circle lies behind
        return math.inf
    return -b - math.sqrt(disc)


def ray_segment(ox: float, oy: float, dx: float, dy: float, x1: float, y1: float, x2: float, y2: float) -> float:
    """Distance along the unit ray (o, d) to the segment, inf for a miss (or a parallel one)."""
    ex, ey = x2 - x1, y2 - y1
    denom = dx * ey - dy * ex
    if abs(denom) < 1e-12:
        return math.inf
    px, py = x1 - ox, y1 - oy
    t = (px * ey - py * ex) / denom  # along the ray
    s = (px * dy - py * dx) / denom  # along the segment
    return t if t >= 0.0 and 0.0 <= s <= 1.0 else math.inf


def sonar_ranges(robot_pose: tuple[float, float, float], transducers: Iterable, world: SonarWorld, max_range_m: float,
                 half_beam_rad: float = HALF_BEAM_RAD, rays: int = RAYS, only: Sequence[int] | None = None) -> list[float]:
    """The range each transducer (``x_m, y_m, heading_rad`` in the base frame) reads from the
    robot at ``robot_pose`` (x, y, theta), capped at ``max_range_m``; ``only`` picks some of
    them (in that order)."""
    x, y, theta = robot_pose
    c, s = math.cos(theta), math.sin(theta)
    chosen = list(transducers)
    if only is not None:
        chosen = [chosen[i] for i in only]
    offsets = [0.0] if rays <= 1 else [half_beam_rad * (2.0 * k / (rays - 1) - 1.0) for k in range(rays)]
    out = []
    for t in chosen:
        ox, oy = x + c * t.x_m - s * t.y_m, y + s * t.x_m + c * t.y_m
        best = max_range_m
        for offset in offsets:
            a = theta + t.heading_rad + offset
            dx, dy = math.cos(a), math.sin(a)
            for cx, cy, r in world.circles:
                best = min(best, ray_circle(ox, oy, dx, dy, cx, cy, r))
            for x1, y1, x2, y2 in world.segments:
                best = min(best, ray_segment(ox, oy, dx, dy, x1, y1, x2, y2))
        out.append(best)
    return out
