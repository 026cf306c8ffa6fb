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
- ``latency_ms``: for each frame, the time from its capture to the first velocity command
  that acted on it (over commands on a tracked target); ``command_age_ms``: for every such
  command, its time minus the capture time of the frame behind it (the fixed-rate ticks
  between frames re-issue the newest state, which adds up to one frame interval).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from shared.geometry import wrap_angle as wrap  # the one angle wrap

LOSS_LIMIT_S = 2.0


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


def first_command_latencies(commands) -> list[float]:
    """For each distinct capture stamp, the time from capture to the first command carrying it.

    ``commands``: rows (command stamp, capture stamp, ...) in arrival order.
    """
    first: dict[float, float] = {}
    for row in commands:
        stamp, capture = row[0], row[1]
        if capture not in first or stamp < first[capture]:
            first[capture] = stamp
    return [stamp - capture for capture, stamp in first.items()]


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


# -- reliability: memory, latency over time, fault outcomes ------------------------------------

#: A set-point below this (m/s and rad/s) counts as "zero velocity at the platform".
STOPPED_EPS = 1e-3
#: Following has resumed when the platform is commanded at least this fast with a detection
#: in the preceding ``RESUME_DETECTION_S``.
RESUME_SPEED_M_S = 0.05
RESUME_DETECTION_S = 0.5


def memory_summary(samples: dict[str, list[tuple[float, int, float]]], start: float) -> dict:
    """Per service ``{rss_start_mb, rss_end_mb, growth_mb, rss_max_mb, samples, restarted}`` from
    ``(wall time, pid, rss MB)`` samples. Start is the first sample at or after ``start`` (the
    walk's start: the services are warm by then) of the process that was running at the end,
    so a restart does not count as growth; ``restarted`` says the pid changed."""
    out = {}
    for name, rows in samples.items():
        if not rows:
            continue
        last_pid = rows[-1][1]
        mine = [r for r in rows if r[1] == last_pid]
        warm = [r for r in mine if r[0] >= start] or mine
        mbs = [r[2] for r in warm]
        out[name] = {
            "rss_start_mb": round(mbs[0], 1),
            "rss_end_mb": round(mbs[-1], 1),
            "growth_mb": round(mbs[-1] - mbs[0], 1),
            "rss_max_mb": round(max(mbs), 1),
            "samples": len(warm),
            "restarted": len({r[1] for r in rows}) > 1,
        }
    return out


def latency_windows(stamps, latencies_s, start: float, end: float, window_s: float = 60.0) -> list[dict]:
    """Latency percentiles per ``window_s`` window of the run (does the latency hold over time?):
    ``[{"from_s", "to_s", "commands", "p50", "p95", "max"}]``, times relative to ``start``."""
    t = np.asarray(stamps, dtype=float)
    lat = np.asarray(latencies_s, dtype=float)
    out = []
    lo = start
    while lo < end - 1e-9:
        hi = min(lo + window_s, end)
        mask = (t >= lo) & (t < hi)
        out.append({"from_s": round(lo - start, 1), "to_s": round(hi - start, 1), "commands": int(mask.sum()),
                    **percentiles_ms(lat[mask])})
        lo = hi
    return out


def fault_outcome(t0: float, cleared_at: float, window_end: float, truth_t, cmd_v, cmd_omega, detection_times,
                  command_times_zero=()) -> dict:
    """What one fault did at the platform, from the ground truth.

    ``t0``: injection time; ``cleared_at``: when the fault's cause was gone (a killed service
    restarted, a link back, garbage over); ``window_end``: the next fault's injection or the run's
    end (effects are attributed to the latest fault). ``truth_t, cmd_v, cmd_omega``: the
    set-point the emulated platform executes over time; ``detection_times``: capture stamps of
    detected frames; ``command_times_zero``: ``(stamp, is_zero)`` of every velocity command the
    controller published.

    - ``stop_latency_s``: from ``t0`` to the first set-point of zero (|v|, |omega| <
      ``STOPPED_EPS``) in the window, None when the platform never stopped (0 when already stopped);
    - ``resumed_after_s``: from ``t0`` to the first instant, after both the stop (if any) and
      ``cleared_at``, at which the platform is commanded forward or back at least
      ``RESUME_SPEED_M_S`` with a detection in the preceding ``RESUME_DETECTION_S``: following
      actually resumed; None when it did not within the window;
    - ``recovered``: ``resumed_after_s`` is not None;
    - ``longest_detection_gap_s``: the longest interval without a detection in the window;
    - ``stopped_by``: ``controller`` when the controller's latest command at the stop (issued after
      ``t0``) was zero, else ``platform`` (the hardware service's watchdog or liveliness stop, a
      reconnecting driver, the firmware watchdog).
    """
    t = np.asarray(truth_t, dtype=float)
    v = np.asarray(cmd_v, dtype=float)
    w = np.asarray(cmd_omega, dtype=float)
    det = np.sort(np.asarray(detection_times, dtype=float))
    inside = (t >= t0) & (t < window_end)
    stopped = inside & (np.abs(v) < STOPPED_EPS) & (np.abs(w) < STOPPED_EPS)
    stop_t = float(t[stopped][0]) if stopped.any() else None
    before = t[t < t0]
    moving_at_fault = bool(before.size and (abs(v[t < t0][-1]) >= STOPPED_EPS or abs(w[t < t0][-1]) >= STOPPED_EPS))
    stop_latency = None if stop_t is None else (max(0.0, stop_t - t0) if moving_at_fault else 0.0)
    resume_from = max(cleared_at, stop_t if stop_t is not None else t0)
    candidates = inside & (t >= resume_from) & (np.abs(v) >= RESUME_SPEED_M_S)
    resumed = None
    for ti in t[candidates]:
        k = np.searchsorted(det, ti, side="right")
        if k and ti - det[k - 1] <= RESUME_DETECTION_S:
            resumed = float(ti - t0)
            break
    in_window = det[(det >= t0) & (det < window_end)]
    gap = float(np.max(np.diff(np.concatenate([[t0], in_window, [window_end]])))) if window_end > t0 else 0.0
    stopped_by = None
    if stop_t is not None:
        commands = sorted(command_times_zero)
        k = bisect.bisect_right([c[0] for c in commands], stop_t + 0.02)
        stopped_by = "controller" if k and commands[k - 1][0] >= t0 and commands[k - 1][1] else "platform"
    return {
        "moving_at_fault": moving_at_fault,
        "stop_latency_s": None if stop_latency is None else round(stop_latency, 3),
        "stopped_by": stopped_by,
        "resumed_after_s": None if resumed is None else round(resumed, 3),
        "recovered": resumed is not None,
        "longest_detection_gap_s": round(gap, 3),
    }
