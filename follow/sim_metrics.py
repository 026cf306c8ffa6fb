"""The summary of a closed-loop simulation run, computed from what was recorded on the bus.

Pure numpy over arrays and the samples of follow/sim_records.py; ``follow sim`` feeds it the
ground truth (``sim/truth``), the perception results, the tracker states, the follower's
states and the velocity commands, all with their header stamps (wall-clock seconds). Every
interval counts from the start of the walk to its end. Definitions (also in the README):

- ``frames``: the frames captured during the walk (by capture stamp: those the supervisor
  received and those perception processed), so ``frames_with_detection`` <= ``frames``.
- ``longest_loss_s``: the longest interval without a detected frame (by capture time) from
  the start of the walk to its end: a loss at the start counts, and so does one at the end.
- ``tracker_lost_s``: the time the tracker said ``lost`` (or ``blind``), or said nothing
  for longer than ``STATE_HOLD_S``.
- ``lost``: the run aborted, or the target went undetected for longer than the tracker's own
  loss timeout (``lost_after_s``, 2 s: the tracker declares it lost then), or the tracker said
  lost at any time (``tracker_lost_s`` > 0).
- ``wrong_target_s``: the time the tracker's estimate (placed in the world from the camera's
  true pose) was nearer another person than the target; ``wrong_target_by_status_s`` splits
  it by the tracker's status (``tracking``: fused from detections, another person's or a
  corrupted pose; ``predicting``/``lost``: coasted there).
- ``occlusions``: the intervals in which the target was inside the camera's view but less
  than ``OCCLUDED_BELOW`` of its print was visible (other people in front), each with its
  ``start_s``, ``duration_s`` and ``reacquired_after_s`` (from its end to the next detection;
  None when there was none before the next occlusion or the end).
- ``min_distance_m``: the least distance from the camera to any person, target included.
- ``searches``: each time the follower went ``searching``: ``lost_at_s`` and ``found_after_s``
  (None when it gave up or the run ended first).
- ``range_error_rms_m``, ``bearing_error_rms_deg``, ``orientation_error_rms_deg``: the
  tracker's estimate against the ground truth at the same instant, over the states that
  were fused from a measurement or predicted (not ``lost``). Range is the horizontal
  distance from the camera to the torso plane's centre; bearing the direction of the
  torso centre in the robot base frame (left positive); orientation the torso's heading
  relative to the robot's heading.
- ``following_error_rms_m``: true range minus the desired following distance (how well
  the controller holds the distance, rather than how well it is estimated);
  ``obstructed_s`` and ``following_error_unobstructed_rms_m``: how long a pedestrian stood in
  the robot's path ahead, and the following error away from those times (follow/sim_obstruction.py).
- ``latency_ms``: for each frame, the time from its capture to the first velocity command
  that acted on it (over commands on a tracked target); ``command_age_ms``: for every such
  command, its time minus the capture time of the frame behind it (the fixed-rate ticks
  between frames re-issue the newest state, which adds up to one frame interval);
  ``latency_windows_ms`` the command age and ``frame_latency_windows_ms`` the per-frame
  latency, each per minute of the run.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from follow.sim_obstruction import obstruction_summary
from follow.sim_records import Recording, TruthSample
from shared.geometry import camera_pose, wrap_angle as wrap  # the one angle wrap

#: The tracker's loss timeout (services/tracker/ekf.py TrackerConfig.lost_after_s) unless told.
LOST_AFTER_S = 2.0
#: A tracker state speaks for at most this long; silence beyond counts as no estimate.
STATE_HOLD_S = 0.5
#: The target counts as occluded when less than this fraction of its print is visible.
OCCLUDED_BELOW = 0.5
#: The tracker statuses without an estimate of the target.
NO_ESTIMATE = ("lost", "blind")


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
    """Longest interval without a detection in [start, end]: from the start to the first
    detection, between detections, from the last one to the end; the whole run if none."""
    t = np.sort(np.asarray(detection_times, dtype=float))
    t = t[(t >= start) & (t <= end)]
    return float(np.max(np.diff(np.concatenate([[start], t, [end]]))))


def time_where(stamps, flags, start: float, end: float, hold_s: float = np.inf, missing: bool = False) -> float:
    """Total time in [start, end] at which the latest sample said True. Each sample (stamp,
    flag) holds from its stamp until the next one, for at most ``hold_s``; where no sample
    speaks (before the first, after a silence longer than ``hold_s``) the time counts as
    ``missing``."""
    t = np.asarray(stamps, dtype=float)
    order = np.argsort(t, kind="stable")
    t, f = t[order], np.asarray(flags, dtype=bool)[order]
    if end <= start:
        return 0.0
    until = np.minimum(np.append(t[1:], np.inf), t + hold_s)
    covered = np.maximum(np.clip(until, start, end) - np.clip(t, start, end), 0.0)
    out = float(np.sum(covered[f]))
    if missing:
        out += (end - start) - float(np.sum(covered))
    return out


def true_intervals(t, flags) -> list[tuple[float, float | None]]:
    """The runs of True in the sampled ``flags``: (the first True sample's time, the first False
    sample's time after it, or None when still True at the last sample)."""
    t = np.asarray(t, dtype=float)
    f = np.asarray(flags, dtype=bool)
    out: list[tuple[float, float | None]] = []
    opened = None
    for ti, fi in zip(t, f):
        if fi and opened is None:
            opened = float(ti)
        elif not fi and opened is not None:
            out.append((opened, float(ti)))
            opened = None
    if opened is not None:
        out.append((opened, None))
    return out


def first_commands(commands) -> list[tuple[float, float]]:
    """For each distinct capture stamp, (the first command's stamp, the capture stamp).

    ``commands``: rows (command stamp, capture stamp, ...) in arrival order.
    """
    first: dict[float, float] = {}
    for row in commands:
        stamp, capture = row[0], row[1]
        if capture not in first or stamp < first[capture]:
            first[capture] = stamp
    return [(stamp, capture) for capture, stamp in first.items()]


def first_command_latencies(commands) -> list[float]:
    """For each distinct capture stamp, the time from capture to the first command carrying it
    (``commands`` as :func:`first_commands`)."""
    return [stamp - capture for stamp, capture in first_commands(commands)]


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


def occlusions(truth_t, in_view, visible, detection_times, start: float, end: float,
               occluded_below: float = OCCLUDED_BELOW) -> list[dict]:
    """The intervals in [start, end] in which the target was in the camera's view but less than
    ``occluded_below`` of its print was visible: ``start_s`` (after ``start``), ``duration_s``
    (to ``end`` when it never ended) and ``reacquired_after_s``, from its end to the first
    detection after it and before the next occlusion; None when there was none.
    ``observed_after_s``: how long the run watched for that detection (from the end to the next
    occlusion or the end of the run; None when it never ended), so a None there says whether
    the target was not found or the run stopped looking first."""
    t = np.asarray(truth_t, dtype=float)
    inside = (t >= start) & (t <= end)
    hidden = np.asarray(in_view, dtype=bool) & (np.asarray(visible, dtype=float) < occluded_below)
    spans = true_intervals(t[inside], hidden[inside])
    det = np.sort(np.asarray(detection_times, dtype=float))
    out = []
    for i, (t0, t1) in enumerate(spans):
        reacquired = observed = None
        if t1 is not None:
            limit = spans[i + 1][0] if i + 1 < len(spans) else end
            after = det[(det >= t1) & (det <= limit)]
            reacquired = round(float(after[0] - t1), 3) if after.size else None
            observed = round(float(limit - t1), 3)
        out.append({"start_s": round(t0 - start, 3), "duration_s": round((end if t1 is None else t1) - t0, 3),
                    "reacquired_after_s": reacquired, "observed_after_s": observed})
    return out


def _positions(rows) -> np.ndarray:
    """(n, 2) positions from n rows of (x, y, ...)."""
    return np.asarray([tuple(r)[:2] for r in rows], dtype=float).reshape(-1, 2)


def estimate_in_world(truth: Truth, times, est_range, est_bearing) -> tuple[np.ndarray, np.ndarray]:
    """The tracker's estimates as world positions: from the camera's true position along the
    estimated bearing (robot base frame, left positive) at the estimated range."""
    s = truth.at(times)
    heading = s["robot_theta"] + np.asarray(est_bearing, dtype=float)
    rng = np.asarray(est_range, dtype=float)
    return s["camera_x"] + rng * np.cos(heading), s["camera_y"] + rng * np.sin(heading)


def nearer_another(est_x, est_y, target_x, target_y, people) -> np.ndarray:
    """Per estimate i: is some other person (``people[i]``: their (x, y, ...) rows at that
    instant) nearer to it than the target?"""
    out = np.zeros(len(est_x), dtype=bool)
    for i, others in enumerate(people):
        others = _positions(others)
        if others.size:
            to_target = np.hypot(est_x[i] - target_x[i], est_y[i] - target_y[i])
            out[i] = bool(np.min(np.hypot(others[:, 0] - est_x[i], others[:, 1] - est_y[i])) < to_target)
    return out


def min_distance(camera_x, camera_y, person_x, person_y, people) -> float | None:
    """The least distance from the camera to any person: the target (``person_x/y``) or one of
    ``people[i]`` (their (x, y, ...) rows at sample i); None without samples."""
    if len(camera_x) == 0:
        return None
    best = float(np.min(np.hypot(np.asarray(person_x) - camera_x, np.asarray(person_y) - camera_y)))
    for cx, cy, others in zip(camera_x, camera_y, people):
        others = _positions(others)
        if others.size:
            best = min(best, float(np.min(np.hypot(others[:, 0] - cx, others[:, 1] - cy))))
    return best


def searches(stamps, states, since, start: float, end: float) -> list[dict]:
    """Each time the follower went ``searching`` in [start, end]: ``lost_at_s`` (when it began,
    after ``start``) and ``found_after_s`` (until it was ``following`` again; None when it gave
    up or the run ended first). ``since``: when each state began (0 or less: its stamp)."""
    order = np.argsort(np.asarray(stamps, dtype=float), kind="stable")
    out: list[dict] = []
    current, opened = None, None
    for i in order:
        stamp, state = float(stamps[i]), states[i]
        began = float(since[i]) if since[i] and since[i] > 0 else stamp
        if state == current or stamp > end:
            continue
        if state == "searching" and began >= start:
            opened = {"lost_at_s": round(began - start, 3), "found_after_s": None}
            out.append(opened)
        elif state == "following" and opened is not None:
            opened["found_after_s"] = round(began - start - opened["lost_at_s"], 3)
            opened = None
        elif state != "searching":
            opened = None  # given up: it stays None
        current = state
    return out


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
              aborted: str | None, lost_after_s: float = LOST_AFTER_S) -> dict:
    """The summary of one run (the contract's JSON fields) from its recording; ``setup`` (scenario,
    controller, matcher, speed_m_s, world) is copied in first; ``start``/``end``: the walk's wall
    times; ``lost_after_s``: the tracker's loss timeout."""
    in_run = lambda t: start <= t <= end  # noqa: E731
    poses = [p for p in rec.poses if in_run(p.capture_stamp)]
    detections = [p.capture_stamp for p in poses if p.detected]
    longest = longest_gap(detections, start, end)
    states = sorted(rec.states, key=lambda x: x.stamp)
    tracker_lost = time_where([x.stamp for x in states], [x.status in NO_ESTIMATE for x in states], start, end,
                              STATE_HOLD_S, missing=True)
    truth_rows = [t for t in rec.truth if in_run(t.stamp)]
    frames = {t for t in rec.frame_stamps if in_run(t)} | {p.capture_stamp for p in poses}
    result: dict = {
        **setup,
        "duration_s": round(end - start, 3),
        "frames": len(frames),
        "frames_with_detection": len(set(detections)),
        "longest_loss_s": round(longest, 3),
        "tracker_lost_s": round(tracker_lost, 3),
        "lost": bool(aborted) or longest > lost_after_s or tracker_lost > 0.0,
        "perception_fps": len(poses) / (end - start) if end > start else 0.0,
    }
    errors = {"range_error_rms_m": None, "bearing_error_rms_deg": None, "orientation_error_rms_deg": None}
    following = None
    wrong_target = 0.0
    wrong_by_status = {"tracking": 0.0, "predicting": 0.0, "lost": 0.0}
    nearest = None
    if len(truth_rows) >= 2:
        truth = truth_series(truth_rows)
        people = [r.people for r in truth_rows]
        all_states = np.array([(x.stamp, x.tx, x.tz, x.phi, x.bearing) for x in states], dtype=float).reshape(-1, 5)
        use = np.array([in_run(x.stamp) and x.status not in NO_ESTIMATE for x in states], dtype=bool)  # blind: upstream silent
        if use.any():
            s = all_states[use]
            est_range = np.hypot(s[:, 1], s[:, 2])
            errors = estimation_errors(truth, s[:, 0], est_range, s[:, 4], orientation_estimate(s[:, 3]))
            errors.pop("series", None)
            est_x, est_y = estimate_in_world(truth, s[:, 0], est_range, s[:, 4])
            at = truth.at(s[:, 0])
            # the other people where they were at each estimate: the truth sample at or before it
            k = np.clip(np.searchsorted(truth.t, s[:, 0], side="right") - 1, 0, len(people) - 1)
            wrong = np.zeros(len(states), dtype=bool)
            wrong[use] = nearer_another(est_x, est_y, at["person_x"], at["person_y"], [people[i] for i in k])
            wrong_target = time_where(all_states[:, 0], wrong, start, end, STATE_HOLD_S)
            statuses = np.array([x.status for x in states])
            # a wrong estimate fused from another person's detections (tracking) is not one
            # coasted past the target (predicting, lost): where to look differs
            wrong_by_status = {status: round(time_where(all_states[:, 0], wrong & (statuses == status), start, end,
                                                        STATE_HOLD_S), 3) for status in ("tracking", "predicting", "lost")}
        following = following_error_rms(truth, desired_range_m, start, end)
        result.update(obstruction_summary(truth.t, [r.robot_x for r in truth_rows], [r.robot_y for r in truth_rows],
                                          [r.robot_theta for r in truth_rows], people,
                                          np.hypot(truth.person_x - truth.camera_x, truth.person_y - truth.camera_y)
                                          - desired_range_m, start, end))
        nearest = min_distance(truth.camera_x, truth.camera_y, truth.person_x, truth.person_y, people)
        result["robot_distance_m"] = path_length([r.robot_x for r in truth_rows], [r.robot_y for r in truth_rows])
        result["target_distance_m"] = path_length(truth.person_x, truth.person_y)
    else:
        result["robot_distance_m"] = 0.0
        result["target_distance_m"] = 0.0
        result.update({"obstructed_s": 0.0, "following_error_unobstructed_rms_m": None})
    result.update(errors)
    result["following_error_rms_m"] = following
    result["wrong_target_s"] = round(wrong_target, 3)
    result["wrong_target_by_status_s"] = wrong_by_status
    # to the millimetre, as the times are to the millisecond: a pedestrian stepping round the
    # robot at the world's 0.8 m came out 0.7999999999999999 and failed #14's 0.8 m by float noise
    result["min_distance_m"] = None if nearest is None else round(nearest, 3)
    # a world that does not report visibility (None) has no occlusions to count
    result["occlusions"] = occlusions([r.stamp for r in truth_rows], [bool(r.target_in_view) for r in truth_rows],
                                      [1.0 if r.target_visible is None else r.target_visible for r in truth_rows],
                                      detections, start, end)
    result["searches"] = searches([f.stamp for f in rec.follower], [f.state for f in rec.follower],
                                  [f.since for f in rec.follower], start, end)
    tracked = [c for c in rec.commands if in_run(c.stamp) and c.reason == "track"]
    # latency_ms: per frame, capture to the first command that acted on it (the pipeline's
    # latency); command_age_ms: every command, the age of the frame behind it (the fixed-rate
    # ticks between frames re-issue the newest state, so this adds up to one frame interval).
    pairs = [(c.stamp, c.capture_stamp) for c in tracked]
    firsts = first_commands(pairs)
    frame_latencies = [f - c for f, c in firsts]
    result["latency_ms"] = percentiles_ms(frame_latencies)
    result["command_age_ms"] = percentiles_ms([c.stamp - c.capture_stamp for c in tracked])
    result["latency_windows_ms"] = latency_windows([c.stamp for c in tracked], [c.stamp - c.capture_stamp for c in tracked],
                                                   start, end)
    # #19's soak target is the per-frame latency in every minute: latency_ms's figure per window
    # (by the first command's time; "commands" there counts the frames acted on)
    result["frame_latency_windows_ms"] = latency_windows([f for f, _ in firsts], frame_latencies, start, end)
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
