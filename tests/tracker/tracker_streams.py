"""Simulated measurement streams for the tracker tests: a walking person, a following robot.

The person walks piecewise-constant segments (speed 0-1.5 m/s, turn rate +-1 rad/s, 1-4 s
each: not the constant-turn model either filter assumes). The robot follows with the
thesis's point-to-point law on the true geometry (so it turns and drives, and the
base-aligned frame moves). Detections come at about 12 Hz with jitter, Gaussian noise,
random drop-outs and a few longer gaps; odometry comes at 20 Hz.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.controller import laws
from services.tracker.models import PoseSample, wrap


@dataclass
class Stream:
    samples: list[PoseSample]
    odometry: list[tuple[float, float, float, float, float, float]]  # t, x, y, theta, v, omega
    truth_t: np.ndarray
    truth: np.ndarray  # (n, 3): tx, tz, phi in the base-aligned frame at truth_t
    gap: np.ndarray  # (n,) bool: no detection for more than 0.25 s before this instant


def make_stream(seed: int, duration_s: float = 30.0, noise=(0.05, 0.08, math.radians(4.0)), drop=0.1,
                gaps=3, gap_s=0.6) -> Stream:
    rng = np.random.default_rng(seed)
    dt = 0.01
    n = int(duration_s / dt)
    # person segments
    seg_v, seg_w, seg_end = [], [], []
    t = 0.0
    while t < duration_s:
        t += rng.uniform(1.0, 4.0)
        seg_end.append(t)
        seg_v.append(rng.uniform(0.0, 1.5))
        seg_w.append(rng.uniform(-1.0, 1.0))
    gap_starts = rng.uniform(3.0, duration_s - 2.0, gaps)
    xp, yp, psi = 1.0, 0.0, 0.0
    xr, yr, th = 0.0, 0.0, 0.0
    v_cmd = w_cmd = 0.0
    samples, odometry, truth_t, truth = [], [], [], []
    next_frame = 0.0
    next_odom = 0.0
    next_truth = 0.0
    for k in range(n):
        t = k * dt
        seg = int(np.searchsorted(seg_end, t))
        vp, wp = seg_v[min(seg, len(seg_v) - 1)], seg_w[min(seg, len(seg_w) - 1)]
        # relative geometry, base-aligned frame
        dx, dy = xp - xr, yp - yr
        fwd = dx * math.cos(th) + dy * math.sin(th)
        left = -dx * math.sin(th) + dy * math.cos(th)
        rel = np.array([-left, fwd, wrap(th - psi)])
        if t >= next_truth:
            truth_t.append(t)
            truth.append(rel)
            next_truth += 0.05
        if t >= next_odom:
            odometry.append((t, xr, yr, th, v_cmd, w_cmd))
            next_odom += 0.05
        if t >= next_frame:
            in_gap = any(g <= t < g + gap_s for g in gap_starts)
            if not in_gap and rng.uniform() > drop:
                z = rel + rng.normal(0.0, noise)
                samples.append(PoseSample(t, float(z[0]), float(z[1]), float(wrap(z[2])), 0.3))
            next_frame += rng.uniform(0.8, 1.2) / 12.0
        # the robot's p2p controller on the truth, at 20 Hz
        if k % 5 == 0:
            geo = laws.geometry(rel[0], rel[1], rel[2])
            v_raw = float(laws.v_pi(geo, 0.0))
            w_raw = float(laws.omega_p2p(geo))
            v, w = laws.limit(v_raw, w_raw, v_cmd, w_cmd, 0.05)
            v_cmd, w_cmd = float(v), float(w)
        xr += v_cmd * math.cos(th) * dt
        yr += v_cmd * math.sin(th) * dt
        th = wrap(th + w_cmd * dt)
        xp += vp * math.cos(psi) * dt
        yp += vp * math.sin(psi) * dt
        psi = wrap(psi + wp * dt)
    truth_t = np.array(truth_t)
    sample_t = np.array([s.t for s in samples])
    last = np.searchsorted(sample_t, truth_t, side="right") - 1
    since = np.where(last >= 0, truth_t - sample_t[np.maximum(last, 0)], np.inf)
    return Stream(samples, odometry, truth_t, np.array(truth), since > 0.25)


def run_tracker(tracker, stream: Stream, delay_s: float = 0.0):
    """Feed ``stream`` in time order (samples arrive ``delay_s`` after capture); estimate at
    every truth instant. Returns (estimates (n, 3) with NaN where lost, statuses)."""
    events = [(o[0], 0, o) for o in stream.odometry] + [(s.t + delay_s, 1, s) for s in stream.samples]
    events += [(t, 2, i) for i, t in enumerate(stream.truth_t)]
    events.sort(key=lambda e: (e[0], e[1]))
    out = np.full((len(stream.truth_t), 3), np.nan)
    statuses = [""] * len(stream.truth_t)
    for t, kind, item in events:
        if kind == 0:
            tracker.add_odometry(*item)
        elif kind == 1:
            tracker.update(item)
        else:
            est = tracker.estimate(t)
            statuses[item] = est.status
            if est.status != "lost":
                out[item] = (est.tx, est.tz, est.phi)
    return out, statuses


def errors(estimates: np.ndarray, stream: Stream, mask=None) -> dict:
    """RMS position error (m) and RMS heading error (deg) where an estimate exists."""
    ok = ~np.isnan(estimates[:, 0])
    if mask is not None:
        ok &= mask
    d = estimates[ok] - stream.truth[ok]
    pos = float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)))
    ang = float(np.degrees(np.sqrt(np.mean(wrap_array(d[:, 2]) ** 2))))
    return {"position_rms_m": pos, "phi_rms_deg": ang, "n": int(ok.sum())}


def wrap_array(a):
    return (a + np.pi) % (2 * np.pi) - np.pi
