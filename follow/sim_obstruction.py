"""Pedestrians in the robot's way during a sim run: when one stood in its path ahead, and the following error away from those times.

The realistic world's crosser walks between the robot and the target, and the sonar's lead
rule (services/controller/safety.py) holds the robot a time gap behind whoever is in its
path: it falls back, and the run's following error is then mostly the pedestrians' (session 10:
0.50-0.68 m rms over kept runs, 0.05-0.09 m away from them on ``turn`` and ``circle``). Two
summary fields tell the two apart; ``following_error_rms_m`` stays the run's figure:

- ``obstructed_s``: the time (truth samples within the walk) some pedestrian's body axis stood
  in the robot's corridor ahead: 0 to ``AHEAD_M`` in front of the robot's centre and within
  the sonar corridor's half width plus a body's radius of its axis (the body's near side in
  the corridor the controller keeps clear);
- ``following_error_unobstructed_rms_m``: the rms following error over the samples of the walk
  at least ``CATCH_UP_S`` after any obstruction (a robot held back needs a few seconds to
  close up again); None when no such sample is left.
"""
from __future__ import annotations

import numpy as np

from services.controller.safety import SafetyConfig
from shared.world import BODY_RADIUS_M

AHEAD_M = 2.0
HALF_WIDTH_M = SafetyConfig().corridor_half_width_m + BODY_RADIUS_M
CATCH_UP_S = 3.0


def obstructed(robot_x, robot_y, robot_theta, people) -> np.ndarray:
    """Per truth sample: was some pedestrian in the corridor ahead? ``people``: per sample, a
    sequence of (x, y, ...) ground points (world frame)."""
    flags = np.zeros(len(robot_x), dtype=bool)
    for i, (x, y, th, crowd) in enumerate(zip(robot_x, robot_y, robot_theta, people)):
        if not crowd:
            continue
        p = np.asarray([q[:2] for q in crowd], dtype=float)
        dx, dy = p[:, 0] - x, p[:, 1] - y
        ahead = dx * np.cos(th) + dy * np.sin(th)
        side = -dx * np.sin(th) + dy * np.cos(th)
        flags[i] = bool(np.any((ahead > 0.0) & (ahead < AHEAD_M) & (np.abs(side) < HALF_WIDTH_M)))
    return flags


def obstruction_summary(t, robot_x, robot_y, robot_theta, people, following_error_m, start: float, end: float) -> dict:
    """``obstructed_s`` and ``following_error_unobstructed_rms_m`` (module docstring) over the
    samples with ``start <= t <= end``; ``following_error_m`` per sample (distance - desired)."""
    t = np.asarray(t, dtype=float)
    err = np.asarray(following_error_m, dtype=float)
    inside = (t >= start) & (t <= end)
    blocked = obstructed(robot_x, robot_y, robot_theta, people)
    if t.size < 2 or not inside.any():
        return {"obstructed_s": 0.0, "following_error_unobstructed_rms_m": None}
    dt = np.diff(t, append=t[-1])  # each sample holds until the next
    last = np.maximum.accumulate(np.where(blocked, t, -np.inf))  # the latest obstruction so far
    clear = inside & ~(t - last <= CATCH_UP_S)
    return {"obstructed_s": round(float(np.sum(dt[inside & blocked])), 3),
            "following_error_unobstructed_rms_m": float(np.sqrt(np.mean(err[clear] ** 2))) if clear.any() else None}
