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
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from follow.sim_records import Recording, TruthSample
from shared.geometry import camera_pose, wrap_angle as wrap  # the one angle wrap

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


# -- the summary of a run ------------------------------------------------------------------------

def truth_series(truth: Sequence[TruthSample]) -> Truth:
    """The ground truth as arrays, with the camera's position from the robot pose and the PTU
    angles (the camera, not the base, is what ranges are measured from)."""
    cams = np.array([camera_pose(r.robot_x, r.robot_y, r.robot_theta, r.pan, r.tilt)[:3, 3] for r in truth],
                    dtype=float).reshape(-1, 3)
    col = lambda name: np.array([getattr(r, name) for r in truth], dtype=float)  # noqa: E731
    return Truth(t=col("stamp"), person_x=col("person_x"), person_y=col("person_y"),
                 person_heading=col("person_heading"), camera_x=cams[:, 0], camera_y=cams[:, 1],
                 robot_theta=col("robot_theta"), pan=col("pan"))


def orientation_estimate(phi) -> np.ndarray:
    """The tracker state lives in the base-aligned frame (shared.messages.TrackerState):
    phi = robot heading - target heading, so the torso's heading relative to the robot is -phi."""
    return wrap(-np.asarray(phi, dtype=float))


def summarise(rec: Recording, setup: dict, desired_range_m: float, start: float, end: float,
              aborted: str | None) -> dict:
    """The summary of one run (the contract's JSON fields) from its recording; ``setup`` (scenario,
    controller, matcher, speed_m_s) is copied in first; ``start``/``end``: the walk's wall times."""
    in_run = lambda t: start <= t <= end  # noqa: E731
    poses = [p for p in rec.poses if in_run(p.capture_stamp)]
    detections = [p.capture_stamp for p in poses if p.detected]
    longest = longest_gap(detections, start, end)
    truth_rows = [t for t in rec.truth if in_run(t.stamp)]
    result: dict = {
        **setup,
        "duration_s": round(end - start, 3),
        "frames": sum(1 for t in rec.frame_times if in_run(t)),
        "frames_with_detection": len(detections),
        "longest_loss_s": round(longest, 3),
        "lost": bool(aborted) or longest > LOSS_LIMIT_S,
        "perception_fps": len(poses) / (end - start) if end > start else 0.0,
    }
    errors = {"range_error_rms_m": None, "bearing_error_rms_deg": None, "orientation_error_rms_deg": None}
    following = None
    if len(truth_rows) >= 2:
        truth = truth_series(truth_rows)
        states = [s for s in rec.states if in_run(s.stamp) and s.status not in ("lost", "blind")]  # blind: upstream silent
        if states:
            s = np.array([(x.stamp, x.tx, x.tz, x.phi, x.bearing) for x in states], dtype=float)
            errors = estimation_errors(truth, s[:, 0], np.hypot(s[:, 1], s[:, 2]), s[:, 4], orientation_estimate(s[:, 3]))
            errors.pop("series", None)
        following = following_error_rms(truth, desired_range_m, start, end)
        result["robot_distance_m"] = path_length([r.robot_x for r in truth_rows], [r.robot_y for r in truth_rows])
        result["target_distance_m"] = path_length(truth.person_x, truth.person_y)
    else:
        result["robot_distance_m"] = 0.0
        result["target_distance_m"] = 0.0
    result.update(errors)
    result["following_error_rms_m"] = following
    tracked = [c for c in rec.commands if in_run(c.stamp) and c.reason == "track"]
    # latency_ms: per frame, capture to the first command that acted on it (the pipeline's
    # latency); command_age_ms: every command, the age of the frame behind it (the fixed-rate
    # ticks between frames re-issue the newest state, so this adds up to one frame interval).
    pairs = [(c.stamp, c.capture_stamp) for c in tracked]
    result["latency_ms"] = percentiles_ms(first_command_latencies(pairs))
    result["command_age_ms"] = percentiles_ms([c.stamp - c.capture_stamp for c in tracked])
    result["latency_windows_ms"] = latency_windows([c.stamp for c in tracked], [c.stamp - c.capture_stamp for c in tracked],
                                                   start, end)
    # Where the latency goes: capture -> pose published -> state published -> command.
    result["latency_breakdown_ms"] = {
        "perception": percentiles_ms([p.stamp - p.capture_stamp for p in poses if p.detected]),
        "tracker": percentiles_ms([s.stamp - s.capture_stamp for s in rec.states if in_run(s.stamp) and s.status == "tracking"]),
        "controller": result["latency_ms"],
    }
    result["rejected_messages"] = sum(rec.rejected_by_service.values())
    result["rejected_by_service"] = dict(rec.rejected_by_service)
    # The last heartbeat's counters of each service (its latest process): watchdog stops,
    # serial noise skipped, rejected packets, reconnections, bad frames...
    result["counters"] = {name: dict(c) for name, c in rec.counters.items()}
    if aborted:
        result["aborted"] = aborted
    return result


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
