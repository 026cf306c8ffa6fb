"""The summary of a closed-loop simulation run, computed from what was recorded on the bus.

Pure numpy over arrays; ``follow sim`` feeds it the ground truth (``sim/truth``), the
perception results, the tracker states and the velocity commands, all with their
header stamps (wall-clock seconds).

Definitions (also in the README):
- ``lost``: the target went undetected for more than ``LOSS_LIMIT_S`` (2 s) after the
  first detection of the run, or the run aborted.
- ``longest_loss_s``: the longest interval between consecutive detected frames (by
  capture time), including the interval from the last detection to the end of the run.
- ``range_error_rms_m``, ``bearing_error_rms_deg``, ``orientation_error_rms_deg``: the
  tracker's estimate against the ground truth at the same instant, over the states that
  were fused from a measurement or predicted (not ``lost``). Range is the horizontal
  distance from the camera to the torso plane's centre; bearing the direction of the
  torso centre in the robot base frame (left positive); orientation the torso's heading
  relative to the robot's heading.
- ``following_error_rms_m``: true range minus the desired following distance (how well
  the controller holds the distance, rather than how well it is estimated).
- ``latency_ms``: velocity command time minus the capture time of the frame behind the
  state it used, over the commands that acted on a tracked target.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LOSS_LIMIT_S = 2.0


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def rms(values) -> float | None:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if values.size else None


def path_length(x, y) -> float:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(x), np.diff(y))))


def longest_gap(detection_times, start: float, end: float) -> float:
    """Longest interval without a detection in [first detection, end]; the whole run if none."""
    t = np.sort(np.asarray(detection_times, dtype=float))
    if t.size == 0:
        return float(end - start)
    edges = np.concatenate([t, [end]])
    return float(np.max(np.diff(edges))) if edges.size > 1 else 0.0


def percentiles_ms(seconds) -> dict:
    values = np.asarray(seconds, dtype=float) * 1e3
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {"p50": None, "p95": None, "max": None}
    return {
        "p50": float(np.percentile(values, 50)),
        "p95": float(np.percentile(values, 95)),
        "max": float(values.max()),
    }


@dataclass
class Truth:
    """Ground truth sampled in time (arrays of equal length, ``t`` increasing)."""

    t: np.ndarray
    person_x: np.ndarray
    person_y: np.ndarray
    person_heading: np.ndarray
    camera_x: np.ndarray
    camera_y: np.ndarray
    robot_theta: np.ndarray
    pan: np.ndarray

    def at(self, times) -> dict[str, np.ndarray]:
        """Interpolate every quantity at ``times`` (angles unwrapped first)."""
        times = np.asarray(times, dtype=float)
        out = {}
        for name in ("person_x", "person_y", "camera_x", "camera_y"):
            out[name] = np.interp(times, self.t, getattr(self, name))
        for name in ("person_heading", "robot_theta", "pan"):
            out[name] = wrap(np.interp(times, self.t, np.unwrap(getattr(self, name))))
        return out

    def relative(self, times) -> dict[str, np.ndarray]:
        """True range, bearing (robot frame, left positive) and orientation of the torso."""
        s = self.at(times)
        dx, dy = s["person_x"] - s["camera_x"], s["person_y"] - s["camera_y"]
        return {
            "range": np.hypot(dx, dy),
            "bearing": wrap(np.arctan2(dy, dx) - s["robot_theta"]),
            "orientation": wrap(s["person_heading"] - s["robot_theta"]),
        }


def estimation_errors(truth: Truth, times, est_range, est_bearing, est_orientation) -> dict:
    if len(times) == 0 or truth.t.size < 2:
        return {"range_error_rms_m": None, "bearing_error_rms_deg": None, "orientation_error_rms_deg": None}
    rel = truth.relative(times)
    range_err = np.asarray(est_range) - rel["range"]
    bearing_err = wrap(np.asarray(est_bearing) - rel["bearing"])
    orient_err = wrap(np.asarray(est_orientation) - rel["orientation"])
    bearing = rms(np.degrees(bearing_err))
    orientation = rms(np.degrees(orient_err))
    return {
        "range_error_rms_m": rms(range_err),
        "bearing_error_rms_deg": bearing,
        "orientation_error_rms_deg": orientation,
        "series": {"t": np.asarray(times), "range": range_err, "bearing": bearing_err, "orientation": orient_err},
    }


def following_error_rms(truth: Truth, desired_range_m: float, start: float, end: float) -> float | None:
    mask = (truth.t >= start) & (truth.t <= end)
    if not np.any(mask):
        return None
    dx = truth.person_x[mask] - truth.camera_x[mask]
    dy = truth.person_y[mask] - truth.camera_y[mask]
    return rms(np.hypot(dx, dy) - desired_range_m)


def is_finite_number(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)
