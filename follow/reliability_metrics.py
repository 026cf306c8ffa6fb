"""What faults and long runs did, from a sim run's records: each fault's stop and recovery at
the platform (``fault_outcome``), each service's memory (``memory_summary``) and its CPU time
(``cpu_summary``).

Pure numpy over arrays, like follow/sim_metrics.py (the rest of the summary).
"""
from __future__ import annotations

import bisect

import numpy as np

#: A set-point below this (m/s and rad/s) counts as "zero velocity at the platform".
STOPPED_EPS = 1e-3
#: Following has resumed when the platform is commanded at least this fast with a detection
#: in the preceding ``RESUME_DETECTION_S``.
RESUME_SPEED_M_S = 0.05
RESUME_DETECTION_S = 0.5
#: The soak target counts each service's growth after its first minute. One RSS sample varies by
#: what the process touched since its allocator last gave memory back (shared/allocator.py:
#: perception 48-62 MB of anonymous memory from one 5 s sample to the next), so growth compares
#: the medians of whole minutes: a step or a leak moves a median, one high or low sample does not.
GROWTH_WINDOW_S = 60.0


def growth_after_first_minute(rows: list[tuple[float, int, float]]) -> float | None:
    """The median RSS (MB) of the last minute's samples minus the median of the second minute's
    (``GROWTH_WINDOW_S``, from the first of ``rows``: (wall time, pid, MB) of one process); None
    when the rows span less than three minutes (the windows would overlap)."""
    if not rows or rows[-1][0] - rows[0][0] < 3 * GROWTH_WINDOW_S:
        return None
    t0, end = rows[0][0], rows[-1][0]
    second = [mb for t, _, mb in rows if t0 + GROWTH_WINDOW_S <= t < t0 + 2 * GROWTH_WINDOW_S]
    last = [mb for t, _, mb in rows if t > end - GROWTH_WINDOW_S]
    if not second:
        return None
    return round(float(np.median(last) - np.median(second)), 1)


def memory_summary(samples: dict[str, list[tuple[float, int, float]]], start: float) -> dict:
    """Per service ``{rss_start_mb, rss_end_mb, growth_mb, growth_after_first_minute_mb,
    rss_max_mb, samples, restarted}`` from ``(wall time, pid, rss MB)`` samples. Start is the
    first sample at or after ``start`` (the walk's start: the services are warm by then) of the
    process that was running at the end, so a restart does not count as growth; ``restarted``
    says the pid changed. ``growth_after_first_minute_mb``: :func:`growth_after_first_minute`
    from that start (the soak target's figure)."""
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
            "growth_after_first_minute_mb": growth_after_first_minute(warm),
            "rss_max_mb": round(max(mbs), 1),
            "samples": len(warm),
            "restarted": len({r[1] for r in rows}) > 1,
        }
    return out


def cpu_summary(samples: dict[str, list[tuple[float, int, float]]], start: float, end: float, frames: int,
                processed: dict[str, int] | None = None) -> dict:
    """The CPU the services used from ``start`` to ``end``, from ``(wall time, pid, CPU seconds so
    far)`` samples: per service ``{cpu_s, cores, ms_per_frame, restarted}`` and ``total`` (the sum
    of the services'). A process's CPU counts from its last sample at or before ``start`` (from 0
    for one started later: a restart) to its last at or before ``end``; CPU a process used after
    its last sample before it died is not seen (``restarted`` says a process changed). ``cores``:
    ``cpu_s`` per second of the interval; ``ms_per_frame``: per frame of ``frames`` (the frames
    captured in it; None without any); ``processed`` (service -> frames it handled, e.g.
    perception's processed frames) adds ``ms_per_processed_frame`` to those services."""
    span = end - start
    used: dict[str, float] = {}
    restarted: dict[str, bool] = {}
    for name, rows in samples.items():
        before = [r for r in rows if r[0] <= start]
        since = before[-1:] + [r for r in rows if start < r[0] <= end]  # the process at the start, then any later
        if not since:
            continue
        pids = list(dict.fromkeys(r[1] for r in since))
        used[name] = 0.0
        for pid in pids:
            mine = [r for r in since if r[1] == pid]
            used[name] += mine[-1][2] - (mine[0][2] if mine[0][0] <= start else 0.0)
        restarted[name] = len(pids) > 1
    out: dict = {}
    for name, seconds in used.items():
        out[name] = {**_cpu_row(seconds, span, frames), "restarted": restarted[name]}
        handled = (processed or {}).get(name)
        if handled is not None:
            out[name]["ms_per_processed_frame"] = round(1000.0 * seconds / handled, 1) if handled > 0 else None
    if used:
        out["total"] = _cpu_row(sum(used.values()), span, frames)
    return out


def _cpu_row(seconds: float, span: float, frames: int) -> dict:
    return {"cpu_s": round(seconds, 2), "cores": round(seconds / span, 3) if span > 0 else None,
            "ms_per_frame": round(1000.0 * seconds / frames, 1) if frames > 0 else None}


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
